//! `nevstereo view CKPT --data DATA` on an ephemeral loopback port: the page, a render as PNG of the asked size,
//! and for garbage bytes, bad JSON, a huge size (refused before rendering), an unknown path: a 4xx with a message,
//! the server still answering afterwards. A non-loopback `--bind` is refused.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{bin, ok};

/// Ends the server when the test ends, however it ends.
struct Server(Child);
impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Sends raw bytes (the write side closed after them) and returns the status and the body.
fn exchange(port: u16, bytes: &[u8]) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    s.write_all(bytes).unwrap();
    s.shutdown(std::net::Shutdown::Write).unwrap();
    let mut resp = vec![];
    s.read_to_end(&mut resp).unwrap();
    let head_end = resp.windows(4).position(|w| w == b"\r\n\r\n").expect("a response head");
    let head = String::from_utf8_lossy(&resp[..head_end]).into_owned();
    let status = head.split(' ').nth(1).and_then(|s| s.parse().ok()).unwrap_or_else(|| panic!("bad head {head}"));
    (status, resp[head_end + 4..].to_vec())
}

fn post(port: u16, body: &str) -> (u16, Vec<u8>) {
    exchange(
        port,
        format!("POST /render HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\n\r\n{body}", body.len()).as_bytes(),
    )
}

fn camera(w: u32, h: u32, extra: &str) -> String {
    // a camera at the origin looking along +z (what it sees does not matter here, only the answer's size)
    format!(
        "{{\"c2w\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1], \"fx\": {}, \"fy\": {}, \"cx\": {}, \"cy\": {}, \"width\": {w}, \
         \"height\": {h}{extra}}}",
        w as f64,
        w as f64,
        w as f64 / 2.0,
        h as f64 / 2.0
    )
}

/// A 6-view 32x24 synthetic tabletop in `dir/data`.
fn tiny_tabletop(dir: &std::path::Path) -> std::path::PathBuf {
    let data = dir.join("data");
    ok(bin()
        .args(["--quiet", "synth", "--scene", "tabletop", "--views", "6", "--width", "32", "--height", "24"])
        .args(["--supersampling", "1", "--shadow-rays", "1", "--out"])
        .arg(&data));
    data
}

#[test]
fn view_serves_the_page_and_renders_and_refuses_bad_requests_with_400() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tiny_tabletop(tmp.path());
    let ckpt = tmp.path().join("field");
    ok(bin().args(["--quiet", "train", "--preset", "test", "--iters", "20"]).arg(&data).arg("--out").arg(&ckpt));

    // only loopback
    let o = bin().arg("view").arg(&ckpt).arg("--data").arg(&data).args(["--bind", "0.0.0.0:0"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("loopback"), "{err}");

    let (server, port) = start(&[ckpt.as_os_str(), "--data".as_ref(), data.as_os_str()]);

    let (status, page) = exchange(port, b"GET / HTTP/1.1\r\nHost: x\r\n\r\n");
    let page = String::from_utf8_lossy(&page);
    assert_eq!(status, 200);
    assert!(page.contains("nv-canvas") && page.contains("nv-live") && page.contains("nevstereoViewer"), "{page:.300}");

    let (status, png) = post(port, &camera(40, 30, ""));
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&png));
    let img = image::load_from_memory(&png).unwrap();
    assert_eq!((img.width(), img.height()), (40, 30));
    let (status, png) = post(port, &camera(20, 10, ", \"output\": \"depth\""));
    assert_eq!(status, 200);
    assert_eq!(image::load_from_memory(&png).unwrap().width(), 20);

    let t0 = Instant::now();
    let cases: Vec<(Vec<u8>, u16, &str)> = vec![
        (b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03\r\n\r\n".to_vec(), 400, "not UTF-8"),
        (b"hello there\r\n\r\n".to_vec(), 400, "request line"),
        (b"\x00\x01\x02".to_vec(), 400, "ended"),
        (b"POST /render HTTP/1.1\r\nContent-Length: 9\r\n\r\n{\"c2w\": [".to_vec(), 400, "not valid JSON"),
        (b"POST /render HTTP/1.1\r\nContent-Length: 4\r\n\r\n\xff\xfe\x00\x01".to_vec(), 400, "not valid JSON"),
        (
            format!(
                "POST /render HTTP/1.1\r\nContent-Length: {}\r\n\r\n{}",
                camera(100000, 100000, "").len(),
                camera(100000, 100000, "")
            )
            .into_bytes(),
            400,
            "1..=4096",
        ),
        (
            format!(
                "POST /render HTTP/1.1\r\nContent-Length: {}\r\n\r\n{}",
                camera(4000, 4000, "").len(),
                camera(4000, 4000, "")
            )
            .into_bytes(),
            400,
            "more than",
        ),
        (b"GET /nowhere HTTP/1.1\r\n\r\n".to_vec(), 404, "no such page"),
        (b"GET /render HTTP/1.1\r\n\r\n".to_vec(), 405, "POST"),
    ];
    for (bytes, want, msg) in &cases {
        let (status, body) = exchange(port, bytes);
        let body = String::from_utf8_lossy(&body);
        assert_eq!(status, *want, "{:?}: {body}", String::from_utf8_lossy(bytes));
        assert!(body.contains(msg), "{:?}: {body}", String::from_utf8_lossy(bytes));
    }
    // refused before rendering: the huge sizes cost nothing
    assert!(t0.elapsed() < Duration::from_secs(5), "the bad requests took {:?}", t0.elapsed());
    // and the server still renders
    let (status, _) = post(port, &camera(16, 12, ""));
    assert_eq!(status, 200);
    drop(server);
}

/// Starts `view` with `args` on an ephemeral port; the server and its port.
fn start(args: &[&std::ffi::OsStr]) -> (Server, u16) {
    let mut child = bin()
        .arg("view")
        .args(args)
        .args(["--bind", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let server = Server(child);
    let port = line
        .trim()
        .strip_prefix("http://127.0.0.1:")
        .and_then(|s| s.trim_end_matches('/').parse().ok())
        .unwrap_or_else(|| panic!("no address on stdout: {line:?}"));
    (server, port)
}

/// `view` of 3DGS Gaussians (`gs-train`'s PLY): a render at a data set's camera is the one `render` writes for it
/// (the same renderer through the backbone seam, not the field's); a run folder with `gaussians.ply` is served as a
/// run, one without a backbone is refused as unfinished.
#[test]
fn view_renders_gaussians_as_render_does() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tiny_tabletop(tmp.path());
    let gs = tmp.path().join("gs");
    ok(bin().args(["--quiet", "gs-train", "--iters", "100"]).arg(&data).arg("--out").arg(&gs));
    let ply = gs.join("point_cloud.ply");
    let rendered = tmp.path().join("r");
    ok(bin().arg("render").arg(&ply).arg("--data").arg(&data).arg("--out").arg(&rendered));

    let scene = nevstereo_io::read_scene(&data).unwrap();
    let (cam, pose) = (scene.pinhole(0), scene.frames[0].pose.unwrap());
    let (r, t) = (pose.r, pose.t);
    let c2w = format!(
        "[{},{},{},{}, {},{},{},{}, {},{},{},{}, 0,0,0,1]",
        r[(0, 0)],
        r[(0, 1)],
        r[(0, 2)],
        t[0],
        r[(1, 0)],
        r[(1, 1)],
        r[(1, 2)],
        t[1],
        r[(2, 0)],
        r[(2, 1)],
        r[(2, 2)],
        t[2]
    );
    let body = format!(
        "{{\"c2w\": {c2w}, \"fx\": {}, \"fy\": {}, \"cx\": {}, \"cy\": {}, \"width\": {}, \"height\": {}}}",
        cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height
    );
    let (server, port) = start(&[ply.as_os_str(), "--data".as_ref(), data.as_os_str()]);
    let (status, png) = post(port, &body);
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&png));
    let got = image::load_from_memory(&png).unwrap().to_rgb8();
    let want = image::open(rendered.join(format!("{}.png", scene.frames[0].stem()))).unwrap().to_rgb8();
    assert_eq!(got.dimensions(), want.dimensions());
    let max = got.pixels().zip(want.pixels()).flat_map(|(a, b)| (0..3).map(move |c| a[c].abs_diff(b[c]))).max();
    assert!(max.unwrap() <= 1, "the view's render differs from render's by {max:?} levels");
    // not a blank image: the Gaussians are seen
    let mean = got.pixels().map(|p| p[0] as f64 + p[1] as f64 + p[2] as f64).sum::<f64>() / got.len() as f64;
    assert!(mean > 5.0, "the render is black (mean {mean})");
    drop(server);

    // a run folder: poses/ and gaussians.ply (no field/)
    let run = tmp.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    let o = bin().arg("view").arg(&run).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("neither a run folder"));
    std::fs::write(run.join("report.json"), "{}").unwrap();
    let o = bin().arg("view").arg(&run).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("has not finished"));
    std::fs::copy(&ply, run.join("gaussians.ply")).unwrap();
    nevstereo_io::transforms::write(&scene, &run.join("poses").join("transforms.json")).unwrap();
    let (server, port) = start(&[run.as_os_str()]);
    let (status, png) = post(port, &body);
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&png));
    assert_eq!(image::load_from_memory(&png).unwrap().to_rgb8(), got);
    drop(server);
}
