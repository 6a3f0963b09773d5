//! A small real HTTP/1.1 server on loopback for tests: keep-alive, Content-Length bodies, a
//! handler closure per request, optional delays, hangs, cut connections and cut bodies, and gates
//! that hold answers until enough requests are in flight. It runs on its own thread and runtime,
//! so synchronous and asynchronous tests can use it alike, and stops when dropped.
//!
//! Assertions inside a handler must reach the test: a handler that panics answers 500 and its
//! panic message is kept; [`Server::violations`] returns them and dropping the server panics with
//! them (unless the test is already panicking), so a failed check is never swallowed by a client
//! that retries.
//!
//! Shared by test crates with `#[path = ".../tests/support/http_server.rs"] mod http_server;`.

#![allow(dead_code, unreachable_pub, missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// A request as the handler sees it.
#[derive(Debug, Clone)]
pub struct Request {
    pub method: String,
    pub path: String,
    /// Header names in lower case.
    pub headers: HashMap<String, String>,
    pub body: Vec<u8>,
}

impl Request {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or(serde_json::Value::Null)
    }
}

/// What to answer.
#[derive(Debug, Clone)]
pub struct Response {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
    /// Wait this long before answering.
    pub delay: Duration,
    /// Never answer (the client must time out).
    pub hang: bool,
    /// Close the connection without answering (a reset from the client's side of view).
    pub drop_connection: bool,
    /// Send the head and only this many bytes of the body, then close.
    pub cut_body_at: Option<usize>,
    /// Hold the answer at this gate.
    pub gate: Option<Arc<Gate>>,
}

impl Response {
    pub fn json(status: u16, v: &serde_json::Value) -> Response {
        Response { status, headers: vec![("content-type".into(), "application/json".into())], body: serde_json::to_vec(v).unwrap(), ..Response::empty() }
    }

    fn empty() -> Response {
        Response { status: 200, headers: vec![], body: vec![], delay: Duration::ZERO, hang: false, drop_connection: false, cut_body_at: None, gate: None }
    }

    /// `body` as it is, with `content_type`.
    pub fn bytes(status: u16, content_type: &str, body: Vec<u8>) -> Response {
        Response { status, headers: vec![("content-type".into(), content_type.into())], body, ..Response::empty() }
    }

    pub fn raw(status: u16, content_type: &str, body: &str) -> Response {
        Response { status, headers: vec![("content-type".into(), content_type.into())], body: body.as_bytes().to_vec(), ..Response::empty() }
    }

    /// Close the connection without a byte of answer.
    pub fn reset() -> Response {
        Response { drop_connection: true, ..Response::empty() }
    }

    /// This answer with only the first `n` bytes of its body sent (its Content-Length still
    /// announces the whole body).
    pub fn cut_at(mut self, n: usize) -> Response {
        self.cut_body_at = Some(n);
        self
    }

    /// This answer, held at `gate` first.
    pub fn gated(mut self, gate: &Arc<Gate>) -> Response {
        self.gate = Some(gate.clone());
        self
    }

    pub fn with_header(mut self, k: &str, v: &str) -> Response {
        self.headers.push((k.into(), v.into()));
        self
    }

    pub fn after(mut self, d: Duration) -> Response {
        self.delay = d;
        self
    }

    pub fn hang() -> Response {
        Response { status: 0, hang: true, ..Response::empty() }
    }
}

/// Holds answers until `bound` requests are in flight at once (or every request still to come is),
/// then holds them a little longer (`grace`) so that a client above its limit shows itself, and
/// records a violation when more than `bound` are ever in flight or when the bound is not reached
/// while work was waiting. A test of a concurrency limit thus fails both ways: a client above the
/// limit trips the count while its requests are held, a client below it never opens the gate (the
/// gate gives up after `patience`, once, and records that). A correct client passes whatever the
/// timing: nothing it does can produce a violation.
#[derive(Debug)]
pub struct Gate {
    bound: usize,
    total: usize,
    patience: Duration,
    grace: Duration,
    state: Mutex<GateState>,
    changed: tokio::sync::Notify,
    violations: Mutex<Vec<String>>,
}

#[derive(Debug, Default)]
struct GateState {
    in_flight: usize,
    done: usize,
    peak: usize,
    /// Requests let through by the current opening, still to leave.
    open_for: usize,
    /// The bound was not reached once: stop holding.
    gave_up: bool,
}

impl Gate {
    /// A gate for `total` requests, of which `bound` should be in flight together.
    pub fn new(bound: usize, total: usize) -> Arc<Gate> {
        Arc::new(Gate {
            bound,
            total,
            patience: Duration::from_secs(10),
            grace: Duration::from_millis(100),
            state: Mutex::new(GateState::default()),
            changed: tokio::sync::Notify::new(),
            violations: Mutex::new(vec![]),
        })
    }

    /// The most requests that were in flight at once.
    pub fn peak(&self) -> usize {
        self.state.lock().unwrap().peak
    }

    /// What went wrong, if anything.
    pub fn violations(&self) -> Vec<String> {
        self.violations.lock().unwrap().clone()
    }

    async fn pass(&self) {
        {
            let mut st = self.state.lock().unwrap();
            st.in_flight += 1;
            st.peak = st.peak.max(st.in_flight);
            if st.in_flight > self.bound {
                self.violations.lock().unwrap().push(format!("{} requests in flight, above the bound of {}", st.in_flight, self.bound));
            }
        }
        self.changed.notify_waiters();
        let deadline = tokio::time::Instant::now() + self.patience;
        loop {
            let notified = self.changed.notified();
            // None: keep waiting; Some(opener): go, after the grace when this request opened.
            let go: Option<bool> = {
                let mut st = self.state.lock().unwrap();
                let waiting_for = self.bound.min(self.total.saturating_sub(st.done));
                if st.gave_up {
                    Some(false)
                } else if st.open_for > 0 || st.in_flight >= waiting_for {
                    let opener = st.open_for == 0;
                    if opener {
                        st.open_for = st.in_flight;
                    }
                    st.open_for -= 1;
                    Some(opener)
                } else {
                    None
                }
            };
            match go {
                Some(true) => {
                    tokio::time::sleep(self.grace).await;
                    break;
                }
                Some(false) => break,
                None => {}
            }
            if tokio::time::timeout_at(deadline, notified).await.is_err() {
                let mut st = self.state.lock().unwrap();
                st.gave_up = true;
                self.violations.lock().unwrap().push(format!(
                    "only {} request(s) in flight while {} were still to come; the bound of {} was never reached",
                    st.in_flight,
                    self.total - st.done,
                    self.bound
                ));
                break;
            }
        }
        self.changed.notify_waiters();
    }

    fn leave(&self) {
        let mut st = self.state.lock().unwrap();
        st.in_flight -= 1;
        st.done += 1;
        drop(st);
        self.changed.notify_waiters();
    }
}

type Handler = Arc<dyn Fn(&Request) -> Response + Send + Sync>;

/// A running server.
pub struct Server {
    pub addr: SocketAddr,
    pub requests: Arc<Mutex<Vec<Request>>>,
    count: Arc<AtomicUsize>,
    violations: Arc<Mutex<Vec<String>>>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Start serving `handler` on 127.0.0.1 at a free port.
    pub fn start(handler: impl Fn(&Request) -> Response + Send + Sync + 'static) -> Server {
        let handler: Handler = Arc::new(handler);
        let requests = Arc::new(Mutex::new(Vec::new()));
        let count = Arc::new(AtomicUsize::new(0));
        let violations = Arc::new(Mutex::new(Vec::new()));
        let vs = violations.clone();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let (reqs, cnt) = (requests.clone(), count.clone());
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
            rt.block_on(async move {
                let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
                addr_tx.send(listener.local_addr().unwrap()).unwrap();
                let accept = async {
                    loop {
                        let Ok((stream, _)) = listener.accept().await else { continue };
                        let (h, r, c, v) = (handler.clone(), reqs.clone(), cnt.clone(), vs.clone());
                        tokio::spawn(async move {
                            let _ = serve(stream, h, r, c, v).await;
                        });
                    }
                };
                tokio::select! {
                    _ = accept => {}
                    _ = stop_rx => {}
                }
            });
        });
        let addr = addr_rx.recv().unwrap();
        Server { addr, requests, count, violations, shutdown: Some(stop_tx), thread: Some(thread) }
    }

    /// Panic messages of handlers that failed an assertion, oldest first.
    pub fn violations(&self) -> Vec<String> {
        self.violations.lock().unwrap().clone()
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// Requests received so far.
    pub fn hits(&self) -> usize {
        self.count.load(Ordering::SeqCst)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let violations = self.violations();
        if !violations.is_empty() && !std::thread::panicking() {
            panic!("the test server's handler failed {} check(s):\n{}", violations.len(), violations.join("\n"));
        }
    }
}

async fn serve(
    mut stream: TcpStream,
    handler: Handler,
    log: Arc<Mutex<Vec<Request>>>,
    count: Arc<AtomicUsize>,
    violations: Arc<Mutex<Vec<String>>>,
) -> std::io::Result<()> {
    let mut buf: Vec<u8> = Vec::new();
    loop {
        // Read the head.
        let head_end = loop {
            if let Some(p) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
                break p;
            }
            let mut chunk = [0u8; 16384];
            let n = stream.read(&mut chunk).await?;
            if n == 0 {
                return Ok(());
            }
            buf.extend_from_slice(&chunk[..n]);
        };
        let head = String::from_utf8_lossy(&buf[..head_end]).to_string();
        let mut lines = head.split("\r\n");
        let mut first = lines.next().unwrap_or("").split(' ');
        let method = first.next().unwrap_or("").to_string();
        let path = first.next().unwrap_or("").to_string();
        let mut headers = HashMap::new();
        for l in lines {
            if let Some((k, v)) = l.split_once(':') {
                headers.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
            }
        }
        let len: usize = headers.get("content-length").and_then(|v| v.parse().ok()).unwrap_or(0);
        let body_start = head_end + 4;
        while buf.len() < body_start + len {
            let mut chunk = [0u8; 65536];
            let n = stream.read(&mut chunk).await?;
            if n == 0 {
                return Ok(());
            }
            buf.extend_from_slice(&chunk[..n]);
        }
        let body = buf[body_start..body_start + len].to_vec();
        buf.drain(..body_start + len);
        let req = Request { method, path, headers, body };
        count.fetch_add(1, Ordering::SeqCst);
        let resp = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| handler(&req))) {
            Ok(r) => r,
            Err(panic) => {
                let message = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "a non-string panic".into());
                violations.lock().unwrap().push(format!("{} {}: {message}", req.method, req.path));
                Response::raw(500, "text/plain", "the test handler panicked")
            }
        };
        log.lock().unwrap().push(req);
        if resp.hang {
            tokio::time::sleep(Duration::from_secs(3600)).await;
            return Ok(());
        }
        if resp.drop_connection {
            return Ok(());
        }
        if !resp.delay.is_zero() {
            tokio::time::sleep(resp.delay).await;
        }
        if let Some(gate) = &resp.gate {
            gate.pass().await;
            // Leave before a byte is written: the client cannot send its next request before it
            // has this answer, so the count never sees a finished request as still in flight.
            gate.leave();
        }
        let reason = match resp.status {
            200 => "OK",
            429 => "Too Many Requests",
            500 => "Internal Server Error",
            503 => "Service Unavailable",
            _ => "Status",
        };
        let mut out = format!("HTTP/1.1 {} {reason}\r\ncontent-length: {}\r\n", resp.status, resp.body.len());
        for (k, v) in &resp.headers {
            out.push_str(&format!("{k}: {v}\r\n"));
        }
        out.push_str("\r\n");
        let mut bytes = out.into_bytes();
        let body = match resp.cut_body_at {
            Some(n) => &resp.body[..n.min(resp.body.len())],
            None => &resp.body[..],
        };
        bytes.extend_from_slice(body);
        stream.write_all(&bytes).await?;
        if resp.cut_body_at.is_some() {
            stream.shutdown().await?;
            return Ok(());
        }
    }
}
