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

/// Decides tied rationales with a local Qwen3 checkpoint in candle (`qwen3-local:DIR`).
struct LocalJudge {
    spec: String,
    judge: critics::local::qwen3::Qwen3Judge,
}

impl PolarityJudge for LocalJudge {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn judge(&self, rationales: &[&str]) -> Vec<Result<bool, String>> {
        rationales.iter().map(|r| self.judge.says_yes(&judge_prompt(r)).map_err(|e| e.to_string())).collect()
    }
}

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

/// The consistency tie judge `--judge SPEC` names: `qwen3-local:DIR` in-process, else a model
/// spec called through the model client on `handle`.
pub(crate) fn polarity_judge(spec: &str, models: &crate::cli::ModelArgs, handle: tokio::runtime::Handle) -> Result<Arc<dyn PolarityJudge>> {
    if let Some(dir) = spec.strip_prefix("qwen3-local:") {
        let judge = critics::local::qwen3::Qwen3Judge::load_cpu(std::path::Path::new(dir)).map_err(|e| anyhow!("--judge {spec}: {e}"))?;
        return Ok(Arc::new(LocalJudge { spec: spec.to_string(), judge }));
    }
    let backends = registry::backends(models.config.as_deref(), models.no_cache)?;
    Ok(Arc::new(ModelJudge::new(spec, &backends, handle)?))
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
    let judge = match &args.judge {
        Some(spec) => Some(polarity_judge(spec, &args.models, runtime.handle().clone())?),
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

/// Varied answers for the benchmark: rationales of every polarity (ties included), both verdicts,
/// broken formats, empty and long texts; labels alternate.
fn bench_items(n: usize) -> Vec<(String, bool)> {
    let rationales = [
        "The tap opens the correct app, which is relevant and necessary for the task.",
        "The click lands on the wrong element; it is irrelevant and an error.",
        "It taps the icon.",
        "The action is valid but the screen already shows the result, so repeating it is redundant.",
        "",
    ];
    let endings = [" Yes", " No", " yes.", ""];
    (0..n)
        .map(|i| {
            let r = rationales[i % rationales.len()].repeat(1 + (i / 7) % 3);
            let e = endings[(i / 5) % endings.len()];
            let text = if e.is_empty() { r } else { format!("{r}\n{}{e}", harness::record::VERIFICATION_QUESTION) };
            (text, i % 2 == 0)
        })
        .collect()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn bench(args: crate::cli::RewardBenchArgs) -> Result<ExitCode> {
    if args.requests == 0 || args.batch == 0 || args.concurrency == 0 {
        bail!("--requests, --batch and --concurrency must be at least 1");
    }
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let items = bench_items(args.batch * 7);
    let batches: Vec<Value> = (0..7)
        .map(|b| json!({"items": items[b * args.batch..(b + 1) * args.batch].iter().map(|(r, l)| json!({"response": r, "label": l})).collect::<Vec<_>>()}))
        .collect();
    // Baseline: the same batches scored directly, in this process.
    let started = std::time::Instant::now();
    let mut direct = 0usize;
    while started.elapsed().as_secs_f64() < 1.0 || direct < 7 {
        let chunk = &items[(direct % 7) * args.batch..(direct % 7 + 1) * args.batch];
        let refs: Vec<&str> = chunk.iter().map(|(r, _)| r.as_str()).collect();
        let labels: Vec<bool> = chunk.iter().map(|(_, l)| *l).collect();
        std::hint::black_box(score(&refs, &labels, Weights::default(), None));
        direct += 1;
    }
    let direct_answers_per_s = (direct * args.batch) as f64 / started.elapsed().as_secs_f64();

    let url = match &args.url {
        Some(u) => u.trim_end_matches('/').to_string(),
        None => {
            let (tx, rx) = std::sync::mpsc::channel();
            let state = Served { weights: Weights::default(), judge: None, max_batch: args.batch.max(4096) };
            let policy = ServePolicy { max_body_bytes: 256 * 1024 * 1024, max_concurrency: 64, ..ServePolicy::default() };
            runtime.spawn(async move {
                let _ = harness::http::serve(
                    router(state),
                    &policy,
                    SocketAddr::from(([127, 0, 0, 1], 0)),
                    move |a| {
                        let _ = tx.send(a);
                    },
                    std::future::pending(),
                )
                .await;
            });
            let addr = rx.recv_timeout(std::time::Duration::from_secs(10)).map_err(|_| anyhow!("the in-process server did not start"))?;
            format!("http://{addr}")
        }
    };
    let client = reqwest::Client::builder().pool_max_idle_per_host(args.concurrency).build()?;
    let bodies: Arc<Vec<String>> = Arc::new(batches.iter().map(Value::to_string).collect());
    let (latencies, errors, wall) = runtime.block_on(async {
        let permits = Arc::new(tokio::sync::Semaphore::new(args.concurrency));
        let mut set = tokio::task::JoinSet::new();
        let started = std::time::Instant::now();
        for i in 0..args.requests {
            let Ok(permit) = permits.clone().acquire_owned().await else { break };
            let (client, url, bodies) = (client.clone(), url.clone(), bodies.clone());
            set.spawn(async move {
                let _permit = permit;
                let t = std::time::Instant::now();
                let ok =
                    match client.post(format!("{url}/score")).header("content-type", "application/json").body(bodies[i % bodies.len()].clone()).send().await {
                        Ok(r) => r.status().is_success() && r.bytes().await.is_ok(),
                        Err(_) => false,
                    };
                (t.elapsed().as_secs_f64() * 1000.0, ok)
            });
        }
        let mut latencies = Vec::with_capacity(args.requests);
        let mut errors = 0usize;
        while let Some(done) = set.join_next().await {
            match done {
                Ok((ms, true)) => latencies.push(ms),
                _ => errors += 1,
            }
        }
        (latencies, errors, started.elapsed().as_secs_f64())
    });
    let mut sorted = latencies.clone();
    sorted.sort_by(f64::total_cmp);
    let served = sorted.len();
    let report = json!({
        "url": url,
        "requests": args.requests,
        "batch": args.batch,
        "concurrency": args.concurrency,
        "errors": errors,
        "seconds": wall,
        "requests_per_s": served as f64 / wall,
        "answers_per_s": (served * args.batch) as f64 / wall,
        "latency_ms": {"p50": percentile(&sorted, 0.5), "p90": percentile(&sorted, 0.9), "p99": percentile(&sorted, 0.99), "max": sorted.last().copied().unwrap_or(0.0)},
        "direct_answers_per_s": direct_answers_per_s,
        "http_over_direct": ((served * args.batch) as f64 / wall) / direct_answers_per_s,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} requests x {} answers at concurrency {} on {}: {:.1} s, {:.0} requests/s, {:.0} answers/s; latency p50 {:.1} ms, p99 {:.1} ms; {} errors",
            args.requests,
            args.batch,
            args.concurrency,
            url,
            wall,
            report["requests_per_s"].as_f64().unwrap_or(0.0),
            report["answers_per_s"].as_f64().unwrap_or(0.0),
            report["latency_ms"]["p50"].as_f64().unwrap_or(0.0),
            report["latency_ms"]["p99"].as_f64().unwrap_or(0.0),
            errors
        );
        println!(
            "scoring the same batches directly in this process: {direct_answers_per_s:.0} answers/s (HTTP reaches {:.2}x of it)",
            report["http_over_direct"].as_f64().unwrap_or(0.0)
        );
    }
    Ok(if errors == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

pub(crate) fn reward(args: RewardArgs, quiet: bool) -> Result<ExitCode> {
    match args.command {
        RewardCommand::Serve(a) => serve(*a, quiet),
        RewardCommand::Bench(a) => bench(a),
    }
}
