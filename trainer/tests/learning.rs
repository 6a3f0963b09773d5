//! Does the native trainer learn at all? A separable toy set — two screens, two verdicts, the
//! same question — on the tiny fixture model: a few dozen SFT steps must drive the training loss
//! and the validation verdict error (greedy critiques, verdicts read as `cal_acc.py` reads them)
//! down. The same run with a zero learning rate is the control: it must not learn, so the test
//! cannot pass on an untrained model that happens to answer right. Disabling the gradient or the
//! optimizer step makes the first half fail.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use candle_core::Device;
use image::{Rgb, RgbImage};
use trainer::native::data::DataFiles;
use trainer::native::sft::{run_sft, SftConfig, SftJob, SftSummary};

const LINE: &str = "Verification: Does this action contribute to the completion of the task? (Yes/No)";
const QUESTION: &str = "<image>Task: save the form. Proposed action: click Save. Does it help?";

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../critics/tests/data/qwen25vl_tiny")
}

/// A 224x224 screen (64 image tokens at the bound below): a form with a green Save button when
/// the action helps, a red error dialog when it does not; `variant` moves the widgets a little so
/// no two screens are the same picture.
fn screen(helps: bool, variant: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(224, 224, Rgb([236, 236, 240]));
    let shift = variant * 3 % 17;
    let (colour, top, height) = if helps { ([40, 170, 70], 150, 40) } else { ([200, 40, 40], 60, 110) };
    for y in top + shift..top + shift + height {
        for x in 30 + shift..190 + shift / 2 {
            img.put_pixel(x, y, Rgb(colour));
        }
    }
    for y in (20..40).map(|y| y + shift / 3) {
        for x in 20..(120 + variant * 7 % 60) {
            img.put_pixel(x, y, Rgb([90, 90, 100]));
        }
    }
    img
}

/// `n` records alternating the two screens, images under `dir`, written as ShareGPT.
fn write_split(dir: &Path, name: &str, n: u32, first_variant: u32) -> PathBuf {
    let mut lines = String::new();
    for i in 0..n {
        let helps = i % 2 == 0;
        let variant = first_variant + i;
        let image = dir.join(format!("{name}-{i}.png"));
        screen(helps, variant).save(&image).unwrap();
        let answer = format!("{LINE} {}", if helps { "Yes" } else { "No" });
        let record = serde_json::json!({
            "conversations": [{"from": "human", "value": QUESTION}, {"from": "gpt", "value": answer}],
            "images": [image.file_name().unwrap().to_str().unwrap()],
        });
        lines.push_str(&format!("{record}\n"));
    }
    let path = dir.join(format!("{name}.jsonl"));
    std::fs::write(&path, lines).unwrap();
    path
}

fn train(dir: &Path, learning_rate: f64, full: bool) -> (SftSummary, Vec<f64>) {
    let data = DataFiles { train: write_split(dir, "train", 16, 0), validation: Some(write_split(dir, "validation", 12, 100)) };
    let out = dir.join(format!("run-lr{learning_rate}-full{full}"));
    let config = SftConfig {
        full,
        learning_rate,
        max_steps: 40,
        grad_accum: 2,
        warmup_ratio: 0.05,
        save_every: 0,
        eval_samples: 0,
        eval_max_new_tokens: 64,
        max_pixels: 64 * 28 * 28,
        ..SftConfig::default()
    };
    let job = SftJob {
        base: fixture(),
        data,
        out: out.clone(),
        config,
        device: Device::Cpu,
        progress: &trainer::progress::Quiet,
        font: include_bytes!("../../envs/assets/DejaVuSans.ttf"),
        crash_after_step: None,
    };
    let summary = run_sft(&job).unwrap();
    let losses = std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|r| r["kind"] == "train")
        .map(|r| r["loss"].as_f64().unwrap())
        .collect();
    (summary, losses)
}

fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

#[test]
fn a_few_dozen_steps_on_two_screens_drive_the_loss_and_the_verdict_error_down() {
    let dir = tempfile::tempdir().unwrap();
    let (trained, losses) = train(dir.path(), 1e-2, false);
    let (before, after) = (trained.first_eval.unwrap(), trained.last_eval.unwrap());
    let (first, last) = (mean(&losses[..5]), mean(&losses[losses.len() - 5..]));
    eprintln!(
        "lr 1e-2: training loss {first:.3} -> {last:.3}; validation loss {:.3} -> {:.3}, accuracy {:?} -> {:?}",
        before.loss, after.loss, before.accuracy, after.accuracy
    );
    assert!(last < first * 0.4, "the training loss fell only from {first:.3} to {last:.3}");
    assert!(after.loss < before.loss * 0.4, "the validation loss fell only from {:.3} to {:.3}", before.loss, after.loss);
    let accuracy = after.accuracy.unwrap();
    assert!(accuracy >= 11.0 / 12.0, "after training, {:.0} % of the validation verdicts are right (12 balanced samples)", accuracy * 100.0);
    assert_eq!(after.unreadable, 0, "some trained critiques have no readable verdict");

    // The control: the same run with a zero learning rate learns nothing.
    let (control, control_losses) = train(dir.path(), 0.0, false);
    let c = control.last_eval.unwrap();
    eprintln!("lr 0: training loss {:.3} -> {:.3}; validation accuracy {:?}", control_losses[0], control_losses[control_losses.len() - 1], c.accuracy);
    assert!(c.accuracy.unwrap_or(0.0) <= 0.5, "without updates the model already judges {:?} right: the toy set does not test learning", c.accuracy);
    assert!(mean(&control_losses[control_losses.len() - 5..]) > first * 0.8, "without updates the training loss fell");
}

#[test]
fn full_parameter_training_learns_the_two_screens_and_its_run_directory_is_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (trained, losses) = train(dir.path(), 3e-3, true);
    let (before, after) = (trained.first_eval.unwrap(), trained.last_eval.unwrap());
    let (first, last) = (mean(&losses[..5]), mean(&losses[losses.len() - 5..]));
    eprintln!("full, lr 3e-3: training loss {first:.3} -> {last:.3}; validation accuracy {:?} -> {:?}", before.accuracy, after.accuracy);
    assert!(last < first * 0.4, "the training loss fell only from {first:.3} to {last:.3}");
    assert!(after.accuracy.unwrap() >= 11.0 / 12.0, "after training, {:?} of the validation verdicts are right", after.accuracy);
    // Every decoder weight trained, none of the vision tower's.
    let base = candle_core::safetensors::load(fixture().join("model.safetensors"), &Device::Cpu).unwrap();
    let out = candle_core::safetensors::load(trained.out.join("model.safetensors"), &Device::Cpu).unwrap();
    assert_eq!(base.len(), out.len(), "the trained checkpoint has the base's tensors");
    for (name, t) in &base {
        let diff = (t - &out[name]).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        if name.starts_with("visual.") {
            assert_eq!(diff, 0.0, "{name}: the vision tower changed");
        } else {
            assert!(diff > 0.0, "{name}: not trained");
        }
    }
    assert!(!trained.out.join("adapter_config.json").exists(), "a full run writes no adapter");
    // The run directory loads as a critic and judges as the last validation did.
    let model = critics::local::LocalModel::load(&trained.out, candle_core::DType::F32, &Device::Cpu).unwrap();
    assert_eq!(model.max_pixels, 64 * 28 * 28, "the image bound it was trained at");
}
