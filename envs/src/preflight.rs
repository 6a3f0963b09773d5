//! Preflight checks of real environments (`precritic env check`): for each server, what works —
//! liveness, a screenshot, an action round trip, the UI tree, and for OSWorld the sidecar and one
//! evaluation through it — each with what was seen or why it failed, and how long it took.

use std::time::{Duration, Instant};

use harness::Action;
use serde::Serialize;
use serde_json::json;

use crate::androidworld::json_action::json_action;
use crate::osworld::client::VmClient;
use crate::osworld::sidecar::Sidecar;
use crate::remote::{Body, RetryPolicy, ServerClient};

/// One line of a preflight.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// The server checked.
    pub server: String,
    /// What was checked.
    pub check: &'static str,
    /// Whether it passed.
    pub ok: bool,
    /// What was seen, or why it failed, or (`not checked: ...`) why it was skipped.
    pub detail: String,
    /// How long it took.
    pub ms: u64,
}

impl Check {
    /// Skipped rather than failed.
    pub fn skipped(&self) -> bool {
        !self.ok && self.detail.starts_with("not checked")
    }
}

struct Checks {
    server: String,
    lines: Vec<Check>,
}

impl Checks {
    fn add<T>(&mut self, check: &'static str, started: Instant, r: std::result::Result<T, String>, detail: impl FnOnce(&T) -> String) -> Option<T> {
        let ms = started.elapsed().as_millis() as u64;
        match r {
            Ok(v) => {
                self.lines.push(Check { server: self.server.clone(), check, ok: true, detail: detail(&v), ms });
                Some(v)
            }
            Err(e) => {
                self.lines.push(Check { server: self.server.clone(), check, ok: false, detail: e, ms });
                None
            }
        }
    }

    fn skip(&mut self, check: &'static str, why: &str) {
        self.lines.push(Check { server: self.server.clone(), check, ok: false, detail: format!("not checked: {why}"), ms: 0 });
    }
}

fn quick_retry() -> RetryPolicy {
    RetryPolicy { tries: 1, backoff_base: Duration::from_millis(100), backoff_max: Duration::from_millis(100) }
}

/// Check one OSWorld VM server (and the sidecar, when there is one).
pub async fn check_osworld(url: &str, sidecar: Option<&Sidecar>, client_password: &str) -> Vec<Check> {
    let mut c = Checks { server: url.to_string(), lines: vec![] };
    let vm = match VmClient::new(url, quick_retry()) {
        Ok(vm) => vm,
        Err(e) => {
            c.lines.push(Check { server: url.into(), check: "url", ok: false, detail: e.message, ms: 0 });
            return c.lines;
        }
    };
    let t = Instant::now();
    let alive = c.add("liveness (GET /terminal)", t, vm.alive().await.map_err(|e| e.message), |_| "answers".into()).is_some();
    if !alive {
        for what in ["screenshot", "action round trip", "UI tree"] {
            c.skip(what, "the server does not answer");
        }
    } else {
        let t = Instant::now();
        let shot =
            c.add("screenshot", t, vm.screenshot().await.map_err(|e| e.message), |(png, s)| format!("{}x{} PNG, {} kB", s.width, s.height, png.len() / 1024));
        let t = Instant::now();
        // pyautogui's own round trip, moving nothing: read the screen size through /execute.
        let r = vm.execute_python("print(pyautogui.size())").await.map_err(|e| e.message).and_then(|o| {
            if o.returncode == 0 {
                // Only the last line: python-xlib prints warnings on stdout in bare X servers.
                Ok(o.output.trim().lines().last().unwrap_or("").to_string())
            } else {
                Err(format!("pyautogui failed in the VM (return code {}): {}", o.returncode, o.error.trim()))
            }
        });
        c.add("action round trip (POST /execute)", t, r, |out| format!("pyautogui answered {out}"));
        let t = Instant::now();
        let size = shot.map(|(_, s)| s).unwrap_or(harness::Size { width: 1920, height: 1080 });
        let tree =
            vm.accessibility().await.map_err(|e| format!("{} (the server answers 500 when LibreOffice is missing; runs go on without a tree)", e.message));
        let parsed = tree.and_then(|xml| crate::osworld::a11y::parse(&xml, size).map_err(|e| e.to_string()));
        c.add("UI tree (GET /accessibility)", t, parsed, |els| format!("{} visible elements", els.len()));
    }
    match sidecar {
        None => {
            c.skip("sidecar", "no --osworld-python and no venv from `precritic env setup osworld`");
            c.skip("evaluation", "needs the sidecar");
        }
        Some(sc) => {
            let t = Instant::now();
            let hello = c.add("sidecar", t, sc.call("hello", json!({})).await.map_err(|e| e.message), |v| {
                format!("desktop-env {} on Python {}", v["desktop_env"].as_str().unwrap_or("?"), v["python"].as_str().unwrap_or("?"))
            });
            if hello.is_some() {
                let t = Instant::now();
                // An infeasible task answered with FAIL: upstream's evaluate must score it 1.
                let task = json!({"id": "precritic-check", "instruction": "check", "config": [], "evaluator": {"func": "infeasible"}});
                let vm = crate::osworld::sidecar_vm(vm.url(), client_password).unwrap_or_default();
                let params = json!({"vm": vm, "task": task, "action_history": ["FAIL"], "cache_dir": sc.config().work_dir.join("check").display().to_string()});
                let r = sc.call("evaluate", params).await.map_err(|e| e.message).and_then(|v| match v["score"].as_f64() {
                    Some(s) if s == 1.0 => Ok(s),
                    other => Err(format!("an infeasible task answered with FAIL scored {other:?}, expected 1.0")),
                });
                c.add("evaluation (sidecar evaluate)", t, r, |s| format!("OSWorld's evaluate ran (score {s})"));
            } else {
                c.skip("evaluation", "the sidecar did not start");
            }
        }
    }
    c.lines
}

/// Check one AndroidWorld server.
pub async fn check_androidworld(url: &str) -> Vec<Check> {
    let mut c = Checks { server: url.to_string(), lines: vec![] };
    let server = match ServerClient::new(url, quick_retry()) {
        Ok(s) => s,
        Err(e) => {
            c.lines.push(Check { server: url.into(), check: "url", ok: false, detail: e.message, ms: 0 });
            return c.lines;
        }
    };
    let t = Instant::now();
    let health = c.add("health (GET /health)", t, server.get_json("/health", &[], Duration::from_secs(10)).await.map_err(|e| e.message), |_| "healthy".into());
    if health.is_none() {
        for what in ["screenshot", "action round trip", "task list"] {
            c.skip(what, "the server is not healthy");
        }
        return c.lines;
    }
    let t = Instant::now();
    let shot = server
        .get("/screenshot", &[("wait_to_stabilize", "false".into())], Duration::from_secs(60))
        .await
        .map_err(|e| e.message)
        .and_then(|a| crate::androidworld::pixels::parse(&a.body).map_err(|e| e.to_string()).map(|f| (f, a.body.len())));
    c.add("screenshot", t, shot, |(f, bytes)| format!("{}x{} frame, {} MB of JSON", f.width, f.height, bytes / 1_000_000));
    let t = Instant::now();
    let wait = Action::parse(r#"{"name": "mobile_use", "arguments": {"action": "wait"}}"#)
        .map_err(|e| e.to_string())
        .and_then(|a| json_action(&a).map_err(|e| e.to_string()));
    let r = match wait {
        Ok(body) => server.post_json("/execute_action", &[], &Body::Json(body), Duration::from_secs(60)).await.map_err(|e| e.message),
        Err(e) => Err(e),
    };
    c.add("action round trip (POST /execute_action wait)", t, r, |_| "executed".into());
    let t = Instant::now();
    let list = server.get_json("/suite/task_list", &[("max_index", "-1".into())], Duration::from_secs(60)).await.map_err(|e| e.message);
    c.add("task list (GET /suite/task_list)", t, list, |v| format!("{} tasks in the server's suite", v["task_list"].as_array().map(Vec::len).unwrap_or(0)));
    c.skip("UI tree", "AndroidWorld's server exposes no UI elements");
    c.skip("evaluation", "/task/score needs an initialized task; run one episode to check it");
    c.lines
}
