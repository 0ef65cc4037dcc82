//! `nevstereo view OUT` (a finished run's folder) or `nevstereo view CKPT --data DATA`: a web page served on the
//! loopback address only, with the report's 3D view (the mesh, the points, the cameras; `viewer.js`) and a panel
//! that renders the refined backbone (the field or the 3DGS Gaussians) at the camera the user drags,
//! progressively: a quarter-size render while the camera moves, the full size when it stops. `POST /render` (a JSON camera, `request.rs`) answers a PNG; a malformed
//! request gets HTTP 400 with a message (`http.rs`), and a panic while rendering a 500, never a crash.

mod http;
mod page;
mod request;

use anyhow::{Context, Result, bail};
use clap::Args;
use http::{Request, Response};
use nevstereo_pipeline::backbone::{GAUSSIANS_PLY, Located, Trained};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Arguments of `nevstereo view`.
#[derive(Args, Debug)]
pub struct ViewArgs {
    /// A finished run's output folder (its `field/` or `gaussians.ply`, `poses/`, `mesh.ply`, `points.ply`), or a
    /// field checkpoint (a folder with field.json, or the file) or 3DGS Gaussians (a .ply) with `--data`.
    pub target: PathBuf,
    /// With a checkpoint: the data set whose cameras are shown and where the view starts.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The address to listen on: loopback only (127.0.0.1 or ::1); port 0 picks a free port.
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub bind: String,
    /// Most triangles of the mesh in the page.
    #[arg(long, default_value_t = 200_000)]
    pub max_faces: usize,
    #[command(flatten)]
    pub backend: crate::backend_args::BackendArgs,
}

/// What the server holds.
struct App {
    /// The run's refined backbone (the field or the Gaussians) or the checkpoint.
    trained: Trained,
    page: String,
    active: AtomicUsize,
}

/// Connections served at once; more get a 503.
const MAX_ACTIVE: usize = 8;

/// A finished run's refined backbone: its `field/` (zipnerf, nerfacto) or its `gaussians.ply` (3dgs) beside its
/// `poses/`.
fn run_backbone(t: &std::path::Path) -> Option<Located> {
    if !t.join("poses").is_dir() {
        return None;
    }
    let (field, gs) = (t.join("field"), t.join(GAUSSIANS_PLY));
    if field.join("field.json").is_file() {
        Some(Located::Field(field))
    } else if gs.is_file() {
        Some(Located::Gaussians(gs))
    } else {
        None
    }
}

/// The backbone and the page of the target.
fn open(args: &ViewArgs) -> Result<(Trained, String, String)> {
    let limits = nevstereo_pipeline::report::ViewerLimits { max_faces: args.max_faces, max_points: 100_000 };
    let t = &args.target;
    // PLY files do not store a background: the default `[backbone.gs]` one, as the pipeline renders
    let background = nevstereo_pipeline::backbone::BackboneConfig::default().gs.background;
    let (located, scene_path, mesh, points, label) = if let Some(l) = run_backbone(t) {
        if args.data.is_some() {
            bail!("{} is a run folder; --data is for a checkpoint (the run's cameras are its poses/)", t.display());
        }
        let present = |n: &str| Some(t.join(n)).filter(|p| p.is_file());
        (l, t.join("poses"), present("mesh.ply"), present("points.ply"), format!("run {}", t.display()))
    } else if t.join("report.json").is_file() {
        bail!(
            "{}: the run has no field/ or {GAUSSIANS_PLY} yet (it has not finished); view a checkpoint with --data",
            t.display()
        );
    } else if let Some(l) = nevstereo_pipeline::backbone::locate(t) {
        let Some(d) = &args.data else {
            bail!("{}: a checkpoint needs --data DATA (the cameras to show and to start from)", t.display());
        };
        let what = if matches!(l, Located::Field(_)) { "field" } else { "3dgs" };
        (l, d.clone(), None, None, format!("{what} {}", t.display()))
    } else {
        bail!(
            "{}: neither a run folder (with field/ or {GAUSSIANS_PLY}, and poses/) nor a field checkpoint (field.json) \
             nor 3DGS Gaussians (.ply)",
            t.display()
        );
    };
    let mut trained = Trained::load(&located, background)?;
    crate::backend_args::render_on("view", &mut trained, args.backend.backend.unwrap_or_default())?;
    let scene = nevstereo_io::read_scene(&scene_path)
        .with_context(|| format!("reading the cameras {}", scene_path.display()))?;
    if !scene.has_poses() {
        bail!("{}: no camera poses", scene_path.display());
    }
    let data = nevstereo_pipeline::report::scene_view_data(&scene, None, mesh.as_deref(), points.as_deref(), &limits)?;
    Ok((trained, page::page(&label, &data), label))
}

/// Parses `--bind` and refuses an address that is not loopback.
fn loopback(bind: &str) -> Result<SocketAddr> {
    let addr: SocketAddr = bind.parse().with_context(|| format!("--bind {bind:?}: not an address:port"))?;
    if !addr.ip().is_loopback() {
        bail!("--bind {bind}: view serves the loopback address only (127.0.0.1 or [::1]), not {}", addr.ip());
    }
    Ok(addr)
}

/// Runs `nevstereo view`.
pub fn run(args: &ViewArgs) -> Result<()> {
    let addr = loopback(&args.bind)?;
    let (trained, page, label) = open(args)?;
    let listener = TcpListener::bind(addr).with_context(|| format!("listening on {addr}"))?;
    let local = listener.local_addr()?;
    // the one line on stdout: what to open (tests read the port from it)
    println!("http://{local}/");
    eprintln!("view: {label} at http://{local}/ (Ctrl-C stops)");
    let app = Arc::new(App { trained, page, active: AtomicUsize::new(0) });
    serve(listener, app)
}

fn serve(listener: TcpListener, app: Arc<App>) -> Result<()> {
    for conn in listener.incoming() {
        let mut s = match conn {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("view: accepting a connection failed: {e}");
                continue;
            }
        };
        if app.active.load(Ordering::SeqCst) >= MAX_ACTIVE {
            let _ = http::write_response(&mut s, &Response::text(503, "busy: too many connections at once"));
            continue;
        }
        app.active.fetch_add(1, Ordering::SeqCst);
        let app = app.clone();
        std::thread::spawn(move || {
            handle(&mut s, &app);
            app.active.fetch_sub(1, Ordering::SeqCst);
        });
    }
    Ok(())
}

fn handle(s: &mut TcpStream, app: &App) {
    let _ = s.set_read_timeout(Some(Duration::from_secs(10)));
    let _ = s.set_write_timeout(Some(Duration::from_secs(30)));
    let resp = match http::read_request(s) {
        Ok(req) => std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| route(app, &req)))
            .unwrap_or_else(|_| Response::text(500, "rendering failed (a panic; see the server's log)")),
        Err(r) => r,
    };
    if resp.status >= 400 {
        tracing::info!("view: {} {}", resp.status, String::from_utf8_lossy(&resp.body).trim_end());
    }
    let _ = http::write_response(s, &resp);
    let _ = s.shutdown(std::net::Shutdown::Both);
}

fn route(app: &App, req: &Request) -> Response {
    match (req.method.as_str(), req.path.as_str()) {
        ("GET", "/") | ("GET", "/index.html") => {
            Response::ok("text/html; charset=utf-8", app.page.clone().into_bytes())
        }
        ("POST", "/render") => render(app, &req.body),
        (_, "/render") => {
            let mut r = Response::text(405, "POST a JSON camera to /render");
            r.headers.push("Allow: POST".into());
            r
        }
        (_, "/") | (_, "/index.html") => {
            let mut r = Response::text(405, format!("{} {}: only GET", req.method, req.path));
            r.headers.push("Allow: GET".into());
            r
        }
        (_, p) => Response::text(404, format!("no such page: {p}")),
    }
}

fn render(app: &App, body: &[u8]) -> Response {
    let req = match request::parse(body) {
        Ok(r) => r,
        Err(msg) => return Response::text(400, msg),
    };
    let t0 = Instant::now();
    let view = match app.trained.renderer().render(&req.camera, &req.pose) {
        Ok(v) => v,
        Err(e) => return Response::text(500, format!("rendering failed: {e}")),
    };
    let secs = t0.elapsed().as_secs_f64();
    tracing::info!("view: rendered {}x{} {:?} in {secs:.3} s", req.camera.width, req.camera.height, req.output);
    match request::encode(&view, req.output) {
        Ok(png) => {
            let mut r = Response::ok("image/png", png);
            r.headers.push(format!("X-Render-Seconds: {secs:.4}"));
            r
        }
        Err(msg) => Response::text(500, msg),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_addresses_are_served() {
        assert!(loopback("127.0.0.1:0").is_ok());
        assert!(loopback("[::1]:8765").is_ok());
        for bad in ["0.0.0.0:8765", "192.168.1.2:80", "[::]:80"] {
            let e = loopback(bad).unwrap_err().to_string();
            assert!(e.contains("loopback"), "{bad}: {e}");
        }
        assert!(loopback("localhost").unwrap_err().to_string().contains("not an address"));
    }
}
