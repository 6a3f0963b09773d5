//! The Python sidecar (`envs/python/osworld_sidecar.py`, embedded in the binary): a child process
//! speaking one JSON object per line; its docstring is the protocol's documentation.
//!
//! One sidecar per VM, started on first use and restarted after it dies. A call that fails
//! because the process died is transient; an answer with `"ok": false` (upstream code raised) is
//! fatal for the episode.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use harness::ComponentError;
use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::{Child, ChildStdin, ChildStdout};
use tokio::sync::Mutex;

/// The sidecar's source, written next to the cache when the sidecar starts.
pub const SCRIPT: &str = include_str!("../../python/osworld_sidecar.py");

/// How to start the sidecar.
#[derive(Debug, Clone)]
pub struct SidecarConfig {
    /// The Python interpreter (a virtual environment's, with `desktop-env` installed).
    pub python: PathBuf,
    /// Prepended to `PYTHONPATH` (tests point it at a stand-in `desktop_env`).
    pub pythonpath: Option<PathBuf>,
    /// Where the script is written and the caches live.
    pub work_dir: PathBuf,
    /// Longest wait for one answer.
    pub timeout: Duration,
}

struct Process {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    next_id: u64,
}

/// A handle on one sidecar process.
pub struct Sidecar {
    config: SidecarConfig,
    process: Mutex<Option<Process>>,
}

impl std::fmt::Debug for Sidecar {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sidecar").field("python", &self.config.python).finish_non_exhaustive()
    }
}

fn script_path(work_dir: &Path) -> Result<PathBuf, ComponentError> {
    std::fs::create_dir_all(work_dir).map_err(|e| ComponentError::fatal(format!("{}: {e}", work_dir.display())))?;
    let path = work_dir.join(format!("osworld_sidecar_{}.py", &harness::observation::hex_sha256(SCRIPT.as_bytes())[..12]));
    if !path.exists() {
        // Write then rename, so that concurrent starts never run a half-written script.
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, SCRIPT).and_then(|_| std::fs::rename(&tmp, &path)).map_err(|e| ComponentError::fatal(format!("{}: {e}", path.display())))?;
    }
    Ok(path)
}

impl Sidecar {
    /// A sidecar that starts on first call.
    pub fn new(config: SidecarConfig) -> Self {
        Sidecar { config, process: Mutex::new(None) }
    }

    /// The configuration.
    pub fn config(&self) -> &SidecarConfig {
        &self.config
    }

    fn spawn(&self) -> Result<Process, ComponentError> {
        let script = script_path(&self.config.work_dir)?;
        let mut cmd = tokio::process::Command::new(&self.config.python);
        cmd.arg("-u").arg(&script).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).kill_on_drop(true);
        if let Some(extra) = &self.config.pythonpath {
            let joined = match std::env::var_os("PYTHONPATH") {
                Some(old) if !old.is_empty() => {
                    let mut v = extra.clone().into_os_string();
                    v.push(":");
                    v.push(old);
                    v
                }
                _ => extra.clone().into_os_string(),
            };
            cmd.env("PYTHONPATH", joined);
        }
        let mut child = cmd.spawn().map_err(|e| {
            ComponentError::fatal(format!("cannot start the OSWorld sidecar with {}: {e} (run `precritic env setup osworld`)", self.config.python.display()))
        })?;
        let (Some(stdin), Some(stdout), Some(stderr)) = (child.stdin.take(), child.stdout.take(), child.stderr.take()) else {
            return Err(ComponentError::fatal("the OSWorld sidecar's pipes are missing"));
        };
        tokio::spawn(async move {
            let mut lines = BufReader::new(stderr).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                tracing::debug!(target: "precritic::osworld_sidecar", "{line}");
            }
        });
        Ok(Process { child, stdin, stdout: BufReader::new(stdout), next_id: 1 })
    }

    /// Call `method` with `params` and return its `result`.
    pub async fn call(&self, method: &str, params: Value) -> Result<Value, ComponentError> {
        let mut guard = self.process.lock().await;
        if guard.as_mut().is_some_and(|p| p.child.try_wait().ok().flatten().is_some()) {
            *guard = None;
        }
        if guard.is_none() {
            *guard = Some(self.spawn()?);
        }
        let Some(p) = guard.as_mut() else { return Err(ComponentError::fatal("the OSWorld sidecar did not start")) };
        let id = p.next_id;
        p.next_id += 1;
        let mut line = json!({"id": id, "method": method, "params": params}).to_string();
        line.push('\n');
        let exchange = async {
            p.stdin.write_all(line.as_bytes()).await?;
            p.stdin.flush().await?;
            let mut answer = String::new();
            loop {
                answer.clear();
                if p.stdout.read_line(&mut answer).await? == 0 {
                    return Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "the sidecar exited"));
                }
                if !answer.trim().is_empty() {
                    return Ok(answer.clone());
                }
            }
        };
        let answer = match tokio::time::timeout(self.config.timeout, exchange).await {
            Err(_) => {
                *guard = None;
                return Err(ComponentError::transient(format!(
                    "the OSWorld sidecar gave no answer to `{method}` within {:.0} s",
                    self.config.timeout.as_secs_f64()
                )));
            }
            Ok(Err(e)) => {
                *guard = None;
                return Err(ComponentError::transient(format!("the OSWorld sidecar failed during `{method}`: {e}")));
            }
            Ok(Ok(a)) => a,
        };
        let v: Value = serde_json::from_str(&answer)
            .map_err(|e| ComponentError::fatal(format!("the OSWorld sidecar answered `{method}` with a line that is not JSON ({e})")))?;
        if v.get("id").and_then(Value::as_u64) != Some(id) {
            *guard = None;
            return Err(ComponentError::transient(format!("the OSWorld sidecar answered `{method}` out of turn")));
        }
        if v.get("ok").and_then(Value::as_bool) == Some(true) {
            return Ok(v.get("result").cloned().unwrap_or(Value::Null));
        }
        let error = v.get("error").and_then(Value::as_str).unwrap_or("no error message");
        if let Some(tb) = v.get("traceback").and_then(Value::as_str) {
            tracing::debug!(target: "precritic::osworld_sidecar", "{tb}");
        }
        Err(ComponentError::fatal(format!("OSWorld's Python code failed in `{method}`: {error}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sidecar(dir: &Path) -> Option<Sidecar> {
        if std::process::Command::new("python3").arg("--version").output().is_err() {
            assert!(std::env::var_os("CI").is_none(), "CI must have python3");
            eprintln!("*** python3 missing: the sidecar protocol test did NOT run ***");
            return None;
        }
        let standin = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/desktop_env_standin");
        Some(Sidecar::new(SidecarConfig { python: "python3".into(), pythonpath: Some(standin), work_dir: dir.to_path_buf(), timeout: Duration::from_secs(30) }))
    }

    #[tokio::test]
    async fn protocol_answers_errors_and_restarts() {
        let dir = tempfile::tempdir().unwrap();
        let Some(sc) = sidecar(dir.path()) else { return };
        let hello = sc.call("hello", json!({})).await.unwrap();
        assert_eq!(hello["protocol"], 1);
        assert_eq!(hello["desktop_env"], "0.0.0-standin");
        // Upstream code that raises is a fatal answer; the sidecar lives on.
        let e = sc.call("nope", json!({})).await.unwrap_err();
        assert_eq!(e.class, harness::ErrorClass::Fatal);
        assert!(e.message.contains("unknown method 'nope'"), "{}", e.message);
        let task = json!({"id": "t", "instruction": "x", "evaluator": {"func": "infeasible"}});
        let vm = json!({"ip": "127.0.0.1", "server_port": 9});
        let v = sc.call("evaluate", json!({"vm": vm, "task": task, "action_history": ["FAIL"], "cache_dir": dir.path().display().to_string()})).await.unwrap();
        assert_eq!(v["score"], 1.0);
        let v = sc.call("evaluate", json!({"vm": vm, "task": task, "action_history": ["DONE"], "cache_dir": dir.path().display().to_string()})).await.unwrap();
        assert_eq!(v["score"], 0.0);
        // A dead process is restarted on the next call.
        if let Some(p) = sc.process.lock().await.as_mut() {
            p.child.start_kill().unwrap();
            let _ = p.child.wait().await;
        }
        assert_eq!(sc.call("hello", json!({})).await.unwrap()["protocol"], 1);
        // A missing interpreter says how to get one.
        let bad = Sidecar::new(SidecarConfig {
            python: "/nonexistent/python".into(),
            pythonpath: None,
            work_dir: dir.path().into(),
            timeout: Duration::from_secs(5),
        });
        let e = bad.call("hello", json!({})).await.unwrap_err();
        assert!(e.message.contains("precritic env setup osworld"), "{}", e.message);
    }
}

/// What `precritic env setup osworld` made: the sidecar's interpreter and what it reported.
#[derive(Debug, Clone)]
pub struct Installed {
    /// The virtual environment's Python.
    pub python: PathBuf,
    /// `desktop-env`'s version, as the sidecar reports it.
    pub desktop_env: String,
    /// The Python version.
    pub python_version: String,
}

/// Make (or reuse) a virtual environment at `venv` with `python`, `pip install package` into it,
/// then start the sidecar once and ask it `hello`. `announce` gets each command before it runs.
pub async fn install(venv: &Path, python: &Path, package: &str, announce: &mut dyn FnMut(&str)) -> Result<Installed, ComponentError> {
    let run = |what: String, cmd: &mut std::process::Command, announce: &mut dyn FnMut(&str)| -> Result<(), ComponentError> {
        announce(&what);
        let status = cmd.status().map_err(|e| ComponentError::fatal(format!("running {what}: {e}")))?;
        if status.success() {
            Ok(())
        } else {
            Err(ComponentError::fatal(format!("{what} failed ({status})")))
        }
    };
    if !venv.join("bin").join("python").exists() {
        run(format!("{} -m venv {}", python.display(), venv.display()), std::process::Command::new(python).arg("-m").arg("venv").arg(venv), announce)?;
    }
    let pip = venv.join("bin").join("pip");
    run(format!("{} install {package}", pip.display()), std::process::Command::new(&pip).arg("install").arg(package), announce)?;
    let venv_python = venv.join("bin").join("python");
    let sidecar = Sidecar::new(SidecarConfig {
        python: venv_python.clone(),
        pythonpath: None,
        work_dir: venv.with_file_name("osworld-cache"),
        timeout: Duration::from_secs(120),
    });
    let hello = sidecar.call("hello", json!({})).await.map_err(|e| ComponentError::fatal(format!("the sidecar does not start: {}", e.message)))?;
    let field = |k: &str| hello[k].as_str().unwrap_or("?").to_string();
    Ok(Installed { python: venv_python, desktop_env: field("desktop_env"), python_version: field("python") })
}
