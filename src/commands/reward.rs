//! `precritic reward serve`: the CP-GRPO reward (`trainer::reward`) over HTTP, for the EasyR1 and
//! verl plug-ins (`trainer/plugins/`), behind `harness::http::serve`'s guards (Host check, body
//! limit, timeout, bounded concurrency, loopback by default).
//!
//! `POST /score` takes `{"items": [{"response": "...", "label": true | "Yes" | ...}], "weights"?:
//! {"accuracy", "format", "consistency"}}` and answers `{"rewards": [{overall, accuracy, format,
//! consistency, verdict, polarity, polarity_source, notes}]}` in order; a malformed request gets a
//! 4xx naming the item and field, and the server goes on. `GET /` is the health check.

use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{anyhow, bail, Result};
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use harness::http::ServePolicy;
use harness::model::{ChatMessage, ChatRequest, Endpoint, Generation, ModelClient, Role};
use serde_json::{json, Value};
use trainer::reward::{judge_prompt, score, PolarityJudge, Weights};

use crate::cli::{RewardArgs, RewardCommand, RewardServeArgs};
use crate::registry;

/// Decides tied rationales by a model's next-token log-probabilities for Yes vs No.
struct ModelJudge {
    spec: String,
    endpoint: Endpoint,
    generation: Generation,
    client: ModelClient,
    runtime: tokio::runtime::Handle,
}

impl ModelJudge {
    fn new(spec_text: &str, backends: &harness::model::Backends, runtime: tokio::runtime::Handle) -> Result<ModelJudge> {
        let spec = harness::Spec::parse(spec_text).map_err(|e| anyhow!("--judge: {e}"))?;
        let Some((_, family, default_model, _, _)) = critics::api::KINDS.iter().find(|k| k.0 == spec.name) else {
            let names: Vec<&str> = critics::api::KINDS.iter().map(|k| k.0).collect();
            bail!("--judge {spec_text:?}: a model spec ({})", names.join(", "));
        };
        let generation = Generation { temperature: Some(0.0), max_tokens: Some(1), top_logprobs: Some(20), ..Generation::default() };
        let (endpoint, generation) =
            harness::model::backends::resolve(&spec, *family, *default_model, &backends.config, harness::model::ImagePolicy::NATIVE_PNG, generation)
                .map_err(|e| anyhow!("--judge: {e}"))?;
        Ok(ModelJudge { spec: spec_text.to_string(), endpoint, generation, client: backends.client.clone(), runtime })
    }
}

impl PolarityJudge for ModelJudge {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn judge(&self, rationales: &[&str]) -> Vec<Result<bool, String>> {
        let mut calls = tokio::task::JoinSet::new();
        for (i, r) in rationales.iter().enumerate() {
            let request = ChatRequest { messages: vec![ChatMessage::text(Role::User, judge_prompt(r))], generation: self.generation.clone() };
            let (client, endpoint) = (self.client.clone(), self.endpoint.clone());
            calls.spawn_on(
                async move {
                    let answer = client.chat(&endpoint, &request, "reward-judge").await.map_err(|e| e.to_string());
                    (i, answer)
                },
                &self.runtime,
            );
        }
        let mut out: Vec<Result<bool, String>> = (0..rationales.len()).map(|_| Err("the judge's call did not finish".to_string())).collect();
        self.runtime.block_on(async {
            while let Some(done) = calls.join_next().await {
                let Ok((i, answer)) = done else { continue };
                out[i] = answer.and_then(|a| {
                    // Yes vs No at the next token; the text itself when the server gives no logprobs.
                    match a.logprobs.as_deref().and_then(critics::api::p_yes) {
                        Some(p) => Ok(p >= 0.5),
                        None => match a.text.trim().trim_matches(|c: char| !c.is_alphanumeric()).to_ascii_lowercase().as_str() {
                            "yes" => Ok(true),
                            "no" => Ok(false),
                            other => Err(format!("the judge answered {other:?}, not Yes or No, and gave no log-probabilities")),
                        },
                    }
                });
            }
        });
        out
    }
}

#[derive(Clone)]
struct Served {
    weights: Weights,
    judge: Option<Arc<dyn PolarityJudge>>,
    max_batch: usize,
}

fn error(status: StatusCode, message: String) -> Response {
    (status, Json(json!({ "error": message }))).into_response()
}

async fn health(State(s): State<Served>) -> Json<Value> {
    Json(json!({
        "status": "ok",
        "service": "precritic-reward",
        "version": env!("CARGO_PKG_VERSION"),
        "weights": s.weights,
        "judge": s.judge.as_ref().map(|j| j.name()),
    }))
}

async fn score_batch(State(s): State<Served>, body: axum::body::Bytes) -> Response {
    let v: Value = match serde_json::from_slice(&body) {
        Ok(v) => v,
        Err(e) => return error(StatusCode::BAD_REQUEST, format!("the body is not JSON: {e}")),
    };
    let Some(items) = v.get("items").and_then(Value::as_array) else {
        return error(StatusCode::UNPROCESSABLE_ENTITY, "expected {\"items\": [{\"response\": ..., \"label\": ...}]}".into());
    };
    if items.len() > s.max_batch {
        return error(StatusCode::PAYLOAD_TOO_LARGE, format!("{} items; this server takes at most {} per request", items.len(), s.max_batch));
    }
    let weights = match v.get("weights") {
        None | Some(Value::Null) => s.weights,
        Some(w) => match serde_json::from_value::<Weights>(w.clone()) {
            Ok(w) => w,
            Err(e) => return error(StatusCode::UNPROCESSABLE_ENTITY, format!("weights: {e}")),
        },
    };
    let mut responses = Vec::with_capacity(items.len());
    let mut labels = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let Some(response) = item.get("response").and_then(Value::as_str) else {
            return error(StatusCode::UNPROCESSABLE_ENTITY, format!("items[{i}].response: missing, or not a string"));
        };
        let Some(label) = item.get("label").and_then(critics::verdict::gold_label) else {
            return error(StatusCode::UNPROCESSABLE_ENTITY, format!("items[{i}].label: missing, or not a label (true/false, Yes/No, 1/0)"));
        };
        responses.push(response.to_string());
        labels.push(label);
    }
    // Scoring is CPU work (and the judge blocks on its calls): off the async threads.
    let judge = s.judge.clone();
    let scored = tokio::task::spawn_blocking(move || {
        let refs: Vec<&str> = responses.iter().map(String::as_str).collect();
        score(&refs, &labels, weights, judge.as_deref())
    })
    .await;
    match scored {
        Ok(rewards) => Json(json!({ "rewards": rewards })).into_response(),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, format!("scoring failed: {e}")),
    }
}

/// The reward server's routes.
fn router(state: Served) -> Router {
    Router::new().route("/", get(health)).route("/score", post(score_batch)).with_state(state)
}

fn serve(args: RewardServeArgs, quiet: bool) -> Result<ExitCode> {
    let weights = Weights { accuracy: args.alpha, format: args.beta, consistency: args.gamma };
    if [weights.accuracy, weights.format, weights.consistency].iter().any(|w| !w.is_finite() || *w < 0.0) {
        bail!("--alpha, --beta, --gamma must be non-negative numbers");
    }
    if args.max_batch == 0 || args.concurrency == 0 {
        bail!("--max-batch and --concurrency must be at least 1");
    }
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let judge: Option<Arc<dyn PolarityJudge>> = match &args.judge {
        Some(spec) => {
            let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
            Some(Arc::new(ModelJudge::new(spec, &backends, runtime.handle().clone())?))
        }
        None => None,
    };
    let policy = ServePolicy {
        allowed_hosts: args.allow_hosts.clone(),
        max_body_bytes: 256 * 1024 * 1024,
        request_timeout: std::time::Duration::from_secs(900),
        max_concurrency: args.concurrency,
        ..ServePolicy::default()
    };
    let addr = SocketAddr::new(args.bind, args.port);
    let state = Served { weights, judge, max_batch: args.max_batch };
    let serving = harness::http::serve(
        router(state),
        &policy,
        addr,
        |bound| {
            // The one line scripts wait for (the port, when 0 picked one).
            println!("precritic reward server on http://{bound} (POST /score, GET /)");
            if !quiet {
                eprintln!("weights: α={} β={} γ={}; set PRECRITIC_REWARD_URL=http://{bound} for the plug-ins", args.alpha, args.beta, args.gamma);
            }
        },
        std::future::pending(),
    );
    runtime.block_on(serving)?;
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn reward(args: RewardArgs, quiet: bool) -> Result<ExitCode> {
    match args.command {
        RewardCommand::Serve(a) => serve(*a, quiet),
    }
}
