//! `precritic report RUN_DIR --serve`: the run directory over HTTP on a loopback port, rendering
//! simulator screenshots the first time a page asks for them (and storing them, so the static
//! viewer has them too).
//!
//! A deliberately small HTTP/1.1 server: `GET` only, one response per connection, files under the
//! run directory only (no `..`), nothing but loopback by default.

use std::net::SocketAddr;
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use crate::error::Error;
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

/// The file under `root` that `target` (a request path) names, or `None` when it leaves `root`.
fn resolve(root: &Path, target: &str) -> Option<PathBuf> {
    let path = target.split(['?', '#']).next().unwrap_or("");
    let decoded = percent_decode(path)?;
    let rel = Path::new(decoded.trim_start_matches('/'));
    if rel.components().any(|c| !matches!(c, Component::Normal(_))) {
        return None;
    }
    Some(root.join(rel))
}

fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

async fn respond(stream: &mut TcpStream, status: &str, content_type: &str, extra: &str, body: &[u8]) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\ncontent-type: {content_type}\r\ncontent-length: {}\r\ncache-control: no-cache\r\nconnection: close\r\n{extra}\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes()).await?;
    stream.write_all(body).await?;
    stream.flush().await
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

async fn handle(mut stream: TcpStream, dir: Arc<RunDir>, renderers: SceneRenderers) -> std::io::Result<()> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    while !buf.windows(4).any(|w| w == b"\r\n\r\n") {
        let n = stream.read(&mut chunk).await?;
        if n == 0 || buf.len() > 64 * 1024 {
            return Ok(());
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    let head = String::from_utf8_lossy(&buf);
    let mut first = head.lines().next().unwrap_or("").split(' ');
    let (method, target) = (first.next().unwrap_or(""), first.next().unwrap_or("/"));
    if method != "GET" && method != "HEAD" {
        return respond(&mut stream, "405 Method Not Allowed", "text/plain", "", b"GET only\n").await;
    }
    if target == "/" || target.starts_with("/?") {
        return respond(&mut stream, "302 Found", "text/plain", "location: /viewer/index.html\r\n", b"").await;
    }
    let Some(path) = resolve(dir.root(), target) else {
        return respond(&mut stream, "403 Forbidden", "text/plain", "", b"outside the run directory\n").await;
    };
    let body = match tokio::fs::read(&path).await {
        Ok(b) => Some(b),
        Err(_) => {
            let (dir2, path2) = (dir.clone(), path.clone());
            tokio::task::spawn_blocking(move || render_missing(&dir2, renderers, &path2)).await.ok().flatten()
        }
    };
    match body {
        Some(b) => respond(&mut stream, "200 OK", content_type(&path), "", if method == "HEAD" { &[] } else { &b }).await,
        None => respond(&mut stream, "404 Not Found", "text/plain", "", b"not found\n").await,
    }
}

/// Serve `dir` on `addr` until the process ends; `ready` gets the bound address (port 0 picks one).
pub async fn serve(dir: Arc<RunDir>, renderers: SceneRenderers, addr: SocketAddr, ready: impl FnOnce(SocketAddr)) -> Result<(), Error> {
    let listener = TcpListener::bind(addr).await.map_err(|e| Error::io(Path::new(&addr.to_string()), e))?;
    let bound = listener.local_addr().map_err(|e| Error::io(Path::new(&addr.to_string()), e))?;
    ready(bound);
    loop {
        let (stream, _) = match listener.accept().await {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("accept failed: {e}");
                continue;
            }
        };
        let dir = dir.clone();
        tokio::spawn(async move {
            if let Err(e) = handle(stream, dir, renderers).await {
                tracing::debug!("a viewer connection failed: {e}");
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_stay_inside_the_run_directory() {
        let root = Path::new("/runs/x");
        assert_eq!(resolve(root, "/viewer/index.html?a=1#b"), Some(PathBuf::from("/runs/x/viewer/index.html")));
        assert_eq!(resolve(root, "/images/ab%20c.png"), Some(PathBuf::from("/runs/x/images/ab c.png")));
        assert_eq!(resolve(root, "/../etc/passwd"), None);
        assert_eq!(resolve(root, "/viewer/%2e%2e/%2e%2e/etc"), None);
        assert_eq!(resolve(root, "/x%zz"), None);
    }
}
