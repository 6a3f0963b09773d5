//! `bench score --format cal-acc` prints exactly what OS-Oracle's `cal_acc.py` prints, on crafted
//! outputs covering every verdict shape and gold encoding (goldens made by running upstream's
//! script: `scripts/golden_cal_acc.py`).

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use critics::bench::score::{collect_paths, render_cal_acc, score, Fallback, ScoreOptions};

fn cases() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/cal_acc");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&root).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    v.sort();
    assert!(v.len() >= 4, "golden cases missing under {}", root.display());
    v
}

#[test]
fn cal_acc_output_is_reproduced_byte_for_byte() {
    for case in cases() {
        let args: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(case.join("args.json")).unwrap()).unwrap();
        let inputs: Vec<String> =
            args["inputs"].as_array().unwrap().iter().map(|i| case.join("in").join(i.as_str().unwrap()).to_string_lossy().into_owned()).collect();
        let fallback: Fallback = args["fallback_domain"].as_str().unwrap().parse().unwrap();
        let paths = collect_paths(&inputs).unwrap();
        let report = score(&paths, &ScoreOptions { fallback, threads: 2, bootstrap: 0, ..ScoreOptions::default() }).unwrap();
        let expected = std::fs::read_to_string(case.join("expected.txt")).unwrap();
        let got = render_cal_acc(&report);
        if got != expected {
            let first = got.lines().zip(expected.lines()).position(|(a, b)| a != b);
            panic!("{}: output differs from cal_acc.py (first differing line {first:?})\n--- got\n{got}\n--- expected\n{expected}", case.display());
        }
    }
}

#[test]
fn failed_rows_are_reported_and_counted_only_when_strict() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    std::fs::create_dir_all(&out).unwrap();
    let v = "Verification: Does this action contribute to the completion of the task? (Yes/No)";
    let rows = [
        serde_json::json!({"domain": "mobile", "pred_label": true, "critic_output": format!("{v} Yes"), "source": {"file": "mobile.jsonl", "line": 1}, "critic": "c"}),
        serde_json::json!({"domain": "mobile", "pred_label": false, "critic_output": format!("{v} Yes"), "source": {"file": "mobile.jsonl", "line": 2}, "critic": "c"}),
    ];
    let text: String = rows.iter().map(|r| format!("{r}\n")).collect();
    std::fs::write(out.join("critic_merged.jsonl"), text).unwrap();
    // Line 3 failed twice (two runs); line 2 failed once, then succeeded.
    let failed = |line: usize, gold: bool| {
        serde_json::json!({"source": {"file": "mobile.jsonl", "line": line}, "episode_id": "e", "domain": "mobile", "pred_label": gold,
            "critic": "c", "error": {"class": "transient", "message": "HTTP 503"}, "time": "2026-12-12T00:00:00Z"})
    };
    let f = [failed(3, true), failed(3, true), failed(2, false)].iter().map(|r| format!("{r}\n")).collect::<String>();
    std::fs::write(out.join("failed-rows.ndjson"), f).unwrap();
    let paths = collect_paths(&[out.to_string_lossy().into_owned()]).unwrap();
    let lax = score(&paths, &ScoreOptions { bootstrap: 0, ..ScoreOptions::default() }).unwrap();
    let c = &lax.critics[0];
    assert_eq!((c.overall.total_with_gold, c.overall.failed, c.overall.invalid), (2, 1, 0));
    let strict = score(&paths, &ScoreOptions { bootstrap: 0, strict: true, ..ScoreOptions::default() }).unwrap();
    let c = &strict.critics[0];
    assert_eq!((c.overall.total_with_gold, c.overall.failed, c.overall.invalid, c.overall.invalid_fn), (3, 1, 1, 1));
    // cal_acc.py never sees failed rows, so its view is the same either way.
    assert_eq!(render_cal_acc(&lax), render_cal_acc(&strict));
}

#[test]
fn a_malformed_line_names_file_line_and_field_or_is_skipped_by_policy() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("out.jsonl");
    std::fs::write(&p, "{\"pred_label\": true, \"critic_output\": \"Grade: Yes\"}\n{not json\n{\"pred_label\": true, \"critic_output\": 5}\n").unwrap();
    let paths = vec![p.clone()];
    let e = score(&paths, &ScoreOptions::default()).unwrap_err().to_string();
    assert!(e.contains("out.jsonl, line 2") && e.contains("not a JSON object"), "{e}");
    let r = score(&paths, &ScoreOptions { on_bad_row: critics::bench::BadRowPolicy::Skip, bootstrap: 0, ..ScoreOptions::default() }).unwrap();
    assert_eq!(r.skipped.len(), 2);
    assert!(r.skipped[1].reason.contains("line 3, field `critic_output`"), "{}", r.skipped[1].reason);
    assert_eq!(r.pooled.overall.total_with_gold, 1);
}

#[test]
fn line_numbers_stay_right_across_read_chunks() {
    // Rows of ~100 bytes: the bad one sits past the first 8 MiB read.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("big.jsonl");
    let good = "{\"domain\": \"web\", \"pred_label\": true, \"critic_output\": \"Grade: Yes\", \"pad\": \"xxxxxxxxxxxxxxxxxxxxxxxx\"}\n";
    let mut text = good.repeat(99_999);
    text.push_str("{\"domain\": \"web\", \"pred_label\": true, \"critic_output\": 7}\n");
    text.push_str(&good.repeat(20_000));
    assert!(text.len() > 9 << 20);
    std::fs::write(&p, text).unwrap();
    let e = score(std::slice::from_ref(&p), &ScoreOptions { bootstrap: 0, ..ScoreOptions::default() }).unwrap_err().to_string();
    assert!(e.contains("big.jsonl, line 100000, field `critic_output`"), "{e}");
    let r = score(&[p], &ScoreOptions { bootstrap: 0, on_bad_row: critics::bench::BadRowPolicy::Skip, ..ScoreOptions::default() }).unwrap();
    assert_eq!(r.skipped[0].line, 100_000);
    assert_eq!(r.pooled.overall.total_with_gold, 119_999);
}

/// `cal_acc.py` walks directories with `os.walk`, in the order the file system lists entries; the
/// invalid outputs it prints follow that order. Checked against python3's own `os.walk` on a tree
/// whose files were created out of sorted order (python3 is in CI; elsewhere the test skips, loudly).
#[test]
fn directories_are_walked_in_os_walk_order() {
    let python = std::process::Command::new("python3").arg("--version").output();
    if python.is_err() {
        assert!(std::env::var_os("CI").is_none(), "python3 is required under CI");
        eprintln!("SKIPPED: python3 not found; os.walk order not checked");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("outputs");
    let names = ["m.jsonl", "z/q.jsonl", "a.jsonl", "k/x/late.jsonl", "z/b.jsonl", "c.txt", "b.jsonl", "k/e.jsonl", "y.jsonl", "d/j.jsonl"];
    for (i, n) in names.iter().enumerate() {
        let p = root.join(n);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        let row = serde_json::json!({"domain": "mobile", "pred_label": i % 2 == 0, "critic_output": format!("no verdict in {n}")});
        std::fs::write(&p, format!("{row}\n")).unwrap();
    }
    let script = "import os, sys\nfor r, _d, fs in os.walk(sys.argv[1]):\n    for f in fs:\n        if f.endswith('.jsonl'): print(os.path.join(r, f))";
    let out = std::process::Command::new("python3").args(["-c", script, root.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let want: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_string).collect();
    assert_eq!(want.len(), 9);
    let got: Vec<String> = collect_paths(&[root.to_string_lossy().into_owned()]).unwrap().iter().map(|p| p.to_string_lossy().into_owned()).collect();
    assert_eq!(got, want, "os.walk's order");
    // And the invalid outputs print in that order.
    let report = score(&collect_paths(&[root.to_string_lossy().into_owned()]).unwrap(), &ScoreOptions { bootstrap: 0, ..ScoreOptions::default() }).unwrap();
    let printed: Vec<String> =
        render_cal_acc(&report).lines().take_while(|l| l.starts_with("no verdict in ")).map(|l| l.trim_start_matches("no verdict in ").to_string()).collect();
    let walked: Vec<String> = want.iter().map(|p| Path::new(p).strip_prefix(&root).unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(printed, walked);
}
