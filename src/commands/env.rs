//! `precritic env check` and `precritic env setup`, and what real environments add to a run
//! directory (OSWorld's result layout, AndroidWorld's summary).

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use envs::androidworld::json_action::json_action;
use envs::osworld::client::VmClient;
use envs::osworld::sidecar::Sidecar;
use envs::remote::{Body, RetryPolicy, ServerClient};
use harness::report::Report;
use harness::rundir::{Manifest, RunDir};
use harness::Action;
use serde::Serialize;
use serde_json::json;

use crate::cli::{EnvArgs, EnvCheckArgs, EnvCommand, EnvSetupArgs};
use crate::registry;

pub(crate) fn env(args: EnvArgs) -> Result<ExitCode> {
    match args.command {
        EnvCommand::Check(a) => check(*a),
        EnvCommand::Setup(a) => setup(a),
    }
}

/// One line of a preflight.
#[derive(Debug, Serialize)]
struct Check {
    server: String,
    check: &'static str,
    ok: bool,
    detail: String,
    ms: u64,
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

async fn check_osworld(url: &str, sidecar: Option<&Sidecar>, client_password: &str) -> Vec<Check> {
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
        let parsed = tree.and_then(|xml| envs::osworld::a11y::parse(&xml, size).map_err(|e| e.to_string()));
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
                let vm = envs::osworld::sidecar_vm(vm.url(), client_password).unwrap_or_default();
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

async fn check_androidworld(url: &str) -> Vec<Check> {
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
        .and_then(|a| envs::androidworld::pixels::parse(&a.body).map_err(|e| e.to_string()).map(|f| (f, a.body.len())));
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

fn check(args: EnvCheckArgs) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")?;
    let lines: Vec<Check> = match args.env.as_str() {
        "osworld" => {
            let config = registry::osworld_config(&args.real, &args.urls)?;
            if config.urls.is_empty() {
                bail!("give the VM server to check: --url http://HOST:5000 (or --osworld-url)");
            }
            let sidecar = config.sidecar.clone().map(Sidecar::new);
            rt.block_on(async {
                let mut all = Vec::new();
                for url in &config.urls {
                    all.extend(check_osworld(url, sidecar.as_ref(), &config.client_password).await);
                }
                all
            })
        }
        "androidworld" => {
            let config = registry::androidworld_config(&args.real, &args.urls);
            if config.urls.is_empty() {
                bail!("give the server to check: --url http://HOST:5000 (or --androidworld-url)");
            }
            rt.block_on(async {
                let mut all = Vec::new();
                for url in &config.urls {
                    all.extend(check_androidworld(url).await);
                }
                all
            })
        }
        other => bail!("`env check` knows osworld and androidworld, not `{other}` (the simulator needs no check)"),
    };
    let failed = lines.iter().filter(|l| !l.ok && !l.detail.starts_with("not checked")).count();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&json!({"env": args.env, "checks": lines, "failed": failed}))?);
    } else {
        let mut server = "";
        for l in &lines {
            if l.server != server {
                server = &l.server;
                println!("{server}");
            }
            let mark = if l.ok {
                "ok  "
            } else if l.detail.starts_with("not checked") {
                "--  "
            } else {
                "FAIL"
            };
            println!("  {mark} {:<48} {} ({} ms)", l.check, l.detail, l.ms);
        }
        println!("\n{} check(s) failed", failed);
    }
    Ok(if failed == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

fn run_step(what: &str, cmd: &mut std::process::Command) -> Result<()> {
    eprintln!("$ {what}");
    let status = cmd.status().with_context(|| format!("running {what}"))?;
    if !status.success() {
        bail!("{what} failed ({status})");
    }
    Ok(())
}

fn setup(args: EnvSetupArgs) -> Result<ExitCode> {
    match args.env.as_str() {
        "osworld" => {}
        "androidworld" => {
            println!("AndroidWorld needs nothing on this machine: start its server (its Docker image, `docker run --privileged -p 5000:5000 android_world:latest`) and pass --androidworld-url.");
            return Ok(ExitCode::SUCCESS);
        }
        "sim" => {
            println!("The simulator is built in; nothing to install.");
            return Ok(ExitCode::SUCCESS);
        }
        other => bail!("unknown environment `{other}`"),
    }
    let venv = args.venv.clone().unwrap_or_else(registry::default_osworld_venv);
    if !venv.join("bin").join("python").exists() {
        run_step(&format!("{} -m venv {}", args.python.display(), venv.display()), std::process::Command::new(&args.python).arg("-m").arg("venv").arg(&venv))?;
    }
    let pip = venv.join("bin").join("pip");
    run_step(&format!("{} install {}", pip.display(), args.package), std::process::Command::new(&pip).arg("install").arg(&args.package))?;
    let python = venv.join("bin").join("python");
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let sidecar = Sidecar::new(envs::osworld::sidecar::SidecarConfig {
        python: python.clone(),
        pythonpath: None,
        work_dir: venv.with_file_name("osworld-cache"),
        timeout: Duration::from_secs(120),
    });
    let hello = rt.block_on(sidecar.call("hello", json!({}))).map_err(|e| anyhow::anyhow!("the sidecar does not start: {}", e.message))?;
    println!(
        "OSWorld sidecar ready: desktop-env {} on Python {}\npython: {}\n(`--env osworld` uses it by default; or pass --osworld-python {})",
        hello["desktop_env"].as_str().unwrap_or("?"),
        hello["python"].as_str().unwrap_or("?"),
        python.display(),
        python.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// What a real environment adds to a run directory after the report: OSWorld's result layout
/// (`osworld/`), AndroidWorld's per-template summary (`androidworld.json`). Returns lines to print.
pub(crate) fn write_extras(dir: &RunDir, manifest: &Manifest, report: &Report) -> Result<Vec<String>> {
    let mut out = Vec::new();
    match manifest.settings.environment.split(['(', ':']).next().unwrap_or("") {
        "osworld" => {
            let root = dir.root().join("osworld");
            let s = envs::osworld::layout::write(dir, manifest, &root)?;
            out.push(format!("OSWorld's result layout: {} example(s) under {}", s.examples, s.root.display()));
        }
        "androidworld" => {
            let rows: Vec<_> =
                report.cells.iter().filter(|c| c.status != "incomplete").map(|c| (c.task.clone(), c.agent.clone(), c.critic.clone(), c.score)).collect();
            let summaries = envs::androidworld::summarize(&rows);
            let path = dir.root().join("androidworld.json");
            dir.write_atomic(&path, serde_json::to_string_pretty(&summaries)?.as_bytes())?;
            for s in &summaries {
                out.push(format!(
                    "AndroidWorld success rate (mean over {} task templates) · {} × {}: {} · {} errored episode(s) counted apart",
                    s.templates.len(),
                    s.agent,
                    s.critic,
                    s.macro_success_rate.map(|r| format!("{:.1}%", r * 100.0)).unwrap_or_else(|| "n/a".into()),
                    s.errored
                ));
            }
            out.push(format!("per template: {}", path.display()));
        }
        _ => {}
    }
    Ok(out)
}
