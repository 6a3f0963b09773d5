//! End-to-end: runs that police themselves, through the real binary against a real
//! OpenAI-compatible critic server on loopback — `--max-error-rate` stops scheduling when most
//! episodes error, `--max-cost` stops (cutting off running episodes) when the price table says the
//! spend reached the cap; both are recorded in the journal and the report, and a re-run resumes
//! without duplicating or losing a cell. (The hung-VM limit, `--env-call-timeout`, is tested in
//! `tests/osworld.rs` against a fake VM that stops answering.)

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;
mod util;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use serde_json::{json, Value};
use support::http_server::{Response, Server};
use util::{journal, read_json, Sandbox};

const KEY: &str = "sk-precritic-limits-test";
const USAGE_TOKENS: (u64, u64) = (1500, 40);

fn yes() -> Response {
    Response::json(
        200,
        &json!({"choices": [{"message": {"role": "assistant", "content": "Fine.\nVerification: Does this action contribute to the completion of the task? (Yes/No) Yes"},
        "finish_reason": "stop"}], "usage": {"prompt_tokens": USAGE_TOKENS.0, "completion_tokens": USAGE_TOKENS.1}}),
    )
}

/// A critic server; while `failing` is set, three requests in five answer 400 (a failure no retry
/// helps, so the episode errors at once).
fn critic_server(failing: Arc<AtomicBool>) -> Server {
    let n = AtomicUsize::new(0);
    Server::start(move |r| {
        assert_eq!(r.path, "/v1/chat/completions");
        assert_eq!(r.headers.get("authorization").map(String::as_str), Some(&*format!("Bearer {KEY}")));
        if failing.load(Ordering::SeqCst) && n.fetch_add(1, Ordering::SeqCst) % 5 < 3 {
            return Response::json(400, &json!({"error": {"message": "bad request (on purpose)"}}));
        }
        yes()
    })
}

fn run_args<'a>(critic: &'a str, dir: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["run", "--critics", critic, "--seeds", "2", "-j", "2", "--no-cache", "-q", "--run-dir", dir];
    args.extend_from_slice(extra);
    args
}

/// Every cell's tries and which of them ended how.
fn tries(events: &[Value]) -> BTreeMap<String, Vec<(u64, Option<String>)>> {
    let mut out: BTreeMap<String, Vec<(u64, Option<String>)>> = BTreeMap::new();
    for e in events {
        let cell = e["cell"].to_string();
        match e["event"].as_str() {
            Some("cell_start") => out.entry(cell).or_default().push((e["try"].as_u64().unwrap(), None)),
            Some("cell_end") => {
                let t = out.get_mut(&cell).and_then(|ts| ts.iter_mut().find(|(n, _)| Some(*n) == e["try"].as_u64())).expect("an end follows its start");
                t.1 = Some(e["status"].as_str().unwrap().to_string());
            }
            _ => {}
        }
    }
    out
}

#[test]
fn an_error_rate_past_the_limit_stops_scheduling_and_a_resume_finishes_the_run() {
    let failing = Arc::new(AtomicBool::new(true));
    let server = critic_server(failing.clone());
    let sb = Sandbox::new();
    let critic = format!("openai:fake-critic@{}(key_env=PRECRITIC_TEST_KEY)", server.url("/v1"));
    let limit = ["--tasks", "contacts.*,settings.*", "--max-error-rate", "0.5", "--error-rate-min-episodes", "6"];
    let first = sb.command(&run_args(&critic, "run", &limit)).env("PRECRITIC_TEST_KEY", KEY).output().unwrap();
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert_eq!(first.status.code(), Some(3), "a stop at a limit exits 3\n{stderr}");
    assert!(stderr.contains("the run stopped at a limit") && stderr.contains("past --max-error-rate 50.0 %"), "{stderr}");

    let events = journal(&sb.path("run"));
    let stops: Vec<&Value> = events.iter().filter(|e| e["event"] == "run_stopped").collect();
    assert_eq!(stops.len(), 1, "one stop, recorded once: {stops:?}");
    let stop = stops[0];
    assert_eq!(stop["reason"], "error_rate");
    assert_eq!(stop["cut_in_flight"], false, "running episodes finish");
    let (errored, ended) = (stop["errored"].as_u64().unwrap(), stop["ended"].as_u64().unwrap());
    assert!(ended >= 6 && errored * 2 > ended, "the stop's figures pass the limit: {stop}");
    // Nothing was scheduled after the stop: no try starts after its line, and the plan is not done.
    let at = events.iter().position(|e| e["event"] == "run_stopped").unwrap();
    assert!(events[at..].iter().all(|e| e["event"] != "cell_start"), "no episode started after the stop");
    let planned = read_json(&sb.path("run/manifest.json"))["invocations"][0]["cells_planned"].as_u64().unwrap();
    let started = tries(&events).len() as u64;
    assert!(started < planned, "{started} of {planned} cells started");
    // Every started try ended (none was cut off), and the journal's tally is the stop's or more
    // (the running ones ended after it).
    let t = tries(&events);
    assert!(t.values().flatten().all(|(_, end)| end.is_some()), "{t:?}");
    let errored_ends = t.values().flatten().filter(|(_, e)| e.as_deref() == Some("errored")).count() as u64;
    assert!(errored_ends >= errored, "{errored_ends} errored ends, the stop counted {errored}");

    let report = read_json(&sb.path("run/report.json"));
    assert_eq!(report["run"]["stops"][0]["stop"]["reason"], "error_rate", "{}", report["run"]);
    let md = std::fs::read_to_string(sb.path("run/report.md")).unwrap();
    assert!(md.contains("**Stopped at a limit**") && md.contains("were left to finish"), "{md}");

    // The cause is fixed: the same command resumes and finishes every cell, each exactly once.
    failing.store(false, Ordering::SeqCst);
    let second = sb.command(&run_args(&critic, "run", &limit)).env("PRECRITIC_TEST_KEY", KEY).output().unwrap();
    assert_eq!(second.status.code(), Some(0), "{}", String::from_utf8_lossy(&second.stderr));
    let events = journal(&sb.path("run"));
    let t = tries(&events);
    assert_eq!(t.len() as u64, planned);
    for (cell, ts) in &t {
        assert_eq!(ts.iter().filter(|(_, e)| e.as_deref() == Some("finished")).count(), 1, "{cell}: {ts:?}");
    }
    let report = read_json(&sb.path("run/report.json"));
    assert_eq!(report["run"]["errored"], 0);
    assert_eq!(report["run"]["stops"].as_array().unwrap().len(), 1, "the first invocation's stop stays on record");
}

#[test]
fn a_spending_cap_cuts_off_running_episodes_and_a_higher_cap_resumes_them() {
    let server = critic_server(Arc::new(AtomicBool::new(false)));
    let sb = Sandbox::new();
    let (input_per_mtok, output_per_mtok) = (2.0, 8.0);
    std::fs::write(sb.path("precritic.toml"), format!("[prices.\"fake-critic\"]\ninput_per_mtok = {input_per_mtok}\noutput_per_mtok = {output_per_mtok}\n"))
        .unwrap();
    let per_call = (USAGE_TOKENS.0 as f64 * input_per_mtok + USAGE_TOKENS.1 as f64 * output_per_mtok) / 1e6;
    let cap = 12.5 * per_call;
    let cap_text = format!("{cap}");
    let critic = format!("openai:fake-critic@{}(key_env=PRECRITIC_TEST_KEY)", server.url("/v1"));
    let tasks = ["--tasks", "contacts.*,settings.*"];
    let with_cap = |cap: &str| {
        let mut extra = tasks.to_vec();
        extra.extend(["--max-cost", cap]);
        sb.command(&run_args(&critic, "run", &extra)).env("PRECRITIC_TEST_KEY", KEY).output().unwrap()
    };
    let spent = |report: &Value| report["run"]["spent"]["critic"]["cost_usd"].as_f64().unwrap() + report["run"]["spent"]["agent"]["cost_usd"].as_f64().unwrap();

    let first = with_cap(&cap_text);
    let stderr = String::from_utf8_lossy(&first.stderr).into_owned();
    assert_eq!(first.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("reaching --max-cost"), "{stderr}");
    let events = journal(&sb.path("run"));
    let stop = events.iter().find(|e| e["event"] == "run_stopped").expect("a stop line");
    assert_eq!(stop["reason"], "cost");
    assert_eq!(stop["cut_in_flight"], true);
    assert!(stop["spent_usd"].as_f64().unwrap() >= cap, "{stop}");
    let report = read_json(&sb.path("run/report.json"));
    // The stop came at the call that reached the cap; a running episode can add at most the call it
    // had in hand, one per job.
    let total = spent(&report);
    assert!(total >= cap && total <= cap + 2.0 * per_call + 1e-12, "spent {total} against a cap of {cap} (one call costs {per_call})");
    // Tries the stop cut off have no end; nothing started after the stop.
    let t = tries(&events);
    let cut: Vec<&String> = t.iter().filter(|(_, ts)| ts.iter().any(|(_, e)| e.is_none())).map(|(c, _)| c).collect();
    assert!(!cut.is_empty(), "a running episode was cut off: {t:?}");
    let at = events.iter().position(|e| e["event"] == "run_stopped").unwrap();
    assert!(events[at..].iter().all(|e| e["event"] != "cell_start"));
    assert!(std::fs::read_to_string(sb.path("run/report.md")).unwrap().contains("were cut off"));

    // Re-run at the same cap: it is already reached, so nothing is called and nothing starts.
    let hits = server.hits();
    let again = with_cap(&cap_text);
    assert_eq!(again.status.code(), Some(3), "{}", String::from_utf8_lossy(&again.stderr));
    assert_eq!(server.hits(), hits, "no call past the cap");
    let after = journal(&sb.path("run"));
    assert_eq!(after.len(), events.len() + 1, "only the new stop line was written");

    // A higher cap resumes: every cell finishes exactly once, the cut tries stay on record.
    let third = with_cap("100");
    assert_eq!(third.status.code(), Some(0), "{}", String::from_utf8_lossy(&third.stderr));
    let events = journal(&sb.path("run"));
    let planned = read_json(&sb.path("run/manifest.json"))["invocations"][0]["cells_planned"].as_u64().unwrap();
    let t = tries(&events);
    assert_eq!(t.len() as u64, planned);
    for (cell, ts) in &t {
        assert_eq!(ts.iter().filter(|(_, e)| e.as_deref() == Some("finished")).count(), 1, "{cell}: {ts:?}");
    }
    for cell in cut {
        assert!(t[cell].len() >= 2, "the cut cell {cell} ran again: {:?}", t[cell]);
    }
    let report = read_json(&sb.path("run/report.json"));
    assert_eq!(report["run"]["finished"].as_u64().unwrap(), planned);
    assert_eq!(report["run"]["stops"].as_array().unwrap().len(), 2);
    assert!(spent(&report) > total, "the resumed episodes' calls are counted");
}

/// A judge that says every episode completed, at `USAGE_TOKENS` a call.
fn judge_server() -> Server {
    Server::start(move |r| {
        assert_eq!(r.path, "/v1/chat/completions");
        let body = r.json();
        assert_eq!(body["model"], "fake-judge", "only the outcome critic calls a model");
        Response::json(
            200,
            &json!({"choices": [{"message": {"role": "assistant", "content": "The final screen shows it.\nVerification: Has the task been completed? (Yes/No) Yes"},
            "finish_reason": "stop"}], "usage": {"prompt_tokens": USAGE_TOKENS.0, "completion_tokens": USAGE_TOKENS.1}}),
        )
    })
}

/// Each judged episode of an outcomes file, with how many lines judged it.
fn judged_episodes(dir: &std::path::Path) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(dir.join("outcomes")) else { return out };
    for path in entries.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "jsonl")) {
        for line in std::fs::read_to_string(&path).unwrap().lines() {
            let rec: Value = serde_json::from_str(line).unwrap();
            assert!(rec["error"].is_null(), "{rec}");
            *out.entry(format!("{}#{}", rec["cell"], rec["try"])).or_default() += 1;
        }
    }
    out
}

#[test]
fn outcome_judgements_count_against_the_spending_cap_and_a_higher_cap_judges_the_rest() {
    let server = judge_server();
    let sb = Sandbox::new();
    let (input_per_mtok, output_per_mtok) = (2.0, 8.0);
    std::fs::write(sb.path("precritic.toml"), format!("[prices.\"fake-judge\"]\ninput_per_mtok = {input_per_mtok}\noutput_per_mtok = {output_per_mtok}\n"))
        .unwrap();
    let per_call = (USAGE_TOKENS.0 as f64 * input_per_mtok + USAGE_TOKENS.1 as f64 * output_per_mtok) / 1e6;
    let cap = 5.5 * per_call;
    let cap_text = format!("{cap}");
    let judge = format!("openai:fake-judge@{}(key_env=PRECRITIC_TEST_KEY)", server.url("/v1"));
    // The episodes cost nothing (the scripted agent, no critic): every cent is the judge's. With
    // `-j 1` the judging pass runs 4 judgements at once.
    let with = |seeds: &str, cap: &str| {
        let args = ["run", "--critics", "none", "--tasks", "contacts.*,settings.*", "--seeds", seeds, "-j", "1", "--no-cache", "-q", "--run-dir", "run"];
        let mut args = args.to_vec();
        args.extend(["--outcome-critic", &judge, "--max-cost", cap]);
        sb.command(&args).env("PRECRITIC_TEST_KEY", KEY).output().unwrap()
    };
    let finished = |events: &[Value]| events.iter().filter(|e| e["event"] == "cell_end" && e["status"] == "finished").count();

    let first = with("2", &cap_text);
    let stderr = String::from_utf8_lossy(&first.stderr).into_owned();
    assert_eq!(first.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("while `") && stderr.contains("reaching --max-cost"), "{stderr}");
    let events = journal(&sb.path("run"));
    let episodes = finished(&events);
    assert!(episodes > 10, "every episode ran first ({episodes})");
    let stops: Vec<&Value> = events.iter().filter(|e| e["event"] == "run_stopped").collect();
    assert_eq!(stops.len(), 1, "{stops:?}");
    assert_eq!((&stops[0]["reason"], &stops[0]["cut_in_flight"]), (&json!("cost"), &json!(false)), "{}", stops[0]);
    assert!(stops[0]["outcome_critic"].as_str().is_some_and(|c| c.starts_with("openai:fake-judge")), "{}", stops[0]);
    // The judgement that reached the cap was the 6th; at most the 3 others running finished.
    let judged = judged_episodes(&sb.path("run"));
    assert!((6..=9).contains(&judged.len()), "{} judged: {judged:?}", judged.len());
    assert_eq!(server.hits(), judged.len(), "a call for each judgement, none after the stop");
    let report = read_json(&sb.path("run/report.json"));
    let summary = &report["outcomes"][0];
    assert_eq!(summary["stopped"]["reason"], "cost", "{summary}");
    assert_eq!(summary["unjudged"].as_u64(), Some((episodes - judged.len()) as u64), "{summary}");
    assert!((summary["usage"]["cost_usd"].as_f64().unwrap() - judged.len() as f64 * per_call).abs() < 1e-9, "{summary}");
    let md = std::fs::read_to_string(sb.path("run/report.md")).unwrap();
    assert!(md.contains("while the outcome critic") && md.contains("not judged yet"), "{md}");

    // More seeds at the same cap: the judge's spend counts, so no new episode starts and nothing
    // is called.
    let hits = server.hits();
    let again = with("3", &cap_text);
    assert_eq!(again.status.code(), Some(3), "{}", String::from_utf8_lossy(&again.stderr));
    assert_eq!(server.hits(), hits, "no call past the cap");
    let after = journal(&sb.path("run"));
    assert_eq!(after.iter().filter(|e| e["event"] == "cell_start").count(), events.iter().filter(|e| e["event"] == "cell_start").count(), "nothing started");

    // A higher cap: the new seed's episodes run and every finished episode is judged exactly once.
    let third = with("3", "100");
    assert_eq!(third.status.code(), Some(0), "{}", String::from_utf8_lossy(&third.stderr));
    let events = journal(&sb.path("run"));
    let episodes = finished(&events);
    let judged = judged_episodes(&sb.path("run"));
    assert_eq!(judged.len(), episodes, "every finished episode judged");
    assert!(judged.values().all(|&n| n == 1), "each once: {judged:?}");
    assert_eq!(server.hits(), episodes);
    let report = read_json(&sb.path("run/report.json"));
    assert!(report["outcomes"][0]["stopped"].is_null(), "{}", report["outcomes"][0]);
    assert_eq!(report["outcomes"][0]["judged"].as_u64(), Some(episodes as u64));
    assert!(server.violations().is_empty(), "{:?}", server.violations());
}
