//! `precritic report RUN_DIR --serve`: the run directory over HTTP, rendering simulator
//! screenshots the first time a page asks for them (and storing them, so the static viewer has
//! them too).
//!
//! An axum router behind [`crate::http::serve`]'s guards (the Host check against DNS rebinding,
//! limits, timeouts; loopback unless `--bind` says otherwise): `GET` and `HEAD` only, files under
//! the run directory only ([`crate::http::resolve_under`]: no `..`, no symlink out of it).

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;

use axum::extract::State;
use axum::http::{header, Method, StatusCode, Uri};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;
use axum::Router;

use crate::error::Error;
use crate::http::{resolve_under, ServePolicy};
use crate::observation::ScreenshotRef;
use crate::rundir::{RunDir, SceneRenderers};

fn content_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("png") => "image/png",
        Some("json") | Some("jsonl") => "application/json",
        Some("md") | Some("csv") | Some("txt") => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// A missing `images/<id>.png` whose scene is stored: render and store it.
fn render_missing(dir: &RunDir, renderers: SceneRenderers, path: &Path) -> Option<Vec<u8>> {
    let rel = path.strip_prefix(dir.root()).ok()?;
    let mut parts = rel.components();
    if parts.next()?.as_os_str() != "images" {
        return None;
    }
    let id = parts.next()?.as_os_str().to_str()?.strip_suffix(".png")?.to_string();
    let scene = dir.load_scene(&id).ok()?;
    let r = ScreenshotRef { id, width: scene.width, height: scene.height };
    let shot = dir.load_screenshot(&r, renderers).ok()?;
    let png = shot.png().ok()?.to_vec();
    if let Err(e) = dir.write_atomic(path, &png) {
        tracing::warn!("could not store a rendered screenshot: {e}");
    }
    Some(png)
}

#[derive(Clone)]
struct Served {
    dir: Arc<RunDir>,
    renderers: SceneRenderers,
}

async fn file(State(served): State<Served>, method: Method, uri: Uri) -> Response {
    if method != Method::GET && method != Method::HEAD {
        return (StatusCode::METHOD_NOT_ALLOWED, [(header::ALLOW, "GET, HEAD")], "GET only\n").into_response();
    }
    let Some(path) = resolve_under(served.dir.root(), uri.path()) else {
        return (StatusCode::FORBIDDEN, "outside the run directory\n").into_response();
    };
    let body = match tokio::fs::read(&path).await {
        Ok(b) => Some(b),
        Err(_) => {
            let (dir, p) = (served.dir.clone(), path.clone());
            tokio::task::spawn_blocking(move || render_missing(&dir, served.renderers, &p)).await.ok().flatten()
        }
    };
    match body {
        Some(b) => {
            let body = if method == Method::HEAD { Vec::new() } else { b };
            (StatusCode::OK, [(header::CONTENT_TYPE, content_type(&path)), (header::CACHE_CONTROL, "no-cache")], body).into_response()
        }
        None => (StatusCode::NOT_FOUND, "not found\n").into_response(),
    }
}

/// The viewer's routes over `dir`.
pub fn router(dir: Arc<RunDir>, renderers: SceneRenderers) -> Router {
    Router::new().route("/", get(|| async { Redirect::to("/viewer/index.html") })).fallback(file).with_state(Served { dir, renderers })
}

/// Serve `dir` on `addr` until the process ends, answering to the host names `allowed_hosts` as
/// well as the bound address (and the loopback names on loopback); `ready` gets the bound
/// address (port 0 picks one).
pub async fn serve(
    dir: Arc<RunDir>,
    renderers: SceneRenderers,
    addr: SocketAddr,
    allowed_hosts: Vec<String>,
    ready: impl FnOnce(SocketAddr),
) -> Result<(), Error> {
    // The viewer only reads: small requests, short timeouts.
    let policy = ServePolicy { allowed_hosts, max_body_bytes: 16 * 1024, request_timeout: std::time::Duration::from_secs(30), ..ServePolicy::default() };
    crate::http::serve(router(dir, renderers), &policy, addr, ready, std::future::pending())
        .await
        .map_err(|e| Error::io(Path::new(&e.addr.to_string()), e.source))
}
