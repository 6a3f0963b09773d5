//! End-to-end: crash safety. A run killed with SIGKILL and re-run equals an uninterrupted run;
//! a torn journal line is recovered and kept; a corrupt one stops the run with a clear error.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod util;

use std::time::{Duration, Instant};

use util::{journal, outcomes, read_json, Sandbox};

const GRID: &[&str] = &["run", "--tasks", "contacts.*,settings.*,files.*", "--seeds", "2", "--sleep-after-action", "0.02", "-q"];

fn grid_args<'a>(dir: &'a str, jobs: &'a str) -> Vec<&'a str> {
    GRID.iter().copied().chain(["--run-dir", dir, "-j", jobs]).collect()
}

fn finished_cells(events: &[serde_json::Value]) -> Vec<String> {
    events.iter().filter(|e| e["event"] == "cell_end" && e["status"] == "finished").map(|e| e["cell"].to_string()).collect()
}

#[test]
fn kill_nine_then_resume_equals_an_uninterrupted_run() {
    kill_nine_then_resume(2);
}

/// Many episodes at once share the journal's syncs (group commit); a kill still loses nothing and
/// duplicates nothing.
#[test]
fn kill_nine_of_a_concurrent_run_then_resume_equals_an_uninterrupted_run() {
    kill_nine_then_resume(32);
}

fn kill_nine_then_resume(jobs: usize) {
    let jobs = jobs.to_string();
    let grid_args = |dir| grid_args(dir, &jobs);
    let sb = Sandbox::new();
    sb.run(&grid_args("whole")).expect_code(0);
    let whole = read_json(&sb.path("whole/report.json"));
    let total = whole["run"]["cells"].as_u64().unwrap() as usize;

    let mut child = sb.command(&grid_args("cut")).spawn().unwrap();
    let journal_path = sb.path("cut/journal.jsonl");
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let done = std::fs::read_to_string(&journal_path).map(|t| t.matches("\"event\":\"cell_end\"").count()).unwrap_or(0);
        if done >= total / 3 {
            break;
        }
        assert!(Instant::now() < deadline, "the run did not progress");
        assert!(child.try_wait().unwrap().is_none(), "the run finished before it could be killed; slow it down");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL on Unix: no chance to clean up.
    child.wait().unwrap();
    let partial = finished_cells(&journal(&sb.path("cut")));
    assert!(!partial.is_empty() && partial.len() < total, "killed mid-run ({} of {total} cells)", partial.len());

    let resumed = sb.run(&grid_args("cut")).expect_code(0);
    let resumed_line = format!("({} run now, {} already done)", total - partial.len(), partial.len());
    assert!(resumed.stdout.contains(&resumed_line), "expected {resumed_line:?} in\n{}", resumed.stdout);
    let report = read_json(&sb.path("cut/report.json"));
    assert_eq!(outcomes(&report), outcomes(&whole), "resumed results equal the uninterrupted run");
    let events = journal(&sb.path("cut"));
    let finished = finished_cells(&events);
    let unique: std::collections::BTreeSet<&String> = finished.iter().collect();
    assert_eq!(finished.len(), total, "every cell finished exactly once");
    assert_eq!(unique.len(), total, "no duplicates");
    assert_eq!(report["run"]["invocations"], 2);
    let manifest = read_json(&sb.path("cut/manifest.json"));
    assert_eq!(manifest["invocations"][1]["cells_skipped"].as_u64().unwrap() as usize, partial.len());
    // Tries cut off by the kill stay in the journal: nothing already written is lost.
    assert!(report["run"]["tries"].as_u64().unwrap() as usize >= total);
    // Re-running a finished directory schedules nothing.
    let again = sb.run(&grid_args("cut")).expect_code(0);
    assert!(again.stdout.contains("(0 run now"), "{}", again.stdout);
}

#[test]
fn a_torn_last_line_is_recovered_and_kept() {
    let sb = Sandbox::new();
    let cmd = ["run", "--tasks", "clock.*", "--seeds", "1", "-q", "--run-dir", "r"];
    sb.run(&cmd).expect_code(0);
    let path = sb.path("r/journal.jsonl");
    let mut text = std::fs::read_to_string(&path).unwrap();
    let before = journal(&sb.path("r")).len();
    text.push_str("{\"v\":1,\"event\":\"cell_start\",\"cell\":{\"task\":\"clo");
    std::fs::write(&path, text).unwrap();
    // A report of the damaged directory still works (read-only, the torn line is skipped).
    sb.run(&["report", "r"]).expect_code(0);
    let out = sb.run(&cmd).expect_code(0);
    assert!(out.stderr.contains("recovered a torn journal line"), "{}", out.stderr);
    let torn = std::fs::read_to_string(sb.path("r/journal.jsonl.torn.1")).unwrap();
    assert!(torn.starts_with("{\"v\":1,\"event\":\"cell_start\""), "the torn bytes are saved, not dropped");
    assert_eq!(journal(&sb.path("r")).len(), before, "the journal is back to its complete lines");
}

#[test]
fn a_corrupt_line_in_the_middle_is_a_clear_error_and_changes_nothing() {
    let sb = Sandbox::new();
    let cmd = ["run", "--tasks", "clock.timer", "--seeds", "1", "-q", "--run-dir", "r"];
    sb.run(&cmd).expect_code(0);
    let path = sb.path("r/journal.jsonl");
    let mut lines: Vec<String> = std::fs::read_to_string(&path).unwrap().lines().map(str::to_string).collect();
    lines.insert(3, "this is not json".into());
    let damaged = lines.join("\n") + "\n";
    std::fs::write(&path, &damaged).unwrap();
    let out = sb.run(&cmd).expect_code(2);
    assert!(out.stderr.contains("journal.jsonl, line 4") && out.stderr.contains("not valid JSON"), "{}", out.stderr);
    assert_eq!(std::fs::read_to_string(&path).unwrap(), damaged, "nothing already written is changed");
}

/// A run directory written before 0.2 (its manifest has no `seed_scheme` and no `on_critic_error`,
/// which is all that changed in the format) still reads and resumes, drawing with the seed scheme
/// it was made with, so its cells stay comparable with each other.
#[test]
fn a_run_directory_from_before_the_seed_scheme_resumes_with_its_own() {
    let sb = Sandbox::new();
    let base = ["run", "--tasks", "settings.toggle,contacts.add", "--critics", "none,rules", "-q", "--run-dir", "old"];
    sb.run(&[&base[..], &["--seeds", "2"]].concat()).expect_code(0);
    let path = sb.path("old/manifest.json");
    let mut manifest = read_json(&path);
    let lp = manifest["settings"]["loop"].as_object_mut().unwrap();
    assert_eq!(lp.remove("seed_scheme"), Some(serde_json::json!("common_random_numbers")), "new runs use common random numbers");
    lp.remove("on_critic_error");
    std::fs::write(&path, serde_json::to_vec_pretty(&manifest).unwrap()).unwrap();

    sb.run(&["report", "old", "--json"]).expect_code(0);
    let out = sb.run(&[&base[..], &["--seeds", "0..4"]].concat()).expect_code(0);
    let report = read_json(&sb.path("old/report.json"));
    assert_eq!(report["run"]["cells"], 2 * 4 * 2, "{}", out.stderr);
    let manifest = read_json(&path);
    assert_eq!(manifest["settings"]["loop"]["seed_scheme"], "agent_and_critic", "the old scheme is kept, and now written down");
    assert_eq!(manifest["invocations"][1]["cells_skipped"], 8, "the cells it had (2 tasks x 2 seeds x 2 critics) were not run again");
    // And the new cells drew as the old scheme does: the agent's seed still hashed the critic, so
    // `none` and `rules` cells of one (task, seed) differ somewhere before any rejection.
    let first = |critic: &str| -> Vec<(String, u64, u64, String)> {
        let mut seen_rejection = std::collections::BTreeSet::new();
        let mut out = vec![];
        for e in journal(&sb.path("old")) {
            if e["event"] != "attempt" || e["cell"]["critic"] != critic || e["cell"]["seed"].as_u64().unwrap() < 2 {
                continue;
            }
            let key = (e["cell"]["task"].as_str().unwrap().to_string(), e["cell"]["seed"].as_u64().unwrap());
            if e["attempt"] == 1 && !seen_rejection.contains(&key) {
                out.push((key.0.clone(), key.1, e["step"].as_u64().unwrap(), e["proposal"]["raw"].as_str().unwrap().to_string()));
            }
            if e["decision"] == "rejected" {
                seen_rejection.insert(key);
            }
        }
        out
    };
    let (none, rules) = (first("none"), first("rules"));
    let differs = none.iter().any(|n| rules.iter().any(|r| r.0 == n.0 && r.1 == n.1 && r.2 == n.2 && r.3 != n.3));
    assert!(differs, "the resumed cells used common random numbers, not the run's own scheme");
}
