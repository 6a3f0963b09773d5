//! The candle Qwen2.5-VL against transformers, on the tiny random model that
//! `scripts/qwen25vl_fixture.py` built (`tests/data/qwen25vl_tiny/`): the rendered prompt and input
//! ids exactly, 3-D position ids and rope_delta exactly, pixel_values from our own preprocessing
//! within a documented tolerance, prefill logits from the reference pixel_values within 1e-4, the
//! greedy continuation token for token, p(Yes) at the verdict, and full-sequence log-probs
//! consistent with the prefill logits. Both images exercise partial attention windows; one is
//! RGBA and portrait.

#![cfg(feature = "candle")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use critics::local::model::{rope_index, Cache};
use critics::local::{preprocess, LocalModel, Sampling};
use serde_json::Value;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/qwen25vl_tiny")
}

struct Reference {
    tensors: std::collections::HashMap<String, Tensor>,
    json: Value,
}

fn reference() -> Reference {
    let tensors = candle_core::safetensors::load(dir().join("reference.safetensors"), &Device::Cpu).unwrap();
    let json: Value = serde_json::from_str(&std::fs::read_to_string(dir().join("reference.json")).unwrap()).unwrap();
    Reference { tensors, json }
}

impl Reference {
    fn t(&self, case: usize, name: &str) -> Tensor {
        self.tensors[&format!("case{case}.{name}")].clone()
    }

    fn ids(&self, case: usize, name: &str) -> Vec<u32> {
        self.t(case, name).to_vec1::<i64>().unwrap().into_iter().map(|x| x as u32).collect()
    }

    fn grid(&self, case: usize) -> [usize; 3] {
        let g: Vec<i64> = self.t(case, "image_grid_thw").flatten_all().unwrap().to_vec1().unwrap();
        [g[0] as usize, g[1] as usize, g[2] as usize]
    }
}

fn model() -> LocalModel {
    let mut m = LocalModel::load(&dir(), DType::F32, &Device::Cpu).unwrap();
    m.min_pixels = 3136;
    m.max_pixels = 200_704;
    m
}

const SYSTEM: &str = "You are a helpful assistant.";

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
}

#[test]
fn prompt_ids_positions_and_pixels_match_transformers() {
    let r = reference();
    let m = model();
    for case in 0..2 {
        let c = &r.json["cases"][case];
        let png = std::fs::read(dir().join(c["image"].as_str().unwrap())).unwrap();
        let prompt = m.prompt(SYSTEM, c["prompt_text"].as_str().unwrap(), Some(&png), "").unwrap();
        assert_eq!(prompt.rendered, c["rendered"].as_str().unwrap(), "case {case}: the chat template");
        assert_eq!(prompt.ids, r.ids(case, "input_ids"), "case {case}: input ids");
        assert_eq!(prompt.grids, vec![r.grid(case)], "case {case}: grid");
        // Positions exactly.
        let cfg = &m.model.config;
        let (pos, delta) = rope_index(&prompt.ids, &prompt.grids, cfg.image_token_id, cfg.vision_start_token_id, 2).unwrap();
        let want: Vec<Vec<i64>> = r.t(case, "position_ids").squeeze(1).unwrap().to_vec2().unwrap();
        assert_eq!(pos, want, "case {case}: 3-D position ids");
        assert_eq!(delta, r.t(case, "rope_delta").to_vec1::<i64>().unwrap()[0], "case {case}: rope_delta");
        // Our PIL-exact preprocessing against the processor's pixel_values. Tolerance: the
        // processor's float rounding of rescale/normalise (differences of 1e-6 order); a
        // different resampled byte would show as >= 1/255/0.27 ≈ 0.0146.
        let ours = prompt.pixel_values.unwrap();
        let diff = max_abs_diff(&ours, &r.t(case, "pixel_values"));
        eprintln!("case {case}: pixel_values max abs diff {diff:e}");
        assert!(diff < 1e-5, "case {case}: pixel_values differ by {diff}");
        let p = preprocess::preprocess(&png, 3136, 200_704, 14, 2, 2, preprocess::PassOrder::default()).unwrap();
        assert_eq!(p.tokens(2), prompt.ids.iter().filter(|&&t| t == cfg.image_token_id).count());
    }
}

#[test]
fn prefill_logits_greedy_and_p_yes_match_transformers() {
    let r = reference();
    let m = model();
    for case in 0..2 {
        let c = &r.json["cases"][case];
        let ids = r.ids(case, "input_ids");
        let pv = r.t(case, "pixel_values");
        let grids = [r.grid(case)];
        let mut cache = Cache::default();
        let logits = m.model.prefill(&ids, Some(&pv), &grids, &mut cache, true).unwrap();
        let diff = max_abs_diff(&logits, &r.t(case, "logits"));
        eprintln!("case {case}: prefill logits max abs diff {diff:e}");
        assert!(diff < 1e-4, "case {case}: prefill logits differ by {diff} (max abs)");

        // Greedy continuation, token for token (from our own preprocessing).
        let png = std::fs::read(dir().join(c["image"].as_str().unwrap())).unwrap();
        let prompt = m.prompt(SYSTEM, c["prompt_text"].as_str().unwrap(), Some(&png), "").unwrap();
        let want: Vec<u32> = c["greedy"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect();
        let (got, _) = m.generate(&prompt, &Sampling { max_new_tokens: want.len(), ..Sampling::default() }).unwrap();
        assert_eq!(got, want, "case {case}: greedy continuation");

        // p(Yes) after the critique prefix.
        let scored = m.prompt(SYSTEM, c["prompt_text"].as_str().unwrap(), Some(&png), c["score_prefix"].as_str().unwrap()).unwrap();
        assert_eq!(scored.ids, r.ids(case, "scored_input_ids"), "case {case}: scored ids");
        let (y, n) = (c["yes_id"].as_u64().unwrap() as u32, c["no_id"].as_u64().unwrap() as u32);
        assert_eq!((m.single_token(" Yes"), m.single_token(" No")), (Some(y), Some(n)));
        let p = m.p_yes_next(&scored, y, n).unwrap();
        let want_p = c["p_yes"].as_f64().unwrap();
        eprintln!("case {case}: p(Yes) {p} vs transformers {want_p}");
        assert!((p - want_p).abs() < 1e-4, "case {case}: p(Yes) {p} vs {want_p}");

        // The same p(Yes) from the prompt's cache, running only the critique prefix's tokens.
        let continued = m.continued(&prompt, c["score_prefix"].as_str().unwrap()).unwrap();
        assert_eq!(continued.ids, scored.ids, "case {case}: continued ids");
        let mut prompt_cache = Cache::default();
        m.model.prefill(&prompt.ids, prompt.pixel_values.as_ref(), &prompt.grids, &mut prompt_cache, false).unwrap();
        assert!(m.shares_prefix(&prompt, &prompt_cache, &continued), "case {case}: the critique should extend the prompt's cache");
        let shared = m.p_yes_after(&prompt, &prompt_cache, &continued, y, n).unwrap();
        eprintln!("case {case}: p(Yes) from the prompt's cache {shared} vs one prefill {p}");
        assert!((shared - want_p).abs() < 1e-4 && (shared - p).abs() < 1e-5, "case {case}: p(Yes) {shared} from the cache vs {p} ({want_p})");
        assert_eq!(prompt_cache.len, prompt.ids.len(), "the prompt's cache is left as it was");
    }
}

#[test]
fn sequence_logprobs_agree_with_one_prefill() {
    let r = reference();
    let m = model();
    let ids = r.ids(0, "input_ids");
    let (prompt_ids, cont) = ids.split_at(ids.len() - 6);
    let pv = r.t(0, "pixel_values");
    let prompt = critics::local::Prompt {
        ids: prompt_ids.to_vec(),
        pixel_values: Some(pv.clone()),
        grids: vec![r.grid(0)],
        rendered: String::new(),
        reuse_points: Vec::new(),
        images_digest: String::new(),
    };
    let lps = m.sequence_logprobs(&prompt, cont).unwrap();
    // From the reference logits of the whole sequence.
    let logits: Vec<Vec<f32>> = r.t(0, "logits").to_vec2().unwrap();
    for (k, &tok) in cont.iter().enumerate() {
        let row = &logits[prompt_ids.len() - 1 + k];
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        let lse = row.iter().map(|&l| (l as f64 - max).exp()).sum::<f64>().ln() + max;
        let want = row[tok as usize] as f64 - lse;
        assert!((lps[k] - want).abs() < 1e-4, "token {k}: {} vs {want}", lps[k]);
    }
}

#[test]
fn bf16_loads_and_runs_and_bad_checkpoints_are_named() {
    let m = LocalModel::load(&dir(), DType::BF16, &Device::Cpu).unwrap();
    let r = reference();
    let mut cache = Cache::default();
    let logits = m.model.prefill(&r.ids(1, "input_ids"), Some(&r.t(1, "pixel_values")), &[r.grid(1)], &mut cache, false).unwrap();
    assert_eq!(logits.dims(), &[1, 427]);
    // A checkpoint with the newer prefixes loads the same.
    let tmp = tempfile::tempdir().unwrap();
    for f in ["config.json", "tokenizer.json"] {
        std::fs::copy(dir().join(f), tmp.path().join(f)).unwrap();
    }
    let weights = candle_core::safetensors::load(dir().join("model.safetensors"), &Device::Cpu).unwrap();
    let renamed: std::collections::HashMap<String, Tensor> = weights
        .into_iter()
        .map(|(k, v)| {
            let k = if let Some(rest) = k.strip_prefix("visual.") {
                format!("model.visual.{rest}")
            } else if let Some(rest) = k.strip_prefix("model.") {
                format!("model.language_model.{rest}")
            } else {
                k
            };
            (k, v)
        })
        .collect();
    candle_core::safetensors::save(&renamed, tmp.path().join("model.safetensors")).unwrap();
    let m2 = LocalModel::load(tmp.path(), DType::F32, &Device::Cpu).unwrap();
    let mut cache = Cache::default();
    let a = m2.model.prefill(&r.ids(1, "input_ids"), Some(&r.t(1, "pixel_values")), &[r.grid(1)], &mut cache, true).unwrap();
    assert!(max_abs_diff(&a, &r.t(1, "logits")) < 1e-4);
    // A missing tensor and a missing tokenizer are named.
    let mut partial = candle_core::safetensors::load(dir().join("model.safetensors"), &Device::Cpu).unwrap();
    partial.remove("model.norm.weight");
    candle_core::safetensors::save(&partial, tmp.path().join("model.safetensors")).unwrap();
    let e = LocalModel::load(tmp.path(), DType::F32, &Device::Cpu).unwrap_err().to_string();
    assert!(e.contains("model.norm.weight"), "{e}");
    std::fs::remove_file(tmp.path().join("tokenizer.json")).unwrap();
    candle_core::safetensors::save(&renamed, tmp.path().join("model.safetensors")).unwrap();
    let e = LocalModel::load(tmp.path(), DType::F32, &Device::Cpu).unwrap_err().to_string();
    assert!(e.contains("tokenizer.json"), "{e}");
}

/// The synthetic image `scripts/qwen25vl_fixture.py` builds (`synthetic`), pixel for pixel.
fn synthetic_png(w: u32, h: u32, rgba: bool) -> Vec<u8> {
    let channels = if rgba { 4 } else { 3 };
    let mut px = Vec::with_capacity((w * h) as usize * channels);
    for y in 0..u64::from(h) {
        for x in 0..u64::from(w) {
            for c in 0..3u64 {
                let v = (x * (7 + 4 * c) + y * (13 + 2 * c) + ((x * y) >> (2 + c))) ^ (x >> 3) ^ (y << 1);
                px.push((v & 255) as u8);
            }
            if rgba {
                px.push(((x * 3 + y * 5) & 255) as u8);
            }
        }
    }
    let mut out = Vec::new();
    let color = if rgba { image::ExtendedColorType::Rgba8 } else { image::ExtendedColorType::Rgb8 };
    image::ImageEncoder::write_image(image::codecs::png::PngEncoder::new(&mut out), &px, w, h, color).unwrap();
    out
}

/// Every resize direction — both sides growing, both shrinking, one growing while the other
/// shrinks — and real screen sizes at OS-Oracle's bounds give exactly the 8-bit image the HF
/// processor resampled (recovered from its pixel_values; `resize_reference.json`).
#[test]
fn resampling_matches_the_processor_in_every_direction() {
    let reference: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir().join("resize_reference.json")).unwrap()).unwrap();
    let cases = reference["cases"].as_array().unwrap();
    assert!(cases.len() >= 10);
    let mut directions = std::collections::BTreeSet::new();
    for c in cases {
        let (w, h) = (c["width"].as_u64().unwrap() as u32, c["height"].as_u64().unwrap() as u32);
        let (lo, hi) = (c["min_pixels"].as_u64().unwrap(), c["max_pixels"].as_u64().unwrap());
        let png = synthetic_png(w, h, c["rgba"].as_bool().unwrap());
        let (rgb, size) = preprocess::resized_rgb(&png, lo, hi, 28, preprocess::PassOrder::Pillow13).unwrap();
        let want = [c["resized"][0].as_u64().unwrap() as u32, c["resized"][1].as_u64().unwrap() as u32];
        assert_eq!([size.width, size.height], want, "{w}x{h}: the smart-resized size");
        assert_eq!(harness::observation::hex_sha256(&rgb), c["sha256"].as_str().unwrap(), "{w}x{h} -> {want:?}: resampled bytes differ from the processor's");
        directions.insert((size.width.cmp(&w), size.height.cmp(&h)));
    }
    use std::cmp::Ordering::{Greater, Less};
    for d in [(Greater, Greater), (Less, Less), (Greater, Less), (Less, Greater)] {
        assert!(directions.contains(&d), "no case resizes {d:?}");
    }
    eprintln!("resampling matched Pillow {} on {} cases", reference["pillow"], cases.len());
}

#[test]
fn pillow_12_runs_the_horizontal_pass_first_where_13_does_not() {
    let png = synthetic_png(216, 480, false);
    let (a, _) = preprocess::resized_rgb(&png, 3136, 200_704, 28, preprocess::PassOrder::Pillow13).unwrap();
    let (b, _) = preprocess::resized_rgb(&png, 3136, 200_704, 28, preprocess::PassOrder::Pillow12).unwrap();
    assert_ne!(a, b, "the pass order changes the 8-bit rounding on a mixed resize");
    let max = a.iter().zip(&b).map(|(x, y)| x.abs_diff(*y)).max().unwrap();
    assert!(max > 0);
    let png = synthetic_png(600, 450, false);
    assert_eq!(
        preprocess::resized_rgb(&png, 3136, 200_704, 28, preprocess::PassOrder::Pillow13).unwrap(),
        preprocess::resized_rgb(&png, 3136, 200_704, 28, preprocess::PassOrder::Pillow12).unwrap(),
        "both shrink: the same order"
    );
}
