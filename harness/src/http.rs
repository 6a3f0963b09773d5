//! The one way precritic serves HTTP: an axum router behind the same guards, on hyper.
//!
//! Every server precritic runs (`report --serve`, and the reward server of the training work)
//! goes through [`serve`], which adds:
//! - **a Host check** against DNS rebinding: a page on any website can make a browser send
//!   requests to a loopback port under the page's own host name, and read the answers. Requests
//!   are answered only when their `Host` names this server: the loopback names when bound to
//!   loopback, the bound address itself, and the names given with `--allow-host`; a server bound
//!   to all interfaces also answers to any IP address (a rebinding attack needs a name). Others get
//!   421 Misdirected Request;
//! - **limits**: request bodies (413 beyond), a per-request timeout (408), bounded concurrency,
//!   and hyper's header read timeout (a client that never finishes its headers is dropped);
//! - loopback by default: binding elsewhere is the caller's explicit choice.
//!
//! Static files go through [`resolve_under`], which refuses `..`, and canonicalises the path so
//! that a symlink inside the served directory cannot hand out a file outside it.

use std::collections::BTreeSet;
use std::future::Future;
use std::net::{IpAddr, SocketAddr};
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::net::TcpListener;
use tower::ServiceExt;

/// Limits and names for one server.
#[derive(Debug, Clone)]
pub struct ServePolicy {
    /// Host names (or addresses) to answer to besides the bound address and, on loopback, the
    /// loopback names.
    pub allowed_hosts: Vec<String>,
    /// The largest request body, in bytes.
    pub max_body_bytes: usize,
    /// How long one request may take.
    pub request_timeout: Duration,
    /// Requests served at once; more wait.
    pub max_concurrency: usize,
    /// How long a client may take to send its request headers.
    pub header_timeout: Duration,
}

impl Default for ServePolicy {
    fn default() -> Self {
        ServePolicy {
            allowed_hosts: Vec::new(),
            max_body_bytes: 64 * 1024,
            request_timeout: Duration::from_secs(60),
            max_concurrency: 64,
            header_timeout: Duration::from_secs(10),
        }
    }
}

/// The host names a server bound to `addr` answers to.
#[derive(Debug, Clone)]
pub struct HostAllowList {
    names: BTreeSet<String>,
    any_ip: bool,
}

impl HostAllowList {
    /// The names for a server bound to `addr`, plus `extra`.
    pub fn for_bind(addr: IpAddr, extra: &[String]) -> HostAllowList {
        let mut names: BTreeSet<String> = extra.iter().map(|n| normalise_host(n)).collect();
        names.insert(normalise_host(&addr.to_string()));
        if addr.is_loopback() || addr.is_unspecified() {
            for n in ["localhost", "127.0.0.1", "::1"] {
                names.insert(n.to_string());
            }
        }
        HostAllowList { names, any_ip: addr.is_unspecified() }
    }

    /// Whether a request whose `Host` header is `host` may be answered.
    pub fn allows(&self, host: &str) -> bool {
        let name = normalise_host(strip_port(host));
        if name.is_empty() {
            return false;
        }
        self.names.contains(&name) || (self.any_ip && name.parse::<IpAddr>().is_ok())
    }
}

/// `[::1]:8765` → `[::1]`, `localhost:8765` → `localhost`.
fn strip_port(host: &str) -> &str {
    let host = host.trim();
    if let Some(rest) = host.strip_prefix('[') {
        return rest.find(']').map_or(host, |end| &host[..end + 2]);
    }
    match host.rsplit_once(':') {
        Some((name, port)) if port.chars().all(|c| c.is_ascii_digit()) => name,
        _ => host,
    }
}

/// Lower case, without brackets and a trailing dot.
fn normalise_host(host: &str) -> String {
    host.trim().trim_start_matches('[').trim_end_matches(']').trim_end_matches('.').to_ascii_lowercase()
}

async fn check_host(State(hosts): State<Arc<HostAllowList>>, req: Request, next: Next) -> Response {
    let host = req.headers().get(header::HOST).and_then(|h| h.to_str().ok()).or_else(|| req.uri().authority().map(|a| a.as_str())).unwrap_or("");
    if !hosts.allows(host) {
        tracing::warn!(host, "refused a request for a host this server is not");
        return (StatusCode::MISDIRECTED_REQUEST, "this server does not answer to that host name\n").into_response();
    }
    next.run(req).await
}

/// Wrap `router` in the guards of `policy` for a server bound to `addr`.
pub fn guarded(router: Router, policy: &ServePolicy, addr: IpAddr) -> Router {
    let hosts = Arc::new(HostAllowList::for_bind(addr, &policy.allowed_hosts));
    router
        .layer(axum::middleware::from_fn_with_state(hosts, check_host))
        .layer(tower_http::limit::RequestBodyLimitLayer::new(policy.max_body_bytes))
        .layer(tower_http::timeout::TimeoutLayer::with_status_code(StatusCode::REQUEST_TIMEOUT, policy.request_timeout))
        .layer(tower::limit::ConcurrencyLimitLayer::new(policy.max_concurrency.max(1)))
}

/// Why a server could not run.
#[derive(Debug, thiserror::Error)]
#[error("serving on {addr}: {source}")]
pub struct ServeError {
    /// The address.
    pub addr: SocketAddr,
    /// The cause.
    pub source: std::io::Error,
}

/// Serve `router` (guarded by `policy`) on `addr` until `shutdown` resolves; `ready` gets the
/// bound address (port 0 picks a free one).
pub async fn serve(
    router: Router,
    policy: &ServePolicy,
    addr: SocketAddr,
    ready: impl FnOnce(SocketAddr),
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServeError> {
    let listener = TcpListener::bind(addr).await.map_err(|source| ServeError { addr, source })?;
    let bound = listener.local_addr().map_err(|source| ServeError { addr, source })?;
    let app = guarded(router, policy, bound.ip());
    ready(bound);
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(policy.header_timeout).max_buf_size(64 * 1024);
    let builder = Arc::new(builder);
    tokio::pin!(shutdown);
    loop {
        let (stream, _) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!("accept failed: {e}");
                    continue;
                }
            },
            () = &mut shutdown => return Ok(()),
        };
        let (app, builder) = (app.clone(), builder.clone());
        tokio::spawn(async move {
            let service = hyper::service::service_fn(move |req: hyper::Request<hyper::body::Incoming>| app.clone().oneshot(req.map(Body::new)));
            if let Err(e) = builder.serve_connection(TokioIo::new(stream), service).await {
                tracing::debug!("a connection ended with an error: {e}");
            }
        });
    }
}

/// The file under `root` that the request path `target` names, or `None` when it would leave
/// `root`: `..` and other non-plain components are refused before touching the disk, and the
/// existing part of the path is canonicalised, so a symlink inside `root` that points outside it
/// is refused too. The file itself need not exist (the caller may render it).
pub fn resolve_under(root: &Path, target: &str) -> Option<PathBuf> {
    let path = target.split(['?', '#']).next().unwrap_or("");
    let decoded = percent_decode(path)?;
    let rel = Path::new(decoded.trim_start_matches('/'));
    if rel.components().any(|c| !matches!(c, Component::Normal(_))) {
        return None;
    }
    let root = root.canonicalize().ok()?;
    let full = root.join(rel);
    // The deepest part of the path that exists decides where it really is.
    let mut existing = full.as_path();
    while !existing.exists() {
        existing = existing.parent()?;
    }
    let real = existing.canonicalize().ok()?;
    if !real.starts_with(&root) {
        return None;
    }
    let rest = full.strip_prefix(existing).ok()?;
    Some(if rest.as_os_str().is_empty() { real } else { real.join(rest) })
}

fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_are_checked_against_what_the_server_is() {
        let local = HostAllowList::for_bind("127.0.0.1".parse().unwrap(), &[]);
        for ok in ["127.0.0.1:8765", "localhost:8765", "LOCALHOST", "[::1]:80", "localhost."] {
            assert!(local.allows(ok), "{ok}");
        }
        for bad in ["evil.example", "evil.example:8765", "127.0.0.1.evil.example", "10.0.0.5:8765", "", "localhost.evil"] {
            assert!(!local.allows(bad), "{bad}");
        }
        let named = HostAllowList::for_bind("10.0.0.5".parse().unwrap(), &["reward.cluster".into()]);
        assert!(named.allows("10.0.0.5:9000") && named.allows("reward.cluster:9000"));
        assert!(!named.allows("localhost:9000") && !named.allows("evil.example"), "bound elsewhere: not loopback names");
        let all = HostAllowList::for_bind("0.0.0.0".parse().unwrap(), &[]);
        assert!(all.allows("10.1.2.3:9000") && all.allows("[fe80::1]:9000") && all.allows("localhost"));
        assert!(!all.allows("rebind.evil.example:9000"), "a name needs --allow-host");
    }

    #[test]
    fn paths_stay_inside_the_root_even_through_symlinks() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("run");
        std::fs::create_dir_all(root.join("viewer")).unwrap();
        std::fs::write(root.join("viewer/index.html"), "x").unwrap();
        let outside = dir.path().join("secret.txt");
        std::fs::write(&outside, "secret").unwrap();
        let real = root.canonicalize().unwrap();
        assert_eq!(resolve_under(&root, "/viewer/index.html?a=1#b"), Some(real.join("viewer/index.html")));
        assert_eq!(resolve_under(&root, "/images/ab%20c.png"), Some(real.join("images/ab c.png")), "a file to render need not exist");
        assert_eq!(resolve_under(&root, "/../secret.txt"), None);
        assert_eq!(resolve_under(&root, "/viewer/%2e%2e/%2e%2e/secret.txt"), None);
        assert_eq!(resolve_under(&root, "/x%zz"), None);
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&outside, root.join("leak.txt")).unwrap();
            std::os::unix::fs::symlink(dir.path(), root.join("up")).unwrap();
            assert_eq!(resolve_under(&root, "/leak.txt"), None, "a symlink to a file outside");
            assert_eq!(resolve_under(&root, "/up/secret.txt"), None, "a symlinked directory outside");
            assert_eq!(resolve_under(&root, "/up/missing.png"), None, "nor a file to be written there");
            std::os::unix::fs::symlink(root.join("viewer"), root.join("inside")).unwrap();
            assert_eq!(resolve_under(&root, "/inside/index.html"), Some(real.join("viewer/index.html")), "a symlink that stays inside is fine");
        }
    }
}
