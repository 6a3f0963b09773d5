//! End-to-end: `--env osworld` against fake VM servers on loopback that speak the wire format of
//! OSWorld's `desktop_env/server/main.py` (real HTTP: JSON, form and multipart bodies, PNG
//! screenshots, the accessibility XML), with the real Python sidecar running a stand-in
//! `desktop_env` package (`tests/fixtures/desktop_env_standin`).
//!
//! The fake VM keeps a little state so that scores depend on what precritic executed: typing
//! `hello` writes `/home/user/answer.txt`, and the evaluator (upstream-shaped, in the stand-in)
//! reads it back over `/file`.
//!
//! Needs `python3` on PATH (the sidecar); under CI its absence fails the test.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;
mod util;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use serde_json::{json, Value};
use support::http_server::{Request, Response, Server};
use util::{read_json, Sandbox};

const A11Y: &str = include_str!("../envs/tests/data/osworld_a11y_gedit.xml");

#[derive(Default)]
struct Vm {
    files: BTreeMap<String, Vec<u8>>,
    executed: Vec<String>,
    setup: Vec<Value>,
    launched: Vec<Value>,
    frames: usize,
}

fn png(frame: usize) -> Vec<u8> {
    let mut img = image::RgbImage::from_pixel(1920, 1080, image::Rgb([236, 239, 244]));
    // A bar whose length counts executed commands, so that every action changes the screen.
    for x in 0..(40 * (frame as u32 + 1)).min(1920) {
        for y in 0..24 {
            img.put_pixel(x, y, image::Rgb([40, 90, 200]));
        }
    }
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn form_field(body: &[u8], name: &str) -> Option<String> {
    let text = String::from_utf8_lossy(body);
    text.split('&').find_map(|kv| {
        let (k, v) = kv.split_once('=')?;
        (k == name).then(|| v.replace('+', " ").replace("%2F", "/").replace("%7E", "~"))
    })
}

/// Multipart: the `file_path` text field and the `file_data` bytes.
fn multipart(r: &Request) -> (String, Vec<u8>) {
    let ct = r.headers.get("content-type").unwrap();
    let boundary = ct.split("boundary=").nth(1).unwrap().trim_matches('"').to_string();
    let body = &r.body;
    let sep = format!("--{boundary}");
    let mut path = String::new();
    let mut data = Vec::new();
    let mut parts: Vec<&[u8]> = Vec::new();
    let mut rest: &[u8] = body;
    while let Some(at) = find(rest, sep.as_bytes()) {
        if at > 0 {
            parts.push(&rest[..at]);
        }
        rest = &rest[at + sep.len()..];
    }
    for p in parts {
        let Some(head_end) = find(p, b"\r\n\r\n") else { continue };
        let head = String::from_utf8_lossy(&p[..head_end]);
        let mut content = &p[head_end + 4..];
        if content.ends_with(b"\r\n") {
            content = &content[..content.len() - 2];
        }
        if head.contains("name=\"file_path\"") {
            path = String::from_utf8_lossy(content).into_owned();
        } else if head.contains("name=\"file_data\"") {
            data = content.to_vec();
        }
    }
    (path, data)
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

const PREFIX: &str = "import pyautogui; import time; pyautogui.FAILSAFE = False; ";

/// A fake VM server. `die_after`: answer 500 to everything once this many requests came in.
fn fake_vm(state: Arc<Mutex<Vm>>, die_after: Option<usize>) -> Server {
    fake_vm_failing(state, die_after, || Response::json(500, &json!({"status": "error", "message": "the VM is gone"})))
}

/// A fake VM that answers `failure()` to every request from the `after`-th on.
fn fake_vm_failing(state: Arc<Mutex<Vm>>, after: Option<usize>, failure: fn() -> Response) -> Server {
    let seen = Arc::new(AtomicUsize::new(0));
    Server::start(move |r| {
        let n = seen.fetch_add(1, Ordering::SeqCst);
        if after.is_some_and(|d| n >= d) {
            return failure();
        }
        let mut vm = state.lock().unwrap();
        match (r.method.as_str(), r.path.as_str()) {
            ("GET", "/terminal") => Response::json(200, &json!({"output": null, "status": "success"})),
            ("POST", "/screen_size") => Response::json(200, &json!({"width": 1920, "height": 1080})),
            ("GET", "/screenshot") => {
                let f = vm.frames;
                Response::bytes(200, "image/png", png(f))
            }
            ("GET", "/accessibility") => Response::json(200, &json!({"AT": A11Y})),
            ("POST", "/execute") => {
                let body = r.json();
                assert_eq!(body["shell"], false);
                let cmd = body["command"].as_array().unwrap();
                assert_eq!((cmd[0].as_str(), cmd[1].as_str()), (Some("python"), Some("-c")));
                let code = cmd[2].as_str().unwrap().strip_prefix(PREFIX).expect("the controller's prefix").to_string();
                if code.contains("pyautogui.typewrite('hello')") {
                    vm.files.insert("/home/user/answer.txt".into(), b"hello".to_vec());
                }
                vm.executed.push(code);
                vm.frames += 1;
                Response::json(200, &json!({"status": "success", "output": "", "error": "", "returncode": 0}))
            }
            ("POST", "/setup/execute") => {
                let body = r.json();
                if body["command"][0] == "standin-setup" {
                    let (ty, params) = (body["command"][1].as_str().unwrap().to_string(), body["command"][2].as_str().unwrap().to_string());
                    vm.files.insert(format!("/tmp/setup-{ty}"), params.into_bytes());
                }
                vm.setup.push(body);
                Response::json(200, &json!({"status": "success", "output": "", "error": "", "returncode": 0}))
            }
            ("POST", "/setup/launch") => {
                vm.launched.push(r.json());
                Response::raw(200, "text/html", "launched successfully")
            }
            ("POST", "/setup/upload") => {
                let (path, data) = multipart(r);
                let n = data.len();
                vm.files.insert(path, data);
                Response::raw(200, "text/html", &format!("File Uploaded: {n} bytes"))
            }
            ("POST", "/file") => match form_field(&r.body, "file_path").and_then(|p| vm.files.get(&p).cloned()) {
                Some(bytes) => Response::bytes(200, "application/octet-stream", bytes),
                None => Response::json(404, &json!({"error": "File not found"})),
            },
            _ => Response::json(404, &json!({"error": format!("no route {} {}", r.method, r.path)})),
        }
    })
}

/// `evaluation_examples/` with three tasks: a file task scored through the sidecar, an
/// infeasible one, and one whose setup needs OSWorld's Python (`chrome_open_tabs`).
fn write_examples(root: &Path, download_url: &str) {
    let ex = root.join("evaluation_examples");
    for d in ["os", "chrome"] {
        std::fs::create_dir_all(ex.join("examples").join(d)).unwrap();
    }
    std::fs::write(ex.join("test_all.json"), r#"{"os": ["write-file", "infeasible"], "chrome": ["tabs"]}"#).unwrap();
    let tasks = [
        (
            "os/write-file",
            json!({"id": "write-file", "snapshot": "os", "instruction": "Type hello into the editor.",
                "config": [
                    {"type": "execute", "parameters": {"command": ["xdotool", "mousemove", "{SCREEN_WIDTH_HALF}", "{SCREEN_HEIGHT_HALF}"], "shell": false}},
                    {"type": "download", "parameters": {"files": [{"url": download_url, "path": "/home/user/input.txt"}]}},
                    {"type": "launch", "parameters": {"command": ["gedit", "/home/user/input.txt"]}},
                    {"type": "sleep", "parameters": {"seconds": 0.1}}
                ],
                "evaluator": {"func": "exact_match", "result": {"type": "vm_file", "path": "/home/user/answer.txt", "dest": "answer.txt"},
                              "expected": {"type": "rule", "rules": {"expected": "hello"}}}}),
        ),
        ("os/infeasible", json!({"id": "infeasible", "instruction": "Install Windows 95 on this machine.", "config": [], "evaluator": {"func": "infeasible"}})),
        (
            "chrome/tabs",
            json!({"id": "tabs", "instruction": "Look at the open tab.",
                "config": [{"type": "chrome_open_tabs", "parameters": {"urls_to_open": ["https://example.org"]}}],
                "evaluator": {"func": "exact_match", "result": {"type": "vm_file", "path": "/tmp/setup-chrome_open_tabs"},
                              "expected": {"type": "rule", "rules": {"expected": "{\"urls_to_open\": [\"https://example.org\"]}"}}}}),
        ),
    ];
    for (key, v) in tasks {
        std::fs::write(ex.join("examples").join(format!("{key}.json")), serde_json::to_string_pretty(&v).unwrap()).unwrap();
    }
}

fn write_actions(path: &Path) {
    let a = |v: Value| json!({"name": "computer_use", "arguments": v});
    let lists = json!({
        "os/write-file": [a(json!({"action": "left_click", "coordinate": [960, 540]})), a(json!({"action": "type", "text": "hello"})), a(json!({"action": "terminate", "status": "success"}))],
        "os/infeasible": [a(json!({"action": "terminate", "status": "failure"}))],
        "chrome/tabs": [a(json!({"action": "scroll", "coordinate": [960, 540], "pixels": -5})), a(json!({"action": "terminate", "status": "success"}))],
    });
    std::fs::write(path, serde_json::to_string_pretty(&lists).unwrap()).unwrap();
}

fn python_available() -> bool {
    let ok = std::process::Command::new("python3").arg("--version").output().is_ok_and(|o| o.status.success());
    if !ok {
        assert!(std::env::var_os("CI").is_none(), "python3 is needed for the OSWorld sidecar test and CI must have it");
        eprintln!("\n\n*** WARNING: python3 is missing; the OSWorld end-to-end tests did NOT run ***\n\n");
    }
    ok
}

fn standin() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/desktop_env_standin").display().to_string()
}

fn osworld_args<'a>(urls: &'a [String], run_dir: &'a str, agent: &'a str, critics: &'a str) -> Vec<&'a str> {
    let mut args = vec![
        "run",
        "--env",
        "osworld",
        "--osworld-examples",
        "evaluation_examples",
        "--osworld-python",
        "python3",
        "--osworld-settle",
        "0",
        "--agent",
        agent,
        "--critics",
        critics,
        "--seeds",
        "1",
        "--run-dir",
        run_dir,
    ];
    for u in urls {
        args.push("--osworld-url");
        args.push(u);
    }
    args
}

fn cells(sb: &Sandbox, run: &str) -> Vec<Value> {
    read_json(&sb.path(&format!("{run}/report.json")))["cells"].as_array().unwrap().clone()
}

#[test]
fn osworld_run_end_to_end_with_sidecar_layout_and_resume() {
    if !python_available() {
        return;
    }
    let vm_state = Arc::new(Mutex::new(Vm::default()));
    let vm = fake_vm(vm_state.clone(), None);
    let files = Server::start(|_| Response::raw(200, "text/plain", "input file contents"));
    let sb = Sandbox::new();
    write_examples(sb.dir.path(), &files.url("/input.txt"));
    write_actions(&sb.path("actions.json"));
    let urls = vec![vm.url("")];
    let args = osworld_args(&urls, "run", "actions:actions.json", "none,rules");
    let out = sb.command(&args).env("PYTHONPATH", standin()).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "--- stdout\n{stdout}\n--- stderr\n{stderr}");

    // Every cell finished with the score OSWorld's rules give.
    let cells = cells(&sb, "run");
    assert_eq!(cells.len(), 6, "3 tasks x 2 critics");
    for c in &cells {
        assert_eq!(c["status"], "finished", "{c}");
        assert_eq!(c["score"], 1.0, "{c}");
    }

    let vm_state = vm_state.lock().unwrap();
    // The exact pyautogui strings reached the VM, in order, for both critics' episodes.
    let click = "pyautogui.click(960.0, 540.0, button='left')";
    assert_eq!(vm_state.executed.iter().filter(|c| c.as_str() == click).count(), 2, "{:?}", vm_state.executed);
    assert!(vm_state.executed.iter().any(|c| c == "pyautogui.typewrite('hello')"));
    assert!(vm_state.executed.iter().any(|c| c == "pyautogui.scroll(-5, x=960.0, y=540.0)"));
    // DONE and FAIL never reach the VM.
    assert!(!vm_state.executed.is_empty() && vm_state.executed.iter().all(|c| !c.contains("DONE") && !c.contains("FAIL")));
    // Setup: placeholders expanded, the host download uploaded, launch sent, and the
    // Python-only step run by the sidecar (through the stand-in's SetupController).
    assert!(vm_state.setup.iter().any(|s| s["command"] == json!(["xdotool", "mousemove", "960", "540"])), "{:?}", vm_state.setup);
    assert_eq!(vm_state.files.get("/home/user/input.txt").map(Vec::as_slice), Some(&b"input file contents"[..]));
    assert_eq!(vm_state.launched[0]["command"], json!(["gedit", "/home/user/input.txt"]));
    assert!(vm_state.setup.iter().any(|s| s["command"][0] == "standin-setup" && s["command"][1] == "chrome_open_tabs"));
    drop(vm_state);

    // The UI tree reached the journal as elements.
    let manifest = read_json(&sb.path("run/manifest.json"));
    assert!(manifest["environment"]["description"].as_str().unwrap().contains("sidecar"));
    let elements: Vec<_> = std::fs::read_dir(sb.path("run/elements")).map(|d| d.flatten().collect()).unwrap_or_default();
    assert!(!elements.is_empty(), "the accessibility tree is stored");

    // OSWorld's result layout, readable by upstream's result tools.
    let layout = sb.path("run/osworld/pyautogui/screenshot/actions_actions.json+none+seed0");
    assert_eq!(std::fs::read_to_string(layout.join("os/write-file/result.txt")).unwrap(), "1.0\n");
    assert_eq!(std::fs::read_to_string(layout.join("os/infeasible/result.txt")).unwrap(), "1.0\n");
    let traj = std::fs::read_to_string(layout.join("os/write-file/traj.jsonl")).unwrap();
    let lines: Vec<Value> = traj.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["action"], click);
    assert_eq!(lines[2]["action"], "DONE");
    assert!(layout.join("os/write-file").join(lines[0]["screenshot_file"].as_str().unwrap()).exists());
    let infeasible: Value = serde_json::from_str(std::fs::read_to_string(layout.join("os/infeasible/traj.jsonl")).unwrap().lines().next().unwrap()).unwrap();
    assert_eq!(infeasible["action"], "FAIL");
    assert!(stdout.contains("OSWorld's result layout: 6 example(s)"), "{stdout}");

    // Resume: nothing runs again and nothing is duplicated.
    let journal_before = std::fs::read_to_string(sb.path("run/journal.jsonl")).unwrap();
    let out = sb.command(&args).env("PYTHONPATH", standin()).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("6 already done"), "{}", String::from_utf8_lossy(&out.stdout));
    assert_eq!(std::fs::read_to_string(sb.path("run/journal.jsonl")).unwrap(), journal_before);
}

/// Two episodes of one multi-step task on a pool of two VMs, the first of which fails with
/// `failure` from its sixth request on (after its liveness probe, setup and first screenshot):
/// whatever the scheduling, the episode there fails mid-episode (a one-step task could finish
/// within the VM's last answers) and must re-run on the healthy VM. Returns the healthy VM, the
/// failing one, the cells, the journal and stderr.
struct TwoVmRun {
    healthy: Arc<Mutex<Vm>>,
    failing: Arc<Mutex<Vm>>,
    cells: Vec<Value>,
    journal: Vec<Value>,
    report: Value,
    stderr: String,
}

fn two_vm_run(failure: fn() -> Response, extra: &[&str]) -> TwoVmRun {
    let healthy = Arc::new(Mutex::new(Vm::default()));
    let failing = Arc::new(Mutex::new(Vm::default()));
    let a = fake_vm(healthy.clone(), None);
    let b = fake_vm_failing(failing.clone(), Some(5), failure);
    let files = Server::start(|_| Response::raw(200, "text/plain", "input file contents"));
    let sb = Sandbox::new();
    write_examples(sb.dir.path(), &files.url("/input.txt"));
    write_actions(&sb.path("actions.json"));
    let urls = vec![b.url(""), a.url("")];
    let mut args = osworld_args(&urls, "run", "actions:actions.json", "none");
    args.retain(|a| *a != "--seeds" && *a != "1");
    args.extend(["--tasks", "os/write-file", "--seeds", "0..2", "-j", "2"]);
    args.extend_from_slice(extra);
    let out = sb.command(&args).env("PYTHONPATH", standin()).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr).into_owned());
    assert!(out.status.success(), "--- stdout\n{stdout}\n--- stderr\n{stderr}");
    let cells = cells(&sb, "run");
    assert_eq!(cells.len(), 2);
    assert!(cells.iter().all(|c| c["status"] == "finished" && c["score"] == 1.0), "{cells:?}");
    let retried: Vec<&Value> = cells.iter().filter(|c| c["retried_after"].is_string()).collect();
    assert_eq!(retried.len(), 1, "exactly the episode on the failing VM was re-run: {cells:?}");
    assert_eq!(retried[0]["try"], 2);
    assert!(stderr.contains("taking the server out of the pool"), "{stderr}");
    assert!(healthy.lock().unwrap().executed.iter().any(|c| c == "pyautogui.typewrite('hello')"));
    TwoVmRun { healthy, failing, journal: util::journal(&sb.path("run")), report: read_json(&sb.path("run/report.json")), cells, stderr }
}

#[test]
fn a_vm_that_dies_mid_episode_leaves_the_pool_and_its_episode_reruns_elsewhere() {
    if !python_available() {
        return;
    }
    let run = two_vm_run(|| Response::json(500, &json!({"status": "error", "message": "the VM is gone"})), &[]);
    let retried = run.cells.iter().find(|c| c["retried_after"].is_string()).unwrap();
    assert!(retried["retried_after"].as_str().unwrap().contains("HTTP 500"), "{retried}");
    assert_eq!(run.report["run"]["retried"], 1);
    // After it died, the dying VM got no new episode: the healthy one ran both.
    assert!(run.failing.lock().unwrap().executed.len() <= 1);
    assert!(!run.healthy.lock().unwrap().executed.is_empty() && !run.stderr.is_empty());
}

#[test]
fn ui_tars_through_a_model_server_clicks_where_osworld_would() {
    if !python_available() {
        return;
    }
    let vm_state = Arc::new(Mutex::new(Vm::default()));
    let vm = fake_vm(vm_state.clone(), None);
    let files = Server::start(|_| Response::raw(200, "text/plain", "x"));
    // UI-TARS-1.5 answers in the smart-resized frame: 1920x1080 -> 1932x1092, so (966, 546) is
    // the screen's centre, which OSWorld's parser turns into pyautogui.click(960.0, 540.0).
    let turns = Arc::new(AtomicUsize::new(0));
    let model = Server::start(move |r| {
        assert_eq!(r.path, "/v1/chat/completions");
        let n = turns.fetch_add(1, Ordering::SeqCst);
        let content =
            if n == 0 { "Thought: click the middle.\nAction: click(start_box='(966,546)')" } else { "Thought: done.\nAction: finished(content='ok')" };
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": content}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 10, "completion_tokens": 5}}),
        )
    });
    let sb = Sandbox::new();
    write_examples(sb.dir.path(), &files.url("/input.txt"));
    let urls = vec![vm.url("")];
    let agent = format!("ui-tars-1.5:{}", model.url("/v1"));
    let mut args = osworld_args(&urls, "run", &agent, "none");
    args.extend(["--tasks", "os/write-file", "--no-cache"]);
    let out = sb.command(&args).env("PYTHONPATH", standin()).output().unwrap();
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let executed = vm_state.lock().unwrap().executed.clone();
    assert_eq!(executed, vec!["pyautogui.click(960.0, 540.0, button='left')".to_string()]);
    // Nothing was typed, so OSWorld's evaluator scores 0.
    assert_eq!(cells(&sb, "run")[0]["score"], 0.0);
}

#[test]
fn env_check_says_what_works() {
    if !python_available() {
        return;
    }
    let vm = fake_vm(Arc::new(Mutex::new(Vm::default())), None);
    let sb = Sandbox::new();
    let out = sb
        .command(&["env", "check", "--env", "osworld", "--url", &vm.url(""), "--osworld-python", "python3", "--json"])
        .env("PYTHONPATH", standin())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_str(&stdout).unwrap();
    let checks = v["checks"].as_array().unwrap();
    let by = |name: &str| checks.iter().find(|c| c["check"].as_str().unwrap().starts_with(name)).unwrap_or_else(|| panic!("{name}: {stdout}"));
    assert_eq!(by("screenshot")["detail"].as_str().unwrap().split(' ').next(), Some("1920x1080"));
    assert_eq!(by("action round trip")["ok"], true);
    assert!(by("UI tree")["detail"].as_str().unwrap().contains("visible elements"));
    assert!(by("sidecar")["detail"].as_str().unwrap().contains("0.0.0-standin"));
    assert_eq!(by("evaluation")["ok"], true);
    assert_eq!(v["failed"], 0);

    // A dead server: every check says so, and the exit code is 1.
    drop(vm);
    let out = sb.run(&["env", "check", "--env", "osworld", "--url", "http://127.0.0.1:9", "--osworld-python", "/nonexistent/python"]);
    assert_eq!(out.code, 1, "{}", out.stdout);
    assert!(out.stdout.contains("FAIL") && out.stdout.contains("cannot connect"), "{}", out.stdout);
}

#[test]
fn tasks_list_without_a_vm_and_run_refuses_without_one() {
    let sb = Sandbox::new();
    write_examples(sb.dir.path(), "http://127.0.0.1:9/unused");
    let out = sb.run(&["tasks", "--env", "osworld", "--osworld-examples", "evaluation_examples", "--json"]).expect_code(0);
    let tasks: Vec<Value> = serde_json::from_str(&out.stdout).unwrap();
    let ids: Vec<&str> = tasks.iter().map(|t| t["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["os/write-file", "os/infeasible", "chrome/tabs"], "the meta file's order");
    assert!(!tasks.is_empty() && tasks.iter().all(|t| t["max_steps"] == 15 && t["platform"] == "desktop"));
    let out = sb.run(&["tasks", "--env", "osworld", "--osworld-examples", "evaluation_examples", "--osworld-domain", "os", "--json"]).expect_code(0);
    assert_eq!(serde_json::from_str::<Vec<Value>>(&out.stdout).unwrap().len(), 2);
    let out = sb.run(&["run", "--env", "osworld", "--osworld-examples", "evaluation_examples", "--run-dir", "r"]);
    assert_ne!(out.code, 0);
    assert!(out.stderr.contains("--osworld-url"), "{}", out.stderr);
    assert!(!sb.path("r").exists());
    // A broken task file is named with its line.
    std::fs::write(sb.path("evaluation_examples/examples/os/infeasible.json"), "{\"id\": \"infeasible\",\n\"instruction\": }").unwrap();
    let out = sb.run(&["tasks", "--env", "osworld", "--osworld-examples", "evaluation_examples"]);
    assert_ne!(out.code, 0);
    assert!(out.stderr.contains("infeasible.json") && out.stderr.contains("line 2"), "{}", out.stderr);
}

#[test]
fn a_vm_call_that_hangs_is_abandoned_and_its_episode_reruns_elsewhere() {
    if !python_available() {
        return;
    }
    let started = std::time::Instant::now();
    let run = two_vm_run(Response::hang, &["--env-call-timeout", "2"]);
    assert!(started.elapsed() < std::time::Duration::from_secs(120), "the hung call did not hold the run");
    let retried = run.cells.iter().find(|c| c["retried_after"].is_string()).unwrap();
    let why = retried["retried_after"].as_str().unwrap();
    assert!(why.contains("did not answer within --env-call-timeout 2 s") && why.contains("abandoned"), "{why}");
    // The abandoned try is in the journal, errored by the environment, before the re-run.
    let abandoned: Vec<&Value> = run.journal.iter().filter(|e| e["event"] == "cell_end" && e["status"] == "errored").collect();
    assert_eq!(abandoned.len(), 1, "{abandoned:?}");
    assert_eq!(abandoned[0]["error"]["role"], "environment");
    assert!(run.failing.lock().unwrap().executed.len() <= 1);
}
