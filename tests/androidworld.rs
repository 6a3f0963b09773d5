//! End-to-end: `--env androidworld` against a fake server on loopback that speaks the wire format
//! of AndroidWorld's `server/android_server.py` (query parameters for scalars, a JSONAction body
//! for `/execute_action`, nested-list pixels for `/screenshot`), with a replayed action list.
//! The fake's scores depend on what was executed, and AndroidWorld's own rules are checked: no
//! `status` action, no score; the step budget is int(10 × complexity); the summary is the mean
//! per template, then the macro average.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;
mod util;

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use serde_json::{json, Value};
use support::http_server::{Request, Response, Server};
use util::{read_json, Sandbox};

#[derive(Default)]
struct Device {
    suite: Option<(u32, u64, String)>,
    actions: Vec<Value>,
    initialized: Vec<(String, u32)>,
    torn_down: Vec<(String, u32)>,
    typed: bool,
}

const W: usize = 108;
const H: usize = 240;

fn frame(shade: usize) -> String {
    let px = format!("[{}, 120, 200]", shade % 256);
    let row = format!("[{}]", vec![px; W].join(", "));
    format!("{{\"pixels\": [{}]}}", vec![row; H].join(", "))
}

fn query(r: &Request) -> (String, BTreeMap<String, String>) {
    let (path, q) = r.path.split_once('?').unwrap_or((&r.path, ""));
    let map = q.split('&').filter_map(|kv| kv.split_once('=')).map(|(k, v)| (k.to_string(), v.to_string())).collect();
    (path.to_string(), map)
}

fn fake_android(state: Arc<Mutex<Device>>) -> Server {
    Server::start(move |r| {
        let (path, q) = query(r);
        let mut d = state.lock().unwrap();
        let task = || (q.get("task_type").cloned().unwrap_or_default(), q.get("task_idx").and_then(|i| i.parse().ok()).unwrap_or(u32::MAX));
        let ok = || Response::json(200, &json!({"status": "success", "message": "ok"}));
        match (r.method.as_str(), path.as_str()) {
            ("GET", "/health") => Response::json(200, &json!({"status": "success"})),
            ("GET", "/suite/reinitialize") => {
                d.suite = Some((q["n_task_combinations"].parse().unwrap(), q["seed"].parse().unwrap(), q["task_family"].clone()));
                ok()
            }
            ("GET", "/suite/task_list") => {
                assert_eq!(q.get("max_index").map(String::as_str), Some("-1"));
                Response::json(200, &json!({"task_list": ["ContactsAddContact", "SystemWifiTurnOn"]}))
            }
            ("GET", "/suite/task_length") => {
                let n = d.suite.as_ref().map(|s| s.0).unwrap_or(1);
                Response::json(200, &json!({"length": if q["task_type"] == "ContactsAddContact" { n } else { 1 }}))
            }
            ("POST", "/reset") => {
                assert_eq!(q.get("go_home").map(String::as_str), Some("true"));
                d.typed = false;
                ok()
            }
            ("POST", "/task/initialize") => {
                d.initialized.push(task());
                ok()
            }
            ("POST", "/task/tear_down") => {
                d.torn_down.push(task());
                ok()
            }
            ("GET", "/task/goal") => {
                let (name, idx) = task();
                Response::json(200, &json!({"goal": format!("{name} #{idx}: Create a new contact for Keiko Volkov.")}))
            }
            ("GET", "/task/score") => {
                // Contacts: solved when the name was typed. Wi-Fi: the fake says 1.0 whatever happened.
                let (name, _) = task();
                let score = if name == "ContactsAddContact" {
                    if d.typed {
                        1.0
                    } else {
                        0.0
                    }
                } else {
                    1.0
                };
                Response::json(200, &json!({"score": score}))
            }
            ("GET", "/screenshot") => {
                assert_eq!(q.get("wait_to_stabilize").map(String::as_str), Some("false"));
                Response::raw(200, "application/json", &frame(d.actions.len()))
            }
            ("POST", "/execute_action") => {
                let a = r.json();
                // The action types the real server builds a `JSONAction` from.
                if !envs::androidworld::json_action::ACTION_TYPES.contains(&a["action_type"].as_str().unwrap_or("")) {
                    return Response::json(500, &json!({"detail": "invalid action"}));
                }
                if a["action_type"] == "input_text" && a["text"].as_str().unwrap_or("").contains("Keiko") {
                    d.typed = true;
                }
                d.actions.push(a);
                Response::json(200, &json!({"status": "success", "message": "Action executed."}))
            }
            _ => Response::json(404, &json!({"detail": "Not Found"})),
        }
    })
}

fn write_actions(sb: &Sandbox) {
    let m = |v: Value| json!({"name": "mobile_use", "arguments": v});
    let contacts = json!([
        m(json!({"action": "click", "coordinate": [54, 120]})),
        m(json!({"action": "type", "text": "Keiko Volkov\n"})),
        m(json!({"action": "terminate", "status": "success"}))
    ]);
    let wifi: Vec<Value> = (0..14).map(|i| m(json!({"action": "click", "coordinate": [10 + i, 20]}))).collect();
    let lists = json!({"ContactsAddContact/0": contacts, "ContactsAddContact/1": contacts, "SystemWifiTurnOn/0": wifi});
    std::fs::write(sb.path("actions.json"), serde_json::to_string(&lists).unwrap()).unwrap();
}

#[test]
fn androidworld_run_follows_its_rules() {
    let state = Arc::new(Mutex::new(Device::default()));
    let server = fake_android(state.clone());
    let sb = Sandbox::new();
    write_actions(&sb);
    let url = server.url("");

    let tasks = sb.run(&["tasks", "--env", "androidworld", "--androidworld-url", &url, "--androidworld-combinations", "2", "--json"]).expect_code(0);
    let tasks: Vec<Value> = serde_json::from_str(&tasks.stdout).unwrap();
    let ids: Vec<&str> = tasks.iter().map(|t| t["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["ContactsAddContact/0", "ContactsAddContact/1", "SystemWifiTurnOn/0"]);
    assert_eq!(tasks[0]["max_steps"], 12, "int(10 x 1.2)");
    assert_eq!(tasks[2]["max_steps"], 10);
    assert_eq!(state.lock().unwrap().suite, Some((2, 30, "android_world".to_string())));

    let out = sb
        .run(&[
            "run",
            "--env",
            "androidworld",
            "--androidworld-url",
            &url,
            "--androidworld-combinations",
            "2",
            "--agent",
            "actions:actions.json",
            "--critics",
            "none",
            "--seeds",
            "1",
            "--run-dir",
            "run",
        ])
        .expect_code(0);
    let cells = read_json(&sb.path("run/report.json"))["cells"].as_array().unwrap().clone();
    let by = |t: &str| cells.iter().find(|c| c["task"] == t).unwrap().clone();
    assert_eq!(by("ContactsAddContact/0")["score"], 1.0);
    assert_eq!(by("ContactsAddContact/1")["score"], 1.0);
    // The server scored Wi-Fi 1.0, but the agent never said `status`: AndroidWorld scores 0.
    let wifi = by("SystemWifiTurnOn/0");
    assert_eq!(wifi["score"], 0.0);
    assert_eq!(wifi["steps"], 10, "the budget stops it");

    let d = state.lock().unwrap();
    assert_eq!(d.actions[0], json!({"action_type": "click", "x": 54, "y": 120}));
    assert_eq!(d.actions[1], json!({"action_type": "input_text", "text": "Keiko Volkov"}));
    assert_eq!(d.actions[2], json!({"action_type": "status", "goal_status": "complete"}));
    assert_eq!(d.actions.len(), 3 + 3 + 10);
    let mut init = d.initialized.clone();
    init.sort();
    assert_eq!(init, vec![("ContactsAddContact".to_string(), 0), ("ContactsAddContact".to_string(), 1), ("SystemWifiTurnOn".to_string(), 0)]);
    let mut torn = d.torn_down.clone();
    torn.sort();
    assert_eq!(torn, init, "every initialized task is torn down once");
    drop(d);

    // The screenshots are real PNGs of the frame's size.
    let first = &read_json(&sb.path("run/report.json"))["cells"][0];
    assert_eq!(first["status"], "finished");
    let images: Vec<_> = std::fs::read_dir(sb.path("run/images")).unwrap().flatten().collect();
    let png = std::fs::read(images[0].path()).unwrap();
    let img = image::load_from_memory(&png).unwrap();
    assert_eq!((img.width(), img.height()), (W as u32, H as u32));

    // AndroidWorld's summary: mean per template (Contacts 1.0, Wi-Fi 0.0), then the macro average.
    let summary = read_json(&sb.path("run/androidworld.json"));
    assert_eq!(summary[0]["macro_success_rate"], 0.5);
    assert_eq!(summary[0]["templates"].as_array().unwrap().len(), 2);
    assert!(out.stdout.contains("AndroidWorld success rate (mean over 2 task templates)"), "{}", out.stdout);
    assert!(out.stdout.contains("50.0%"), "{}", out.stdout);
}

#[test]
fn env_check_and_unreachable_servers() {
    let server = fake_android(Arc::new(Mutex::new(Device::default())));
    let sb = Sandbox::new();
    let out = sb.run(&["env", "check", "--env", "androidworld", "--url", &server.url("")]).expect_code(0);
    assert!(out.stdout.contains("108x240 frame"), "{}", out.stdout);
    assert!(out.stdout.contains("2 tasks in the server's suite"), "{}", out.stdout);
    // A run against a server that is not there fails before any work, naming it.
    let out = sb.run(&["run", "--env", "androidworld", "--androidworld-url", "http://127.0.0.1:9", "--agent", "actions:actions.json", "--run-dir", "run"]);
    assert_ne!(out.code, 0);
    assert!(out.stderr.contains("127.0.0.1:9") && out.stderr.contains("cannot connect"), "{}", out.stderr);
    assert!(!sb.path("run").exists(), "nothing is created for a run that cannot start");
}

#[test]
fn instruction_only_tasks_go_home_run_and_stay_unscored() {
    let state = Arc::new(Mutex::new(Device::default()));
    let server = fake_android(state.clone());
    let sb = Sandbox::new();
    let url = server.url("");
    std::fs::write(
        sb.path("tasks.jsonl"),
        "{\"id\": \"gen/contacts/0\", \"app\": \"ContactsAddContact\", \"platform\": \"mobile\", \"instruction\": \"Add a contact named Ada Lovelace.\"}\n",
    )
    .unwrap();
    let m = |v: Value| json!({"name": "mobile_use", "arguments": v});
    let actions = json!({"gen/contacts/0": [m(json!({"action": "click", "coordinate": [5, 6]})), m(json!({"action": "terminate", "status": "success"}))]});
    std::fs::write(sb.path("actions.json"), actions.to_string()).unwrap();
    sb.run(&[
        "-q",
        "run",
        "--env",
        "androidworld",
        "--androidworld-url",
        &url,
        "--tasks-file",
        "tasks.jsonl",
        "--agent",
        "actions:actions.json",
        "--critics",
        "none",
        "--seeds",
        "1",
        "--run-dir",
        "run",
    ])
    .expect_code(0);
    let report = read_json(&sb.path("run/report.json"));
    let cell = &report["cells"][0];
    assert_eq!((cell["status"].as_str(), cell["steps"].as_u64()), (Some("unscored"), Some(2)));
    assert_eq!(cell["instruction"], "Add a contact named Ada Lovelace.");
    let d = state.lock().unwrap();
    assert!(d.initialized.is_empty() && d.torn_down.is_empty(), "no AndroidWorld task is initialised, scored or torn down");
    assert_eq!(d.actions.len(), 2);
}
