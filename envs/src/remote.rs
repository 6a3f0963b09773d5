//! HTTP plumbing shared by the adapters of real environments (OSWorld's VM server, AndroidWorld's
//! server): per-request timeouts, retries with backoff and jitter on transient failures (no
//! connection, timeouts, 5xx, 429 with `Retry-After`), and errors that name the route.
//!
//! Errors are [`ComponentError`]s classed so that the runner can tell a dead server (transient:
//! take it out of the pool, retry the episode elsewhere) from a request it rejected (fatal).

use std::sync::Arc;
use std::time::Duration;

use harness::retry::{retry_after, Backoff};
use harness::ComponentError;
use serde_json::Value;

/// How a client retries.
#[derive(Debug, Clone)]
pub struct RetryPolicy {
    /// Tries per request (at least 1).
    pub tries: u32,
    /// First backoff ceiling; doubles per retry.
    pub backoff_base: Duration,
    /// Longest wait between tries.
    pub backoff_max: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        // OSWorld's PythonController: 3 tries, 5 s apart.
        RetryPolicy { tries: 3, backoff_base: Duration::from_secs(2), backoff_max: Duration::from_secs(10) }
    }
}

/// A body to send.
#[derive(Debug, Clone)]
pub enum Body {
    /// No body.
    Empty,
    /// `application/json`.
    Json(Value),
    /// `application/x-www-form-urlencoded`.
    Form(Vec<(String, String)>),
    /// `multipart/form-data`: text fields, then one file field `(name, file name, bytes)`.
    Multipart {
        /// Text fields.
        fields: Vec<(String, String)>,
        /// The file part.
        file: (String, String, Vec<u8>),
    },
}

/// An answer: status, content type and bytes.
#[derive(Debug, Clone)]
pub struct Answer {
    /// HTTP status.
    pub status: u16,
    /// The `content-type` header, lower case.
    pub content_type: String,
    /// The body.
    pub body: Vec<u8>,
}

impl Answer {
    /// The body as JSON, or a fatal error naming `route`.
    pub fn json(&self, route: &str) -> Result<Value, ComponentError> {
        serde_json::from_slice(&self.body).map_err(|e| ComponentError::fatal(format!("{route}: the answer is not JSON ({e})")))
    }

    /// The body as text (lossy).
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

/// Takes a 2xx answer's body chunk by chunk as it arrives ([`ServerClient::get_streamed`]).
pub trait BodySink: Send {
    /// A try begins: forget what an earlier one fed.
    fn restart(&mut self);
    /// The next chunk of the body; `Err` ends the request as failed (not retried).
    fn chunk(&mut self, bytes: &[u8]) -> Result<(), String>;
}

/// How a try reads a successful answer's body.
enum Read<'a> {
    /// Into [`Answer::body`].
    Collect,
    /// Chunk by chunk into a sink; [`Answer::body`] stays empty.
    Stream(&'a mut dyn BodySink),
}

/// A client for one server (`base` like `http://10.0.0.5:5000`). Cheap to clone.
#[derive(Debug, Clone)]
pub struct ServerClient {
    http: reqwest::Client,
    base: Arc<str>,
    retry: RetryPolicy,
    backoff: Arc<Backoff>,
}

impl ServerClient {
    /// A client for `base` (a trailing `/` is dropped).
    pub fn new(base: &str, retry: RetryPolicy) -> Result<Self, ComponentError> {
        let base = base.trim().trim_end_matches('/');
        if !(base.starts_with("http://") || base.starts_with("https://")) {
            return Err(ComponentError::fatal(format!("`{base}` is not an http:// or https:// URL")));
        }
        let http = reqwest::Client::builder()
            .user_agent(concat!("precritic/", env!("CARGO_PKG_VERSION")))
            .connect_timeout(Duration::from_secs(10))
            .build()
            .map_err(|e| ComponentError::fatal(format!("building the HTTP client: {e}")))?;
        let backoff = Arc::new(Backoff::new(retry.backoff_base, retry.backoff_max));
        Ok(ServerClient { http, base: base.into(), retry, backoff })
    }

    /// The base URL.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// Send one request with retries. Non-2xx answers other than 5xx and 429 come back as
    /// `Ok` so that callers can read routes that answer 404 on purpose.
    pub async fn request(
        &self,
        method: reqwest::Method,
        route: &str,
        query: &[(&str, String)],
        body: &Body,
        timeout: Duration,
    ) -> Result<Answer, ComponentError> {
        self.request_reading(method, route, query, body, timeout, Read::Collect).await
    }

    async fn request_reading(
        &self,
        method: reqwest::Method,
        route: &str,
        query: &[(&str, String)],
        body: &Body,
        timeout: Duration,
        mut read: Read<'_>,
    ) -> Result<Answer, ComponentError> {
        let url = format!("{}{route}", self.base);
        let tries = self.retry.tries.max(1);
        let mut last = String::new();
        for try_no in 0..tries {
            let mut rb = self.http.request(method.clone(), &url).timeout(timeout);
            if !query.is_empty() {
                rb = rb.query(query);
            }
            rb = match body {
                Body::Empty => rb,
                Body::Json(v) => rb.header(reqwest::header::CONTENT_TYPE, "application/json").body(v.to_string()),
                Body::Form(fields) => rb.form(fields),
                Body::Multipart { fields, file } => {
                    let mut form = reqwest::multipart::Form::new();
                    for (k, v) in fields {
                        form = form.text(k.clone(), v.clone());
                    }
                    form = form.part(file.0.clone(), reqwest::multipart::Part::bytes(file.2.clone()).file_name(file.1.clone()));
                    rb.multipart(form)
                }
            };
            let mut after = None;
            match rb.send().await {
                Err(e) => {
                    last = if e.is_timeout() {
                        format!("{method} {url}: no answer within {:.0} s", timeout.as_secs_f64())
                    } else if e.is_connect() {
                        format!("{method} {url}: cannot connect")
                    } else {
                        format!("{method} {url}: request failed")
                    };
                }
                Ok(mut resp) => {
                    let status = resp.status().as_u16();
                    after = retry_after(resp.headers());
                    let content_type = resp.headers().get(reqwest::header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("").to_ascii_lowercase();
                    if let (Read::Stream(sink), true) = (&mut read, (200..300).contains(&status)) {
                        sink.restart();
                        let streamed = loop {
                            match resp.chunk().await {
                                Ok(Some(bytes)) => {
                                    if let Err(e) = sink.chunk(&bytes) {
                                        return Err(ComponentError::fatal(format!("{method} {url}: {e}")));
                                    }
                                }
                                Ok(None) => break Ok(()),
                                Err(e) => break Err(e),
                            }
                        };
                        match streamed {
                            Ok(()) => return Ok(Answer { status, content_type, body: Vec::new() }),
                            Err(e) => last = read_failed(&method, &url, &e),
                        }
                    } else {
                        match resp.bytes().await {
                            Err(e) => last = read_failed(&method, &url, &e),
                            Ok(bytes) if status >= 500 || status == 429 => {
                                let detail = String::from_utf8_lossy(&bytes[..bytes.len().min(300)]).trim().to_string();
                                last = format!("{method} {url}: HTTP {status}{}", if detail.is_empty() { String::new() } else { format!(": {detail}") });
                            }
                            // Takes the buffer over where reqwest's is not shared (a screenshot is tens of MB).
                            Ok(bytes) => return Ok(Answer { status, content_type, body: Vec::from(bytes) }),
                        }
                    }
                }
            }
            if try_no + 1 < tries {
                let wait = self.backoff.delay(try_no, after);
                tracing::warn!(url = %url, try_no = try_no + 1, wait_ms = wait.as_millis() as u64, "{last}; retrying");
                tokio::time::sleep(wait).await;
            }
        }
        Err(ComponentError::transient(format!("{last} (gave up after {tries} tries)")))
    }

    /// `request` that insists on a 2xx answer.
    pub async fn ok(&self, method: reqwest::Method, route: &str, query: &[(&str, String)], body: &Body, timeout: Duration) -> Result<Answer, ComponentError> {
        self.ok_reading(method, route, query, body, timeout, Read::Collect).await
    }

    /// GET `route`, insisting on a 2xx answer, handing its body to `sink` as it arrives (told to
    /// restart on every try, so a retried answer is read afresh): a large answer is never held
    /// whole.
    pub async fn get_streamed(&self, route: &str, query: &[(&str, String)], timeout: Duration, sink: &mut dyn BodySink) -> Result<(), ComponentError> {
        self.ok_reading(reqwest::Method::GET, route, query, &Body::Empty, timeout, Read::Stream(sink)).await.map(|_| ())
    }

    async fn ok_reading(
        &self,
        method: reqwest::Method,
        route: &str,
        query: &[(&str, String)],
        body: &Body,
        timeout: Duration,
        read: Read<'_>,
    ) -> Result<Answer, ComponentError> {
        let answer = self.request_reading(method.clone(), route, query, body, timeout, read).await?;
        if !(200..300).contains(&answer.status) {
            let detail = answer.text();
            let detail = detail.trim();
            return Err(ComponentError::fatal(format!(
                "{method} {}{route}: HTTP {}{}",
                self.base,
                answer.status,
                if detail.is_empty() { String::new() } else { format!(": {}", truncate(detail, 300)) }
            )));
        }
        Ok(answer)
    }

    /// GET `route`, insisting on a 2xx answer, and return the raw answer.
    pub async fn get(&self, route: &str, query: &[(&str, String)], timeout: Duration) -> Result<Answer, ComponentError> {
        self.ok(reqwest::Method::GET, route, query, &Body::Empty, timeout).await
    }

    /// GET `route` and read JSON.
    pub async fn get_json(&self, route: &str, query: &[(&str, String)], timeout: Duration) -> Result<Value, ComponentError> {
        self.ok(reqwest::Method::GET, route, query, &Body::Empty, timeout).await?.json(route)
    }

    /// POST `body` to `route` and read JSON.
    pub async fn post_json(&self, route: &str, query: &[(&str, String)], body: &Body, timeout: Duration) -> Result<Value, ComponentError> {
        self.ok(reqwest::Method::POST, route, query, body, timeout).await?.json(route)
    }
}

fn read_failed(method: &reqwest::Method, url: &str, e: &reqwest::Error) -> String {
    format!("{method} {url}: reading the answer failed ({})", if e.is_timeout() { "timed out" } else { "connection lost" })
}

fn truncate(s: &str, n: usize) -> &str {
    match s.char_indices().nth(n) {
        Some((i, _)) => &s[..i],
        None => s,
    }
}

/// Width and height from a PNG's IHDR chunk, without decoding the pixels.
pub fn png_size(bytes: &[u8]) -> Option<harness::Size> {
    const MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";
    if bytes.len() < 24 || &bytes[..8] != MAGIC || &bytes[12..16] != b"IHDR" {
        return None;
    }
    let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
    let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
    (w > 0 && h > 0).then_some(harness::Size { width: w, height: h })
}

/// A field of a JSON object, or a fatal error naming the route and the field.
pub(crate) fn field<'a>(v: &'a Value, route: &str, name: &str) -> Result<&'a Value, ComponentError> {
    v.get(name).ok_or_else(|| ComponentError::fatal(format!("{route}: the answer has no `{name}` field")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    fn fast() -> RetryPolicy {
        RetryPolicy { tries: 3, backoff_base: Duration::from_millis(5), backoff_max: Duration::from_millis(10) }
    }

    /// A loopback server answering the n-th connection with `answers[n]` (`None`: never answer).
    async fn serve(answers: Vec<Option<&'static str>>) -> (String, tokio::task::JoinHandle<usize>) {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("http://{}", listener.local_addr().unwrap());
        let handle = tokio::spawn(async move {
            let mut held = Vec::new();
            for (n, answer) in answers.into_iter().enumerate() {
                let (mut s, _) = listener.accept().await.unwrap();
                let mut buf = [0u8; 4096];
                let _ = s.read(&mut buf).await;
                match answer {
                    Some(a) => {
                        s.write_all(a.as_bytes()).await.unwrap();
                        s.shutdown().await.unwrap();
                    }
                    None => held.push(s),
                }
                if n > 100 {
                    break;
                }
            }
            // Keep the unanswered connections open past the clients' timeouts.
            tokio::time::sleep(Duration::from_millis(400)).await;
            held.len()
        });
        (url, handle)
    }

    const OK: &str = "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: 12\r\nconnection: close\r\n\r\n{\"ok\": true}";
    const E500: &str = "HTTP/1.1 500 Internal Server Error\r\ncontent-length: 4\r\nconnection: close\r\n\r\noops";

    #[tokio::test]
    async fn retries_5xx_and_timeouts_then_succeeds() {
        let (url, server) = serve(vec![Some(E500), None, Some(OK)]).await;
        let c = ServerClient::new(&url, fast()).unwrap();
        let v = c.get_json("/x", &[], Duration::from_millis(300)).await.unwrap();
        assert_eq!(v["ok"], true);
        assert_eq!(server.await.unwrap(), 1, "one connection was left hanging and timed out");
    }

    /// Collects what it is fed, counting restarts; refuses a chunk containing `!`.
    #[derive(Default)]
    struct Collected {
        restarts: usize,
        bytes: Vec<u8>,
    }

    impl BodySink for Collected {
        fn restart(&mut self) {
            self.restarts += 1;
            self.bytes.clear();
        }

        fn chunk(&mut self, bytes: &[u8]) -> Result<(), String> {
            if bytes.contains(&b'!') {
                return Err("a refused chunk".into());
            }
            self.bytes.extend_from_slice(bytes);
            Ok(())
        }
    }

    #[tokio::test]
    async fn a_streamed_answer_cut_off_is_read_afresh_on_the_retry() {
        // The first answer promises 12 bytes and the connection closes after 5.
        const CUT: &str = "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: 12\r\nconnection: close\r\n\r\n{\"ok\"";
        let (url, _server) = serve(vec![Some(CUT), Some(E500), Some(OK)]).await;
        let c = ServerClient::new(&url, fast()).unwrap();
        let mut sink = Collected::default();
        c.get_streamed("/screenshot", &[], Duration::from_millis(300), &mut sink).await.unwrap();
        assert_eq!(String::from_utf8_lossy(&sink.bytes), "{\"ok\": true}", "only the whole answer's bytes, once");
        assert_eq!(sink.restarts, 2, "the cut answer and the whole one (the 500 is not streamed)");

        // A chunk the sink refuses fails the request at once, without a retry.
        const BANG: &str = "HTTP/1.1 200 OK\r\ncontent-length: 3\r\nconnection: close\r\n\r\nno!";
        let (url, _server) = serve(vec![Some(BANG), Some(OK)]).await;
        let c = ServerClient::new(&url, fast()).unwrap();
        let mut sink = Collected::default();
        let e = c.get_streamed("/screenshot", &[], Duration::from_millis(300), &mut sink).await.unwrap_err();
        assert_eq!(e.class, harness::ErrorClass::Fatal);
        assert!(e.message.contains("/screenshot") && e.message.contains("a refused chunk"), "{}", e.message);
        assert_eq!(sink.restarts, 1);
    }

    #[tokio::test]
    async fn a_dead_server_is_a_transient_error_naming_the_route() {
        let (url, _server) = serve(vec![None, None, None]).await;
        let c = ServerClient::new(&url, fast()).unwrap();
        let e = c.get_json("/screenshot", &[], Duration::from_millis(100)).await.unwrap_err();
        assert_eq!(e.class, harness::ErrorClass::Transient);
        assert!(e.message.contains("/screenshot") && e.message.contains("no answer") && e.message.contains("3 tries"), "{}", e.message);
        let e = ServerClient::new("ftp://x", fast()).unwrap_err();
        assert!(e.message.contains("not an http"), "{}", e.message);
    }
}
