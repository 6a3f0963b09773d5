//! End-to-end: model-backed agents and critics through the real binary against a real
//! OpenAI-compatible HTTP server on loopback — usage and cost, p(Yes), the cache, errors, and keys
//! that never reach a file.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;
mod util;

use std::path::Path;

use serde_json::json;
use support::http_server::{Response, Server};
use util::{group, journal, read_json, Sandbox};

const SECRET: &str = "sk-precritic-test-SECRET-1234";

/// A fake model server: `fake-agent` opens an app, then terminates; `fake-critic` says Yes with
/// logprobs when asked; anything else is a 404.
fn fake_models(critic_status: u16) -> Server {
    Server::start(move |r| {
        assert_eq!(r.path, "/v1/chat/completions");
        assert_eq!(r.headers.get("authorization").map(String::as_str), Some(&*format!("Bearer {SECRET}")), "the key is sent");
        let body = r.json();
        let user = body["messages"].as_array().unwrap().iter().rev().find(|m| m["role"] == "user").unwrap().clone();
        let text: String = user["content"].as_array().unwrap().iter().filter_map(|p| p["text"].as_str()).collect();
        let system = body["messages"][0]["content"][0]["text"].as_str().unwrap_or("").to_string();
        let usage = json!({"prompt_tokens": 1500, "completion_tokens": 40});
        match body["model"].as_str() {
            Some("fake-agent") => {
                let mobile = system.contains("mobile_use");
                let call = match (mobile, text.contains("current device): None")) {
                    (true, true) => json!({"name": "mobile_use", "arguments": {"action": "open", "text": "Settings"}}),
                    (true, false) => json!({"name": "mobile_use", "arguments": {"action": "terminate", "status": "success"}}),
                    (false, true) => json!({"name": "computer_use", "arguments": {"action": "wait", "time": 1}}),
                    (false, false) => json!({"name": "computer_use", "arguments": {"action": "terminate", "status": "success"}}),
                };
                let content = format!("<tool_call>\n{call}\n</tool_call>");
                Response::json(200, &json!({"choices": [{"message": {"role": "assistant", "content": content}, "finish_reason": "stop"}], "usage": usage}))
            }
            Some("fake-critic") => {
                if critic_status != 200 {
                    return Response::json(critic_status, &json!({"error": {"message": "overloaded"}}));
                }
                // The screenshot comes first, the OS-Oracle prompt after it.
                assert_eq!(user["content"][0]["type"], "image_url");
                assert!(user["content"][0]["image_url"]["url"].as_str().unwrap().starts_with("data:image/jpeg;base64,"));
                assert!(text.contains("Verification: Does this action contribute to the completion of the task?"));
                let logprobs = body.get("logprobs").map(|_| {
                    json!({"content": [{"token": " Yes", "logprob": (0.75f64).ln(), "top_logprobs": [{"token": " Yes", "logprob": (0.75f64).ln()}, {"token": " No", "logprob": (0.25f64).ln()}]}]})
                });
                Response::json(
                    200,
                    &json!({"choices": [{"message": {"role": "assistant", "content": "It opens the right app.\nVerification: Does this action contribute to the completion of the task? (Yes/No) Yes"},
                    "finish_reason": "stop", "logprobs": logprobs}], "usage": usage}),
                )
            }
            _ => Response::json(404, &json!({"error": {"message": "model not found"}})),
        }
    })
}

fn files_under(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                files_under(&p, out);
            } else {
                out.push(p);
            }
        }
    }
}

#[test]
fn model_backed_run_with_usage_cost_cache_and_no_leaked_keys() {
    let server = fake_models(200);
    let sb = Sandbox::new();
    std::fs::write(
        sb.path("precritic.toml"),
        "[prices.\"fake-critic\"]\ninput_per_mtok = 2.0\noutput_per_mtok = 8.0\n[prices.\"fake-agent\"]\ninput_per_mtok = 1.0\noutput_per_mtok = 1.0\n",
    )
    .unwrap();
    let url = server.url("/v1");
    let agent = format!("openai:fake-agent@{url}(key_env=PRECRITIC_TEST_KEY)");
    let critic = format!("openai:fake-critic@{url}(key_env=PRECRITIC_TEST_KEY, logprobs=5)");
    let run = |dir: &str| {
        let mut c = sb.command(&[
            "run",
            "--tasks",
            "settings.dark_theme,files.trash",
            "--seeds",
            "1",
            "--agent",
            &agent,
            "--critics",
            &format!("none,{critic}"),
            "-q",
            "--run-dir",
            dir,
        ]);
        c.env("PRECRITIC_TEST_KEY", SECRET).env("PRECRITIC_CACHE_DIR", sb.path("cache"));
        let o = c.output().unwrap();
        assert_eq!(o.status.code(), Some(0), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    };
    run("r1");
    let hits = server.hits();
    assert!(hits >= 6, "agent and critic calls reached the server ({hits})");
    let report = read_json(&sb.path("r1/report.json"));
    let g = group(&report, &critic);
    assert!(g["usage"]["critic"]["calls"].as_u64().unwrap() >= 2);
    assert_eq!(g["usage"]["critic"]["input_tokens"].as_u64().unwrap() % 1500, 0);
    let critic_cost = g["usage"]["critic"]["cost_usd"].as_f64().unwrap();
    let calls = g["usage"]["critic"]["calls"].as_f64().unwrap();
    assert!((critic_cost - calls * (1500.0 * 2.0 + 40.0 * 8.0) / 1e6).abs() < 1e-9, "cost from the price table: {critic_cost}");
    // Agent calls the cells of one (task, seed) share are paid once, by whichever cell asked first
    // (the others wait and read the cache), so agent cost is checked over the run.
    assert!(report["run"]["spent"]["agent"]["cost_usd"].as_f64().unwrap() > 0.0, "agent cost is reported separately");
    let agent_calls: u64 = report["groups"].as_array().unwrap().iter().map(|g| g["usage"]["agent"]["calls"].as_u64().unwrap()).sum();
    let agent_cached: u64 = report["groups"].as_array().unwrap().iter().map(|g| g["usage"]["agent"]["cached_calls"].as_u64().unwrap()).sum();
    assert!(agent_cached >= 1 && agent_calls >= 1, "the two critics' cells shared their agent's first calls ({agent_calls} paid, {agent_cached} shared)");
    assert!(g["cost_per_step"]["critic"].as_f64().unwrap() > 0.0);
    let p_yes: Vec<f64> = journal(&sb.path("r1"))
        .iter()
        .filter(|e| e["event"] == "attempt" && e["cell"]["critic"] == critic.as_str())
        .filter_map(|e| e["critique"]["p_yes"].as_f64())
        .collect();
    assert!(!p_yes.is_empty() && p_yes.iter().all(|p| (p - 0.75).abs() < 1e-9), "p(Yes) from the logprobs: {p_yes:?}");

    // The same command into another directory is answered by the cache.
    run("r2");
    assert_eq!(server.hits(), hits, "a second identical run made no request");
    let r2 = read_json(&sb.path("r2/report.json"));
    let g2 = group(&r2, &critic);
    assert_eq!(g2["usage"]["critic"]["calls"], 0);
    assert!(g2["usage"]["critic"]["cached_calls"].as_u64().unwrap() >= 2);
    assert_eq!(util::outcomes(&report), util::outcomes(&r2));

    let stats = sb.command(&["cache", "stats", "--json", "--dir", sb.path("cache").to_str().unwrap()]).output().unwrap();
    let stats: serde_json::Value = serde_json::from_slice(&stats.stdout).unwrap();
    assert_eq!(stats["entries"].as_u64().unwrap() as usize, hits);

    // The key appears in no file precritic wrote.
    let mut files = vec![];
    files_under(sb.dir.path(), &mut files);
    assert!(files.len() > 10);
    for f in files {
        let bytes = std::fs::read(&f).unwrap();
        assert!(!bytes.windows(SECRET.len()).any(|w| w == SECRET.as_bytes()), "the API key leaked into {}", f.display());
    }
    let manifest = read_json(&sb.path("r1/manifest.json"));
    let specs = |role: &str| -> Vec<String> { manifest[role].as_array().unwrap().iter().map(|c| c["spec"].as_str().unwrap().to_string()).collect() };
    assert_eq!(specs("critics"), vec!["none".to_string(), critic.clone()], "the manifest records the critics by the specs that rebuild them");
    assert_eq!(specs("agents"), vec![agent.clone()]);
    assert!(critic.contains("key_env=PRECRITIC_TEST_KEY"), "a spec names the key's variable, never the key");
}

#[test]
fn a_failing_critic_errors_its_episodes_and_records_the_cause_on_the_attempt() {
    let server = fake_models(500);
    let sb = Sandbox::new();
    let url = server.url("/v1");
    let critic = format!("openai:fake-critic@{url}(key_env=PRECRITIC_TEST_KEY, retries=1)");
    let mut c = sb.command(&[
        "run",
        "--tasks",
        "settings.dark_theme",
        "--seeds",
        "1",
        "--agent",
        &format!("openai:fake-agent@{url}(key_env=PRECRITIC_TEST_KEY)"),
        "--critics",
        &format!("none,{critic}"),
        "-q",
        "--run-dir",
        "r",
        "--no-cache",
    ]);
    c.env("PRECRITIC_TEST_KEY", SECRET);
    let o = c.output().unwrap();
    assert_eq!(o.status.code(), Some(1), "episodes errored: {}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("1 episode(s) errored"));
    let report = read_json(&sb.path("r/report.json"));
    assert_eq!(report["run"]["errored"], 1);
    assert_eq!(group(&report, "none")["episodes"], 1, "the other cell finished");
    let failed: Vec<serde_json::Value> = journal(&sb.path("r")).into_iter().filter(|e| e["event"] == "attempt" && e["decision"] == "errored").collect();
    assert_eq!(failed.len(), 1);
    assert_eq!(failed[0]["error"]["class"], "transient");
    assert!(failed[0]["error"]["message"].as_str().unwrap().contains("server error 500: overloaded"));
}

/// The faults of a flaky OpenAI-compatible server, in the order it serves them, with the kind
/// precritic must record for each.
const FAULTS: &[(&str, &str)] = &[
    ("429 with Retry-After", "rate_limited"),
    ("500", "server_error"),
    ("503", "server_error"),
    ("connection reset", "connection"),
    ("hang past the timeout", "timeout"),
    ("200, JSON cut short with the connection", "connection"),
    ("200, complete but truncated JSON", "malformed_json"),
    ("200, an HTML gateway page", "not_json"),
];

/// A critic server where one request in four fails, cycling through [`FAULTS`]; it counts what it
/// served.
/// What the flaky server served: the successful answers and the faults' kinds.
type Served = std::sync::Arc<std::sync::Mutex<(u64, Vec<&'static str>)>>;

fn flaky_critic() -> (Server, Served) {
    let served = std::sync::Arc::new(std::sync::Mutex::new((0u64, Vec::new())));
    let log = served.clone();
    let n = std::sync::atomic::AtomicUsize::new(0);
    let server = Server::start(move |r| {
        assert_eq!(r.path, "/v1/chat/completions");
        let i = n.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let ok = Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": "Fine.\nVerification: Does this action contribute to the completion of the task? (Yes/No) Yes"},
            "finish_reason": "stop"}], "usage": {"prompt_tokens": 1500, "completion_tokens": 40}}),
        );
        if i % 4 != 3 {
            log.lock().unwrap().0 += 1;
            return ok;
        }
        let (what, kind) = FAULTS[(i / 4) % FAULTS.len()];
        log.lock().unwrap().1.push(kind);
        match what {
            "429 with Retry-After" => Response::json(429, &json!({"error": {"message": "slow down"}})).with_header("retry-after", "1"),
            "500" => Response::json(500, &json!({"error": {"message": "boom"}})),
            "503" => Response::raw(503, "text/plain", "unavailable"),
            "connection reset" => Response::reset(),
            "hang past the timeout" => Response::hang(),
            "200, JSON cut short with the connection" => ok.cut_at(30),
            "200, complete but truncated JSON" => Response::raw(200, "application/json", "{\"choices\": [{\"message\": {\"role\": \"assis"),
            _ => Response::raw(200, "text/html", "<html><body><h1>502 Bad Gateway</h1></body></html>"),
        }
    });
    (server, served)
}

#[test]
fn a_flaky_critic_server_loses_no_episode_and_every_fault_is_on_its_attempt() {
    let (server, served) = flaky_critic();
    let sb = Sandbox::new();
    std::fs::write(sb.path("precritic.toml"), "[retry]\nbackoff_base_s = 0.01\nbackoff_max_s = 0.05\n").unwrap();
    // The timeout only has to outlast a loaded machine's slowest honest answer: the hang is the
    // one fault that waits for it.
    let critic = format!("openai:flaky@{}(key_env=, timeout=4, retries=4, concurrency=4)", server.url("/v1"));
    let out = sb.run(&["run", "--tasks", "settings.*", "--seeds", "1", "--critics", &critic, "-q", "--run-dir", "r", "--no-cache"]);
    let out = out.expect_code(0);
    let report = read_json(&sb.path("r/report.json"));
    assert_eq!(report["run"]["errored"], 0, "{}", out.stderr);
    let (successes, faults) = served.lock().unwrap().clone();
    assert!(faults.len() >= FAULTS.len(), "every kind of fault was served ({} faults)", faults.len());
    // Every fault is on the attempt it hit, by kind.
    let mut want: std::collections::BTreeMap<&str, u64> = std::collections::BTreeMap::new();
    for k in &faults {
        *want.entry(k).or_default() += 1;
    }
    let mut seen: std::collections::BTreeMap<String, u64> = std::collections::BTreeMap::new();
    let mut calls = 0;
    for ev in journal(&sb.path("r")).iter().filter(|e| e["event"] == "attempt") {
        let critique = &ev["critique"];
        calls += critique["usage"]["calls"].as_u64().unwrap_or(0);
        for f in critique["faults"].as_array().into_iter().flatten() {
            *seen.entry(f["kind"].as_str().unwrap().to_string()).or_default() += 1;
        }
    }
    let want: std::collections::BTreeMap<String, u64> = want.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    eprintln!("flaky critic: {} episodes, {} errored, {successes} answers, faults {want:?}", report["run"]["finished"], report["run"]["errored"]);
    assert_eq!(seen, want, "faults recorded on the attempts, by kind");
    assert_eq!(report["run"]["faults"], serde_json::to_value(&want).unwrap(), "and counted in the report");
    // The tokens of every completed call are counted, and only those.
    assert_eq!(calls, successes, "one completed call per judged attempt");
    assert_eq!(report["run"]["spent"]["critic"]["input_tokens"].as_u64().unwrap(), 1500 * successes);
    assert!(std::fs::read_to_string(sb.path("r/report.md")).unwrap().contains("Failed tries of model calls"));
}

#[test]
fn under_accept_a_critic_that_never_answers_does_not_stop_the_run() {
    // Nothing listens on this port: every call fails for good.
    let sb = Sandbox::new();
    std::fs::write(sb.path("precritic.toml"), "[retry]\nbackoff_base_s = 0.01\nbackoff_max_s = 0.02\n").unwrap();
    let critic = "openai:gone@http://127.0.0.1:9/v1(key_env=, timeout=1, retries=1)";
    let base = ["run", "--tasks", "settings.dark_theme", "--seeds", "1", "--critics", critic, "-q", "--no-cache"];
    let errored = sb.run(&[&base[..], &["--run-dir", "e"]].concat());
    assert_eq!(errored.code, 1, "the default policy errors the episode: {}", errored.stderr);
    sb.run(&[&base[..], &["--run-dir", "a", "--on-critic-error", "accept"]].concat()).expect_code(0);
    let report = read_json(&sb.path("a/report.json"));
    assert_eq!(report["run"]["errored"], 0);
    let g = group(&report, critic);
    assert!(g["critic_failures"].as_u64().unwrap() >= 1 && g["judged"] == 0, "{g}");
    let attempts: Vec<serde_json::Value> = journal(&sb.path("a")).into_iter().filter(|e| e["event"] == "attempt").collect();
    assert!(
        !attempts.is_empty() && attempts.iter().all(|a| a["decision"] == "accepted" && a["error"]["faults"].as_array().is_some_and(|f| f.len() == 2)),
        "{attempts:?}"
    );
    // Resuming with another policy is refused: the cells would not be comparable.
    let other = sb.run(&[&base[..], &["--run-dir", "a", "--on-critic-error", "reject"]].concat());
    assert_eq!(other.code, 2);
    assert!(other.stderr.contains("critic-error policy"), "{}", other.stderr);
}

#[test]
fn missing_keys_stop_before_any_work() {
    let sb = Sandbox::new();
    let out = sb.command(&["run", "--critics", "none,gpt-4o", "--run-dir", "r"]).env_remove("OPENAI_API_KEY").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("OPENAI_API_KEY is not set"), "{stderr}");
    assert!(!sb.path("r").exists());
    let out = sb.run(&["run", "--critics", "os-oracle", "--run-dir", "r"]);
    assert_eq!(out.code, 2);
    assert!(out.stderr.contains("needs the URL of your server"), "{}", out.stderr);
}

#[test]
fn inspect_commands() {
    let sb = Sandbox::new();
    let out = sb.run(&["inspect", "resize", "1078", "1920", "--max-pixels", "12845056"]).expect_code(0);
    assert!(out.stdout.contains("1078x1920 -> 1064x1932"), "{}", out.stdout);
    let out =
        sb.run(&["inspect", "parse", "--format", "ui-tars", "--width", "1920", "--height", "1080", "Action: click(start_box='(966,546)')"]).expect_code(0);
    let v: serde_json::Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(v["screen_target"], json!([960.0, 540.0]));
    let out = sb
        .run(&[
            "inspect",
            "parse",
            "--format",
            "qwen2.5-vl",
            "--width",
            "1080",
            "--height",
            "2400",
            "--platform",
            "mobile",
            "<tool_call>{\"name\": \"mobile_use\", \"arguments\": {\"action\": \"click\", \"coordinate\": [546, 1204]}}</tool_call>",
        ])
        .expect_code(0);
    let v: serde_json::Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(v["screen_target"], json!([540.0, 1200.0]));
    let bad = sb.run(&["inspect", "parse", "--format", "ui-tars", "--width", "10", "--height", "10", "no action"]);
    assert_eq!(bad.code, 2);
    let out = sb.run(&["inspect", "prompt", "--critic", "os-oracle:http://127.0.0.1:9/v1", "--task", "files.trash"]).expect_code(0);
    assert!(out.stdout.contains("===== System\nYou are a helpful assistant."));
    assert!(out.stdout.contains("[image image/jpeg 1876x1036"), "desktop screenshots are smart-resized for the critic: {}", &out.stdout[..400]);
    assert!(out.stdout.contains("The screen's resolution is 1876x1036."));
    let out = sb.run(&["inspect", "prompt", "--critic", "rules"]).expect_code(0);
    assert!(out.stdout.contains("sends no prompt"));
}
