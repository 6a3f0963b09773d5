//! End-to-end: `precritic bench run|score|make` and `precritic replay` through the real binary —
//! the shipped benchmark with offline critics, an API critic against a real HTTP server killed
//! mid-run and resumed, failed rows, bad input, benchmarks made from runs, replays.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;
mod util;

use std::collections::HashSet;
use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use support::http_server::{Response, Server};
use util::{read_json, Sandbox};

const KEY: &str = "sk-bench-test-key";

fn shipped() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/sim")
}

fn lines(p: &Path) -> Vec<Value> {
    std::fs::read_to_string(p).unwrap().lines().filter(|l| !l.trim().is_empty()).map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// A benchmark of the first `n` rows of each file of the shipped one, images included.
fn small_bench(sb: &Sandbox, name: &str, n: usize) -> std::path::PathBuf {
    let out = sb.path(name);
    for file in ["mobile.jsonl", "desktop.jsonl", "web.jsonl"] {
        let text = std::fs::read_to_string(shipped().join(file)).unwrap();
        let mut kept = String::new();
        for line in text.lines().take(n) {
            let row: Value = serde_json::from_str(line).unwrap();
            let img = row["image"].as_str().unwrap();
            let dest = out.join(img);
            std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
            std::fs::copy(shipped().join(img), &dest).unwrap();
            kept.push_str(line);
            kept.push('\n');
        }
        std::fs::write(out.join(file), kept).unwrap();
    }
    out
}

fn scores_of<'a>(v: &'a Value, critic: &str) -> &'a Value {
    v["critics"].as_array().unwrap().iter().find(|c| c["critic"] == critic).unwrap_or_else(|| panic!("no scores for {critic}"))
}

#[test]
fn the_shipped_bench_runs_offline_critics_side_by_side_and_scores_them() {
    let sb = Sandbox::new();
    let ran = sb.run(&["bench", "run", "--out", "o", "--json", "-q"]).expect_code(0);
    let v: Value = serde_json::from_str(&ran.stdout).unwrap();
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3, "none, rules, oracle by default");
    for r in runs {
        assert_eq!(r["rows"], 300);
        assert_eq!(r["judged"], 300);
    }
    let scores = &v["scores"];
    let acc = |c: &str| scores_of(scores, c)["overall"]["confusion"].clone();
    assert_eq!(acc("oracle"), json!({"tp": 150, "fp": 0, "tn": 150, "fn": 0}), "the oracle reads the gold labels");
    assert_eq!(acc("none"), json!({"tp": 150, "fp": 150, "tn": 0, "fn": 0}), "no critic accepts everything; the bench is balanced");
    let rules = scores_of(scores, "rules");
    let rules_acc = rules["overall"]["confusion"]["tn"].as_u64().unwrap();
    assert!(rules_acc > 0 && rules_acc < 150, "rules catches some mistakes but not all: {rules_acc}");
    let b = &rules["bootstrap"];
    assert!(b["accuracy"]["lo"].as_f64().unwrap() < b["accuracy"]["hi"].as_f64().unwrap());
    assert!(!rules["by_action_type"].as_array().unwrap().is_empty() && !rules["by_source"].as_array().unwrap().is_empty());
    assert_eq!(rules["by_error_type"].as_array().unwrap().len(), 6, "correct, the four types, other");
    let cmp = scores["comparisons"].as_array().unwrap();
    assert_eq!(cmp.len(), 3, "each pair of the three critics");
    let none_vs_oracle = cmp.iter().find(|c| c["first"] == "none" && c["second"] == "oracle").unwrap();
    assert_eq!(none_vs_oracle["matched"], 300);
    assert_eq!(none_vs_oracle["counts"]["only_second"], 150);
    assert!(none_vs_oracle["mcnemar_p"].as_f64().unwrap() < 1e-30);

    // Output rows: OS-Oracle's fields first and in its order, then precritic's.
    let rows = lines(&sb.path("o/rules/critic_merged.jsonl"));
    assert_eq!(rows.len(), 300);
    let keys: Vec<&String> = rows[0].as_object().unwrap().keys().take(11).collect();
    let upstream = [
        "episode_id",
        "domain",
        "critic_messages",
        "critic_output",
        "orig_prediction",
        "answer",
        "image_width",
        "image_height",
        "resized_image_width",
        "resized_image_height",
        "pred_label",
    ];
    assert_eq!(keys, upstream.iter().collect::<Vec<_>>());
    assert!(!rows.is_empty() && rows.iter().all(|r| r["source"]["file"].is_string() && r["source"]["line"].is_u64()));

    // Scoring the outputs again, in cal_acc.py's format, pooled over a glob.
    let again = sb.run(&["bench", "score", "o/*/critic_merged.jsonl", "--format", "cal-acc"]).expect_code(0);
    assert!(again.stdout.contains("Files Scanned: 3"), "{}", again.stdout);
    assert!(again.stdout.contains("Total (with gold): 900 | Counted in confusion: 900"));

    // The same command again resumes: nothing left to judge.
    let ran = sb.run(&["bench", "run", "--out", "o", "-q"]).expect_code(0);
    assert!(ran.stdout.contains("300 rows: 0 judged now, 300 done before"), "{}", ran.stdout);
    assert_eq!(lines(&sb.path("o/rules/critic_merged.jsonl")).len(), 300);
}

/// An OpenAI-compatible critic that answers after `delay`, Yes for rows whose action is a click,
/// No otherwise, or fails with 500 when `fail` is set.
fn critic_server(delay: Duration, fail: bool) -> Server {
    Server::start(move |r| {
        if fail {
            return Response::json(500, &json!({"error": {"message": "overloaded"}}));
        }
        let body = r.json();
        let text: String = body["messages"][1]["content"].as_array().unwrap().iter().filter_map(|p| p["text"].as_str()).collect();
        let verdict = if text.contains("\"click\"") || text.contains("\"left_click\"") { "Yes" } else { "No" };
        let content = format!("The action is relevant.\nVerification: Does this action contribute to the completion of the task? (Yes/No) {verdict}");
        Response::json(200, &json!({"choices": [{"message": {"role": "assistant", "content": content}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 1200, "completion_tokens": 30}}))
            .after(delay)
    })
}

#[test]
fn a_killed_bench_run_resumes_without_duplicates_or_losses() {
    let sb = Sandbox::new();
    let data = small_bench(&sb, "data", 20);
    let server = critic_server(Duration::from_millis(120), false);
    let critic = format!("openai:fake-critic@{}(key_env=PRECRITIC_TEST_KEY)", server.url("/v1"));
    let args = ["bench", "run", "--data", data.to_str().unwrap(), "--critics", &critic, "--out", "o", "--jobs", "2", "--no-cache", "-q"];
    let out = sb.path("o/").join(harness::spec::slug(&critic)).join("critic_merged.jsonl");

    let mut child = sb.command(&args).env("PRECRITIC_TEST_KEY", KEY).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let done = std::fs::read_to_string(&out).map(|t| t.lines().count()).unwrap_or(0);
        if done >= 10 {
            break;
        }
        assert!(Instant::now() < deadline, "the bench run did not progress");
        assert!(child.try_wait().unwrap().is_none(), "the run finished before it could be killed");
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = lines(&out).len();
    assert!((10..60).contains(&before), "killed mid-run after {before} rows");

    let o = sb.command(&args).env("PRECRITIC_TEST_KEY", KEY).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains(&format!("60 rows: {} judged now, {before} done before", 60 - before)), "{stdout}");
    let rows = lines(&out);
    assert_eq!(rows.len(), 60, "every row exactly once");
    let keys: HashSet<String> = rows.iter().map(|r| r["source"].to_string()).collect();
    assert_eq!(keys.len(), 60, "no duplicates");
    // What the critic saw: OS-Oracle's messages, with the image path and the unified prompt.
    let r = &rows[0];
    assert_eq!(r["critic_messages"][0]["content"][0]["text"], "You are a helpful assistant.");
    assert_eq!(r["critic_messages"][1]["content"][0]["type"], "image");
    assert!(r["critic_messages"][1]["content"][0]["image"].as_str().unwrap().ends_with(".png"));
    assert!(r["critic_messages"][1]["content"][1]["text"].as_str().unwrap().contains("Current Action:\n{\"name\": "));
    assert_eq!(r["usage"]["input_tokens"], 1200);
    // No key in any file.
    for f in [out.clone(), sb.path("o/bench-run.json")] {
        assert!(!std::fs::read_to_string(&f).unwrap().contains(KEY));
    }
}

#[test]
fn failed_rows_are_recorded_counted_and_retried() {
    let sb = Sandbox::new();
    let data = small_bench(&sb, "data", 2);
    let failing = critic_server(Duration::ZERO, true);
    let spec = |url: &str| format!("openai:fake-critic@{url}(key_env=PRECRITIC_TEST_KEY, retries=0)");
    let critic = spec(&failing.url("/v1"));
    let dir = harness::spec::slug(&critic);
    let o = sb
        .command(&["bench", "run", "--data", "data", "--critics", &critic, "--out", "o", "--no-cache", "-q", "--json"])
        .env("PRECRITIC_TEST_KEY", KEY)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "failed rows make the exit status 1");
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["runs"][0]["failed"], 6);
    let failed = lines(&sb.path(&format!("o/{dir}/failed-rows.ndjson")));
    assert_eq!(failed.len(), 6);
    assert!(failed[0]["error"]["message"].as_str().unwrap().contains("500"));
    let lax = sb.run(&["bench", "score", &format!("o/{dir}"), "--json"]).expect_code(0);
    let lax: Value = serde_json::from_str(&lax.stdout).unwrap();
    assert_eq!(lax["critics"][0]["overall"]["failed"], 6);
    assert_eq!(lax["critics"][0]["overall"]["total_with_gold"], 0);
    let strict = sb.run(&["bench", "score", &format!("o/{dir}"), "--json", "--strict"]).expect_code(0);
    let strict: Value = serde_json::from_str(&strict.stdout).unwrap();
    assert_eq!(strict["critics"][0]["overall"]["invalid"], 6, "strict: failed rows are invalid-as-error");
    drop(data);
}

#[test]
fn bad_benchmark_rows_are_named_and_change_nothing_or_are_skipped_by_policy() {
    let sb = Sandbox::new();
    let data = small_bench(&sb, "data", 4);
    let mobile = data.join("mobile.jsonl");
    let mut rows: Vec<Value> = lines(&mobile);
    rows[2].as_object_mut().unwrap().remove("current_action");
    rows[3]["image"] = json!("images/missing.png");
    std::fs::write(&mobile, rows.iter().map(|r| format!("{r}\n")).collect::<String>()).unwrap();
    let ran = sb.run(&["bench", "run", "--data", "data", "--out", "o", "--critics", "rules", "-q"]).expect_code(2);
    assert!(ran.stderr.contains("mobile.jsonl, line 3, field `current_action`: missing"), "{}", ran.stderr);
    assert!(!sb.path("o").exists(), "nothing is written before the input is valid");
    let ran = sb.run(&["bench", "run", "--data", "data", "--out", "o", "--critics", "rules", "-q", "--on-bad-row", "skip"]).expect_code(0);
    assert!(ran.stderr.contains("2 bad rows skipped"), "{}", ran.stderr);
    assert!(ran.stderr.contains("line 4, field `image`"), "{}", ran.stderr);
    assert_eq!(lines(&sb.path("o/rules/critic_merged.jsonl")).len(), 10);
}

#[test]
fn bench_make_turns_a_run_into_a_balanced_benchmark_and_replay_rejudges_it() {
    let sb = Sandbox::new();
    sb.run(&["run", "--tasks", "contacts.*,files.*,shop.*", "--seeds", "3", "--critics", "none,rules", "--run-dir", "r", "-q"]).expect_code(0);
    let made = sb.run(&["bench", "make", "--from-run", "r", "--out", "b", "--per-platform", "20", "--json"]).expect_code(0);
    let summary: Value = serde_json::from_str(&made.stdout).unwrap();
    for (platform, rows) in summary["platforms"].as_object().unwrap() {
        let negatives: u64 = rows["negatives"].as_object().unwrap().values().map(|n| n.as_u64().unwrap()).sum();
        assert_eq!(rows["positives"].as_u64().unwrap(), negatives, "{platform} is balanced");
        assert!(negatives > 0);
    }
    let ran = sb.run(&["bench", "run", "--data", "b", "--out", "o", "--critics", "oracle", "--json", "-q"]).expect_code(0);
    let v: Value = serde_json::from_str(&ran.stdout).unwrap();
    let oracle = scores_of(&v["scores"], "oracle");
    assert_eq!(oracle["overall"]["metrics"]["accuracy"], 1.0);
    let c = &oracle["overall"]["confusion"];
    assert_eq!(c["fp"].as_u64().unwrap() + c["fn"].as_u64().unwrap(), 0, "the oracle agrees with the labels the bench was made from");
    // Making into the same (now non-empty) directory is refused.
    let again = sb.run(&["bench", "make", "--from-run", "r", "--out", "b"]).expect_code(2);
    assert!(again.stderr.contains("not empty"), "{}", again.stderr);

    // Replay the run's proposals with the oracle: it rejects exactly the labelled mistakes.
    let rep = sb.run(&["replay", "r", "--critic", "oracle", "--json", "-q"]).expect_code(0);
    let s: Value = serde_json::from_str(&rep.stdout).unwrap();
    let s = &s[0];
    let judged = s["judged"].as_u64().unwrap();
    assert!(judged > 20);
    let conf = &s["against_labels"]["confusion"];
    assert_eq!(conf["fp"].as_u64().unwrap() + conf["fn"].as_u64().unwrap(), 0, "{s}");
    let vs_none = s["versus"].as_array().unwrap().iter().find(|v| v["original"] == "none").unwrap();
    assert_eq!(vs_none["removed_rejections"], 0, "none rejected nothing");
    assert_eq!(vs_none["added_rejections"], vs_none["replay_against_labels"]["confusion"]["tp"]);
    assert_eq!(lines(&sb.path("r/replays/oracle.jsonl")).len() as u64, judged);
    // Replaying again judges nothing new.
    let rep = sb.run(&["replay", "r", "--critic", "oracle", "--json", "-q"]).expect_code(0);
    let again: Value = serde_json::from_str(&rep.stdout).unwrap();
    assert_eq!(again[0]["judged"].as_u64().unwrap(), judged);
    assert_eq!(lines(&sb.path("r/replays/oracle.jsonl")).len() as u64, judged, "no duplicates");
    assert!(sb.path("r/replays/oracle.summary.json").exists());
    let _ = read_json(&sb.path("r/replays/oracle.summary.json"));
}

/// GUI-Critic-R1's statistic.py output for a file of test.py outputs, as the golden script
/// recorded it by running their code (`critics/tests/golden/gui_critic.json`).
#[test]
fn gui_critic_test_outputs_score_as_statistic_py_prints_them() {
    let golden = read_json(&Path::new(env!("CARGO_MANIFEST_DIR")).join("critics/tests/golden/gui_critic.json"));
    let runs = golden["runs"].as_array().unwrap();
    let sb = Sandbox::new();
    // statistic.py prints a suggestion score only for rows judged already (the golden's judge was
    // a stand-in), so the runs whose rows carry one.
    let judged: Vec<&Value> = runs.iter().filter(|r| r["crashed"].is_null() && r["rows"][0].get("suggestion_score").is_some()).collect();
    assert!(!judged.is_empty());
    for (k, run) in judged.into_iter().enumerate() {
        let file = format!("out{k}/gui_i_output.jsonl");
        std::fs::create_dir_all(sb.path(&format!("out{k}"))).unwrap();
        let body: String = run["rows"].as_array().unwrap().iter().map(|r| format!("{r}\n")).collect();
        std::fs::write(sb.path(&file), body).unwrap();
        let printed = sb.run(&["bench", "score", &file, "--benchmark", "gui-critic-test", "--format", "statistic"]).expect_code(0);
        assert_eq!(printed.stdout, run["stdout"].as_str().unwrap(), "{}", run["name"]);
        let table = sb.run(&["bench", "score", &file, "--benchmark", "gui-critic-test"]).expect_code(0);
        assert!(table.stdout.contains("| GUI-I |") && table.stdout.contains("95% CI"), "{}", table.stdout);
    }
    // A row without a label is named by file, line and field.
    std::fs::write(sb.path("bad_output.jsonl"), "{\"critic_result\": \"Correct\"}\n").unwrap();
    let bad = sb.run(&["bench", "score", "bad_output.jsonl", "--benchmark", "gui-critic-test"]);
    assert_ne!(bad.code, 0);
    assert!(bad.stderr.contains("bad_output.jsonl") && bad.stderr.contains("line 1") && bad.stderr.contains("solution"), "{}", bad.stderr);
}

/// GUI-Critic-Test's real rows (`../shared/reference/datasets/gui-critic-test`, a dozen of each
/// subset, GUI-S's chosen where the image's folder contradicts the label) through `bench run`:
/// a GUI-Critic-R1 server on loopback gets test.py's messages (its system prompt, the row's
/// `problem` verbatim, then the screenshot) and answers in GUI-Critic-R1's format; the outputs are
/// test.py's, resumable, and scored from `solution` alone. The screenshots are not released: the
/// test draws plausible ones (AMEX and GUI-Odyssey phones 1080x2400, GUIAct pages 1280x720).
#[test]
#[cfg_attr(shared_absent, ignore = "needs ../shared/reference/datasets (absent when built; after adding it, touch build.rs)")]
fn gui_critic_test_rows_are_judged_as_test_py_judges_them() {
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/datasets/gui-critic-test");
    if !source.is_dir() {
        assert!(std::env::var_os("CI").is_none(), "{} is absent under CI", source.display());
        eprintln!("SKIPPED: {} is absent", source.display());
        return;
    }
    let sb = Sandbox::new();
    std::fs::create_dir_all(sb.path("gct")).unwrap();
    let mut kept: Vec<Value> = Vec::new();
    for (file, size) in [("gui_i.jsonl", (1080, 2400)), ("gui_s.jsonl", (1080, 2400)), ("gui_web.jsonl", (1280, 720))] {
        let text = std::fs::read_to_string(source.join(file)).unwrap();
        let rows: Vec<Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        let gold = |r: &Value| !r["solution"].as_str().unwrap().contains("Incorrect");
        let folder_says_correct = |r: &Value| r["images"][0].as_str().unwrap().contains("/correct/");
        let picked: Vec<Value> = if file == "gui_s.jsonl" {
            rows.iter().filter(|r| folder_says_correct(r) != gold(r)).take(12).cloned().collect()
        } else {
            rows.iter().take(12).cloned().collect()
        };
        assert_eq!(picked.len(), 12, "{file}");
        let body: String = picked.iter().map(|r| format!("{}\n", serde_json::to_string(r).unwrap())).collect();
        std::fs::write(sb.path("gct").join(file), body).unwrap();
        for r in &picked {
            let path = sb.path("images").join(r["images"][0].as_str().unwrap());
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            image::RgbImage::from_pixel(size.0, size.1, image::Rgb([200, 210, 220])).save(&path).unwrap();
        }
        kept.extend(picked);
    }
    // GUI-R1's answer: Incorrect when the decision is a swipe or scroll, Correct otherwise.
    let problems: Vec<String> = kept.iter().map(|r| r["problem"].as_str().unwrap().to_string()).collect();
    let server = Server::start(move |r| {
        let body = r.json();
        assert_eq!(body["messages"][0]["role"], "system");
        assert_eq!(body["messages"][0]["content"][0]["text"], "You are a helpful critic agent for GUI operation.");
        let content = body["messages"][1]["content"].as_array().unwrap();
        let text = content[0]["text"].as_str().unwrap();
        assert!(problems.iter().any(|p| p == text), "the row's problem goes verbatim");
        assert!(content[1]["image_url"]["url"].as_str().unwrap().starts_with("data:image/png;base64,"), "then the screenshot");
        assert_eq!(body["max_tokens"], 2048);
        let decision = text.split("3. Decision:").nth(1).unwrap_or("").split("4. Image").next().unwrap_or("");
        let score = if body["model"] == "always-correct" || !(decision.contains("swipe") || decision.contains("scroll")) { "Correct" } else { "Incorrect" };
        let answer = format!("<thinking>\n**Observation**: a screen.\n</thinking>\n<score>\n{score}\n</score>\n<suggestion>\nTap Apply.\n</suggestion>");
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": answer}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 900, "completion_tokens": 40}}),
        )
    });
    let critic = format!("gui-critic-r1:{}", server.url("/v1"));
    let args = ["bench", "run", "--data", "gct", "--images", "images", "--critics", &critic, "--out", "o", "--no-cache", "--json", "-q"];
    let ran = sb.run(&args).expect_code(0);
    let v: Value = serde_json::from_str(&ran.stdout).unwrap();
    assert_eq!(v["runs"][0]["judged"], 36, "{v}");
    assert_eq!(server.hits(), 36);
    // The outputs are test.py's: the row, then critic_response, critic_result, accuracy_value.
    let dir = sb.path("o").join(harness::spec::slug(&critic));
    let out = lines(&dir.join("gui_s_output.jsonl"));
    assert_eq!(out.len(), 12);
    assert!(out.iter().all(|r| r["critic_result"] == "Correct" || r["critic_result"] == "Incorrect"));
    assert!(out.iter().all(|r| r["accuracy_value"] == 0 && r["critic_response"].as_str().unwrap().contains("<score>")));
    // Scored from `solution`: recount from the rows themselves.
    for s in v["scores"].as_array().unwrap() {
        let file = s["path"].as_str().unwrap();
        let rows = lines(&sb.path(file));
        let (mut tp, mut tn) = (0u64, 0u64);
        for r in &rows {
            let gold = !r["solution"].as_str().unwrap().contains("Incorrect");
            let said = r["critic_result"] == "Correct";
            tp += u64::from(gold && said);
            tn += u64::from(!gold && !said);
        }
        assert_eq!((s["counts"]["tp"].as_u64().unwrap(), s["counts"]["tn"].as_u64().unwrap()), (tp, tn), "{file}");
        let acc = s["metrics"]["overall_accuracy"].as_f64().unwrap();
        assert!((acc - (tp + tn) as f64 / rows.len() as f64).abs() < 1e-12, "{file}");
    }
    // A re-run judges nothing again.
    let again = sb.run(&args).expect_code(0);
    let v: Value = serde_json::from_str(&again.stdout).unwrap();
    assert_eq!((v["runs"][0]["judged"].as_u64(), v["runs"][0]["already_done"].as_u64()), (Some(0), Some(36)), "{v}");
    // A second critic on the same rows, then both side by side with paired tests (`bench report`).
    let always = format!("openai:always-correct@{}(key_env=)", server.url("/v1"));
    sb.run(&["bench", "run", "--data", "gct", "--images", "images", "--critics", &always, "--out", "o", "--no-cache", "-q"]).expect_code(0);
    let t: Value = serde_json::from_str(&sb.run(&["-q", "bench", "report", "o", "--json"]).expect_code(0).stdout).unwrap();
    assert_eq!(t["benchmarks"], json!(["GUI-Critic-Test"]));
    let cells: Vec<&Value> = t["cells"].as_object().unwrap().values().map(|c| &c["GUI-Critic-Test"]).collect();
    assert_eq!(cells.len(), 2);
    assert!(cells.iter().all(|c| c["n"] == 36));
    let loser = cells.iter().find(|c| c["best"] == false).unwrap();
    assert_eq!(loser["versus_best"]["matched"], 36, "paired on the same 36 rows");
    let gold_correct = kept.iter().filter(|r| !r["solution"].as_str().unwrap().contains("Incorrect")).count() as f64;
    let always_cell = &t["cells"][harness::spec::slug(&always)]["GUI-Critic-Test"];
    assert!((always_cell["accuracy"].as_f64().unwrap() - gold_correct / 36.0).abs() < 1e-12, "{always_cell}");
    // A missing screenshot is named before any call.
    std::fs::remove_file(sb.path("images").join(kept[0]["images"][0].as_str().unwrap())).unwrap();
    let missing = sb.run(&["bench", "run", "--data", "gct", "--images", "images", "--critics", &critic, "--out", "o2", "--no-cache", "-q"]);
    assert_ne!(missing.code, 0);
    assert!(missing.stderr.contains("gui_i.jsonl") && missing.stderr.contains("line 1") && missing.stderr.contains("images"), "{}", missing.stderr);
}

/// GUI-Critic-R1 as a critic backend (`gui-critic-r1:URL`) on OS-Critic Bench rows and in an
/// online run: its prompt (the release's template around the row's instruction, history and
/// action in its own action language, after its system prompt) and its `<score>` answers read
/// as verdicts.
#[test]
fn gui_critic_r1_judges_os_critic_bench_rows_and_live_proposals_in_its_own_format() {
    let server = Server::start(|r| {
        let body = r.json();
        assert_eq!(body["messages"][0]["content"][0]["text"], "You are a helpful critic agent for GUI operation.");
        let content = body["messages"][1]["content"].as_array().unwrap();
        let text = content[0]["text"].as_str().unwrap();
        assert!(text.starts_with("<image>\nThere is a multimodal agent"), "{text}");
        assert!(text.contains("\n3. Decision:\nAction: ") && text.ends_with("</suggestion>"), "{text}");
        assert!(content[1]["image_url"]["url"].as_str().unwrap().starts_with("data:image/png;base64,"));
        let action = text.split("\n3. Decision:\nAction: ").nth(1).unwrap().split('\n').next().unwrap();
        // Phones speak Python dicts of the arguments; computers the computer_use call.
        assert!(action.starts_with("{'action': ") || action.starts_with("{\"name\": \"computer_use\""), "{action}");
        let score = if action.contains("click") { "Correct" } else { "Incorrect" };
        let answer = format!("<thinking>\n**Critique**: fine.\n</thinking>\n<score>\n{score}\n</score>\n<suggestion>\nGo on.\n</suggestion>");
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": answer}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 800, "completion_tokens": 30}}),
        )
    });
    let sb = Sandbox::new();
    let data = small_bench(&sb, "b", 4);
    let critic = format!("gui-critic-r1:{}", server.url("/v1"));
    let ran = sb.run(&["bench", "run", "--data", data.to_str().unwrap(), "--critics", &critic, "--out", "o", "--no-cache", "--json", "-q"]).expect_code(0);
    let v: Value = serde_json::from_str(&ran.stdout).unwrap();
    let canonical = harness::Spec::parse(&critic).unwrap().to_string();
    let s = scores_of(&v["scores"], &canonical);
    assert_eq!(s["overall"]["invalid"], 0, "every <score> answer reads as a verdict: {s}");
    let out = lines(&sb.path("o").join(harness::spec::slug(&critic)).join("critic_merged.jsonl"));
    assert_eq!(out.len(), 12);
    // Online: the pre-critic loop with GUI-Critic-R1 on the simulator.
    sb.run(&["-q", "run", "--tasks", "contacts.add", "--seeds", "1", "--max-steps", "3", "--critics", &critic, "--run-dir", "r", "--no-cache"]).expect_code(0);
    let report = read_json(&sb.path("r/report.json"));
    assert_eq!(report["run"]["errored"], 0, "{}", report["run"]);
    assert!(server.hits() > 12, "the online run called the critic");
}

/// statistic.py's suggestion score with a judge model: rows without a `suggestion_score` are
/// judged (statistic.py's prompt, `Yes` in the reply scores 1), and the printout equals theirs on
/// the golden's rows, whose judge answered by the same rule as this server.
#[test]
fn gui_critic_test_suggestions_are_judged_as_statistic_py_judges_them() {
    let golden = read_json(&Path::new(env!("CARGO_MANIFEST_DIR")).join("critics/tests/golden/gui_critic.json"));
    let run = golden["runs"].as_array().unwrap().iter().find(|r| r["name"] == "every crafted answer").unwrap().clone();
    let judge = Server::start(|r| {
        let body = r.json();
        assert_eq!(body["messages"][0]["content"][0]["text"], "You are a helpful assistant.", "{body}");
        let user = body["messages"][1]["content"][0]["text"].as_str().unwrap().to_string();
        let second = user.split_once("\n2. ").unwrap().1.rsplit_once("\nDetermine whether").unwrap().0;
        let reply = if second.contains("Apply") || second.contains("Back") { "**Yes**" } else { "No" };
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": reply}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 80, "completion_tokens": 2}}),
        )
    });
    let sb = Sandbox::new();
    let body: String = run["rows"].as_array().unwrap().iter().map(|r| format!("{r}\n")).collect();
    std::fs::write(sb.path("gui_i_output.jsonl"), body).unwrap();
    let spec = format!("openai:qwen2.5-72b-instruct@{}(key_env=PRECRITIC_TEST_KEY)", judge.url("/v1"));
    let args = ["bench", "score", "gui_i_output.jsonl", "--benchmark", "gui-critic-test", "--format", "statistic", "--judge", &spec];
    let printed = sb.command(&args).env("PRECRITIC_TEST_KEY", KEY).output().unwrap();
    assert!(printed.status.success(), "{}", String::from_utf8_lossy(&printed.stderr));
    assert_eq!(String::from_utf8_lossy(&printed.stdout), run["stdout"].as_str().unwrap());
    assert!(judge.hits() > 0);
    // Without a judge the suggestion line is left out, and stderr says why.
    let bare = sb.run(&["bench", "score", "gui_i_output.jsonl", "--benchmark", "gui-critic-test", "--format", "statistic"]).expect_code(0);
    assert!(!bare.stdout.contains("Suggestion score") && bare.stderr.contains("--judge"), "{}", bare.stderr);
}

/// AgentRewardBench through `bench score`: the golden's judgments of two judges against the real
/// `annotations.csv`, into the CSV files its `score_judgments.py` wrote for them, byte for byte
/// (its files also list the released judges without judgments here, which precritic leaves out).
#[test]
#[cfg_attr(shared_absent, ignore = "needs ../shared/reference/datasets (absent when built; after adding it, touch build.rs)")]
fn agent_reward_bench_judgments_score_as_its_script_scores_them() {
    let annotations = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/datasets/agent-reward-bench");
    if !annotations.is_dir() {
        assert!(std::env::var_os("CI").is_none(), "{} is absent under CI", annotations.display());
        eprintln!("SKIPPED: {} is absent", annotations.display());
        return;
    }
    let golden = read_json(&Path::new(env!("CARGO_MANIFEST_DIR")).join("critics/tests/golden/agent_reward_bench.json"));
    let sb = Sandbox::new();
    for (rel, doc) in golden["judgments"].as_object().unwrap() {
        let path = sb.path("j").join(rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, doc.to_string()).unwrap();
    }
    sb.run(&["bench", "score", "j", "--benchmark", "agent-reward-bench", "--annotations", annotations.to_str().unwrap(), "--out", "o"]).expect_code(0);
    for (file, shown) in [("metrics_test.csv", ["functional", "GPT-4o Mini (Both)"]), ("success_rates_test.csv", ["functional", "gpt-4o-mini"])] {
        let want: String = golden["outputs"][file]
            .as_str()
            .unwrap()
            .split_inclusive("\r\n")
            .enumerate()
            .filter(|(i, l)| *i == 0 || shown.iter().any(|j| l.starts_with(&format!("{j},"))))
            .map(|(_, l)| l)
            .collect();
        assert_eq!(std::fs::read_to_string(sb.path("o").join(file)).unwrap(), want, "{file}");
    }
}

/// A loopback model server for CUARewardBench: `fake-judge` (outcome) says completed when the last
/// listed action is `DONE` and gives no answer on instructions marked ambiguous; `fake-critic`
/// (step) accepts clicks and rejects everything else. Both check what they are sent.
fn cua_reward_models() -> Server {
    Server::start(|r| {
        let body = r.json();
        let user = body["messages"].as_array().unwrap().iter().rev().find(|m| m["role"] == "user").unwrap().clone();
        let parts = user["content"].as_array().cloned().unwrap_or_default();
        let text: String = parts.iter().filter_map(|p| p["text"].as_str()).collect();
        let images = parts.iter().filter(|p| p["type"] == "image_url").count();
        let content = match body["model"].as_str() {
            Some("fake-judge") => {
                assert!((1..=2).contains(&images), "screenshots=2: {images} screens");
                assert!(text.contains("Platform: desktop computer") && text.contains("Step 1: "), "{text}");
                if text.contains("(ambiguous)") {
                    "I cannot tell from these screens.".to_string()
                } else {
                    let last = text.lines().rfind(|l| l.starts_with("Step ")).unwrap_or("");
                    format!("Checked.\nVerification: Has the task been completed? (Yes/No) {}", if last.ends_with(": DONE") { "Yes" } else { "No" })
                }
            }
            Some("fake-critic") => {
                assert_eq!(images, 1, "one screen: the one the action was decided on");
                let current = text.rsplit("Current Action:\n").next().unwrap_or("");
                let yes = current.starts_with("pyautogui.click");
                format!("Judged.\nVerification: Does this action contribute to the completion of the task? (Yes/No) {}", if yes { "Yes" } else { "No" })
            }
            other => panic!("unexpected model {other:?}"),
        };
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": content}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 10, "completion_tokens": 5}}),
        )
    })
}

#[test]
fn cua_reward_bench_is_judged_from_its_release_layout_and_scored_with_undecided_answers() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/cua_reward_bench");
    let items: Value = read_json(&fixture.join("data/annotations/cuarewardbench-v0.4.json"));
    let server = cua_reward_models();
    let sb = Sandbox::new();
    let judge = format!("openai:fake-judge@{}(key_env=, screenshots=2)", server.url("/v1"));
    let critic = format!("openai:fake-critic@{}(key_env=)", server.url("/v1"));
    let data = fixture.to_string_lossy().to_string();
    let args = ["-q", "bench", "run", "--data", &data, "--outcome-critic", &judge, "--critics", &critic, "--out", "o", "--no-cache", "--json"];
    let ran = sb.run(&args);
    assert!(server.violations().is_empty(), "{:?}", server.violations());
    let ran = ran.expect_code(0);
    let out: Value = serde_json::from_str(&ran.stdout).unwrap();

    // Expected from the annotations and the servers' rules, computed here.
    let (mut orm, mut prm) = ([0u64; 4], [0u64; 4]); // tp fp fn tn
    let (mut orm_none, mut prm_none) = (0u64, 0u64);
    for it in items.as_array().unwrap() {
        let dir = fixture
            .join("data/trajectories/osworld_verified")
            .join(it["model_setting"].as_str().unwrap())
            .join(it["task_type"].as_str().unwrap())
            .join(it["task_id"].as_str().unwrap());
        let actions: Vec<String> = std::fs::read_to_string(dir.join("traj.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let v: Value = serde_json::from_str(l).unwrap();
                v["action"].as_str().map(str::to_string).unwrap_or_else(|| v["action"]["command"].as_str().unwrap().to_string())
            })
            .collect();
        let success = it["result"] == "1";
        let count = |c: &mut [u64; 4], predicted: bool, label: bool| {
            c[match (predicted, label) {
                (true, true) => 0,
                (true, false) => 1,
                (false, true) => 2,
                (false, false) => 3,
            }] += 1
        };
        if it["instruction"].as_str().unwrap().contains("(ambiguous)") {
            orm_none += 1;
        } else {
            count(&mut orm, actions.last().unwrap() == "DONE", success);
        }
        for (list, label) in [
            ("key_good_in_success", true),
            ("key_bad_in_success", false),
            ("key_good_after_bad_in_success", true),
            ("key_bad_in_fail", false),
            ("key_good_before_bad_in_fail", true),
        ] {
            for s in it.get(list).and_then(Value::as_array).into_iter().flatten() {
                let n = s.as_u64().unwrap() as usize;
                if n == 1 {
                    prm_none += 1;
                } else {
                    count(&mut prm, actions[n - 1].starts_with("pyautogui.click"), label);
                }
            }
        }
    }
    let scores = out["scores"].as_array().unwrap();
    let of = |kind: &str| scores.iter().find(|s| s["kind"] == kind).unwrap_or_else(|| panic!("no {kind} scores"));
    let counts = |s: &Value| {
        let c = &s["overall"]["confusion"];
        let d = &c["decided"];
        (
            [d["tp"].as_u64().unwrap(), d["fp"].as_u64().unwrap(), d["fn"].as_u64().unwrap(), d["tn"].as_u64().unwrap()],
            c["undecided_positive"].as_u64().unwrap() + c["undecided_negative"].as_u64().unwrap(),
        )
    };
    assert_eq!(counts(of("orm")), (orm, orm_none));
    assert_eq!(counts(of("prm")), (prm, prm_none));
    assert!(orm_none > 0 && prm_none > 0 && orm[1] > 0, "the fixture exercises undecided answers and a false success");
    // Undecided answers count against recall, specificity and accuracy, not precision or NPV.
    let m = &of("orm")["overall"];
    let total = (orm.iter().sum::<u64>() + orm_none) as f64;
    assert!((m["accuracy"].as_f64().unwrap() - (orm[0] + orm[3]) as f64 / total).abs() < 1e-12);
    assert!((m["precision"].as_f64().unwrap() - orm[0] as f64 / (orm[0] + orm[1]) as f64).abs() < 1e-12);
    assert!(of("orm")["by_task_type"].as_object().unwrap().contains_key("libreoffice_calc"));
    assert_eq!(of("prm")["unseen"], prm_none);

    // Resumable: a re-run calls nothing; `bench score` reads the same files to the same scores.
    let hits = server.hits();
    sb.run(&args).expect_code(0);
    assert_eq!(server.hits(), hits);
    let scored: Value =
        serde_json::from_str(&sb.run(&["-q", "bench", "score", "--benchmark", "cua-reward-bench", "o", "--json"]).expect_code(0).stdout).unwrap();
    assert_eq!(&scored, &out["scores"]);
    let text = sb.run(&["-q", "bench", "score", "--benchmark", "cua-reward-bench", "o"]).expect_code(0).stdout;
    assert!(text.contains("ORM (trajectory outcome") && text.contains("task_type chrome"), "{text}");

    // A bad annotation names its file, line and field, and nothing is judged.
    let bad = sb.path("bad");
    std::fs::create_dir_all(bad.join("data/annotations")).unwrap();
    std::fs::create_dir_all(bad.join("data/trajectories")).unwrap();
    std::fs::write(
        bad.join("data/annotations/a.json"),
        "[\n {\"model_setting\": \"m\", \"task_type\": \"t\", \"task_id\": \"x\", \"instruction\": \"i\", \"result\": \"1\", \"step_num\": \"two\"}\n]\n",
    )
    .unwrap();
    let err = sb.run(&["-q", "bench", "run", "--data", &bad.to_string_lossy(), "--outcome-critic", "self-report", "--out", "o2"]);
    assert_ne!(err.code, 0);
    assert!(err.stderr.contains("a.json, line 2, field `step_num`"), "{}", err.stderr);
}

/// AgentRewardBench trajectories (release layout, `scripts/make_agent_reward_bench_fixture.py`)
/// judged by outcome critics over real HTTP, written as judgments its scorer reads, and scored
/// against the real annotations.csv: the precision on primary labels (Unsure dropped, test split)
/// equals the one computed here from the judge's rule.
#[test]
#[cfg_attr(shared_absent, ignore = "needs ../shared/reference/datasets (absent when built; after adding it, touch build.rs)")]
fn agent_reward_bench_trajectories_are_judged_into_judgments_its_scorer_reads() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/agent_reward_bench");
    let annotations = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/datasets/agent-reward-bench");
    let server = Server::start(|r| {
        let body = r.json();
        let user = body["messages"].as_array().unwrap().iter().rev().find(|m| m["role"] == "user").unwrap().clone();
        let parts = user["content"].as_array().cloned().unwrap_or_default();
        let text: String = parts.iter().filter_map(|p| p["text"].as_str()).collect();
        assert!(text.contains("Platform: web browser") && text.contains("Task: Made-up goal"), "{text}");
        let images = parts.iter().filter(|p| p["type"] == "image_url").count();
        assert_eq!(images, 3, "the last three screens");
        let last = text.lines().rfind(|l| l.starts_with("Step ")).unwrap_or("");
        let yes = last.contains(": send_msg_to_user(");
        let content = format!("Looked.\nVerification: Has the task been completed? (Yes/No) {}", if yes { "Yes" } else { "No" });
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": content}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 10, "completion_tokens": 5}}),
        )
    });
    let sb = Sandbox::new();
    let judge = format!("openai:fake-judge@{}(key_env=)", server.url("/v1"));
    let data = fixture.to_string_lossy().to_string();
    let ran = sb.run(&["-q", "bench", "run", "--data", &data, "--outcome-critic", &format!("{judge},self-report"), "--out", "j", "--no-cache", "--json"]);
    assert!(server.violations().is_empty(), "{:?}", server.violations());
    let runs: Value = serde_json::from_str(&ran.expect_code(0).stdout).unwrap();
    let slug = runs[0]["judge"].as_str().unwrap().to_string();
    assert_eq!(runs[0]["judged"], 15);

    // Expected: primary labels (first row of a trajectory in file order), Unsure dropped, test split.
    let mut primary: std::collections::HashMap<(String, String, String), String> = std::collections::HashMap::new();
    for r in csv::Reader::from_path(annotations.join("annotations.csv")).unwrap().records() {
        let r = r.unwrap();
        primary.entry((r[1].to_string(), r[3].to_string(), r[2].to_string())).or_insert_with(|| r[5].to_string());
    }
    let mut split = std::collections::HashMap::new();
    for r in csv::Reader::from_path(annotations.join("splits.csv")).unwrap().records() {
        let r = r.unwrap();
        split.insert(r[0].to_string(), r[2].to_string());
    }
    let (mut tp, mut fp) = (0u32, 0u32);
    let mut judged = 0;
    for bench in std::fs::read_dir(fixture.join("trajectories/cleaned")).unwrap().flatten() {
        for agent in std::fs::read_dir(bench.path()).unwrap().flatten() {
            for exp in std::fs::read_dir(agent.path()).unwrap().flatten() {
                for f in std::fs::read_dir(exp.path()).unwrap().flatten() {
                    let t = read_json(&f.path());
                    let task = f.path().file_stem().unwrap().to_string_lossy().to_string();
                    let key = (bench.file_name().to_string_lossy().to_string(), agent.file_name().to_string_lossy().to_string(), task.clone());
                    let j = read_json(&sb.path(&format!("j/{}/{}/{slug}/{task}.json", key.0, key.1)));
                    assert_eq!(j["trajectory_info"]["summary_info"]["cum_reward"], t["summary_info"]["cum_reward"]);
                    judged += 1;
                    let claims =
                        t["steps"].as_array().unwrap().iter().filter_map(|s| s["action"].as_str()).next_back().unwrap().starts_with("send_msg_to_user");
                    let content = j["response"]["choices"][0]["message"]["content"].as_str().unwrap();
                    assert!(content.ends_with(if claims { "<success>Successful</success>" } else { "<success>Unsuccessful</success>" }), "{content}");
                    let label = &primary[&key];
                    if split.get(&task.replace(".resized", "").replace(".improved", "")).map(String::as_str) != Some("test") || label == "Unsure" {
                        continue;
                    }
                    match (claims, label == "Successful") {
                        (true, true) => tp += 1,
                        (true, false) => fp += 1,
                        _ => {}
                    }
                }
            }
        }
    }
    assert_eq!(judged, 15);
    assert!(tp + fp > 0);
    let ann = annotations.to_string_lossy().to_string();
    sb.run(&["-q", "bench", "score", "--benchmark", "agent-reward-bench", "j", "--annotations", &ann, "--out", "s"]).expect_code(0);
    let metrics = std::fs::read_to_string(sb.path("s/metrics_test.csv")).unwrap();
    let row = |judge: &str| {
        metrics
            .lines()
            .find(|l| l.starts_with(&format!("{judge},Overall,All,Success,")))
            .unwrap_or_else(|| panic!("no overall row for {judge}:\n{metrics}"))
            .to_string()
    };
    let precision: f64 = row(&slug).split(',').nth(5).unwrap().parse().unwrap();
    assert!((precision - (100.0 * tp as f64 / (tp + fp) as f64 * 10.0).round() / 10.0).abs() < 1e-9, "{precision} vs {tp}/{}", tp + fp);
    // self-report reads the same claims from the action texts: the same scores.
    assert_eq!(row(&slug).split_once(',').unwrap().1, row("self-report").split_once(',').unwrap().1);

    // Resumable: nothing is judged again.
    let hits = server.hits();
    sb.run(&["-q", "bench", "run", "--data", &data, "--outcome-critic", &judge, "--out", "j", "--no-cache"]).expect_code(0);
    assert_eq!(server.hits(), hits);
}

/// `bench report` over runs of different benchmarks: one table, every critic on every benchmark it
/// ran, with counts that match each benchmark's own scoring and the best critic's paired tests.
#[test]
fn bench_report_compares_critics_across_benchmarks() {
    let sb = Sandbox::new();
    sb.run(&["-q", "bench", "run", "--critics", "none,rules,oracle", "--out", "osc"]).expect_code(0);
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/cua_reward_bench");
    sb.run(&["-q", "bench", "run", "--data", &fixture.to_string_lossy(), "--outcome-critic", "self-report", "--critics", "none", "--out", "cua"])
        .expect_code(0);
    let t: Value = serde_json::from_str(&sb.run(&["-q", "bench", "report", "osc", "cua", "--json"]).expect_code(0).stdout).unwrap();
    let benchmarks: Vec<&str> = t["benchmarks"].as_array().unwrap().iter().map(|b| b.as_str().unwrap()).collect();
    assert_eq!(benchmarks, ["OS-Critic Bench", "CUARewardBench ORM", "CUARewardBench PRM"]);
    // The OS-Critic Bench cells are the accuracies `bench score` reports for the same outputs.
    let scored: Value = serde_json::from_str(&sb.run(&["-q", "bench", "score", "osc", "--format", "json", "--bootstrap", "0"]).expect_code(0).stdout).unwrap();
    for c in scored["critics"].as_array().unwrap() {
        let name = c["critic"].as_str().unwrap();
        let cell = &t["cells"][name]["OS-Critic Bench"];
        assert!(
            (cell["accuracy"].as_f64().unwrap() - c["overall"]["metrics"]["accuracy"].as_f64().unwrap()).abs() < 1e-9,
            "{name}: {cell} vs {}",
            c["overall"]
        );
    }
    let oracle = &t["cells"]["oracle"]["OS-Critic Bench"];
    assert_eq!(oracle["best"], true, "{t}");
    let none = &t["cells"]["none"]["OS-Critic Bench"]["versus_best"];
    assert_eq!((none["best"].as_str(), none["significant"].as_bool()), (Some("oracle"), Some(true)), "{none}");
    assert_eq!(none["matched"], oracle["n"]);
    // CUARewardBench: self-report on ORM alone (best there), `none` on PRM; nobody else.
    assert_eq!(t["cells"]["self-report"]["CUARewardBench ORM"]["n"], 6);
    assert!(t["cells"]["self-report"].get("OS-Critic Bench").is_none());
    assert_eq!(t["cells"]["none"]["CUARewardBench PRM"]["n"], 8);
    let md = sb.run(&["-q", "bench", "report", "osc", "cua"]).expect_code(0).stdout;
    assert!(md.contains("| critic | OS-Critic Bench | CUARewardBench ORM | CUARewardBench PRM |") && md.contains("best") && md.contains("rows; open"), "{md}");
}
