//! [`ModelClient`]: HTTP with bounded concurrency per endpoint, timeouts, classified retries with
//! backoff and jitter honouring `Retry-After`, a response cache, and usage and cost accounting.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::Value;
use tokio::sync::Semaphore;

use super::{wire, ChatRequest, ChatResponse, Endpoint, PriceTable, Provider, ResponseCache};
use crate::component::{CallFault, ComponentError, ErrorClass, FaultKind};
use crate::cpu_stages::{self, Stage};
use crate::record::Usage;
use crate::retry::{retry_after, Backoff};

/// Client-wide settings.
#[derive(Debug, Clone)]
pub struct ClientOptions {
    /// Where responses are cached (`None`: no cache).
    pub cache: Option<ResponseCache>,
    /// First backoff delay; doubles per retry.
    pub backoff_base: Duration,
    /// Longest backoff delay (and longest `Retry-After` honoured).
    pub backoff_max: Duration,
    /// Prices for cost accounting.
    pub prices: PriceTable,
}

impl Default for ClientOptions {
    fn default() -> Self {
        ClientOptions { cache: None, backoff_base: Duration::from_secs(1), backoff_max: Duration::from_secs(60), prices: PriceTable::default() }
    }
}

/// The shared client. Cheap to clone; clones share connections, limits and the cache.
#[derive(Debug, Clone)]
pub struct ModelClient {
    http: reqwest::Client,
    options: Arc<ClientOptions>,
    limits: Arc<Mutex<HashMap<String, Arc<Semaphore>>>>,
    backoff: Arc<Backoff>,
    /// One lock per cache key in flight: an identical request waits for the first and takes its
    /// answer from the cache instead of paying twice. Under common random numbers, the cells of
    /// one (task, seed) ask an agent the same thing at the same time.
    in_flight: Arc<Mutex<HashMap<String, Arc<tokio::sync::Mutex<()>>>>>,
}

/// The outcome of one HTTP try.
enum TryError {
    Retry {
        fault: CallFault,
        after: Option<Duration>,
    },
    /// A success status whose body is not JSON: retried a few times (a gateway's page during a
    /// restart), then fatal with `message`, since an endpoint that always answers so is misnamed.
    NotJson {
        fault: CallFault,
        message: String,
    },
    Fatal(String),
}

/// Tries a call may spend on answers that are not JSON before it gives up.
pub const NOT_JSON_TRIES: u32 = 3;

fn retry(kind: FaultKind, class: ErrorClass, message: String, after: Option<Duration>) -> TryError {
    TryError::Retry { fault: CallFault { kind, class, message }, after }
}

impl ModelClient {
    /// A client with `options`.
    pub fn new(options: ClientOptions) -> Result<Self, ComponentError> {
        let http = reqwest::Client::builder()
            .user_agent(concat!("precritic/", env!("CARGO_PKG_VERSION")))
            // No cap on idle connections: each endpoint's semaphore already bounds the calls in
            // flight, so the pool holds at most that many, and each call goes out on one it
            // already has. A cap below the concurrency (it was 64) closed the connections past it
            // and opened new ones for later calls (`perf fleet` at 1 024 episodes: the client
            // shut down ~100 a second).
            .build()
            .map_err(|e| ComponentError::fatal(format!("building the HTTP client: {e}")))?;
        let backoff = Arc::new(Backoff::new(options.backoff_base, options.backoff_max));
        Ok(ModelClient { http, options: Arc::new(options), limits: Arc::new(Mutex::new(HashMap::new())), backoff, in_flight: Arc::default() })
    }

    /// The cache, if any.
    pub fn cache(&self) -> Option<&ResponseCache> {
        self.options.cache.as_ref()
    }

    fn limit(&self, endpoint: &Endpoint) -> Arc<Semaphore> {
        let mut map = self.limits.lock().unwrap_or_else(|p| p.into_inner());
        map.entry(endpoint.base_url.clone()).or_insert_with(|| Arc::new(Semaphore::new(endpoint.max_concurrency.max(1)))).clone()
    }

    /// Send `req` to `endpoint`. `attempt_key` identifies the attempt (cell, step, attempt, or a
    /// benchmark row) so that a cached answer is reused only for the same attempt.
    ///
    /// `req` is taken, not borrowed: it is what the call holds while the model answers (each
    /// retry builds its body from it again), and its images — history screenshots read back for
    /// this call — are let go with it. The body, their base64 (a third more, and a copy of the
    /// screenshots every component holds anyway), lives only while it is sent.
    pub async fn chat(&self, endpoint: &Endpoint, req: ChatRequest, attempt_key: &str) -> Result<ChatResponse, ComponentError> {
        let cache_key = self.options.cache.as_ref().map(|_| ResponseCache::key(&wire::cache_view(endpoint, &req), attempt_key));
        let Some(key) = cache_key else { return self.chat_uncached(endpoint, req, None).await };
        let lock = self.in_flight.lock().unwrap_or_else(|p| p.into_inner()).entry(key.clone()).or_default().clone();
        let guard = lock.lock().await;
        let result = self.chat_uncached(endpoint, req, Some(&key)).await;
        drop(guard);
        let mut map = self.in_flight.lock().unwrap_or_else(|p| p.into_inner());
        // Ours and the map's: nobody else waits on this key.
        if Arc::strong_count(&lock) == 2 {
            map.remove(&key);
        }
        result
    }

    async fn chat_uncached(&self, endpoint: &Endpoint, req: ChatRequest, cache_key: Option<&String>) -> Result<ChatResponse, ComponentError> {
        if let (Some(cache), Some(key)) = (&self.options.cache, cache_key) {
            if let Some(mut hit) = cache.get(key) {
                let tokens = hit.usage;
                hit.usage =
                    Usage { calls: 0, cached_calls: 1, input_tokens: tokens.input_tokens, output_tokens: tokens.output_tokens, latency_ms: 0.0, cost_usd: 0.0 };
                tracing::debug!(model = %endpoint.model, "response cache hit");
                return Ok(hit);
            }
        }
        // The body is built once a slot is free (a call waiting on the limit holds its request,
        // not a base64 copy of its images besides), sent, and let go; a retry builds it again.
        let url = wire::url(endpoint);
        let permit = self.limit(endpoint).acquire_owned().await.map_err(|_| ComponentError::fatal("the request limiter was closed"))?;
        let body_of = |req: &ChatRequest| {
            cpu_stages::measure(Stage::RequestJson, || wire::request_bytes(endpoint, req)).map(bytes::Bytes::from).map_err(|e| ComponentError::fatal(e.0))
        };
        let mut first_body = Some(body_of(&req)?);
        let started = Instant::now();
        let mut faults: Vec<CallFault> = Vec::new();
        let mut not_json = 0;
        for try_no in 0..=endpoint.max_retries {
            let body = match first_body.take() {
                Some(body) => body,
                None => body_of(&req)?,
            };
            let after = match self.try_once(endpoint, &url, body).await {
                Ok(parsed) => {
                    drop(permit);
                    let latency_ms = started.elapsed().as_secs_f64() * 1000.0;
                    let cost_usd = self.options.prices.lookup(&endpoint.model).map(|p| p.cost(parsed.input_tokens, parsed.output_tokens)).unwrap_or(0.0);
                    let response = ChatResponse {
                        text: parsed.text,
                        logprobs: parsed.logprobs,
                        finish_reason: parsed.finish_reason,
                        usage: Usage {
                            calls: 1,
                            cached_calls: 0,
                            input_tokens: parsed.input_tokens,
                            output_tokens: parsed.output_tokens,
                            latency_ms,
                            cost_usd,
                        },
                        faults,
                    };
                    if let (Some(cache), Some(key)) = (&self.options.cache, cache_key) {
                        if let Err(e) = cache.put(key, &endpoint.model, &response) {
                            tracing::warn!(dir = %cache.dir().display(), "cannot write the response cache: {e}");
                        }
                    }
                    return Ok(response);
                }
                Err(TryError::Fatal(message)) => return Err(ComponentError::fatal(message).with_faults(faults)),
                Err(TryError::NotJson { fault, message }) => {
                    faults.push(fault);
                    not_json += 1;
                    if not_json >= NOT_JSON_TRIES {
                        return Err(ComponentError::fatal(message).with_faults(faults));
                    }
                    None
                }
                Err(TryError::Retry { fault, after }) => {
                    faults.push(fault);
                    after
                }
            };
            if try_no < endpoint.max_retries {
                let wait = self.backoff.delay(try_no, after);
                let last = faults.last().map(|f| f.message.as_str()).unwrap_or_default();
                tracing::warn!(model = %endpoint.model, url = %url, try_no = try_no + 1, wait_ms = wait.as_millis() as u64, "{last}; retrying");
                tokio::time::sleep(wait).await;
            }
        }
        let (class, last) = faults.last().map(|f| (f.class, f.message.clone())).unwrap_or((ErrorClass::Transient, "no try was made".into()));
        Err(ComponentError::new(class, format!("{last} (gave up after {} tries)", endpoint.max_retries + 1)).with_faults(faults))
    }

    /// One try. `body` goes as a one-shot body: `reqwest` keeps a copy of a reusable (`Bytes`)
    /// body until the answer, in case of a 307/308 redirect, and these are megabytes, for the
    /// seconds a model takes, a thousand calls at once in a fleet. The length is given, so it
    /// goes with a `Content-Length` as before, not chunked.
    async fn try_once(&self, endpoint: &Endpoint, url: &str, body: bytes::Bytes) -> Result<wire::Parsed, TryError> {
        let length = body.len();
        let body = reqwest::Body::wrap(http_body_util::Full::new(body));
        let mut rb = self
            .http
            .post(url)
            .timeout(endpoint.timeout)
            .header(reqwest::header::CONTENT_TYPE, "application/json")
            .header(reqwest::header::CONTENT_LENGTH, length)
            .body(body);
        match (endpoint.provider, &endpoint.api_key) {
            (Provider::OpenAi, Some(k)) => rb = rb.bearer_auth(k.expose()),
            (Provider::Anthropic, Some(k)) => rb = rb.header("x-api-key", k.expose()),
            _ => {}
        }
        if endpoint.provider == Provider::Anthropic {
            rb = rb.header("anthropic-version", "2023-06-01");
        }
        let resp = match rb.send().await {
            Ok(r) => r,
            Err(e) => {
                let (kind, what) = if e.is_timeout() {
                    (FaultKind::Timeout, format!("{url}: no answer within {:.1} s", endpoint.timeout.as_secs_f64()))
                } else if e.is_connect() {
                    (FaultKind::Connection, format!("{url}: cannot connect"))
                } else {
                    (FaultKind::Connection, format!("{url}: the connection failed before an answer"))
                };
                return Err(retry(kind, ErrorClass::Transient, what, None));
            }
        };
        let status = resp.status();
        let after = retry_after(resp.headers());
        let location = resp.headers().get(reqwest::header::LOCATION).and_then(|v| v.to_str().ok()).map(str::to_owned);
        let content_type = resp.headers().get(reqwest::header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("").to_ascii_lowercase();
        let text = match resp.text().await {
            Ok(t) => t,
            Err(e) => {
                let (kind, message) = if e.is_timeout() {
                    (FaultKind::Timeout, format!("{url}: the response body timed out"))
                } else {
                    (FaultKind::Connection, format!("{url}: the connection broke while reading the response"))
                };
                return Err(retry(kind, ErrorClass::Transient, message, None));
            }
        };
        let api_message = || wire::error_message(&text).map(|m| format!(": {m}")).unwrap_or_default();
        if status.as_u16() == 429 {
            return Err(retry(FaultKind::RateLimited, ErrorClass::RateLimit, format!("{url}: rate limited (429){}", api_message()), after));
        }
        if status.is_server_error() {
            return Err(retry(FaultKind::ServerError, ErrorClass::Transient, format!("{url}: server error {}{}", status.as_u16(), api_message()), after));
        }
        if !status.is_success() {
            let hint = match status.as_u16() {
                401 | 403 => " (check the API key variable and the base URL)".to_owned(),
                404 => " (check the base URL and the model name)".to_owned(),
                // Not followed: the body is sent once (see above), and an API that moved is
                // better named in the configuration than redirected to on every call.
                307 | 308 => format!(" (the endpoint redirects to {}: give that as the base URL)", location.as_deref().unwrap_or("an unnamed location")),
                _ => String::new(),
            };
            return Err(TryError::Fatal(format!("{url}: HTTP {}{}{hint}", status.as_u16(), api_message())));
        }
        if !content_type.contains("json") {
            let shown = if content_type.is_empty() { "no content type" } else { content_type.as_str() };
            let what = format!("{url}: expected a JSON response, got {shown}; is the base URL an API endpoint?");
            let message = format!("{what} ({NOT_JSON_TRIES} such answers)");
            return Err(TryError::NotJson { fault: CallFault { kind: FaultKind::NotJson, class: ErrorClass::Transient, message: what }, message });
        }
        let parsed =
            cpu_stages::measure(Stage::ResponseJson, || serde_json::from_str::<Value>(&text).map(|json| wire::parse_response(endpoint.provider, &json)));
        match parsed {
            Ok(shape) => shape.map_err(|e| TryError::Fatal(format!("{url}: unexpected response shape: {e}"))),
            Err(e) => Err(retry(FaultKind::MalformedJson, ErrorClass::Transient, format!("{url}: malformed JSON in the response ({e})"), None)),
        }
    }
}
