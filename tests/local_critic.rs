//! End-to-end: the in-process critic `local:PATH` (candle Qwen2.5-VL) through the real binary in
//! `run`, `replay` and `bench run`, on the tiny random checkpoint of `critics/tests/data/`. Its
//! critiques are noise (random weights); what is checked is that it plugs into every driver:
//! prompts with the screenshot, generation, usage, verdicts read (unparseable ones handled by the
//! policy), resumable outputs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod util;

use std::path::Path;

use serde_json::Value;
use util::{read_json, Sandbox};

fn spec() -> String {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("critics/tests/data/qwen25vl_tiny");
    // Small images keep the tiny model's vision tower cheap in a debug build.
    format!("local:{}(max_new_tokens=6, max_pixels=50176)", dir.display())
}

#[test]
fn local_critic_runs_in_run_replay_and_bench() {
    let sb = Sandbox::new();
    let critics = format!("none,{}", spec());
    sb.run(&["run", "--tasks", "contacts.add", "--seeds", "1", "--max-steps", "3", "--critics", &critics, "--run-dir", "r", "-q", "--no-cache"]).expect_code(0);
    let report = read_json(&sb.path("r/report.json"));
    let group = report["groups"]
        .as_array()
        .unwrap()
        .iter()
        .find(|g| g["critic"].as_str().unwrap().starts_with("local:"))
        .expect("a group for the local critic")
        .clone();
    assert_eq!(group["episodes"], 1, "{group}");
    let journal = std::fs::read_to_string(sb.path("r/journal.jsonl")).unwrap();
    let critiques: Vec<Value> = journal
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|e| e["event"] == "attempt" && e["cell"]["critic"].as_str().unwrap_or("").starts_with("local:"))
        .map(|e| e["critique"].clone())
        .collect();
    assert!(!critiques.is_empty());
    for c in &critiques {
        assert!(c["usage"]["input_tokens"].as_u64().unwrap() > 100, "the prompt with the image: {c}");
        let out = c["usage"]["output_tokens"].as_u64().unwrap();
        assert!((1..=6).contains(&out), "max_new_tokens bounds the critique: {c}");
    }
    let manifest = read_json(&sb.path("r/manifest.json"));
    assert!(manifest["critics"].to_string().contains("candle"), "{}", manifest["critics"]);

    // The same model as an outcome critic: two screens of each finished episode in one prompt.
    let outcome = spec().replace("max_pixels=50176)", "max_pixels=50176, screenshots=2)");
    sb.run(&[
        "run",
        "--tasks",
        "contacts.add",
        "--seeds",
        "1",
        "--max-steps",
        "3",
        "--critics",
        &critics,
        "--run-dir",
        "r",
        "-q",
        "--no-cache",
        "--outcome-critic",
        &outcome,
    ])
    .expect_code(0);
    let outcomes_dir = sb.path("r/outcomes");
    let file = std::fs::read_dir(&outcomes_dir).unwrap().flatten().map(|e| e.path()).find(|p| p.extension().is_some_and(|x| x == "jsonl")).unwrap();
    let records: Vec<Value> = std::fs::read_to_string(&file).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(records.len(), 2, "one judgement per finished episode");
    for r in &records {
        let screens = r["screenshots"].as_array().unwrap().len();
        assert!((1..=2).contains(&screens), "{r}");
        let u = &r["judgement"]["usage"];
        assert!(u["input_tokens"].as_u64().unwrap() > 100 * screens as u64, "the prompt holds the screens: {r}");
        assert!((1..=6).contains(&u["output_tokens"].as_u64().unwrap()), "{r}");
        assert!(r["judgement"]["prompt"].as_str().unwrap().contains("Has the task been completed?"));
    }
    assert_eq!(read_json(&sb.path("r/report.json"))["outcomes"][0]["judged"], 2);

    // Replay the recorded proposals with the local critic.
    let rep = sb.run(&["replay", "r", "--critic", &spec(), "--json", "-q"]).expect_code(0);
    let s: Value = serde_json::from_str(&rep.stdout).unwrap();
    assert!(s[0]["judged"].as_u64().unwrap() > 0, "{s}");

    // And a few benchmark rows.
    let bench = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/sim");
    let data = sb.path("data");
    for file in ["mobile.jsonl", "desktop.jsonl", "web.jsonl"] {
        let text = std::fs::read_to_string(bench.join(file)).unwrap();
        let mut kept = String::new();
        for line in text.lines().take(1) {
            let row: Value = serde_json::from_str(line).unwrap();
            let img = row["image"].as_str().unwrap();
            std::fs::create_dir_all(data.join(img).parent().unwrap()).unwrap();
            std::fs::copy(bench.join(img), data.join(img)).unwrap();
            kept.push_str(line);
            kept.push('\n');
        }
        std::fs::write(data.join(file), kept).unwrap();
    }
    let ran = sb.run(&["bench", "run", "--data", "data", "--critics", &spec(), "--out", "o", "--json", "-q"]).expect_code(0);
    let v: Value = serde_json::from_str(&ran.stdout).unwrap();
    assert_eq!(v["runs"][0]["judged"], 3, "{v}");

    // Quantized decoders: q8_0 at load, and llama.cpp's GGUF of the same model (gguf-py's golden).
    let gguf = Path::new(env!("CARGO_MANIFEST_DIR")).join("critics/tests/golden/qwen25vl_tiny_q8_0.gguf");
    for (n, extra) in ["quant=q8_0".to_string(), "quant=q4k".to_string(), format!("gguf={}", gguf.display())].iter().enumerate() {
        let quantized = spec().replace("max_pixels=50176)", &format!("max_pixels=50176, {extra})"));
        let out = format!("q{n}");
        let ran = sb.run(&["bench", "run", "--data", "data", "--critics", &quantized, "--out", &out, "--json", "-q"]).expect_code(0);
        let v: Value = serde_json::from_str(&ran.stdout).unwrap();
        assert_eq!(v["runs"][0]["judged"], 3, "{extra}: {v}");
    }
    let bad = sb.run(&["bench", "run", "--data", "data", "--critics", &spec().replace("max_pixels=50176)", "max_pixels=50176, quant=q3)"), "--out", "qbad"]);
    assert_ne!(bad.code, 0);
    assert!(bad.stderr.contains("`quant`: \"q3\" is not a quantization (q8_0 or q4k)"), "{}", bad.stderr);

    // A bad checkpoint path fails before any work, naming the file.
    let bad = sb.run(&["run", "--critics", "local:/nonexistent/ckpt", "--run-dir", "bad"]);
    assert_ne!(bad.code, 0);
    assert!(bad.stderr.contains("/nonexistent/ckpt"), "{}", bad.stderr);
    assert!(!sb.path("bad").exists());
}
