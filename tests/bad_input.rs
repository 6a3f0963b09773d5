//! End-to-end: bad input gets a clear error (exit 2) naming the thing, and loses nothing.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod util;

use util::Sandbox;

fn fails(sb: &Sandbox, args: &[&str], needle: &str) {
    let out = sb.run(args).expect_code(2);
    assert!(out.stderr.contains(needle), "`{}` should say {needle:?}:\n{}", args.join(" "), out.stderr);
}

#[test]
fn unknown_names_and_bad_values() {
    let sb = Sandbox::new();
    fails(&sb, &["run", "--tasks", "contacts.nope", "--run-dir", "r"], "no task matches `contacts.nope`");
    fails(&sb, &["run", "--critics", "none,rulez", "--run-dir", "r"], "unknown critic `rulez` (did you mean `rules`?)");
    fails(&sb, &["run", "--agent", "scriptd", "--run-dir", "r"], "unknown agent `scriptd`");
    fails(&sb, &["run", "--env", "osworl", "--run-dir", "r"], "unknown environment `osworl`");
    fails(&sb, &["run", "--critics", "random:2", "--run-dir", "r"], "not a probability");
    fails(&sb, &["run", "--agent", "scripted(iel=0.1, typo=1)", "--run-dir", "r"], "unknown parameter `typo`");
    fails(&sb, &["run", "--seeds", "0", "--run-dir", "r"], "selects no seed");
    fails(&sb, &["run", "--max-attempts", "0", "--run-dir", "r"], "--max-attempts must be at least 1");
    fails(&sb, &["run", "--critics", "none,none", "--run-dir", "r"], "listed twice");
    fails(&sb, &["run", "--bogus-flag"], "unexpected argument");
    // Numbers that are not finite, or absurd, are refused where they are read.
    fails(&sb, &["run", "--critics", "openai:m@http://127.0.0.1:9/v1(key_env=, timeout=inf)", "--run-dir", "r"], "`timeout`: \"inf\" is not a finite number");
    fails(&sb, &["run", "--critics", "openai:m@http://127.0.0.1:9/v1(key_env=, timeout=1e400)", "--run-dir", "r"], "not a finite number");
    fails(&sb, &["run", "--critics", "openai:m@http://127.0.0.1:9/v1(key_env=, temperature=nan)", "--run-dir", "r"], "`temperature`");
    fails(&sb, &["run", "--critics", "random:nan", "--run-dir", "r"], "not a probability");
    fails(&sb, &["run", "--sleep-after-action", "inf", "--run-dir", "r"], "--sleep-after-action");
    std::fs::write(sb.path("precritic.toml"), "[endpoints.local]\ntimeout_s = inf\n").unwrap();
    fails(&sb, &["run", "--run-dir", "r"], "timeout_s");
    std::fs::remove_file(sb.path("precritic.toml")).unwrap();
    assert!(!sb.path("r").exists(), "nothing is created when the plan is invalid");
}

#[test]
fn errors_print_one_prefix_and_say_where_they_looked() {
    let sb = Sandbox::new();
    let out = sb.run(&["tasks", "--env", "osworld", "--osworld-meta", "meta/test_all.json"]).expect_code(2);
    assert!(!out.stderr.contains("error: error:"), "{}", out.stderr);
    assert!(out.stderr.starts_with("error: meta/test_all.json: no such file") && out.stderr.contains("read from the working directory"), "{}", out.stderr);
    std::fs::create_dir_all(sb.path("evaluation_examples")).unwrap();
    std::fs::write(sb.path("evaluation_examples/test_all.json"), "{}").unwrap();
    let out = sb.run(&["tasks", "--env", "osworld", "--osworld-meta", "test_all.json"]).expect_code(2);
    assert!(out.stderr.contains("did you mean evaluation_examples/test_all.json?"), "{}", out.stderr);
}

#[test]
fn foreign_unreadable_and_mismatched_run_directories() {
    let sb = Sandbox::new();
    std::fs::create_dir(sb.path("other")).unwrap();
    std::fs::write(sb.path("other/notes.txt"), "mine").unwrap();
    fails(&sb, &["run", "--tasks", "clock.timer", "--seeds", "1", "--run-dir", "other"], "not a precritic run directory");
    assert_eq!(std::fs::read_dir(sb.path("other")).unwrap().count(), 1, "nothing written into a foreign directory");

    std::fs::write(sb.path("afile"), "x").unwrap();
    fails(&sb, &["run", "--tasks", "clock.timer", "--seeds", "1", "--run-dir", "afile"], "is not a directory");
    fails(&sb, &["report", "missing"], "no such run directory");

    sb.run(&["run", "--tasks", "clock.timer", "--seeds", "1", "-q", "--run-dir", "r"]).expect_code(0);
    fails(&sb, &["run", "--tasks", "clock.timer", "--seeds", "1", "--max-attempts", "2", "--run-dir", "r"], "different settings (max attempts 3 here, 2 now)");

    std::fs::write(sb.path("r/manifest.json"), "{\"format\": \"something-else\"}").unwrap();
    fails(&sb, &["report", "r"], "not a precritic run directory");
}
