//! `precritic train sft | grpo | merge` end to end on the tiny fixture model and a small
//! synthesized corpus: the run directory's files, a killed SFT run resuming to the byte-identical
//! adapter of an uninterrupted one (without duplicated metrics), GRPO from the merged SFT
//! checkpoint, the results used as critics by `bench run` and `run` (`local:OUT`, an adapter
//! directory, and `local:BASE(adapter=DIR)`), and bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod util;

use std::path::{Path, PathBuf};

use serde_json::Value;
use util::{read_json, Sandbox};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("critics/tests/data/qwen25vl_tiny")
}

fn lines(p: &Path) -> Vec<Value> {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// Small and fast: 1 sample per step, 64 image tokens, short validation.
fn sft_args<'a>(fixture: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "-q",
        "train",
        "sft",
        "--model",
        fixture,
        "--data",
        "data",
        "--out",
        out,
        "--max-steps",
        "4",
        "--save-every",
        "2",
        "--grad-accum",
        "1",
        "--max-samples",
        "12",
        "--lr",
        "0.01",
        "--max-pixels",
        "50176",
        "--eval-samples",
        "2",
        "--eval-max-new-tokens",
        "4",
        "--json",
    ];
    v.extend_from_slice(extra);
    v
}

#[test]
fn full_parameter_sft_resumes_after_a_kill_to_the_same_weights() {
    let sb = Sandbox::new();
    sb.run(&["-q", "synth", "--out", "data", "--sim-seeds", "1"]).expect_code(0);
    let fx = fixture().display().to_string();
    sb.run(&sft_args(&fx, "a", &["--full"])).expect_code(0);
    for f in ["model.safetensors", "config.json", "tokenizer.json", "precritic.json", "merged/model.safetensors", "checkpoints/step-000002/trained.safetensors"]
    {
        assert!(sb.path("a").join(f).is_file(), "a/{f} missing");
    }
    assert!(!sb.path("a/adapter_config.json").exists(), "a full run writes no adapter");
    let crashed = sb.run(&sft_args(&fx, "b", &["--full", "--crash-after-step", "2"]));
    assert_ne!(crashed.code, 0, "the crash hook aborts the process");
    let resumed = sb.run(&sft_args(&fx, "b", &["--full"])).expect_code(0);
    let s: Value = serde_json::from_str(&resumed.stdout).unwrap();
    assert_eq!(s["summary"]["resumed_from"], 2, "{s}");
    let same = std::fs::read(sb.path("a/model.safetensors")).unwrap() == std::fs::read(sb.path("b/model.safetensors")).unwrap();
    assert!(same, "the resumed full run's weights differ from the uninterrupted run's");
    let lora = sb.run(&sft_args(&fx, "c", &["--full", "--lora"]));
    assert_ne!(lora.code, 0, "--full and --lora together are refused");
}

#[test]
fn sft_resumes_after_a_kill_then_grpo_and_the_critics_run() {
    let sb = Sandbox::new();
    sb.run(&["-q", "synth", "--out", "data", "--sim-seeds", "1"]).expect_code(0);
    let fx = fixture().display().to_string();

    // Uninterrupted.
    let ran = sb.run(&sft_args(&fx, "a", &[])).expect_code(0);
    let summary: Value = serde_json::from_str(&ran.stdout).unwrap();
    assert_eq!(summary["summary"]["steps"], 4, "{summary}");
    for f in [
        "adapter_model.safetensors",
        "adapter_config.json",
        "precritic.json",
        "merged/model.safetensors",
        "merged/tokenizer.json",
        "plots/loss.png",
        "train.json",
    ] {
        assert!(sb.path("a").join(f).is_file(), "a/{f} missing");
    }
    let png = std::fs::read(sb.path("a/plots/loss.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let metrics = lines(&sb.path("a/metrics.jsonl"));
    let steps: Vec<u64> = metrics.iter().filter(|m| m["kind"] == "train").map(|m| m["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, vec![1, 2, 3, 4]);
    assert!(metrics.iter().filter(|m| m["kind"] == "train").all(|m| m["loss"].as_f64().unwrap().is_finite() && m["tokens_per_second"].as_f64().unwrap() > 0.0));
    assert_eq!(metrics.iter().filter(|m| m["kind"] == "eval").count(), 2, "validation before and after");
    let config = read_json(&sb.path("a/adapter_config.json"));
    assert_eq!(config["peft_type"], "LORA");
    assert_eq!(config["r"], 8);

    // Killed right after its step-2 checkpoint, then resumed: the same adapter, byte for byte.
    let crashed = sb.run(&sft_args(&fx, "b", &["--crash-after-step", "2"]));
    assert_ne!(crashed.code, 0, "the crash hook aborts the process");
    assert!(sb.path("b/checkpoints/step-000002/state.json").is_file());
    assert!(!sb.path("b/adapter_model.safetensors").exists(), "a killed run has no final adapter");
    let resumed = sb.run(&sft_args(&fx, "b", &[])).expect_code(0);
    let s: Value = serde_json::from_str(&resumed.stdout).unwrap();
    assert_eq!(s["summary"]["resumed_from"], 2, "{s}");
    let same = std::fs::read(sb.path("a/adapter_model.safetensors")).unwrap() == std::fs::read(sb.path("b/adapter_model.safetensors")).unwrap();
    assert!(same, "the resumed run's adapter differs from the uninterrupted run's");
    let steps: Vec<u64> = lines(&sb.path("b/metrics.jsonl")).iter().filter(|m| m["kind"] == "train").map(|m| m["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, vec![1, 2, 3, 4], "no step logged twice or lost");

    // Other settings on the same directory are refused, naming its train.json.
    let other = sb.run(&sft_args(&fx, "a", &["--lora-r", "4"]));
    assert_ne!(other.code, 0);
    assert!(other.stderr.contains("train.json"), "{}", other.stderr);

    // GRPO from the merged SFT checkpoint.
    let ran = sb
        .run(&[
            "-q",
            "train",
            "grpo",
            "--model",
            "a/merged",
            "--data",
            "data",
            "--out",
            "g",
            "--steps",
            "2",
            "--group-size",
            "4",
            "--prompts-per-step",
            "1",
            "--max-new-tokens",
            "12",
            "--json",
        ])
        .expect_code(0);
    let g: Value = serde_json::from_str(&ran.stdout).unwrap();
    assert_eq!(g["summary"]["steps"], 2, "{g}");
    let m = lines(&sb.path("g/metrics.jsonl"));
    assert_eq!(m.len(), 2);
    for r in &m {
        for k in ["reward", "accuracy", "format", "consistency", "kl", "clip_fraction", "response_length", "grad_norm"] {
            assert!(r[k].as_f64().is_some_and(f64::is_finite), "{k} in {r}");
        }
        assert!(r["response_length"].as_f64().unwrap() <= 12.0);
    }
    assert!(sb.path("g/merged/model.safetensors").is_file() && sb.path("g/plots/reward.png").is_file());

    // The trained critics in bench run and run: the run directory, the merged checkpoint, and
    // the adapter on an explicitly named base.
    let bench = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/sim");
    std::fs::create_dir_all(sb.path("bench")).unwrap();
    for file in ["mobile.jsonl", "desktop.jsonl", "web.jsonl"] {
        let text = std::fs::read_to_string(bench.join(file)).unwrap();
        let line = text.lines().next().unwrap();
        let row: Value = serde_json::from_str(line).unwrap();
        let img = row["image"].as_str().unwrap();
        std::fs::create_dir_all(sb.path("bench").join(img).parent().unwrap()).unwrap();
        std::fs::copy(bench.join(img), sb.path("bench").join(img)).unwrap();
        std::fs::write(sb.path("bench").join(file), format!("{line}\n")).unwrap();
    }
    let critics = format!("local:a(max_new_tokens=4),local:g/merged(max_new_tokens=4),local:{fx}(adapter=g,max_new_tokens=4,max_pixels=50176)");
    let ran = sb.run(&["-q", "bench", "run", "--data", "bench", "--critics", &critics, "--out", "o", "--json"]).expect_code(0);
    let v: Value = serde_json::from_str(&ran.stdout).unwrap();
    for r in v["runs"].as_array().unwrap() {
        assert_eq!(r["judged"], 3, "{r}");
    }
    sb.run(&["-q", "run", "--tasks", "contacts.add", "--seeds", "1", "--max-steps", "2", "--critics", "none,local:g(max_new_tokens=4)", "--run-dir", "r"])
        .expect_code(0);
    let report = read_json(&sb.path("r/report.json"));
    assert_eq!(report["groups"].as_array().unwrap().len(), 2);

    // train merge writes a checkpoint local: loads.
    sb.run(&["-q", "train", "merge", "--adapter", "g", "--out", "m2"]).expect_code(0);
    assert!(sb.path("m2/model.safetensors").is_file() && sb.path("m2/precritic.json").is_file());
}

/// The largest |value| of the `lora_B` tensors of a PEFT adapter (safetensors: an 8-byte header
/// length, a JSON header of offsets, then the data; the adapter is f32).
fn max_abs_lora_b(adapter: &Path) -> f32 {
    let bytes = std::fs::read(adapter).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    let mut max = 0f32;
    let mut seen = 0;
    for (name, t) in header.as_object().unwrap() {
        if !name.contains("lora_B") {
            continue;
        }
        seen += 1;
        assert_eq!(t["dtype"], "F32", "{name}");
        let (a, b) = (t["data_offsets"][0].as_u64().unwrap() as usize, t["data_offsets"][1].as_u64().unwrap() as usize);
        for c in data[a..b].chunks_exact(4) {
            max = max.max(f32::from_le_bytes(c.try_into().unwrap()).abs());
        }
    }
    assert!(seen > 0, "{}: no lora_B tensors", adapter.display());
    max
}

#[test]
fn grpo_updates_the_adapter_from_groups_whose_rewards_differ() {
    // A critic SFT-trained on short answers (a one-word rationale and the verification line) so
    // that sampled critiques at temperature 0.5 sometimes keep the format and verdict and sometimes
    // break them: rewards then differ inside a group, and the step must carry that signal into the
    // fresh adapter. A tiny Qwen3 judge decides the lexicon ties ("Ok." names no polarity).
    let sb = Sandbox::new();
    let fx = fixture();
    let question = "Verification: Does this action contribute to the completion of the task? (Yes/No)";
    let actions = ["tap Save", "tap Cancel", "type the name", "scroll down", "press Back", "tap Search", "open Settings", "tap Send"];
    let mut data = String::new();
    for (i, action) in actions.iter().enumerate() {
        let verdict = if i % 2 == 0 { "Yes" } else { "No" };
        let image = format!("image_{}.png", i % 2);
        std::fs::copy(fx.join(&image), sb.path(&image)).unwrap();
        let record = serde_json::json!({
            "conversations": [
                {"from": "human", "value": format!("<image>Task: add the contact. Action: {action}.")},
                {"from": "gpt", "value": format!("Ok.\n{question} {verdict}")},
            ],
            "images": [image],
        });
        data.push_str(&format!("{record}\n"));
    }
    std::fs::write(sb.path("short.jsonl"), data).unwrap();
    let fx_text = fx.display().to_string();
    let sft = [
        "-q",
        "train",
        "sft",
        "--model",
        &fx_text,
        "--data",
        "short.jsonl",
        "--out",
        "s",
        "--max-steps",
        "200",
        "--grad-accum",
        "1",
        "--lr",
        "0.003",
        "--max-pixels",
        "50176",
        "--save-every",
        "0",
        "--json",
    ];
    sb.run(&sft).expect_code(0);
    let judge = format!("qwen3-local:{}", Path::new(env!("CARGO_MANIFEST_DIR")).join("critics/tests/data/qwen3_tiny").display());
    let grpo = [
        "-q",
        "train",
        "grpo",
        "--model",
        "s/merged",
        "--data",
        "short.jsonl",
        "--out",
        "g",
        "--steps",
        "1",
        "--group-size",
        "16",
        "--prompts-per-step",
        "2",
        "--max-new-tokens",
        "40",
        "--temperature",
        "0.5",
        "--judge",
        &judge,
        "--json",
    ];
    sb.run(&grpo).expect_code(0);
    let m = lines(&sb.path("g/metrics.jsonl"));
    assert_eq!(m.len(), 1, "{m:?}");
    let step = &m[0];
    assert!(step["flat_groups"].as_u64().unwrap() < 2, "every group's rewards tied, so the step carried no signal: {step}");
    let reward = step["reward"].as_f64().unwrap();
    assert!(reward > 0.0 && reward < 1.0, "some critiques kept the format and verdict, some did not: {step}");
    assert!(step["grad_norm"].as_f64().unwrap() > 1e-4, "the advantages reached the gradient: {step}");
    // A fresh adapter starts with lora_B = 0 (PEFT's initialisation): only a real update moves it.
    let b = max_abs_lora_b(&sb.path("g/adapter_model.safetensors"));
    assert!(b > 0.0, "lora_B is still zero after the step");
}

#[test]
fn bad_training_input_is_named() {
    let sb = Sandbox::new();
    std::fs::write(sb.path("bad.jsonl"), "{\"conversations\": [{\"from\": \"human\", \"value\": \"hi\"}, {\"from\": \"gpt\", \"value\": \"ok\"}]}\n{\"conversations\": [{\"from\": \"robot\", \"value\": \"x\"}]}\n").unwrap();
    let fx = fixture().display().to_string();
    let ran = sb.run(&["-q", "train", "sft", "--model", &fx, "--data", "bad.jsonl", "--out", "o"]);
    assert_ne!(ran.code, 0);
    assert!(ran.stderr.contains("bad.jsonl:2") && ran.stderr.contains("conversations[0].from"), "{}", ran.stderr);
    let missing = sb.run(&["-q", "train", "grpo", "--model", "nowhere", "--out", "g"]);
    assert_ne!(missing.code, 0);
    assert!(missing.stderr.contains("nowhere"), "{}", missing.stderr);
}
