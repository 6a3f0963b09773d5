//! A loopback fleet of AndroidWorld servers for load tests (`precritic perf fleet --env
//! androidworld`): one HTTP server answering, under `/phone/<i>`, the routes of AndroidWorld's
//! `server/android_server.py` that precritic calls, with its answer shapes — so that
//! `--androidworld-url http://127.0.0.1:PORT/phone/<i>` is one emulator. `GET /screenshot`
//! answers as the real server does, the frame as nested pixel lists (numpy's `tolist()` through
//! FastAPI's compact JSON: about 35 MB for a 1080x2400 phone), from a few frames rendered up front;
//! the first pixel of every answer carries a counter, so no two answers decode to the same image
//! and nothing downstream can cache them away. Latencies are drawn around the peers' (a second per
//! action, 0.3 s per screenshot, an occasional slow one); requests to routes the real server does
//! not have (or that precritic never calls: `/close`, `/task/template`), and action bodies that
//! are not a `JSONAction`, are counted, so a run can check that it spoke only the real server's
//! routes.

use std::sync::Arc;

use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use serde_json::json;

pub use crate::loopback::{fetch_stats, Latencies, Served, STATS_ROUTE};

/// The one task template the loopback suite lists. It is not in AndroidWorld's metadata, so it
/// has no step budget of its own: the run's `--max-steps` bounds it.
pub const TASK_NAME: &str = "LoopbackFleetTask";

/// How the loopback phones behave.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopbackPhones {
    /// Screen size of every phone (width, height).
    pub screen: (u32, u32),
    /// Distinct frames rendered up front (every answer still differs in its first pixel).
    pub frames: usize,
    /// Instances of [`TASK_NAME`] the suite lists.
    pub tasks: u32,
    /// `GET /screenshot` and `POST /execute_action`.
    pub latencies: Latencies,
}

impl Default for LoopbackPhones {
    fn default() -> Self {
        LoopbackPhones { screen: (1080, 2400), frames: 4, tasks: 64, latencies: Latencies::default() }
    }
}

/// A rendered frame's JSON, split where the counter goes: `head` ends just inside the first
/// pixel's list, `tail` starts at its closing bracket.
struct FrameJson {
    head: Bytes,
    tail: Bytes,
}

struct Fleet {
    config: LoopbackPhones,
    frames: Vec<FrameJson>,
    served: Arc<Served>,
}

/// A phone-like frame's RGB pixels: a status bar, an app bar, list rows with avatars and a
/// noisy band (photos, text) that keeps the JSON at a realistic mix of 1- to 3-digit values.
fn phone_pixels(width: u32, height: u32, seed: u32) -> Vec<[u8; 3]> {
    let mut next = crate::loopback::noise(seed);
    let mut pixels = Vec::with_capacity((width * height) as usize);
    for y in 0..height {
        for x in 0..width {
            let row = (y + seed * 37) % 180;
            let rgb = if y < 72 {
                [32, 33, 36]
            } else if y < 220 {
                [(26 + seed * 30 % 200) as u8, 115, 232]
            } else if row < 36 && x > 180 {
                crate::loopback::noise_rgb(next())
            } else if (40..140).contains(&x) && (20..120).contains(&row) {
                [219, 68, 55]
            } else if row == 179 {
                [224, 224, 224]
            } else {
                [255, 255, 255]
            };
            pixels.push(rgb);
        }
    }
    pixels
}

/// The frame as AndroidWorld's server writes it: `{"pixels":[[[r,g,b],...],...]}`.
fn frame_json(width: u32, height: u32, seed: u32) -> FrameJson {
    use std::io::Write;
    let pixels = phone_pixels(width, height, seed);
    let mut out: Vec<u8> = Vec::with_capacity(pixels.len() * 13);
    out.extend_from_slice(b"{\"pixels\":[");
    let mut split = 0;
    for y in 0..height as usize {
        out.push(if y == 0 { b'[' } else { b',' });
        if y > 0 {
            out.push(b'[');
        }
        for x in 0..width as usize {
            if x > 0 {
                out.push(b',');
            }
            out.push(b'[');
            if x == 0 && y == 0 {
                // The counter's pixel: written per answer.
                split = out.len();
            } else {
                let [r, g, b] = pixels[y * width as usize + x];
                let _ = write!(out, "{r},{g},{b}");
            }
            out.push(b']');
        }
        out.push(b']');
    }
    out.extend_from_slice(b"]}");
    let all = Bytes::from(out);
    FrameJson { head: all.slice(..split), tail: all.slice(split..) }
}

/// The counter's pixel: three channels that differ for consecutive counters.
fn counter_pixel(counter: u64) -> Bytes {
    let c = counter.to_le_bytes();
    Bytes::from(format!("{},{},{}", c[0], c[1], c[2]))
}

/// The fleet's router and what it counts. Rendering the frames takes a moment, up front.
pub fn router(config: LoopbackPhones) -> (Router, Arc<Served>) {
    let (w, h) = config.screen;
    let frames = (0..config.frames.max(1) as u32).map(|s| frame_json(w, h, s)).collect();
    let served = Arc::new(Served::default());
    let fleet = Arc::new(Fleet { config, frames, served: served.clone() });
    (Router::new().fallback(route).with_state(fleet), served)
}

fn ok() -> Response {
    Json(json!({"status": "success", "message": "ok"})).into_response()
}

async fn route(State(fleet): State<Arc<Fleet>>, method: Method, uri: Uri, body: Bytes) -> Response {
    let path = uri.path();
    // `/phone/<i>/<route>`: the phone number only tells the phones apart in logs.
    let route = path.strip_prefix("/phone/").and_then(|rest| rest.split_once('/')).map(|(_, r)| format!("/{r}")).unwrap_or_else(|| path.to_string());
    let query = uri.query().unwrap_or("");
    let has = |key: &str| query.split('&').any(|kv| kv.split_once('=').is_some_and(|(k, _)| k == key));
    let c = &fleet.config;
    match (method.as_str(), route.as_str()) {
        ("GET", STATS_ROUTE) => fleet.served.stats(),
        ("GET", "/health") => Json(json!({"status": "success"})).into_response(),
        ("GET", "/suite/reinitialize") if has("n_task_combinations") && has("seed") && has("task_family") => ok(),
        ("GET", "/suite/task_list") if has("max_index") => Json(json!({"task_list": [TASK_NAME]})).into_response(),
        ("GET", "/suite/task_length") if has("task_type") => Json(json!({"length": c.tasks})).into_response(),
        ("POST", "/reset") if has("go_home") => ok(),
        ("POST", "/task/initialize" | "/task/tear_down") if has("task_type") && has("task_idx") => ok(),
        ("GET", "/task/goal") if has("task_type") && has("task_idx") => {
            Json(json!({"goal": "Open the Settings app and turn on Bluetooth, then go back to the home screen."})).into_response()
        }
        // The agent here never says `status`, so AndroidWorld's rule scores its episodes 0 anyway.
        ("GET", "/task/score") if has("task_type") && has("task_idx") => Json(json!({"score": 0.0})).into_response(),
        ("GET", "/screenshot") if has("wait_to_stabilize") => {
            let n = fleet.served.screenshot(&c.latencies).await;
            let frame = &fleet.frames[(n as usize) % fleet.frames.len()];
            // The 35 MB stay shared; only the counter's few bytes are new per answer.
            let chunks: [Result<Bytes, std::convert::Infallible>; 3] = [Ok(frame.head.clone()), Ok(counter_pixel(n)), Ok(frame.tail.clone())];
            Response::builder()
                .header("content-type", "application/json")
                .body(Body::from_stream(futures_util::stream::iter(chunks)))
                .unwrap_or_else(|_| StatusCode::INTERNAL_SERVER_ERROR.into_response())
        }
        ("POST", "/execute_action") => {
            // The real server builds a `JSONAction` from the body; an action it cannot build is a 500.
            let action_type =
                serde_json::from_slice::<serde_json::Value>(&body).ok().and_then(|v| v.get("action_type").and_then(|t| t.as_str()).map(str::to_owned));
            if !action_type.as_deref().is_some_and(|t| super::json_action::ACTION_TYPES.contains(&t)) {
                fleet.served.unknown();
                return (StatusCode::INTERNAL_SERVER_ERROR, Json(json!({"detail": format!("not a JSONAction: {action_type:?}")}))).into_response();
            }
            fleet.served.execute(&c.latencies).await;
            ok()
        }
        _ => {
            fleet.served.unknown();
            (StatusCode::NOT_FOUND, Json(json!({"detail": format!("the loopback phone has no route {method} {route}")}))).into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(frame: &FrameJson, counter: u64) -> Vec<u8> {
        [&frame.head[..], &counter_pixel(counter)[..], &frame.tail[..]].concat()
    }

    #[test]
    fn frames_are_real_size_pixel_lists_that_differ_per_answer() {
        let frame = frame_json(1080, 2400, 1);
        let (a, b) = (answer(&frame, 1), answer(&frame, 2));
        assert!(a.len() > 20_000_000, "a phone frame as nested lists is tens of MB: {} bytes", a.len());
        let (fa, fb) = (super::super::pixels::parse(&a).expect("the real server's shape"), super::super::pixels::parse(&b).expect("parses"));
        assert_eq!((fa.width, fa.height), (1080, 2400));
        assert_ne!(fa.rgb, fb.rgb, "consecutive answers decode to different images");
        assert_eq!(fa.rgb[3..], fb.rgb[3..], "only the counter's pixel differs");
        let expected: Vec<u8> = phone_pixels(1080, 2400, 1).iter().skip(1).flatten().copied().collect();
        assert_eq!(fa.rgb[3..], expected[..], "the pixels written are the frame's");
        // Compact separators, as FastAPI writes numpy's lists.
        assert!(a.starts_with(b"{\"pixels\":[[[1,0,0],[32,33,36],"), "{:?}", String::from_utf8_lossy(&a[..40]));
    }
}

/// `cargo test --release -p precritic-envs --lib pixel_list_decode_speed -- --ignored --nocapture`:
/// AndroidWorld's 1080x2400 pixel lists decoded by `pixels::parse` against serde_json reading the
/// same body into typed nested vectors, in one process (fastest of 5 each).
#[cfg(test)]
mod timing {
    use super::*;

    #[test]
    #[ignore = "a timing run, not a check"]
    fn pixel_list_decode_speed() {
        let frame = frame_json(1080, 2400, 1);
        let body = [&frame.head[..], &counter_pixel(7)[..], &frame.tail[..]].concat();
        let fastest = |f: &dyn Fn() -> usize| {
            (0..5)
                .map(|_| {
                    let t = std::time::Instant::now();
                    assert!(f() > 0);
                    t.elapsed().as_secs_f64()
                })
                .fold(f64::INFINITY, f64::min)
        };
        #[derive(serde::Deserialize)]
        struct Answer {
            pixels: Vec<Vec<[u8; 3]>>,
        }
        let ours = fastest(&|| super::super::pixels::parse(&body).map(|f| f.rgb.len()).unwrap_or(0));
        let serde = fastest(&|| serde_json::from_slice::<Answer>(&body).map(|a| a.pixels.len()).unwrap_or(0));
        let mb = body.len() as f64 / 1e6;
        println!("{mb:.1} MB: pixels::parse {:.1} ms ({:.0} MB/s), serde_json {:.1} ms; {:.2}x", ours * 1e3, mb / ours, serde * 1e3, serde / ours);
    }
}
