//! OSWorld (desktop): precritic drives the in-VM server directly (screenshots, pyautogui actions,
//! the accessibility tree, plain-HTTP setup steps) and leaves to a Python sidecar only what needs
//! OSWorld's own code (the setup types that use Chrome CDP and the like, and evaluation).
//!
//! Semantics follow OSWorld's `DesktopEnv` and runner: `WAIT` sleeps, `DONE`/`FAIL` end the
//! episode without a VM call, an infeasible task scores 1 only when the last action is `FAIL`,
//! the step budget defaults to 15, and a task's `seed` is ignored (OSWorld tasks have no
//! variations). precritic does not revert VM snapshots: give it VMs that a provider resets, or
//! run one pass per fresh VM set.

pub mod a11y;
pub mod client;
pub mod layout;
pub mod loopback;
pub mod pyautogui;
pub mod setup;
pub mod sidecar;
pub mod tasks;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use harness::{Action, ComponentError, ComponentInfo, Environment, EnvironmentProvider, Observation, Platform, Screenshot, Size, TaskInfo, Transition};
use serde_json::{json, Value};

use self::client::VmClient;
use self::pyautogui::Command;
use self::sidecar::{Sidecar, SidecarConfig};
use self::tasks::OsWorldTask;
use crate::pool::{Lease, Pool};
use crate::remote::RetryPolicy;

/// Everything `--env osworld` needs.
#[derive(Debug, Clone)]
pub struct OsWorldConfig {
    /// VM server URLs (`http://host:5000`), one episode per VM at a time.
    pub urls: Vec<String>,
    /// `evaluation_examples/` (holding `examples/<domain>/<id>.json`).
    pub examples: PathBuf,
    /// The meta file (`test_all.json`, `test_small.json`, ...).
    pub meta: PathBuf,
    /// Domains to keep (empty: all).
    pub domains: Vec<String>,
    /// Wait after setup before the first screenshot (OSWorld's runner waits 60 s).
    pub settle: Duration,
    /// Read `/accessibility` into the element list at every step.
    pub accessibility: bool,
    /// The Python sidecar, for evaluation and the setup types that need OSWorld's code.
    pub sidecar: Option<SidecarConfig>,
    /// The VM user's password (`{CLIENT_PASSWORD}` in setup commands).
    pub client_password: String,
    /// `WAIT` without a time sleeps this long (`DesktopEnv.step`'s `pause`).
    pub wait_seconds: f64,
    /// Retries of VM calls.
    pub retry: RetryPolicy,
    /// The host-side download cache.
    pub cache_dir: PathBuf,
}

/// One VM of the pool.
#[derive(Debug)]
pub struct Vm {
    client: VmClient,
    sidecar: Option<Sidecar>,
    ports: Value,
}

/// The VM as the sidecar's protocol describes it (`VM` in `osworld_sidecar.py`): host, the server's
/// port from `url`, OSWorld's default ports for Chrome, VNC and VLC, and the VM password.
pub fn sidecar_vm(url: &str, client_password: &str) -> Result<Value, ComponentError> {
    let rest = url.split_once("://").map(|(_, r)| r).unwrap_or(url);
    let host_port = rest.split('/').next().unwrap_or(rest);
    let (host, port) = match host_port.rsplit_once(':') {
        Some((h, p)) => (h.to_string(), p.parse::<u16>().map_err(|_| ComponentError::fatal(format!("`{url}`: the port is not a number")))?),
        None => (host_port.to_string(), 80),
    };
    Ok(json!({
        "ip": host, "server_port": port, "chromium_port": 9222, "vnc_port": 8006, "vlc_port": 8080,
        "client_password": client_password,
    }))
}

impl Vm {
    fn new(url: &str, config: &OsWorldConfig) -> Result<Self, ComponentError> {
        let client = VmClient::new(url, config.retry.clone())?;
        let ports = sidecar_vm(client.url(), &config.client_password)?;
        let sidecar = config.sidecar.clone().map(Sidecar::new);
        Ok(Vm { client, sidecar, ports })
    }

    /// The VM server's URL.
    pub fn url(&self) -> &str {
        self.client.url()
    }
}

struct Shared {
    config: OsWorldConfig,
    tasks: BTreeMap<String, OsWorldTask>,
    pool: Arc<Pool<Vm>>,
}

/// Makes [`OsWorldEnv`]s over a pool of VMs.
pub struct OsWorldProvider {
    shared: Arc<Shared>,
    infos: Vec<TaskInfo>,
}

impl std::fmt::Debug for OsWorldProvider {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OsWorldProvider").field("tasks", &self.infos.len()).field("pool", &self.shared.pool).finish()
    }
}

impl OsWorldProvider {
    /// Load the tasks and set up the pool (no VM is contacted yet). With no URL the tasks can be
    /// listed but no episode can run.
    pub fn new(config: OsWorldConfig) -> Result<Self, ComponentError> {
        let tasks = tasks::load(&config.examples, &config.meta, &config.domains).map_err(|e| ComponentError::fatal(e.to_string()))?;
        let vms = config.urls.iter().map(|u| Vm::new(u, &config)).collect::<Result<Vec<_>, _>>()?;
        let infos = tasks.iter().map(tasks::task_info).collect();
        let pool = Pool::new(vms, |vm| vm.url().to_string());
        Ok(OsWorldProvider { shared: Arc::new(Shared { tasks: tasks::index(tasks), pool, config }), infos })
    }

    /// The task configs by key (`<domain>/<id>`).
    pub fn task(&self, key: &str) -> Option<&OsWorldTask> {
        self.shared.tasks.get(key)
    }
}

/// OSWorld's result layout (`osworld/pyautogui/screenshot/...`) from a finished run directory.
pub fn write_run_extras(
    dir: &harness::rundir::RunDir,
    manifest: &harness::rundir::Manifest,
    _report: &harness::report::Report,
) -> Result<Vec<String>, harness::Error> {
    let root = dir.root().join("osworld");
    let s = layout::write(dir, manifest, &root).map_err(|e| harness::Error::RunDir { path: root.clone(), message: e.to_string() })?;
    Ok(vec![format!("OSWorld's result layout: {} example(s) under {}", s.examples, s.root.display())])
}

#[async_trait]
impl EnvironmentProvider for OsWorldProvider {
    fn info(&self) -> ComponentInfo {
        let c = &self.shared.config;
        ComponentInfo::new(
            "osworld",
            format!(
                "OSWorld VM servers ({} in the pool), tasks from {}{}; evaluation {}",
                c.urls.len(),
                c.meta.display(),
                if c.domains.is_empty() { String::new() } else { format!(" ({})", c.domains.join(", ")) },
                if c.sidecar.is_some() { "by OSWorld's code in the sidecar" } else { "of infeasible tasks only (no sidecar)" }
            ),
        )
    }

    fn tasks(&self) -> Vec<TaskInfo> {
        self.infos.clone()
    }

    async fn acquire(&self) -> Result<Box<dyn Environment>, ComponentError> {
        if self.shared.config.urls.is_empty() {
            return Err(ComponentError::fatal("no OSWorld VM: give --osworld-url URL (repeat it for a pool) or --osworld-urls-file FILE"));
        }
        let lease = self.shared.pool.acquire().await?;
        Ok(Box::new(OsWorldEnv { shared: self.shared.clone(), lease, task: None, history: vec![], screen: None, a11y_warned: false }))
    }

    fn episode_retries(&self) -> u32 {
        1
    }
}

/// One episode on one VM.
pub struct OsWorldEnv {
    shared: Arc<Shared>,
    lease: Lease<Vm>,
    task: Option<OsWorldTask>,
    history: Vec<String>,
    screen: Option<Size>,
    a11y_warned: bool,
}

impl std::fmt::Debug for OsWorldEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OsWorldEnv").field("vm", &self.lease.get().url()).field("task", &self.task.as_ref().map(|t| &t.key)).finish_non_exhaustive()
    }
}

impl OsWorldEnv {
    fn task(&self) -> Result<&OsWorldTask, ComponentError> {
        self.task.as_ref().ok_or_else(|| ComponentError::fatal("internal: the OSWorld environment was used before reset"))
    }

    fn cache_dir(&self, task: &OsWorldTask) -> PathBuf {
        self.shared.config.cache_dir.join(&task.id)
    }

    fn sidecar_params(&self) -> Value {
        let mut vm = self.lease.get().ports.clone();
        let screen = self.screen.unwrap_or(Size { width: 1920, height: 1080 });
        vm["screen_width"] = json!(screen.width);
        vm["screen_height"] = json!(screen.height);
        vm
    }

    async fn observe(&mut self) -> Result<Observation, ComponentError> {
        let vm = self.lease.get().client.clone();
        let shot = vm.screenshot().await;
        let (png, size) = self.lease.watch(shot)?;
        self.screen = Some(size);
        let elements = if self.shared.config.accessibility {
            match vm.accessibility().await {
                Ok(xml) => match a11y::parse(&xml, size) {
                    Ok(els) => Some(els),
                    Err(e) => {
                        tracing::warn!(vm = %vm.url(), "{e}");
                        None
                    }
                },
                Err(e) => {
                    if !self.a11y_warned {
                        // The server answers 500 when LibreOffice is missing; screenshots still work.
                        tracing::warn!(vm = %vm.url(), "no accessibility tree this episode: {}", e.message);
                        self.a11y_warned = true;
                    }
                    None
                }
            }
        } else {
            None
        };
        let instruction = self.task()?.instruction.clone();
        Ok(Observation { platform: Platform::Desktop, instruction, screenshot: Screenshot::from_png(png, size), elements })
    }

    async fn run_setup(&mut self, steps: &[Value]) -> Result<(), ComponentError> {
        let task = self.task()?.clone();
        let cache = self.cache_dir(&task);
        let screen = self.screen.unwrap_or(Size { width: 1920, height: 1080 });
        let placeholders = setup::Placeholders { client_password: self.shared.config.client_password.clone(), screen };
        for (i, step) in steps.iter().enumerate() {
            let ty = step.get("type").and_then(Value::as_str).unwrap_or("?").to_string();
            let r = if setup::is_native(step) {
                setup::run_native(&self.lease.get().client, step, &placeholders, &cache).await
            } else {
                match &self.lease.get().sidecar {
                    None => Err(ComponentError::fatal(format!(
                        "{}: setup step {} (`{ty}`) needs OSWorld's Python code: give --osworld-python (see `precritic env setup osworld`)",
                        task.key,
                        i + 1
                    ))),
                    Some(sc) => {
                        let params = json!({"vm": self.sidecar_params(), "steps": [step], "task_id": task.id, "cache_dir": cache.display().to_string()});
                        sc.call("setup", params).await.map(|_| ())
                    }
                }
            };
            let r = r.map_err(|e| ComponentError::new(e.class, format!("{}: setup step {} (`{ty}`): {}", task.key, i + 1, e.message)));
            self.lease.watch(r)?;
        }
        Ok(())
    }
}

#[async_trait]
impl Environment for OsWorldEnv {
    fn abandon(&mut self, why: &str) {
        self.lease.mark_dead(why);
    }

    async fn reset(&mut self, task: &TaskInfo, _seed: u64) -> Result<Observation, ComponentError> {
        let t = self.shared.tasks.get(&task.id).cloned().ok_or_else(|| ComponentError::fatal(format!("OSWorld has no task `{}`", task.id)))?;
        self.task = Some(t.clone());
        self.history.clear();
        let alive = self.lease.get().client.alive().await;
        self.lease.watch(alive)?;
        match self.lease.get().client.screen_size().await {
            Ok(s) => self.screen = Some(s),
            Err(e) => tracing::debug!("no /screen_size ({}); the first screenshot gives the size", e.message),
        }
        self.run_setup(&t.config).await?;
        if !self.shared.config.settle.is_zero() {
            tokio::time::sleep(self.shared.config.settle).await;
        }
        self.observe().await
    }

    async fn step(&mut self, action: &Action) -> Result<Transition, ComponentError> {
        let command = pyautogui::command(action, self.shared.config.wait_seconds)
            .map_err(|e| ComponentError::fatal(format!("OSWorld cannot execute {}: {e}", action.to_json_string())))?;
        self.history.push(command.history_entry());
        let done = match &command {
            Command::Code(code) => {
                let r = self.lease.get().client.execute_python(code).await;
                let out = self.lease.watch(r)?;
                if out.returncode != 0 {
                    tracing::debug!(returncode = out.returncode, "the action's command failed: {}", out.error.trim());
                }
                false
            }
            Command::Wait(secs) => {
                tokio::time::sleep(Duration::from_secs_f64(secs.min(600.0))).await;
                false
            }
            Command::Done | Command::Fail => true,
        };
        Ok(Transition { observation: self.observe().await?, done })
    }

    async fn evaluate(&mut self) -> Result<f64, ComponentError> {
        let task = self.task()?.clone();
        let last_is_fail = self.history.last().is_some_and(|h| h == "FAIL");
        match &self.lease.get().sidecar {
            Some(sc) => {
                let params = json!({
                    "vm": self.sidecar_params(), "task": task.raw, "action_history": self.history,
                    "cache_dir": self.shared.config.cache_dir.display().to_string(),
                });
                let r = sc.call("evaluate", params).await;
                let v = self.lease.watch(r)?;
                let score =
                    v.get("score").and_then(Value::as_f64).ok_or_else(|| ComponentError::fatal("the sidecar's evaluate answer has no numeric `score`"))?;
                if !(0.0..=1.0).contains(&score) {
                    return Err(ComponentError::fatal(format!("{}: OSWorld's evaluator returned {score}, outside [0, 1]", task.key)));
                }
                Ok(score)
            }
            // The two rules that need no getter: OSWorld's `evaluate` checks them first.
            None if task.infeasible => Ok(if last_is_fail { 1.0 } else { 0.0 }),
            None if last_is_fail => Ok(0.0),
            None => Err(ComponentError::fatal(format!(
                "{}: scoring needs OSWorld's evaluators: give --osworld-python (see `precritic env setup osworld`)",
                task.key
            ))),
        }
    }
}
