//! What the loopback fleets of environment servers share ([`crate::osworld::loopback`] for VMs,
//! [`crate::androidworld::loopback`] for phones): the peers' latencies with their occasional slow
//! screenshot, the counts a benchmark checks at the end (screenshots, actions, calls to routes the
//! real server does not have) and the route that reports them, and the noise that keeps rendered
//! frames at a realistic size. Load tests only; nothing here speaks a wire format.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use axum::response::{IntoResponse, Response};
use axum::Json;
use harness::model::loopback::jittered;
use serde_json::json;

/// `GET` this (outside any server's prefix) for what a fleet served: `screenshots`, `executed`,
/// `unknown_routes`.
pub const STATS_ROUTE: &str = "/loopback/stats";

/// How long a fleet's servers take, drawn around the peers' figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Latencies {
    /// Mean latency of a screenshot.
    pub screenshot: Duration,
    /// Mean latency of an executed action.
    pub execute: Duration,
    /// Latencies vary uniformly within this share of their mean.
    pub jitter: f64,
    /// One screenshot in this many is slow.
    pub slow_screenshot_every: u64,
    /// How much slower a slow screenshot is.
    pub slow_factor: f64,
}

impl Default for Latencies {
    fn default() -> Self {
        Latencies { screenshot: Duration::from_millis(300), execute: Duration::from_secs(1), jitter: 0.3, slow_screenshot_every: 50, slow_factor: 5.0 }
    }
}

/// What a fleet served, counted as it serves.
#[derive(Debug, Default)]
pub struct Served {
    /// Screenshots sent.
    pub screenshots: AtomicU64,
    /// Actions executed.
    pub executed: AtomicU64,
    /// Requests for routes the real server does not have (or that precritic should not call).
    pub unknown: AtomicU64,
    draws: AtomicU64,
}

impl Served {
    /// Count a screenshot and wait as long as it takes; returns its number (0 first).
    pub async fn screenshot(&self, latencies: &Latencies) -> u64 {
        let n = self.screenshots.fetch_add(1, Ordering::Relaxed);
        let every = latencies.slow_screenshot_every;
        let slow = every > 0 && n % every == every - 1;
        let mean = if slow { latencies.screenshot.mul_f64(latencies.slow_factor) } else { latencies.screenshot };
        tokio::time::sleep(jittered(mean, latencies.jitter, self.draw())).await;
        n
    }

    /// Count an executed action and wait as long as it takes.
    pub async fn execute(&self, latencies: &Latencies) {
        self.executed.fetch_add(1, Ordering::Relaxed);
        tokio::time::sleep(jittered(latencies.execute, latencies.jitter, self.draw())).await;
    }

    /// Count a call the real server would not answer.
    pub fn unknown(&self) {
        self.unknown.fetch_add(1, Ordering::Relaxed);
    }

    /// The [`STATS_ROUTE`] answer.
    pub fn stats(&self) -> Response {
        Json(json!({
            "screenshots": self.screenshots.load(Ordering::Relaxed),
            "executed": self.executed.load(Ordering::Relaxed),
            "unknown_routes": self.unknown.load(Ordering::Relaxed),
        }))
        .into_response()
    }

    fn draw(&self) -> u64 {
        self.draws.fetch_add(1, Ordering::Relaxed)
    }
}

/// What the fleet at `base` served so far (its [`STATS_ROUTE`]).
pub async fn fetch_stats(base: &str) -> Result<serde_json::Value, harness::ComponentError> {
    let client = crate::remote::ServerClient::new(base, crate::remote::RetryPolicy::default())?;
    client.get_json(STATS_ROUTE, &[], Duration::from_secs(10)).await
}

/// A xorshift32 stream of noise seeded by a frame's number: the busy parts of a rendered frame
/// (text, photos) that keep its encoding at a realistic size.
pub fn noise(seed: u32) -> impl FnMut() -> u32 {
    let mut state = 0x2545_F491u32 ^ seed.wrapping_mul(0x9E37_79B9);
    move || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        state
    }
}

/// Three bytes of a noise draw, as an RGB pixel.
pub fn noise_rgb(draw: u32) -> [u8; 3] {
    [(draw & 0xff) as u8, (draw >> 8 & 0xff) as u8, (draw >> 16 & 0xff) as u8]
}
