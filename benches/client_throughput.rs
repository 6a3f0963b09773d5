//! The model client's overhead: throughput against a loopback server that answers every request
//! after a fixed delay, as a ratio to the ideal of Little's law (concurrency / latency).
//!
//! `cargo bench --bench client_throughput [-- CONCURRENCY LATENCY_MS REQUESTS]` (default 32, 50,
//! 3200: ideal 640 requests/s). Server and client share the machine, so the ratio includes the
//! server's own cost — a conservative measure of the client.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

#[path = "../tests/support/http_server.rs"]
mod http_server;

use std::time::{Duration, Instant};

use harness::model::{ChatMessage, ChatRequest, ClientOptions, Endpoint, Generation, ModelClient, Provider, Role};
use http_server::{Response, Server};
use serde_json::json;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let concurrency: usize = args.first().and_then(|a| a.parse().ok()).unwrap_or(32);
    let latency_ms: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(50);
    let requests: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(3200);
    let answer = Response::json(200, &json!({
        "choices": [{"message": {"role": "assistant", "content": "Fine.\nVerification: Does this action contribute to the completion of the task? (Yes/No) Yes"}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 1500, "completion_tokens": 30}
    }))
    .after(Duration::from_millis(latency_ms));
    let server = Server::start(move |_| answer.clone());
    let mut endpoint = Endpoint::new(Provider::OpenAi, server.url("/v1"), "bench-model", None);
    endpoint.max_concurrency = concurrency;
    endpoint.max_retries = 0;
    let client = ModelClient::new(ClientOptions::default()).unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let request = ChatRequest {
        messages: vec![ChatMessage::text(Role::System, "You are a helpful assistant."), ChatMessage::text(Role::User, "x".repeat(6000))],
        generation: Generation { temperature: Some(0.2), ..Default::default() },
    };
    let run = |n: usize| {
        rt.block_on(async {
            let t = Instant::now();
            let mut set = tokio::task::JoinSet::new();
            for i in 0..n {
                let (c, e, r) = (client.clone(), endpoint.clone(), request.clone());
                set.spawn(async move { c.chat(&e, r, &i.to_string()).await.map(|_| ()) });
            }
            let mut failed = 0;
            while let Some(r) = set.join_next().await {
                if !matches!(r, Ok(Ok(()))) {
                    failed += 1;
                }
            }
            (t.elapsed(), failed)
        })
    };
    run(concurrency * 2); // warm up connections
    let (elapsed, failed) = run(requests);
    let throughput = requests as f64 / elapsed.as_secs_f64();
    let ideal = concurrency as f64 / (latency_ms as f64 / 1000.0);
    println!(
        "{requests} requests, concurrency {concurrency}, server latency {latency_ms} ms: {throughput:.1} requests/s in {:.2} s; ideal {ideal:.0}/s; ratio {:.3} ({failed} failed)",
        elapsed.as_secs_f64(),
        throughput / ideal
    );
}
