//! The model client against a real HTTP server on loopback that speaks the OpenAI-compatible and
//! Anthropic wire formats: success, rate limits with Retry-After, 5xx then success, timeouts,
//! malformed JSON, wrong content types, missing keys, the cache, and key handling.

#![allow(clippy::unwrap_used)]

#[path = "../../tests/support/http_server.rs"]
mod http_server;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use harness::model::{ChatMessage, ChatRequest, ClientOptions, Endpoint, Generation, ModelClient, Provider, ResponseCache, Role};
use harness::ErrorClass;
use http_server::{Gate, Response, Server};
use serde_json::json;

fn openai_ok(text: &str) -> Response {
    Response::json(
        200,
        &json!({
            "id": "x", "object": "chat.completion",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 1200, "completion_tokens": 80, "total_tokens": 1280}
        }),
    )
}

fn request() -> ChatRequest {
    ChatRequest {
        messages: vec![ChatMessage::text(Role::System, "You are a helpful assistant."), ChatMessage::text(Role::User, "Judge this.")],
        generation: Generation { temperature: Some(0.2), ..Default::default() },
    }
}

fn endpoint(server: &Server, provider: Provider) -> Endpoint {
    let mut e = Endpoint::new(provider, server.url(if provider == Provider::OpenAi { "/v1" } else { "" }), "gpt-4o", None);
    e.timeout = Duration::from_millis(500);
    e.max_retries = 3;
    e
}

fn client() -> ModelClient {
    ModelClient::new(ClientOptions { backoff_base: Duration::from_millis(5), backoff_max: Duration::from_secs(2), ..Default::default() }).unwrap()
}

#[tokio::test]
async fn openai_success_with_usage_and_cost() {
    let server = Server::start(|r| {
        assert_eq!(r.path, "/v1/chat/completions");
        assert_eq!(r.headers.get("authorization").map(String::as_str), Some("Bearer sk-test-key"));
        openai_ok("Looks right.\nVerification: Does this action contribute to the completion of the task? (Yes/No) Yes")
    });
    let mut e = endpoint(&server, Provider::OpenAi);
    e.api_key = Some(harness::model::Secret::new("sk-test-key"));
    let r = client().chat(&e, request(), "a").await.unwrap();
    assert!(r.text.ends_with("Yes"));
    assert_eq!((r.usage.calls, r.usage.input_tokens, r.usage.output_tokens), (1, 1200, 80));
    assert!((r.usage.cost_usd - (1200.0 * 2.5 + 80.0 * 10.0) / 1e6).abs() < 1e-12, "gpt-4o list price");
    let body = server.requests.lock().unwrap()[0].json();
    assert_eq!(body["model"], "gpt-4o");
    assert_eq!(body["temperature"], 0.2);
    assert!(!format!("{e:?}").contains("sk-test-key"), "keys never print");
}

#[tokio::test]
async fn anthropic_success() {
    let server = Server::start(|r| {
        assert_eq!(r.path, "/v1/messages");
        assert_eq!(r.headers.get("x-api-key").map(String::as_str), Some("ant-key"));
        assert_eq!(r.headers.get("anthropic-version").map(String::as_str), Some("2023-06-01"));
        assert_eq!(r.json()["system"], "You are a helpful assistant.");
        Response::json(
            200,
            &json!({"content": [{"type": "text", "text": "Fine. Verification: ... (Yes/No) No"}], "stop_reason": "end_turn", "usage": {"input_tokens": 10, "output_tokens": 5}}),
        )
    });
    let mut e = endpoint(&server, Provider::Anthropic);
    e.api_key = Some(harness::model::Secret::new("ant-key"));
    let r = client().chat(&e, request(), "a").await.unwrap();
    assert!(r.text.ends_with("No"));
    assert_eq!(r.usage.output_tokens, 5);
}

#[tokio::test]
async fn rate_limits_wait_for_retry_after() {
    let n = Arc::new(AtomicUsize::new(0));
    let seen = n.clone();
    let server = Server::start(move |_| {
        if seen.fetch_add(1, Ordering::SeqCst) == 0 {
            Response::json(429, &json!({"error": {"message": "slow down"}})).with_header("retry-after", "1")
        } else {
            openai_ok("ok")
        }
    });
    let t = Instant::now();
    let r = client().chat(&endpoint(&server, Provider::OpenAi), request(), "a").await.unwrap();
    assert_eq!(r.text, "ok");
    assert!(t.elapsed() >= Duration::from_millis(950), "Retry-After: 1 was honoured ({:?})", t.elapsed());
    assert_eq!(server.hits(), 2);
}

#[tokio::test]
async fn server_errors_are_retried_then_succeed() {
    let n = Arc::new(AtomicUsize::new(0));
    let seen = n.clone();
    let server =
        Server::start(move |_| if seen.fetch_add(1, Ordering::SeqCst) < 2 { Response::raw(500, "text/plain", "boom") } else { openai_ok("third time") });
    let r = client().chat(&endpoint(&server, Provider::OpenAi), request(), "a").await.unwrap();
    assert_eq!(r.text, "third time");
    assert_eq!(server.hits(), 3);
}

#[tokio::test]
async fn client_errors_are_not_retried() {
    let server = Server::start(|_| Response::json(400, &json!({"error": {"message": "image too large"}})));
    let e = client().chat(&endpoint(&server, Provider::OpenAi), request(), "a").await.unwrap_err();
    assert_eq!(e.class, ErrorClass::Fatal);
    assert!(e.message.contains("HTTP 400") && e.message.contains("image too large"), "{e}");
    assert_eq!(server.hits(), 1);
}

#[tokio::test]
async fn timeouts_are_transient_and_bounded() {
    let server = Server::start(|_| Response::hang());
    let mut e = endpoint(&server, Provider::OpenAi);
    e.timeout = Duration::from_millis(150);
    e.max_retries = 1;
    let t = Instant::now();
    let err = client().chat(&e, request(), "a").await.unwrap_err();
    assert_eq!(err.class, ErrorClass::Transient);
    assert!(err.message.contains("no answer within") && err.message.contains("gave up after 2 tries"), "{err}");
    assert!(t.elapsed() < Duration::from_secs(5));
    assert_eq!(server.hits(), 2);
}

#[tokio::test]
async fn malformed_json_and_wrong_content_types() {
    let server = Server::start(|_| Response::raw(200, "application/json", "{\"choices\": [tru"));
    let mut e = endpoint(&server, Provider::OpenAi);
    e.max_retries = 1;
    let err = client().chat(&e, request(), "a").await.unwrap_err();
    assert!(err.message.contains("malformed JSON"), "{err}");
    assert_eq!(server.hits(), 2, "malformed bodies are retried once");

    // A gateway's HTML page is retried a few times (a proxy restarting), then it is fatal with the
    // hint: an endpoint that always answers so is not an API endpoint.
    let server = Server::start(|_| Response::raw(200, "text/html", "<html>login</html>"));
    let err = client().chat(&endpoint(&server, Provider::OpenAi), request(), "a").await.unwrap_err();
    assert_eq!(err.class, ErrorClass::Fatal);
    assert!(err.message.contains("expected a JSON response, got text/html") && err.message.contains("base URL"), "{err}");
    assert_eq!(server.hits(), harness::model::NOT_JSON_TRIES as usize, "bounded, and below the endpoint's retries (3)");
    assert_eq!(err.faults.len(), server.hits(), "every try's failure is kept");
    assert!(err.faults.iter().all(|f| f.kind == harness::FaultKind::NotJson));

    // Once, then a real answer: the call succeeds and remembers what it went through.
    let n = Arc::new(AtomicUsize::new(0));
    let seen = n.clone();
    let server = Server::start(move |_| match seen.fetch_add(1, Ordering::SeqCst) {
        0 => Response::raw(200, "text/html", "<html>502 Bad Gateway</html>"),
        1 => openai_ok("cut").cut_at(20),
        _ => openai_ok("fine"),
    });
    let r = client().chat(&endpoint(&server, Provider::OpenAi), request(), "a").await.unwrap();
    assert_eq!(r.text, "fine");
    let kinds: Vec<_> = r.faults.iter().map(|f| f.kind).collect();
    assert_eq!(kinds.len(), 2, "{:?}", r.faults);
    assert_eq!(kinds[0], harness::FaultKind::NotJson);
    assert!(matches!(kinds[1], harness::FaultKind::MalformedJson | harness::FaultKind::Connection), "a body cut short: {:?}", r.faults[1]);
}

#[tokio::test]
async fn resets_and_absurd_retry_after_values_are_survived() {
    let n = Arc::new(AtomicUsize::new(0));
    let seen = n.clone();
    let server = Server::start(move |_| match seen.fetch_add(1, Ordering::SeqCst) {
        0 => Response::reset(),
        1 => Response::json(503, &json!({"error": {"message": "warming up"}})).with_header("retry-after", "inf"),
        _ => openai_ok("up"),
    });
    let mut e = endpoint(&server, Provider::OpenAi);
    e.max_retries = 3;
    // The backoff ceiling (2 s in `client()`) caps the capped Retry-After.
    let r = client().chat(&e, request(), "a").await.unwrap();
    assert_eq!(r.text, "up");
    let kinds: Vec<_> = r.faults.iter().map(|f| f.kind).collect();
    assert_eq!(kinds, vec![harness::FaultKind::Connection, harness::FaultKind::ServerError]);
}

#[tokio::test]
async fn a_missing_key_names_the_variable() {
    let e = Endpoint::new(Provider::OpenAi, "https://api.openai.com/v1", "gpt-4o", Some("PRECRITIC_TEST_UNSET_KEY_VAR".into()));
    let err = e.with_key_from_env().unwrap_err();
    assert!(err.to_string().contains("PRECRITIC_TEST_UNSET_KEY_VAR is not set"), "{err}");
    let bad = Endpoint::new(Provider::OpenAi, "localhost:8000", "m", None).with_key_from_env().unwrap_err();
    assert!(bad.to_string().contains("must start with http"));
}

#[tokio::test]
async fn the_cache_answers_a_repeat_without_a_request() {
    let server = Server::start(|_| openai_ok("cached answer"));
    let dir = tempfile::tempdir().unwrap();
    let client = ModelClient::new(ClientOptions { cache: Some(ResponseCache::new(dir.path())), ..Default::default() }).unwrap();
    let e = endpoint(&server, Provider::OpenAi);
    let first = client.chat(&e, request(), "cell-1/step-1/attempt-1").await.unwrap();
    let second = client.chat(&e, request(), "cell-1/step-1/attempt-1").await.unwrap();
    assert_eq!(server.hits(), 1, "the second identical call made no request");
    assert_eq!(first.text, second.text);
    assert_eq!((second.usage.calls, second.usage.cached_calls, second.usage.cost_usd), (0, 1, 0.0));
    client.chat(&e, request(), "cell-1/step-1/attempt-2").await.unwrap();
    assert_eq!(server.hits(), 2, "another attempt is another request");
    let mut changed = request();
    changed.generation.temperature = Some(1.0);
    client.chat(&e, changed, "cell-1/step-1/attempt-1").await.unwrap();
    assert_eq!(server.hits(), 3, "generation settings are part of the key");
}

#[tokio::test]
async fn concurrency_is_bounded_per_endpoint() {
    // The gate holds every answer until `bound` requests are in flight together, and records a
    // violation when more ever are, or when fewer are while work waits: a client above the limit
    // and a serial client both fail, whatever the timing.
    for bound in [1, 2, 3] {
        let total = 8;
        let gate = Gate::new(bound, total);
        let g = gate.clone();
        let server = Server::start(move |_| openai_ok("x").gated(&g));
        let mut e = endpoint(&server, Provider::OpenAi);
        e.max_concurrency = bound;
        e.timeout = Duration::from_secs(60);
        let client = client();
        let mut tasks = vec![];
        for i in 0..total {
            let (c, e) = (client.clone(), e.clone());
            tasks.push(tokio::spawn(async move { c.chat(&e, request(), &i.to_string()).await.unwrap() }));
        }
        for t in tasks {
            t.await.unwrap();
        }
        assert!(gate.violations().is_empty(), "bound {bound}: {:?}", gate.violations());
        assert_eq!(gate.peak(), bound, "bound {bound}: the limit is used, not only respected");
        assert_eq!(server.hits(), total);
    }
}

#[tokio::test]
async fn identical_requests_in_flight_together_are_sent_once() {
    // The answer takes a while, so the duplicate is sent while the first is in flight. A correct
    // client makes one request whatever the timing (a late duplicate is a plain cache hit).
    let server = Server::start(|_| openai_ok("shared").after(Duration::from_millis(300)));
    let dir = tempfile::tempdir().unwrap();
    let client = ModelClient::new(ClientOptions { cache: Some(ResponseCache::new(dir.path())), ..Default::default() }).unwrap();
    let e = endpoint(&server, Provider::OpenAi);
    let calls: Vec<_> = (0..2)
        .map(|_| {
            let (c, e) = (client.clone(), e.clone());
            tokio::spawn(async move { c.chat(&e, request(), "cell-1/step-1/attempt-1").await.unwrap() })
        })
        .collect();
    let mut answers = vec![];
    for c in calls {
        answers.push(c.await.unwrap());
    }
    assert_eq!(server.hits(), 1, "the duplicate waited for the first answer");
    let paid: u64 = answers.iter().map(|a| a.usage.calls).sum();
    let cached: u64 = answers.iter().map(|a| a.usage.cached_calls).sum();
    assert_eq!((answers[0].text.as_str(), answers[1].text.as_str(), paid, cached), ("shared", "shared", 1, 1));
}

#[tokio::test]
async fn a_call_holds_its_request_and_each_try_sends_a_fresh_body_of_the_same_bytes() {
    // While the model answers (and between retries), the client holds the request — its images
    // as bytes — and builds the body again for a retry; the body itself is sent once, with its
    // length (reqwest would hold a reusable body's copy until the answer, for redirects).
    let png: Arc<[u8]> = Arc::from(vec![137u8; 64 * 1024]);
    let held = Arc::downgrade(&png);
    let held_after = held.clone();
    let image = harness::model::ImageData::new("image/png", png, "0".repeat(64), harness::Size::new(8, 8));
    let held_when_served = Arc::new(std::sync::Mutex::new(Vec::new()));
    let (seen, answers) = (held_when_served.clone(), Arc::new(AtomicUsize::new(0)));
    let server = Server::start(move |r| {
        let framing = (r.headers.get("content-length").cloned(), r.headers.get("transfer-encoding").cloned());
        seen.lock().unwrap().push((held.strong_count(), r.body.clone(), framing));
        // One server error first: the retry builds and sends the body again.
        if answers.fetch_add(1, Ordering::SeqCst) == 0 {
            return Response::json(500, &json!({"error": {"message": "busy"}}));
        }
        openai_ok("x")
    });
    let req = ChatRequest {
        messages: vec![ChatMessage { role: Role::User, content: vec![harness::model::Part::Image(image), harness::model::Part::Text("Judge this.".into())] }],
        generation: Generation::default(),
    };
    client().chat(&endpoint(&server, Provider::OpenAi), req, "a").await.unwrap();
    let seen = held_when_served.lock().unwrap().clone();
    assert_eq!(seen.len(), 2, "one error, one retry");
    assert_eq!((seen[0].0, seen[1].0), (1, 1), "the request's image is held until the answer");
    assert!(seen[1].1 == seen[0].1, "the retry sent the same bytes");
    assert!(seen[0].1.len() > 64 * 1024 * 4 / 3, "the body carries the image's base64: {} bytes", seen[0].1.len());
    for (_, body, framing) in &seen {
        assert_eq!(framing, &(Some(body.len().to_string()), None), "sent with its length, not chunked");
    }
    assert_eq!(held_after.strong_count(), 0, "and the image is let go with the call");
}

#[tokio::test]
async fn a_redirected_endpoint_is_named_not_followed() {
    let server =
        Server::start(|_| Response { headers: vec![("location".into(), "https://api.example/v1/chat/completions".into())], ..Response::json(308, &json!({})) });
    let err = client().chat(&endpoint(&server, Provider::OpenAi), request(), "a").await.unwrap_err();
    assert_eq!(err.class, ErrorClass::Fatal, "{}", err.message);
    assert!(err.message.contains("HTTP 308") && err.message.contains("redirects to https://api.example/v1/chat/completions"), "{}", err.message);
    assert_eq!(server.hits(), 1, "not retried");
}
