//! A loopback OpenAI-compatible model server for load tests (`precritic perf fleet`): answers
//! `POST /v1/chat/completions` for an agent model (UI-TARS-1.5 answers: a thought, then a click
//! at a varying point) and a critic model (a critique ending in the paper's verification line),
//! each after a latency drawn around its mean, with token counts in `usage`. Nothing here is a
//! model: it stands in for the endpoints so that what is measured is the coordinator.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use axum::{Json, Router};
use serde_json::{json, Value};

/// The agent model's name on the loopback server.
pub const AGENT_MODEL: &str = "loopback-ui-tars";
/// The critic model's name on the loopback server.
pub const CRITIC_MODEL: &str = "loopback-critic";

/// The largest request the loopback server reads.
pub const MAX_REQUEST_BYTES: usize = 256 << 20;

/// How the loopback models answer.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopbackModels {
    /// Mean latency of an agent answer.
    pub agent_latency: Duration,
    /// Mean latency of a critic answer.
    pub critic_latency: Duration,
    /// Each latency is the mean times a factor drawn uniformly from `[1 - jitter, 1 + jitter]`.
    pub jitter: f64,
    /// The screen the agent's clicks fall on.
    pub screen: (u32, u32),
}

#[derive(Debug, Default)]
struct Counters {
    requests: AtomicU64,
    unknown_model: AtomicU64,
    draws: AtomicU64,
}

/// Draw a factor in `[1 - jitter, 1 + jitter]` from a counter (SplitMix64), so latencies vary
/// without a shared random generator.
pub fn jittered(mean: Duration, jitter: f64, draw: u64) -> Duration {
    let mut z = draw.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    let u = (z >> 11) as f64 / (1u64 << 53) as f64;
    mean.mul_f64((1.0 + jitter * (2.0 * u - 1.0)).max(0.0))
}

/// The router; requests are counted in its state.
pub fn router(models: LoopbackModels) -> Router {
    let state = Arc::new((models, Counters::default()));
    // Agent requests carry several full-size screenshots in base64.
    Router::new().route("/v1/chat/completions", post(chat)).layer(axum::extract::DefaultBodyLimit::max(MAX_REQUEST_BYTES)).with_state(state)
}

async fn chat(State(state): State<Arc<(LoopbackModels, Counters)>>, body: Bytes) -> Response {
    let (models, counters) = &*state;
    let n = counters.requests.fetch_add(1, Ordering::Relaxed);
    let Ok(request) = serde_json::from_slice::<Value>(&body) else {
        return (StatusCode::BAD_REQUEST, Json(json!({"error": {"message": "the body is not JSON"}}))).into_response();
    };
    let model = request.get("model").and_then(Value::as_str).unwrap_or("");
    // A token is about four bytes of text; an image part is counted as its base64 size / 4 too,
    // which is more than a VLM's patch count but only the figures' scale matters here.
    let prompt_tokens = (body.len() / 4) as u64;
    let draw = counters.draws.fetch_add(1, Ordering::Relaxed);
    let (text, latency) = match model {
        AGENT_MODEL => {
            let (w, h) = models.screen;
            let (x, y) = ((n * 97) % u64::from(w.max(1)), (n * 61) % u64::from(h.max(1)));
            (format!("Thought: The next control to use is at ({x}, {y}).\nAction: click(start_box='({x},{y})')"), models.agent_latency)
        }
        CRITIC_MODEL => (
            "The proposed click targets the control the task needs next.\n\
             Verification: Does this action contribute to the completion of the task? (Yes/No) Yes"
                .to_string(),
            models.critic_latency,
        ),
        other => {
            counters.unknown_model.fetch_add(1, Ordering::Relaxed);
            return (StatusCode::NOT_FOUND, Json(json!({"error": {"message": format!("no model {other:?} on the loopback server")}}))).into_response();
        }
    };
    tokio::time::sleep(jittered(latency, models.jitter, draw)).await;
    let completion_tokens = (text.len() / 4) as u64;
    Json(json!({
        "id": format!("loopback-{n}"),
        "object": "chat.completion",
        "model": model,
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens, "total_tokens": prompt_tokens + completion_tokens},
    }))
    .into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_stays_in_its_band_and_varies() {
        let mean = Duration::from_secs(3);
        let draws: Vec<Duration> = (0..1000).map(|i| jittered(mean, 0.3, i)).collect();
        assert!(draws.iter().all(|d| *d >= mean.mul_f64(0.7) && *d <= mean.mul_f64(1.3)));
        let avg = draws.iter().map(Duration::as_secs_f64).sum::<f64>() / draws.len() as f64;
        assert!((avg - 3.0).abs() < 0.1, "{avg}");
        assert_eq!(jittered(mean, 0.0, 7), mean);
    }
}
