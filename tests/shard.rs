//! `run --shard I/N` and `precritic merge`: a simulator study run as four shard processes (one
//! with its index given as a Kubernetes Indexed Job gives it, `JOB_COMPLETION_INDEX`) merges into
//! a run whose report equals the single-process run's; a killed shard re-run alone completes the
//! merge; overlapping, missing and foreign shards are refused with a clear error.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod util;

use serde_json::Value;
use util::{journal, outcomes, read_json, Sandbox};

const STUDY: [&str; 6] = ["--tasks", "contacts.*,clock.*", "--seeds", "2", "--critics", "none,rules"];

/// A group's statistics, without what depends on timing.
fn statistics(report: &Value) -> Vec<Value> {
    report["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| {
            let mut g = g.clone();
            let o = g.as_object_mut().unwrap();
            o.remove("critic_ms_per_call");
            o.remove("usage");
            o.remove("spent");
            g
        })
        .collect()
}

fn run(sb: &Sandbox, extra: &[&str]) -> util::Ran {
    let mut args = vec!["-q", "run"];
    args.extend(STUDY);
    args.extend(extra);
    sb.run(&args)
}

#[test]
fn four_shards_merge_into_the_unsharded_run() {
    let sb = Sandbox::new();
    run(&sb, &["--run-dir", "whole"]).expect_code(0);
    for i in 0..3 {
        run(&sb, &["--shard", &format!("{i}/4"), "--run-dir", &format!("s{i}")]).expect_code(0);
    }
    let mut k8s = sb.command(&["-q", "run", "--shard", "4", "--run-dir", "s3"]);
    k8s.args(STUDY).env("JOB_COMPLETION_INDEX", "3");
    assert!(k8s.status().unwrap().success());
    let cells = |d: &str| read_json(&sb.path(&format!("{d}/report.json")))["run"]["cells"].as_u64().unwrap();
    let per_shard: Vec<u64> = (0..4).map(|i| cells(&format!("s{i}"))).collect();
    assert_eq!(per_shard.iter().sum::<u64>(), cells("whole"), "disjoint and complete: {per_shard:?}");
    assert!(per_shard.iter().all(|&n| n > 0), "{per_shard:?}");

    // Refusals: a missing shard, a shard given twice, a directory of another shard, a whole run.
    let refused = |args: &[&str], says: &str| {
        let r = sb.run(args);
        assert_ne!(r.code, 0, "{args:?}");
        assert!(r.stderr.contains(says), "{args:?}: {}", r.stderr);
    };
    refused(&["merge", "s0", "s1", "s2", "--out", "m0"], "3/4 missing");
    refused(&["merge", "s0", "s1", "s2", "s3", "s1", "--out", "m0"], "given twice");
    refused(&["merge", "s0", "s1", "s2", "s3", "whole", "--out", "m0"], "not a shard");
    let other = run(&sb, &["--shard", "1/4", "--run-dir", "s0"]);
    assert_ne!(other.code, 0);
    assert!(other.stderr.contains("shard 0/4 here, shard 1/4 now"), "{}", other.stderr);
    assert!(!sb.path("m0").exists(), "a refused merge writes nothing");

    // A shard killed mid-run (its journal cut after its first finished cell) is re-run alone.
    let j = std::fs::read_to_string(sb.path("s2/journal.jsonl")).unwrap();
    let first_end = j.lines().position(|l| l.contains("\"cell_end\"")).unwrap();
    let kept: String = j.lines().take(first_end + 1).map(|l| format!("{l}\n")).collect();
    std::fs::write(sb.path("s2/journal.jsonl"), kept).unwrap();
    run(&sb, &["--shard", "2/4", "--run-dir", "s2"]).expect_code(0);

    sb.run(&["-q", "merge", "s3", "s1", "s0", "s2", "--out", "m"]).expect_code(0);
    let (whole, merged) = (read_json(&sb.path("whole/report.json")), read_json(&sb.path("m/report.json")));
    assert_eq!(outcomes(&merged), outcomes(&whole), "the same cells and outcomes");
    assert_eq!(statistics(&merged), statistics(&whole), "the same statistics");
    assert_eq!(merged["run"]["cells"], whole["run"]["cells"]);
    let ends = |d: &str| journal(&sb.path(d)).iter().filter(|e| e["event"] == "cell_end").count();
    assert_eq!(ends("m"), ends("whole"), "no cell lost or doubled");
    assert!(sb.path("m/viewer/index.html").is_file());
    // The merged run resumes as a whole run: nothing is left to do.
    let again = run(&sb, &["--run-dir", "m"]).expect_code(0);
    assert!(again.stdout.contains("0 run now"), "{}", again.stdout);
    // Merging into a directory that is not empty is refused.
    refused(&["merge", "s0", "s1", "s2", "s3", "--out", "m"], "not empty");
}

fn manifest() -> String {
    std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/k8s/precritic-shards.yaml")).unwrap()
}

/// The deploy manifest agrees with itself and with precritic: the shard count after `--shard` is
/// the Job's completions and parallelism, its run directories are per index, and its ConfigMap's
/// precritic.toml is a configuration precritic accepts.
#[test]
fn the_kubernetes_manifest_shards_as_it_says() {
    let text = manifest();
    let field = |name: &str| text.lines().find_map(|l| l.trim().strip_prefix(&format!("{name}: "))).unwrap_or_else(|| panic!("no {name}")).trim().to_string();
    let lines: Vec<&str> = text.lines().map(str::trim).collect();
    let shard_at = lines.iter().position(|l| *l == "- --shard").expect("the study passes --shard");
    let count = lines[shard_at + 1].trim_start_matches("- ").trim_matches('"');
    assert_eq!((field("completions"), field("parallelism")), (count.to_string(), count.to_string()));
    assert_eq!(field("completionMode"), "Indexed");
    assert!(text.contains("--run-dir\n            - /results/shards/$(JOB_COMPLETION_INDEX)"), "one run directory per index");
    let toml: String =
        text.lines().skip_while(|l| !l.contains("precritic.toml: |")).skip(1).take_while(|l| l.starts_with("    ")).map(|l| format!("{}\n", &l[4..])).collect();
    assert!(toml.contains("[retry]"), "{toml}");
    let sb = Sandbox::new();
    std::fs::write(sb.path("precritic.toml"), toml).unwrap();
    sb.run(&["-q", "run", "--config", "precritic.toml", "--tasks", "contacts.add", "--seeds", "1", "--critics", "none", "--shard", count, "--run-dir", "r"])
        .expect_code(2);
    let mut with_index = sb.command(&[
        "-q",
        "run",
        "--config",
        "precritic.toml",
        "--tasks",
        "contacts.add",
        "--seeds",
        "1",
        "--critics",
        "none",
        "--shard",
        count,
        "--run-dir",
        "r",
    ]);
    with_index.env("JOB_COMPLETION_INDEX", "0");
    assert!(with_index.status().unwrap().success(), "the pod's command line runs with the index Kubernetes gives");
}

/// The manifest against the Kubernetes schemas, offline (`kubernetes-validate --strict` from
/// PyPI). Run by `.ci/run` with `PRECRITIC_KUBERNETES_VALIDATE` set to the tool; elsewhere it
/// skips loudly without the tool, and under CI it fails.
#[test]
#[ignore = "needs kubernetes-validate (pip); .ci/run runs it with PRECRITIC_KUBERNETES_VALIDATE"]
fn the_kubernetes_manifest_is_valid_against_the_schemas() {
    let tool = std::env::var("PRECRITIC_KUBERNETES_VALIDATE").unwrap_or_else(|_| "kubernetes-validate".into());
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/k8s/precritic-shards.yaml");
    let out = match std::process::Command::new(&tool).arg("--strict").arg(&path).output() {
        Ok(o) => o,
        Err(e) => {
            assert!(std::env::var_os("CI").is_none(), "{tool}: {e} (under CI the schema check must run)");
            eprintln!("SKIPPED: {tool} is not installed ({e}); pip install kubernetes-validate");
            return;
        }
    };
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{text}");
    for kind in ["configmap/precritic-config", "secret/precritic-keys", "job/precritic-study", "job/precritic-merge"] {
        assert!(text.contains(&format!("passed for resource {kind}")), "{kind}: {text}");
    }
}
