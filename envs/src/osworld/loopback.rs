//! A loopback fleet of OSWorld VM servers for load tests (`precritic perf fleet`): one HTTP server
//! answering, under `/vm/<i>`, the routes of `desktop_env/server/main.py` that precritic calls —
//! `GET /terminal` (the liveness probe), `POST /screen_size`, `GET /screenshot`, `POST /execute`,
//! `POST /setup/execute` — with OSWorld's answer shapes, so that `--osworld-url
//! http://127.0.0.1:PORT/vm/<i>` is one VM. Screenshots are real-size PNGs (1920x1080 by
//! default) that differ in their bytes on every request (a `tEXt` chunk with a counter spliced into
//! one of a few pre-encoded frames), so nothing downstream can cache them away, and the routes
//! answer after latencies drawn around the peers' (a second per action, 0.3 s per screenshot, an
//! occasional slow screenshot). Requests to unknown routes are counted, so a run can check that
//! it spoke only the real server's routes.

use std::sync::Arc;

use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use serde_json::json;

pub use crate::loopback::{fetch_stats, Latencies, Served, STATS_ROUTE};

/// How the loopback VMs behave.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopbackVms {
    /// Screen size of every VM.
    pub screen: (u32, u32),
    /// Distinct frames encoded up front (the bytes still differ per request).
    pub frames: usize,
    /// `GET /screenshot` and `POST /execute` (the action itself).
    pub latencies: Latencies,
}

impl Default for LoopbackVms {
    fn default() -> Self {
        LoopbackVms { screen: (1920, 1080), frames: 8, latencies: Latencies::default() }
    }
}

struct Fleet {
    config: LoopbackVms,
    frames: Vec<Vec<u8>>,
    served: Arc<Served>,
}

/// A desktop-like frame: flat panels and windows, a noisy band (text, photos) that keeps the PNG
/// at a realistic size, all shifted by `seed`.
fn frame(width: u32, height: u32, seed: u32) -> Vec<u8> {
    let mut pixels = vec![0u8; (width * height * 3) as usize];
    let mut next = crate::loopback::noise(seed);
    for y in 0..height {
        for x in 0..width {
            let i = ((y * width + x) * 3) as usize;
            let window = x > 200 + seed * 40 && x < 1400 + seed * 20 && y > 120 && y < 900;
            let band = y % 270 < 24;
            let rgb = if band {
                crate::loopback::noise_rgb(next())
            } else if window {
                [246, 246, 248]
            } else if y < 32 {
                [40, 44, 52]
            } else {
                [(60 + seed * 20 % 120) as u8, 90, 160]
            };
            pixels[i..i + 3].copy_from_slice(&rgb);
        }
    }
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, width, height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        if let Ok(mut writer) = encoder.write_header() {
            let _ = writer.write_image_data(&pixels);
        }
    }
    out
}

/// `png` with a `tEXt` chunk carrying `counter` inserted before `IEND`: the same pixels, other
/// bytes.
fn with_counter(png: &[u8], counter: u64) -> Vec<u8> {
    const IEND_LEN: usize = 12;
    let body = format!("precritic-frame\0{counter}");
    let mut chunk = Vec::with_capacity(body.len() + 12);
    chunk.extend_from_slice(&(body.len() as u32).to_be_bytes());
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(b"tEXt");
    hasher.update(body.as_bytes());
    chunk.extend_from_slice(b"tEXt");
    chunk.extend_from_slice(body.as_bytes());
    chunk.extend_from_slice(&hasher.finalize().to_be_bytes());
    let split = png.len().saturating_sub(IEND_LEN);
    let mut out = Vec::with_capacity(png.len() + chunk.len());
    out.extend_from_slice(&png[..split]);
    out.extend_from_slice(&chunk);
    out.extend_from_slice(&png[split..]);
    out
}

/// The fleet's router and what it counts. Encoding the frames takes a moment, up front.
pub fn router(config: LoopbackVms) -> (Router, Arc<Served>) {
    let (w, h) = config.screen;
    let frames = (0..config.frames.max(1) as u32).map(|s| frame(w, h, s)).collect();
    let served = Arc::new(Served::default());
    let fleet = Arc::new(Fleet { config, frames, served: served.clone() });
    (Router::new().fallback(route).with_state(fleet), served)
}

async fn route(State(fleet): State<Arc<Fleet>>, method: Method, uri: Uri, _body: Bytes) -> Response {
    let path = uri.path();
    // `/vm/<i>/<route>`: the VM number only tells the VMs apart in logs.
    let route = path.strip_prefix("/vm/").and_then(|rest| rest.split_once('/')).map(|(_, r)| format!("/{r}")).unwrap_or_else(|| path.to_string());
    let c = &fleet.config;
    match (method.as_str(), route.as_str()) {
        // Not a VM route: what the fleet served, for the benchmark to check at the end.
        ("GET", STATS_ROUTE) => fleet.served.stats(),
        ("GET", "/terminal") => Json(json!({"output": null, "status": "success"})).into_response(),
        ("POST", "/screen_size") => Json(json!({"width": c.screen.0, "height": c.screen.1})).into_response(),
        ("GET", "/screenshot") => {
            let n = fleet.served.screenshot(&c.latencies).await;
            let png = with_counter(&fleet.frames[(n as usize) % fleet.frames.len()], n);
            Response::builder().header("content-type", "image/png").body(Body::from(png)).unwrap_or_else(|_| StatusCode::INTERNAL_SERVER_ERROR.into_response())
        }
        ("POST", "/execute") | ("POST", "/setup/execute") => {
            if route == "/execute" {
                fleet.served.execute(&c.latencies).await;
            }
            Json(json!({"status": "success", "output": "", "error": "", "returncode": 0})).into_response()
        }
        _ => {
            fleet.served.unknown();
            (StatusCode::NOT_FOUND, Json(json!({"error": format!("the loopback VM has no route {method} {route}")}))).into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_real_size_pngs_whose_bytes_differ_per_request() {
        let png = frame(1920, 1080, 1);
        let a = with_counter(&png, 1);
        let b = with_counter(&png, 2);
        assert_ne!(a, b);
        for bytes in [&a, &b] {
            let decoder = png::Decoder::new(std::io::Cursor::new(bytes.as_slice()));
            let mut reader = decoder.read_info().expect("a valid PNG (chunk CRCs checked)");
            let mut buf = vec![0; reader.output_buffer_size().unwrap()];
            let info = reader.next_frame(&mut buf).unwrap();
            assert_eq!((info.width, info.height), (1920, 1080));
        }
        assert!(png.len() > 200_000, "a realistic size: {} bytes", png.len());
    }
}
