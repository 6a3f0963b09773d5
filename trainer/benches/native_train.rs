//! Native training and batched generation speed on CPU, with HF transformers + peft measured in
//! the same command on the same checkpoint and inputs when `PRECRITIC_HF_PYTHON` names a Python
//! with torch, transformers and peft (it runs `scripts/bench_native.py`):
//!
//! - the LoRA SFT step (forward, backward, clip, AdamW) in tokens/s at batch 1, on the tiny
//!   fixture model, at 1 024 tokens and at 3 584 (a critic prompt's length with the tiny
//!   tokenizer), against transformers + peft;
//! - batched generation: tokens/s at batch 1, 4 and 16 (one prompt, its samples decoded together);
//! - with `PRECRITIC_BENCH_REALISTIC=1`: a random Qwen2.5-VL with a 0.5B-class decoder and an
//!   8-block, 1280-wide vision tower (built by `scripts/bench_native.py build-realistic` at bench
//!   time, never committed; ~2.6 GB of f32 weights): prefill, decode and the SFT step against HF;
//! - quantized weights (`quant=q8_0`, `quant=q4k`): prefill and decode of the tiny model (and of
//!   the realistic one with `PRECRITIC_BENCH_REALISTIC=1`) against HF f32 and precritic f32.
//!
//! `PRECRITIC_BENCH_INFER_ONLY=1` skips the training and batched-generation rows;
//! `PRECRITIC_BENCH_TRAIN_ONLY=1` runs only the SFT rows; `PRECRITIC_BENCH_REALISTIC_DIR=DIR`
//! reuses a realistic checkpoint built before (`scripts/bench_native.py build-realistic DIR`).
//!
//! `PRECRITIC_HF_PYTHON=/tmp/hf/bin/python cargo bench -p precritic-trainer --bench native_train`

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use critics::local::lora::{Init, LoraConfig};
use critics::local::model::{Cache, Mode, SeqInput};
use critics::local::quant::Quant;
use critics::local::{BatchOptions, LocalModel, Sampling};
use trainer::native::optim::{clip_grad_norm, AdamW, AdamWConfig};
use trainer::native::{accumulate, target_logprobs};

// The `precritic` binary's allocator: glibc's returns large blocks to the kernel and faults
// them back in on the next step (a fifth of a tiny-model SFT step's CPU time was page faults).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A prompt with one image, padded with text tokens to `len`; the last 200 tokens are trained.
struct Inputs {
    ids: Vec<u32>,
    pv: Tensor,
    grid: [usize; 3],
    labels_from: usize,
}

fn inputs(m: &LocalModel, len: usize) -> Inputs {
    let img = std::fs::read(repo().join("critics/tests/data/qwen25vl_tiny/image_0.png")).unwrap();
    let p = m.prompt("You are a GUI critic.", "Judge the proposed action on this screen.", Some(&img), "").unwrap();
    let filler = m.encode("The click lands on the Save button, which is what the task needs. ").unwrap();
    let mut ids = p.ids.clone();
    let mut k = 0;
    while ids.len() < len {
        ids.push(filler[k % filler.len()]);
        k += 1;
    }
    ids.truncate(len.max(p.ids.len()));
    let labels_from = ids.len().saturating_sub(200).max(p.ids.len());
    Inputs { ids, pv: p.pixel_values.unwrap(), grid: p.grids[0], labels_from }
}

fn write_inputs(i: &Inputs, path: &Path) {
    let mut map: HashMap<String, Tensor> = HashMap::new();
    let d = Device::Cpu;
    map.insert("input_ids".into(), Tensor::from_vec(i.ids.iter().map(|&x| x as i64).collect::<Vec<_>>(), i.ids.len(), &d).unwrap());
    map.insert("pixel_values".into(), i.pv.clone());
    map.insert("image_grid_thw".into(), Tensor::from_vec(i.grid.iter().map(|&x| x as i64).collect::<Vec<_>>(), (1, 3), &d).unwrap());
    map.insert("labels_from".into(), Tensor::from_vec(vec![i.labels_from as i64], 1, &d).unwrap());
    candle_core::safetensors::save(&map, path).unwrap();
}

fn hf(args: &[&str]) -> Option<serde_json::Value> {
    let py = std::env::var("PRECRITIC_HF_PYTHON").ok()?;
    let out = std::process::Command::new(py).arg(repo().join("scripts/bench_native.py")).args(args).output().expect("run the HF side");
    let text = String::from_utf8_lossy(&out.stdout);
    match serde_json::from_str(text.lines().last().unwrap_or("")) {
        Ok(v) => Some(v),
        Err(_) => panic!("HF side failed: {text}{}", String::from_utf8_lossy(&out.stderr)),
    }
}

/// LoRA SFT steps/s → tokens/s (sequence tokens per second), after one warm-up step.
fn sft_tokens_per_s(dir: &Path, i: &Inputs, steps: usize) -> f64 {
    let mut m = LocalModel::load(dir, DType::F32, &Device::Cpu).unwrap();
    let adapters = m.model.attach_lora(&LoraConfig::default(), Init::Fresh(0)).unwrap();
    let vars = adapters.vars();
    let mut opt = AdamW::new(vars.clone(), AdamWConfig::default()).unwrap();
    let seq = SeqInput { ids: &i.ids, pixel_values: Some(&i.pv), grids: std::slice::from_ref(&i.grid) };
    let positions: Vec<usize> = (i.labels_from - 1..i.ids.len() - 1).collect();
    let targets: Vec<u32> = i.ids[i.labels_from..].to_vec();
    let mut elapsed = 0.0;
    for step in 0..=steps {
        let t = Instant::now();
        let logits = m.model.logits_at(&[seq], std::slice::from_ref(&positions), Mode::train(0)).unwrap();
        let loss = (target_logprobs(&logits, &targets, 1.0).unwrap().sum_all().unwrap().neg().unwrap() / targets.len() as f64).unwrap();
        let mut grads = vec![None; vars.len()];
        accumulate(&mut grads, &vars, &loss.backward().unwrap()).unwrap();
        clip_grad_norm(&mut grads, 1.0).unwrap();
        opt.step(&grads, 1e-4).unwrap();
        if step > 0 {
            elapsed += t.elapsed().as_secs_f64();
        }
    }
    (i.ids.len() * steps) as f64 / elapsed
}

fn infer_tokens_per_s(m: &LocalModel, i: &Inputs, new: usize) -> (f64, f64) {
    // A warm-up prefill, then the timed one into a fresh cache, as HF's is (a second prefill
    // into the same cache would attend over twice the keys).
    m.model.prefill(&i.ids, Some(&i.pv), &[i.grid], &mut Cache::default(), false).unwrap();
    let mut cache = Cache::default();
    let t = Instant::now();
    let mut logits = m.model.prefill(&i.ids, Some(&i.pv), &[i.grid], &mut cache, false).unwrap();
    let prefill = i.ids.len() as f64 / t.elapsed().as_secs_f64();
    let t = Instant::now();
    for _ in 0..new {
        let next = logits.squeeze(0).unwrap().argmax(0).unwrap().to_scalar::<u32>().unwrap();
        logits = m.model.extend(&[next], &mut cache, false).unwrap();
    }
    (prefill, new as f64 / t.elapsed().as_secs_f64())
}

fn ratio(name: &str, ours: f64, theirs: Option<f64>) {
    match theirs {
        Some(h) => println!("  {name:<28} precritic {ours:>9.1} tokens/s   HF {h:>9.1} tokens/s   ratio {:.2}x", ours / h),
        None => println!("  {name:<28} precritic {ours:>9.1} tokens/s   (set PRECRITIC_HF_PYTHON for HF)"),
    }
}

/// Prefill and decode at f32, q8_0 and q4k on one checkpoint, against HF f32 on the same inputs.
fn inference_rows(dir: &Path, i: &Inputs, inputs_path: &Path, new: usize) {
    let h = hf(&["infer", dir.to_str().unwrap(), inputs_path.to_str().unwrap(), &new.to_string()]);
    let (hp, hd) = (h.as_ref().map(|v| v["hf_prefill_tokens_per_s"].as_f64().unwrap()), h.as_ref().map(|v| v["hf_decode_tokens_per_s"].as_f64().unwrap()));
    let m = LocalModel::load(dir, DType::F32, &Device::Cpu).unwrap();
    let (prefill, decode) = infer_tokens_per_s(&m, i, new);
    drop(m);
    ratio(&format!("prefill f32, {} tokens", i.ids.len()), prefill, hp);
    ratio("decode f32", decode, hd);
    for quant in [Quant::Q8_0, Quant::Q4K] {
        let mut m = LocalModel::load(dir, DType::F32, &Device::Cpu).unwrap();
        let summary = m.model.quantize(quant).unwrap();
        let (p, d) = infer_tokens_per_s(&m, i, new);
        ratio(&format!("prefill {quant}"), p, hp);
        ratio(&format!("decode {quant}"), d, hd);
        println!("    {quant}: {summary}; vs precritic f32: prefill {:.2}x, decode {:.2}x", p / prefill, d / decode);
    }
}

fn main() {
    // As the binary does: otherwise every candle matrix product reads /proc/cpuinfo.
    critics::local::device::settle_cpu_threads();
    // As `precritic train` does.
    harness::memory::keep_freed_memory_mapped();
    let tiny = repo().join("critics/tests/data/qwen25vl_tiny");
    let tmp = tempfile::tempdir().unwrap();
    let m = LocalModel::load(&tiny, DType::F32, &Device::Cpu).unwrap();
    let infer_only = std::env::var("PRECRITIC_BENCH_INFER_ONLY").is_ok();
    println!("tiny Qwen2.5-VL (2 layers, hidden 64), f32 and quantized, CPU, one prompt, greedy decoding");
    let train_only = std::env::var("PRECRITIC_BENCH_TRAIN_ONLY").is_ok();
    if !train_only {
        let i = inputs(&m, 512);
        let path = tmp.path().join("inputs-tiny-512.safetensors");
        write_inputs(&i, &path);
        inference_rows(&tiny, &i, &path, 64);
    }
    if infer_only {
        return realistic(tmp.path(), true, false);
    }
    println!();
    println!("tiny Qwen2.5-VL (2 layers, hidden 64), f32, CPU, batch 1, LoRA r 8 on all 7 projections");
    for len in [1024, 3584] {
        let i = inputs(&m, len);
        let path = tmp.path().join(format!("inputs-{len}.safetensors"));
        write_inputs(&i, &path);
        let ours = sft_tokens_per_s(&tiny, &i, 8);
        let theirs = hf(&["sft", tiny.to_str().unwrap(), path.to_str().unwrap(), "8"]).map(|v| v["hf_sft_tokens_per_s"].as_f64().unwrap());
        ratio(&format!("SFT step, {} tokens", i.ids.len()), ours, theirs);
    }
    if train_only {
        return realistic(tmp.path(), false, true);
    }

    println!("\nbatched generation (tiny model, one 1024-token prompt, 32 new tokens per row, greedy)");
    let i = inputs(&m, 1024);
    let prompt = critics::local::Prompt {
        ids: i.ids.clone(),
        pixel_values: Some(i.pv.clone()),
        grids: vec![i.grid],
        rendered: String::new(),
        reuse_points: Vec::new(),
        images_digest: String::new(),
    };
    let s = Sampling { temperature: 0.0, top_p: 1.0, max_new_tokens: 32, seed: 0 };
    let mut base = None;
    for rows in [1usize, 4, 16] {
        let t = Instant::now();
        let out = m.generate_batch(&[&prompt], rows, &s, &vec![0; rows], BatchOptions::default()).unwrap();
        let tokens: usize = out.iter().map(|g| g.ids.len()).sum();
        let tps = tokens as f64 / t.elapsed().as_secs_f64();
        let b = *base.get_or_insert(tps);
        println!("  batch {rows:>2}: {tps:>8.1} tokens/s ({:.2}x batch 1)", tps / b);
    }

    realistic(tmp.path(), false, false);
}

fn realistic(tmp: &Path, infer_only: bool, train_only: bool) {
    if std::env::var("PRECRITIC_BENCH_REALISTIC").is_ok() {
        // A checkpoint built earlier by `scripts/bench_native.py build-realistic DIR` is reused.
        let dir = match std::env::var("PRECRITIC_BENCH_REALISTIC_DIR") {
            Ok(d) => PathBuf::from(d),
            Err(_) => {
                let dir = tmp.join("realistic");
                hf(&["build-realistic", dir.to_str().unwrap()]).expect("PRECRITIC_BENCH_REALISTIC needs PRECRITIC_HF_PYTHON to build the checkpoint");
                dir
            }
        };
        println!("\nrealistic shape: a random Qwen2.5-VL (decoder hidden 896 x 24 layers, 14/2 heads; vision 8 x 1280), f32, CPU");
        let m = LocalModel::load(&dir, DType::F32, &Device::Cpu).unwrap();
        let i = inputs(&m, 512);
        drop(m);
        let path = tmp.join("inputs-realistic.safetensors");
        write_inputs(&i, &path);
        if !train_only {
            inference_rows(&dir, &i, &path, 16);
        }
        if infer_only {
            return;
        }
        let ours = sft_tokens_per_s(&dir, &i, 2);
        let theirs = hf(&["sft", dir.to_str().unwrap(), path.to_str().unwrap(), "2"]).map(|v| v["hf_sft_tokens_per_s"].as_f64().unwrap());
        ratio(&format!("SFT step, {} tokens", i.ids.len()), ours, theirs);
    }
}
