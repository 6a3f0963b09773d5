//! `precritic flywheel` end to end: the embedded default, filters checked against the journal's
//! own labels and decisions (never a step that did not execute, never a bad step under the
//! oracle), exported prompts equal to what the online agents sent a real loopback server, pairs
//! from one step of one episode, and bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;
mod util;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::{Arc, Mutex};

use serde_json::{json, Value};
use support::http_server::{Response, Server};
use util::{journal, read_json, Sandbox};

fn lines(p: &Path) -> Vec<Value> {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// (task, seed, agent, critic, step).
type StepKey = (String, u64, String, String, u64);

/// StepKey → (executed attempt, that attempt's label acceptable).
fn executed_steps(run: &Path) -> HashMap<StepKey, (u64, Option<bool>)> {
    let events = journal(run);
    let mut labels: HashMap<(StepKey, u64), Option<bool>> = HashMap::new();
    let key = |e: &Value| {
        (
            e["cell"]["task"].as_str().unwrap().to_string(),
            e["cell"]["seed"].as_u64().unwrap(),
            e["cell"]["agent"].as_str().unwrap().to_string(),
            e["cell"]["critic"].as_str().unwrap().to_string(),
        )
    };
    for e in events.iter().filter(|e| e["event"] == "attempt") {
        let (t, s, a, c) = key(e);
        let step = e["step"].as_u64().unwrap();
        labels.insert(((t, s, a, c, step), e["attempt"].as_u64().unwrap()), e["label"]["acceptable"].as_bool());
    }
    let mut out = HashMap::new();
    for e in events.iter().filter(|e| e["event"] == "decision") {
        let Some(n) = e["executed"].as_u64() else { continue };
        let (t, s, a, c) = key(e);
        let step = e["step"].as_u64().unwrap();
        let label = labels.get(&((t.clone(), s, a.clone(), c.clone(), step), n)).copied().flatten();
        out.insert((t, s, a, c, step), (n, label));
    }
    out
}

fn prov_key(p: &Value) -> StepKey {
    (
        p["task"].as_str().unwrap().into(),
        p["seed"].as_u64().unwrap(),
        p["agent"].as_str().unwrap().into(),
        p["run_critic"].as_str().unwrap().into(),
        p["step"].as_u64().unwrap(),
    )
}

#[test]
fn the_default_filters_a_simulator_run_and_its_kept_steps_match_the_journal() {
    let sb = Sandbox::new();
    let ran = sb.run(&["-q", "flywheel", "--out", "fw", "--json"]).expect_code(0);
    let v: Value = serde_json::from_str(&ran.stdout).unwrap();
    let filters = v["report"]["filters"].as_array().unwrap();
    let find =
        |judge: &str, policy: &str| filters.iter().find(|f| f["judge"] == judge && f["policy"] == policy).unwrap_or_else(|| panic!("no {judge} {policy}"));
    let none = find("none", "steps");
    assert_eq!(none["steps"]["kept"], none["steps"]["total"], "`none` keeps every executed step");
    assert!(none["labels"]["bad"]["total"].as_u64().unwrap() > 50, "the scripted agent errs, so there is something to filter");
    let oracle = find("oracle", "steps");
    assert_eq!(oracle["labels"]["bad"]["kept"], 0);
    assert_eq!(oracle["labels"]["precision"], 1.0);
    let rules = find("rules", "steps");
    assert!(rules["labels"]["precision"].as_f64().unwrap() > none["labels"]["precision"].as_f64().unwrap());
    let all = find("rules", "all");
    assert!(all["steps"]["kept"].as_u64().unwrap() < rules["steps"]["kept"].as_u64().unwrap(), "whole trajectories keep less than single steps");

    // Every kept sample is an executed step, and under the oracle an acceptable one — read from
    // the journal, not from the report.
    let executed = executed_steps(&sb.path("fw/sim-run"));
    let info = read_json(&sb.path("fw/dataset_info.json"));
    for (judge, policy) in [("oracle", "steps"), ("rules", "steps"), ("none", "all")] {
        let name = format!("flywheel_{judge}_{policy}");
        let file = sb.path("fw").join(info[&name]["file_name"].as_str().unwrap());
        let samples = lines(&file);
        assert_eq!(samples.len() as u64, find(judge, policy)["samples_written"].as_u64().unwrap());
        for s in &samples {
            let p = &s["provenance"];
            let (attempt, acceptable) = executed.get(&prov_key(p)).unwrap_or_else(|| panic!("{p} is not an executed step"));
            assert_eq!(p["attempt"].as_u64().unwrap(), *attempt, "the sample is the attempt that executed");
            if judge == "oracle" {
                assert_eq!(*acceptable, Some(true), "the oracle kept a bad step: {p}");
            }
            for img in s["images"].as_array().unwrap() {
                assert!(sb.path("fw").join(img.as_str().unwrap()).is_file(), "{img} is missing");
            }
            let conv = s["conversations"].as_array().unwrap();
            assert_eq!(conv.last().unwrap()["from"], "gpt");
            assert!(conv.last().unwrap()["value"].as_str().unwrap().starts_with("<tool_call>\n{\"name\": "), "{s}");
        }
    }
    let yaml = std::fs::read_to_string(sb.path("fw/oracle/steps/llamafactory_sft.yaml")).unwrap();
    for want in ["mask_history: true", "image_min_pixels: 3136", "image_max_pixels: 12845056", "dataset: flywheel_oracle_steps", "template: qwen2_vl"] {
        assert!(yaml.contains(want), "{want} not in\n{yaml}");
    }
    // `flywheel report` re-reads what was written.
    let md = sb.run(&["flywheel", "report", "fw"]).expect_code(0).stdout;
    assert!(md.contains("| oracle | steps |") && md.contains("| contacts.add |"), "{md}");
}

/// A loopback model server for `qwen2.5-vl` or `ui-tars-1.5` agents on one phone task: open
/// Settings, then finish. Every request's messages are kept.
fn agent_server(kind: &'static str) -> (Server, Arc<Mutex<Vec<Value>>>) {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    let server = Server::start(move |r| {
        let body = r.json();
        let messages = body["messages"].clone();
        let first = messages.as_array().unwrap().iter().filter(|m| m["role"] == "assistant").count() == 0;
        let text: String = messages
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|m| m["content"].as_array().cloned().unwrap_or_default())
            .filter_map(|p| p["text"].as_str().map(str::to_string))
            .collect();
        log.lock().unwrap().push(messages);
        let content = match kind {
            "qwen" if text.contains("current device): None") => {
                "<tool_call>\n{\"name\": \"mobile_use\", \"arguments\": {\"action\": \"open\", \"text\": \"Settings\"}}\n</tool_call>".to_string()
            }
            "qwen" => "<tool_call>\n{\"name\": \"mobile_use\", \"arguments\": {\"action\": \"terminate\", \"status\": \"success\"}}\n</tool_call>".to_string(),
            _ if first => "Thought: The settings live in their own app.\nAction: open_app(app_name='Settings')".to_string(),
            _ => "Thought: Done.\nAction: finished(content='done')".to_string(),
        };
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": content}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 10, "completion_tokens": 5}}),
        )
    });
    (server, seen)
}

/// A sent message as the export writes it: text parts as they are, each image as `<image>`.
fn flatten(m: &Value) -> (String, String) {
    let text = match &m["content"] {
        Value::String(s) => s.clone(),
        Value::Array(parts) => {
            parts.iter().map(|p| if p["type"] == "image_url" { "<image>".to_string() } else { p["text"].as_str().unwrap_or("").to_string() }).collect()
        }
        _ => String::new(),
    };
    (m["role"].as_str().unwrap().to_string(), text)
}

/// Consecutive messages of one role joined by a newline (what LLaMA-Factory needs).
fn alternating(messages: &[(String, String)]) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for (r, t) in messages {
        match out.last_mut() {
            Some((lr, lt)) if lr == r && r != "system" => {
                lt.push('\n');
                lt.push_str(t);
            }
            _ => out.push((r.clone(), t.clone())),
        }
    }
    out
}

#[test]
fn exported_prompts_are_what_the_online_agents_sent() {
    for (kind, agent_name, format) in [("qwen", "qwen2.5-vl", "qwen2.5-vl"), ("uitars", "ui-tars-1.5", "ui-tars")] {
        let (server, seen) = agent_server(kind);
        let sb = Sandbox::new();
        let agent = format!("{agent_name}:{}", server.url("/v1"));
        sb.run(&["-q", "run", "--tasks", "settings.dark_theme", "--seeds", "1", "--agent", &agent, "--critics", "none", "--run-dir", "r", "--no-cache"])
            .expect_code(0);
        let requests = seen.lock().unwrap().clone();
        assert_eq!(requests.len(), 2, "{kind}: one request per step");
        sb.run(&["-q", "flywheel", "filter", "r", "--format", format, "--out", "fw"]).expect_code(0);
        let samples = lines(&sb.path("fw/recorded/steps/swift.jsonl"));
        assert_eq!(samples.len(), 2, "{kind}: both executed steps (the `none` critic said Yes)");
        for (i, (sample, request)) in samples.iter().zip(&requests).enumerate() {
            let sent: Vec<(String, String)> = request.as_array().unwrap().iter().map(flatten).collect();
            let exported: Vec<(String, String)> = sample["messages"]
                .as_array()
                .unwrap()
                .iter()
                .map(|m| (m["role"].as_str().unwrap().to_string(), m["content"].as_str().unwrap().to_string()))
                .collect();
            let (answer, prompt) = exported.split_last().unwrap();
            assert_eq!(prompt, alternating(&sent).as_slice(), "{kind} step {}: the exported prompt is the online one", i + 1);
            assert_eq!(answer.0, "assistant");
            let images = sent.iter().map(|(_, t)| t.matches("<image>").count()).sum::<usize>();
            assert_eq!(sample["images"].as_array().unwrap().len(), images, "{kind}: one file per image sent");
        }
        // The agent's own answers are kept verbatim when the format is its own.
        let answer = samples[0]["messages"].as_array().unwrap().last().unwrap()["content"].as_str().unwrap().to_string();
        assert!(answer.contains("Settings"), "{answer}");
    }
}

#[test]
fn pairs_come_from_one_step_and_answer_its_original_prompt() {
    let sb = Sandbox::new();
    // The scripted agent errs; `rules` rejects some proposals and a regeneration executes.
    sb.run(&["-q", "run", "--critics", "rules", "--seeds", "2", "--run-dir", "r"]).expect_code(0);
    sb.run(&["-q", "flywheel", "filter", "r", "--policy", "steps,cut", "--format", "ui-tars", "--out", "fw"]).expect_code(0);
    let pairs = lines(&sb.path("fw/recorded/pairs_llamafactory.jsonl"));
    assert!(pairs.len() > 10, "rejections followed by an accepted regeneration: {}", pairs.len());
    let executed = executed_steps(&sb.path("r"));
    let sft: Vec<Value> = lines(&sb.path("fw/recorded/steps/llamafactory.jsonl"));
    let sft_by_step: BTreeMap<StepKey, &Value> = sft.iter().map(|s| (prov_key(&s["provenance"]), s)).collect();
    for p in &pairs {
        let prov = &p["provenance"];
        let (attempt, _) = executed[&prov_key(prov)];
        assert_eq!(prov["attempt"].as_u64().unwrap(), attempt, "chosen is the attempt that executed");
        assert!(prov["rejected_attempt"].as_u64().unwrap() != attempt);
        assert_ne!(p["chosen"]["value"], p["rejected"]["value"]);
        let text = p["conversations"].to_string();
        assert!(!text.contains("not accepted"), "the regeneration feedback is not part of the prompt");
        // The same prompt as the step's SFT sample.
        let s = sft_by_step[&prov_key(prov)];
        let conv = s["conversations"].as_array().unwrap();
        assert_eq!(p["conversations"].as_array().unwrap().as_slice(), &conv[..conv.len() - 1]);
        assert_eq!(s["images"], p["images"]);
        assert_eq!(p["chosen"], conv[conv.len() - 1]);
    }
    let info = read_json(&sb.path("fw/dataset_info.json"));
    assert_eq!(info["flywheel_recorded_pairs"]["ranking"], true);
    assert!(std::fs::read_to_string(sb.path("fw/recorded/llamafactory_dpo.yaml")).unwrap().contains("stage: dpo"));
}

#[test]
fn foreign_and_empty_run_directories_are_clear_errors_that_write_nothing() {
    let sb = Sandbox::new();
    std::fs::create_dir_all(sb.path("foreign")).unwrap();
    std::fs::write(sb.path("foreign/notes.txt"), "hello").unwrap();
    let err = sb.run(&["-q", "flywheel", "filter", "foreign", "--out", "fw"]);
    assert_ne!(err.code, 0);
    assert!(err.stderr.contains("foreign"), "{}", err.stderr);
    assert!(!sb.path("fw").exists(), "nothing written");

    sb.run(&["-q", "run", "--tasks", "settings.toggle", "--seeds", "1", "--critics", "none", "--run-dir", "r"]).expect_code(0);
    // Keep only the journal's first event: no episode finished, so no step executed.
    let j = std::fs::read_to_string(sb.path("r/journal.jsonl")).unwrap();
    std::fs::write(sb.path("r/journal.jsonl"), format!("{}\n", j.lines().next().unwrap())).unwrap();
    let err = sb.run(&["-q", "flywheel", "filter", "r", "--out", "fw"]);
    assert_ne!(err.code, 0);
    assert!(err.stderr.contains("no executed steps"), "{}", err.stderr);
    assert!(!sb.path("fw").exists(), "nothing written");
    let err = sb.run(&["-q", "flywheel", "filter", "r", "--critic", "rules", "--policy", "most", "--out", "fw"]);
    assert!(err.stderr.contains("--policy"), "{}", err.stderr);
    // A run directory another precritic version wrote.
    let manifest = std::fs::read_to_string(sb.path("r/manifest.json")).unwrap().replace("\"format_version\": 1,", "\"format_version\": 99,");
    std::fs::write(sb.path("r/manifest.json"), manifest).unwrap();
    let err = sb.run(&["-q", "flywheel", "filter", "r", "--out", "fw"]);
    assert_ne!(err.code, 0);
    assert!(err.stderr.contains("99") && err.stderr.contains("version"), "{}", err.stderr);
    assert!(!sb.path("fw").exists(), "nothing written");
}

/// A loopback model that writes Clock tasks (with repeats, numbering and chatter), and, as an
/// agent, opens the Clock app and then finishes.
fn task_writer_and_agent() -> (Server, Arc<Mutex<usize>>) {
    let calls = Arc::new(Mutex::new(0usize));
    let count = calls.clone();
    let server = Server::start(move |r| {
        let body = r.json();
        let text: String = body["messages"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|m| match &m["content"] {
                Value::String(s) => vec![s.clone()],
                Value::Array(parts) => parts.iter().filter_map(|p| p["text"].as_str().map(str::to_string)).collect(),
                _ => vec![],
            })
            .collect();
        let content = if text.contains("You write tasks for a GUI agent") {
            let mut n = count.lock().unwrap();
            *n += 1;
            let k = *n;
            assert!(text.contains("\"Clock\"") && text.contains("Answer with the tasks only"), "the task prompt: {text}");
            // Each call: two new tasks, one repeat of the call before, one line of chatter.
            format!("Sure! Here are tasks:\n1. Set an alarm for {k}:00 AM labelled Run {k}.\n2. Start a timer of {k} minutes.\n3. Set an alarm for {}:00 AM labelled run {}\n", k.max(2) - 1, k.max(2) - 1)
        } else if text.contains("current device): None") {
            "<tool_call>\n{\"name\": \"mobile_use\", \"arguments\": {\"action\": \"open\", \"text\": \"Clock\"}}\n</tool_call>".to_string()
        } else {
            "<tool_call>\n{\"name\": \"mobile_use\", \"arguments\": {\"action\": \"terminate\", \"status\": \"success\"}}\n</tool_call>".to_string()
        };
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": content}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 10, "completion_tokens": 5}}),
        )
    });
    (server, calls)
}

#[test]
fn generated_tasks_run_unscored_through_run_report_viewer_resume_and_filter() {
    let (server, calls) = task_writer_and_agent();
    let sb = Sandbox::new();
    let model = format!("qwen2.5-vl:{}", server.url("/v1"));
    sb.run(&[
        "-q",
        "flywheel",
        "tasks",
        "--model",
        &model,
        "--env",
        "sim",
        "--apps",
        "clock",
        "-n",
        "5",
        "--per-call",
        "3",
        "--out",
        "tasks.jsonl",
        "--no-cache",
    ])
    .expect_code(0);
    let tasks = lines(&sb.path("tasks.jsonl"));
    assert_eq!(tasks.len(), 5);
    let mut seen = std::collections::HashSet::new();
    for t in &tasks {
        assert_eq!((t["app"].as_str(), t["platform"].as_str(), t["env"].as_str()), (Some("Clock"), Some("mobile"), Some("sim")));
        let norm = t["instruction"].as_str().unwrap().to_lowercase().replace('.', "");
        assert!(seen.insert(norm), "a repeat was kept: {t}");
        assert!(!t["instruction"].as_str().unwrap().starts_with(char::is_numeric), "numbering stripped: {t}");
    }
    // Asking for more continues the file.
    let before = *calls.lock().unwrap();
    sb.run(&["-q", "flywheel", "tasks", "--model", &model, "--apps", "clock", "-n", "7", "--per-call", "3", "--out", "tasks.jsonl", "--no-cache"])
        .expect_code(0);
    assert_eq!(lines(&sb.path("tasks.jsonl"))[..5], tasks[..], "the first five are kept as they were");
    assert_eq!(lines(&sb.path("tasks.jsonl")).len(), 7);
    assert!(*calls.lock().unwrap() > before);

    // Running them: episodes end at terminate and are unscored, never failures.
    let agent = format!("qwen2.5-vl:{}", server.url("/v1"));
    let args = ["-q", "run", "--tasks-file", "tasks.jsonl", "--seeds", "1", "--agent", &agent, "--critics", "none", "--run-dir", "r", "--no-cache"];
    sb.run(&args).expect_code(0);
    let report = read_json(&sb.path("r/report.json"));
    assert_eq!(report["run"]["unscored"], 7);
    assert_eq!(report["run"]["finished"], 0);
    let g = &report["groups"][0];
    assert_eq!((g["episodes"].as_u64(), g["unscored"].as_u64(), g["successes"].as_u64()), (Some(0), Some(7), Some(0)));
    assert_eq!(g["steps"], 14, "their steps count in the step statistics");
    assert!(report["cells"].as_array().unwrap().iter().all(|c| c["status"] == "unscored" && c["score"].is_null() && c["success"] == false));
    let md = std::fs::read_to_string(sb.path("r/report.md")).unwrap();
    assert!(md.contains("7 unscored"), "{md}");
    let data = std::fs::read_to_string(sb.path("r/viewer/data/index.js")).unwrap();
    assert!(data.contains("\"unscored\""), "the viewer's data marks them");
    // Resuming finds nothing to do.
    let ends = |j: &[Value]| j.iter().filter(|e| e["event"] == "cell_end").count();
    assert_eq!(ends(&journal(&sb.path("r"))), 7);
    let again = sb.run(&args[1..]).expect_code(0);
    assert!(again.stdout.contains("(0 run now, 7 already done)"), "{}", again.stdout);
    assert_eq!(ends(&journal(&sb.path("r"))), 7, "nothing ran again");
    // The flywheel keeps them under +success (no score to fail).
    sb.run(&["-q", "flywheel", "filter", "r", "--policy", "steps+success", "--out", "fw"]).expect_code(0);
    assert_eq!(lines(&sb.path("fw/recorded/steps_success/llamafactory.jsonl")).len(), 14);
    // A task file naming an app the environment lacks is an error naming file, line and field.
    std::fs::write(
        sb.path("bad.jsonl"),
        "{\"id\": \"x\", \"app\": \"clock\", \"instruction\": \"Set an alarm\"}\n{\"id\": \"y\", \"app\": \"fax\", \"instruction\": \"Send a fax\"}\n",
    )
    .unwrap();
    let err = sb.run(&["-q", "run", "--tasks-file", "bad.jsonl", "--agent", &agent, "--run-dir", "r2"]);
    assert_ne!(err.code, 0);
    assert!(err.stderr.contains("bad.jsonl, line 2, field `app`") && err.stderr.contains("fax"), "{}", err.stderr);
}

#[test]
fn the_llamafactory_goldens_were_made_from_what_the_export_writes_now() {
    // trainer/tests/llamafactory_parity.rs checks precritic's token ids against LLaMA-Factory's on
    // these rows; this checks the rows are still what `flywheel filter` writes.
    let golden = read_json(&Path::new(env!("CARGO_MANIFEST_DIR")).join("trainer/tests/golden/llamafactory_sft.json"));
    let sb = Sandbox::new();
    let mut run: Vec<&str> = vec!["-q"];
    run.extend(golden["run"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()));
    run.push("r");
    sb.run(&run).expect_code(0);
    for format in ["ui-tars", "qwen2.5-vl"] {
        sb.run(&["-q", "flywheel", "filter", "r", "--format", format, "--out", format]).expect_code(0);
        let now = lines(&sb.path(&format!("{format}/recorded/steps/llamafactory.jsonl")));
        let bounds = &golden["config_bounds"][format];
        let then: Vec<&Value> =
            golden["cases"].as_array().unwrap().iter().filter(|c| c["format"] == format && &c["image_bounds"] == bounds).map(|c| &c["row"]).collect();
        assert_eq!(now.len(), then.len(), "{format}");
        for (a, b) in now.iter().zip(then) {
            assert_eq!(a, b, "{format}: the export changed since the goldens were made; re-run scripts/golden_llamafactory.py");
        }
    }
}

/// A loopback model server that is both an agent (opens Clock, then terminates with success) and
/// an outcome judge (`fake-judge`: completed when the last listed action is a successful
/// terminate). The judge's handler checks what an outcome critic must send.
fn agent_and_outcome_judge() -> Server {
    Server::start(move |r| {
        let body = r.json();
        let user = body["messages"].as_array().unwrap().iter().rev().find(|m| m["role"] == "user").unwrap().clone();
        let parts = user["content"].as_array().cloned().unwrap_or_default();
        let text: String = parts.iter().filter_map(|p| p["text"].as_str()).collect();
        let content = if body["model"] == "fake-judge" {
            assert!(text.contains("Verification: Has the task been completed? (Yes/No)"), "the outcome question: {text}");
            assert!(text.contains("Task: ") && text.contains("Actions executed ("), "{text}");
            let images = parts.iter().filter(|p| p["type"] == "image_url").count();
            assert!((1..=2).contains(&images), "screenshots=2 bounds the screens shown ({images})");
            assert_eq!(parts.last().unwrap()["type"], "text", "the screens come first, the text last");
            let last_step = text.lines().rfind(|l| l.starts_with("Step ")).unwrap_or("");
            let done = last_step.contains("terminate") && last_step.contains("success");
            format!("The final screen was checked.\nVerification: Has the task been completed? (Yes/No) {}", if done { "Yes" } else { "No" })
        } else if text.contains("current device): None") {
            "<tool_call>\n{\"name\": \"mobile_use\", \"arguments\": {\"action\": \"open\", \"text\": \"Clock\"}}\n</tool_call>".to_string()
        } else {
            "<tool_call>\n{\"name\": \"mobile_use\", \"arguments\": {\"action\": \"terminate\", \"status\": \"success\"}}\n</tool_call>".to_string()
        };
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": content}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 10, "completion_tokens": 5}}),
        )
    })
}

/// The last executed action of each finished episode of a run, by cell: (task, seed, critic).
fn last_actions(run: &Path) -> HashMap<(String, u64), Value> {
    let mut out = HashMap::new();
    for e in journal(run) {
        if e["event"] == "decision" && !e["action"].is_null() {
            out.insert((e["cell"]["task"].as_str().unwrap().to_string(), e["cell"]["seed"].as_u64().unwrap()), e["action"].clone());
        }
    }
    out
}

#[test]
fn outcome_critics_judge_scored_and_unscored_runs_and_the_filter_keeps_what_they_accept() {
    let server = agent_and_outcome_judge();
    let sb = Sandbox::new();
    // A scored simulator run (the scripted agent sometimes claims success wrongly) and an
    // instruction-only run nothing can score.
    sb.run(&["-q", "run", "--critics", "none", "--tasks", "contacts.*,clock.*", "--seeds", "2", "--run-dir", "scored"]).expect_code(0);
    std::fs::write(
        sb.path("tasks.jsonl"),
        "{\"id\": \"alarm-7\", \"app\": \"clock\", \"instruction\": \"Set an alarm for 7:00 AM\"}\n{\"id\": \"timer-5\", \"app\": \"clock\", \"instruction\": \"Start a 5 minute timer\"}\n",
    )
    .unwrap();
    let agent = format!("qwen2.5-vl:{}", server.url("/v1"));
    sb.run(&["-q", "run", "--tasks-file", "tasks.jsonl", "--seeds", "2", "--agent", &agent, "--critics", "none", "--run-dir", "unscored", "--no-cache"])
        .expect_code(0);

    let judge = format!("openai:fake-judge@{}(key_env=, screenshots=2)", server.url("/v1"));
    let err = sb.run(&["-q", "flywheel", "filter", "scored", "--policy", "all+judged-success", "--out", "fw0"]);
    assert_ne!(err.code, 0);
    assert!(err.stderr.contains("--outcome-critic"), "{}", err.stderr);
    let args =
        ["-q", "flywheel", "filter", "scored", "unscored", "--outcome-critic", &judge, "--policy", "all,all+judged-success", "--out", "fw", "--no-cache"];
    sb.run(&args).expect_code(0);
    let report = read_json(&sb.path("fw/report.json"));

    // Every finished episode judged once, with the answer the judge's rule gives.
    let slug = |run: &str| {
        let dir = sb.path(&format!("{run}/outcomes"));
        let f = std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.path()).find(|p| p.extension().is_some_and(|x| x == "jsonl")).unwrap();
        lines(&f)
    };
    let (scored, unscored) = (slug("scored"), slug("unscored"));
    let scored_report = read_json(&sb.path("scored/report.json"));
    let cells = scored_report["cells"].as_array().unwrap();
    assert_eq!(scored.len(), cells.len());
    assert_eq!(unscored.len(), 4);
    let actions = last_actions(&sb.path("scored"));
    let (mut tp, mut fp, mut tn, mut fn_) = (0, 0, 0, 0);
    for rec in &scored {
        let key = (rec["cell"]["task"].as_str().unwrap().to_string(), rec["cell"]["seed"].as_u64().unwrap());
        let a = &actions[&key];
        let claimed = a.to_string().contains("terminate") && a.to_string().contains("success");
        let completed = rec["judgement"]["completed"].as_bool().unwrap();
        assert_eq!(completed, claimed, "{key:?}: {a}");
        let cell = cells.iter().find(|c| c["task"] == key.0.as_str() && c["seed"] == key.1).unwrap();
        match (completed, cell["success"].as_bool().unwrap()) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, false) => tn += 1,
            (false, true) => fn_ += 1,
        }
        assert!(rec["score"].is_number() && rec["judgement"]["usage"]["calls"] == 1);
    }
    assert!(fp + tn > 0 && tp > 0, "the scored run has successes and failures ({tp} {fp} {tn} {fn_})");
    assert!(unscored.iter().all(|r| r["score"].is_null() && r["judgement"]["completed"] == true));

    // The report: the judge's confusion against the simulator's scores, and judged outcomes apart.
    let o = report["outcomes"].as_array().unwrap();
    let c = &o[0]["summary"]["against_scores"]["confusion"]["decided"];
    assert_eq!((c["tp"].as_u64(), c["fp"].as_u64(), c["tn"].as_u64(), c["fn"].as_u64()), (Some(tp), Some(fp), Some(tn), Some(fn_)));
    assert_eq!((o[1]["summary"]["unscored"].as_u64(), o[1]["summary"]["unscored_completed"].as_u64()), (Some(4), Some(4)));
    assert!(o[1]["summary"]["against_scores"].is_null());
    let md = std::fs::read_to_string(sb.path("fw/report.md")).unwrap();
    assert!(md.contains("## Outcome critic") && md.contains("4/4 judged completed"), "{md}");

    // The filter keeps exactly the episodes the judge accepted.
    let filter = |policy: &str| report["filters"].as_array().unwrap().iter().find(|f| f["policy"] == policy).unwrap().clone();
    let judged = filter("all+judged-success");
    let all = filter("all");
    assert_eq!(judged["episodes"]["total"], all["episodes"]["total"]);
    assert!(judged["episodes"]["kept"].as_u64().unwrap() <= tp + fp + 4);
    assert!(judged["episodes"]["kept"].as_u64().unwrap() < all["episodes"]["total"].as_u64().unwrap(), "the judge's Nos drop episodes");
    let kept: std::collections::HashSet<(String, String, u64)> = lines(&sb.path("fw/recorded/all_judged-success/llamafactory.jsonl"))
        .iter()
        .map(|s| {
            let p = &s["provenance"];
            (p["run"].as_str().unwrap().to_string(), p["task"].as_str().unwrap().to_string(), p["seed"].as_u64().unwrap())
        })
        .collect();
    assert!(!kept.is_empty());
    for (run, recs) in [("scored", &scored), ("unscored", &unscored)] {
        for rec in recs.iter() {
            let key = (run.to_string(), rec["cell"]["task"].as_str().unwrap().to_string(), rec["cell"]["seed"].as_u64().unwrap());
            if rec["judgement"]["completed"] == false {
                assert!(!kept.contains(&key), "{key:?} was judged not completed but kept");
            }
        }
    }
    assert!(kept.iter().any(|k| k.0 == "unscored"), "judged-completed unscored episodes are kept");

    // Resuming judges nothing again.
    let hits = server.hits();
    sb.run(&args).expect_code(0);
    assert_eq!(server.hits(), hits, "every episode was already judged");
    assert!(server.violations().is_empty(), "{:?}", server.violations());

    // `run --outcome-critic`: the run report shows the judged outcomes apart from the scores.
    sb.run(&[
        "-q",
        "run",
        "--tasks-file",
        "tasks.jsonl",
        "--seeds",
        "2",
        "--agent",
        &agent,
        "--critics",
        "none",
        "--run-dir",
        "unscored",
        "--no-cache",
        "--outcome-critic",
        "self-report",
    ])
    .expect_code(0);
    let run_md = std::fs::read_to_string(sb.path("unscored/report.md")).unwrap();
    assert!(run_md.contains("## Judged outcomes") && run_md.contains("4/4 judged completed"), "{run_md}");
    assert_eq!(read_json(&sb.path("unscored/report.json"))["outcomes"].as_array().map(Vec::len), Some(2), "both outcome critics' summaries");
}
