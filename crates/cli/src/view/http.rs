//! The little HTTP/1.1 that `nevstereo view` speaks: one request per connection (`Connection: close`), a head of
//! at most [`MAX_HEAD`] bytes, a body of at most [`MAX_BODY`] bytes given by `Content-Length`; anything else is
//! answered with a 4xx status and a message, never a crash.

use std::io::{Read, Write};

/// The most bytes of a request's line and headers.
pub const MAX_HEAD: usize = 16 * 1024;
/// The most bytes of a request's body.
pub const MAX_BODY: usize = 64 * 1024;

/// A request as read.
#[derive(Debug)]
pub struct Request {
    pub method: String,
    /// The path, without the query.
    pub path: String,
    pub body: Vec<u8>,
}

/// A response to send.
#[derive(Debug)]
pub struct Response {
    pub status: u16,
    pub content_type: &'static str,
    pub body: Vec<u8>,
    /// Extra header lines (`Name: value`).
    pub headers: Vec<String>,
}

impl Response {
    /// A plain-text response (the message ends with a newline).
    pub fn text(status: u16, msg: impl Into<String>) -> Response {
        let mut body = msg.into().into_bytes();
        body.push(b'\n');
        Response { status, content_type: "text/plain; charset=utf-8", body, headers: vec![] }
    }
    /// A body of a given type, status 200.
    pub fn ok(content_type: &'static str, body: Vec<u8>) -> Response {
        Response { status: 200, content_type, body, headers: vec![] }
    }
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        413 => "Payload Too Large",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        _ => "Status",
    }
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Reads one request; a malformed, cut or oversized one gives the response that says why.
pub fn read_request(s: &mut impl Read) -> Result<Request, Response> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 4096];
    let head_end = loop {
        if let Some(i) = find(&buf, b"\r\n\r\n") {
            break i;
        }
        if buf.len() > MAX_HEAD {
            return Err(Response::text(400, format!("the request's head is over {MAX_HEAD} bytes")));
        }
        match s.read(&mut chunk) {
            Ok(0) => return Err(Response::text(400, "the request ended before its head did (no blank line)")),
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return Err(Response::text(408, "the request did not arrive in time"));
            }
            Err(e) => return Err(Response::text(400, format!("reading the request: {e}"))),
        }
    };
    let head =
        std::str::from_utf8(&buf[..head_end]).map_err(|_| Response::text(400, "the request's head is not UTF-8"))?;
    let mut lines = head.split("\r\n");
    let line = lines.next().unwrap_or_default();
    let parts: Vec<&str> = line.split(' ').collect();
    let [method, target, version] = parts[..] else {
        return Err(Response::text(400, "the request line is not 'METHOD /path HTTP/1.1'"));
    };
    if method.is_empty() || !method.bytes().all(|b| b.is_ascii_uppercase()) || !target.starts_with('/') {
        return Err(Response::text(400, "the request line is not 'METHOD /path HTTP/1.1'"));
    }
    if !version.starts_with("HTTP/1.") {
        return Err(Response::text(400, format!("unsupported protocol {version:?} (HTTP/1.x only)")));
    }
    let mut length = 0usize;
    for h in lines {
        let Some((name, value)) = h.split_once(':') else {
            return Err(Response::text(400, format!("a header line without a colon: {h:?}")));
        };
        let (name, value) = (name.trim().to_ascii_lowercase(), value.trim());
        if name == "content-length" {
            length =
                value.parse().map_err(|_| Response::text(400, format!("Content-Length {value:?} is not a number")))?;
            if length > MAX_BODY {
                return Err(Response::text(413, format!("the body is {length} bytes, more than {MAX_BODY}")));
            }
        } else if name == "transfer-encoding" {
            return Err(Response::text(400, "a Transfer-Encoding body is not accepted; send Content-Length"));
        }
    }
    let mut body = buf[head_end + 4..].to_vec();
    if body.len() > length {
        return Err(Response::text(400, "more bytes than Content-Length (one request per connection)"));
    }
    while body.len() < length {
        match s.read(&mut chunk) {
            Ok(0) => return Err(Response::text(400, format!("the body ended at {} of {length} bytes", body.len()))),
            Ok(n) => body.extend_from_slice(&chunk[..n]),
            Err(_) => return Err(Response::text(408, "the body did not arrive in time")),
        }
        if body.len() > length {
            return Err(Response::text(400, "more bytes than Content-Length (one request per connection)"));
        }
    }
    let path = target.split_once('?').map_or(target, |(p, _)| p).to_string();
    Ok(Request { method: method.to_string(), path, body })
}

/// Writes a response and closes the exchange.
pub fn write_response(s: &mut impl Write, r: &Response) -> std::io::Result<()> {
    let mut head = format!(
        "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nConnection: close\r\nCache-Control: no-store\r\n",
        r.status,
        reason(r.status),
        r.content_type,
        r.body.len()
    );
    for h in &r.headers {
        head.push_str(h);
        head.push_str("\r\n");
    }
    head.push_str("\r\n");
    s.write_all(head.as_bytes())?;
    s.write_all(&r.body)?;
    s.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(bytes: &[u8]) -> Result<Request, Response> {
        read_request(&mut std::io::Cursor::new(bytes.to_vec()))
    }

    #[test]
    fn requests_parse_and_bad_ones_are_4xx_with_a_reason() {
        let r = read(b"POST /render?x=1 HTTP/1.1\r\nHost: a\r\nContent-Length: 2\r\n\r\n{}").unwrap();
        assert_eq!((r.method.as_str(), r.path.as_str(), &r.body[..]), ("POST", "/render", &b"{}"[..]));
        let r = read(b"GET / HTTP/1.0\r\n\r\n").unwrap();
        assert_eq!((r.method.as_str(), r.path.as_str(), r.body.len()), ("GET", "/", 0));
        let cases: [(&[u8], u16, &str); 8] = [
            (b"\x00\xff\xfe garbage\r\n\r\n", 400, "UTF-8"),
            (b"garbage\r\n\r\n", 400, "request line"),
            (b"GET / SPDY/3\r\n\r\n", 400, "protocol"),
            (b"GET / HTTP/1.1\r\nno colon\r\n\r\n", 400, "colon"),
            (b"GET / HTTP/1.1\r\nContent-Length: x\r\n\r\n", 400, "not a number"),
            (b"POST / HTTP/1.1\r\nContent-Length: 99999999\r\n\r\n", 413, "more than"),
            (b"POST / HTTP/1.1\r\nContent-Length: 5\r\n\r\n{}", 400, "ended at 2"),
            (b"GET / HTTP/1.1\r\nHost: a", 400, "before its head"),
        ];
        for (bytes, status, msg) in cases {
            let e = read(bytes).unwrap_err();
            let text = String::from_utf8_lossy(&e.body).into_owned();
            assert_eq!(e.status, status, "{:?}: {text}", String::from_utf8_lossy(bytes));
            assert!(text.contains(msg), "{:?}: {text}", String::from_utf8_lossy(bytes));
        }
        let long = [b"GET /".as_slice(), &vec![b'a'; MAX_HEAD + 10]].concat();
        assert_eq!(read(&long).unwrap_err().status, 400);
        let mut out = vec![];
        write_response(&mut out, &Response::text(404, "no")).unwrap();
        let out = String::from_utf8(out).unwrap();
        assert!(out.starts_with("HTTP/1.1 404 Not Found\r\n") && out.ends_with("\r\n\r\nno\n"), "{out}");
    }
}
