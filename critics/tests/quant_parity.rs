//! Quantized weights against llama.cpp's reference, on the tiny fixture model: the goldens of
//! `scripts/golden_gguf.py` come from gguf-py (the package llama.cpp's converter writes GGUF files
//! with). candle's q8_0 quantizer must write gguf-py's bytes, candle must read Q4_K blocks as
//! gguf-py dequantizes them, a GGUF decoder must load as `local:DIR(gguf=FILE)` and give the
//! logits of `quant=q8_0`, and the quantized model must stay within a stated bound of f32 (and of
//! transformers' logits).

#![cfg(feature = "candle")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::quantized::{gguf_file, GgmlDType, QTensor};
use candle_core::{DType, Device, Tensor};
use critics::local::model::{Cache, Mode, SeqInput};
use critics::local::quant::{decoder_names, gguf_name, Quant};
use critics::local::LocalModel;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/qwen25vl_tiny")
}

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name)
}

fn read_gguf(path: &Path) -> HashMap<String, QTensor> {
    let mut f = std::fs::File::open(path).unwrap();
    let content = gguf_file::Content::read(&mut f).unwrap();
    let names: Vec<String> = content.tensor_infos.keys().cloned().collect();
    names.into_iter().map(|n| (n.clone(), content.tensor(&mut f, &n, &Device::Cpu).unwrap())).collect()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
}

#[test]
fn candle_quantizes_q8_0_to_gguf_py_bytes() {
    let gguf = read_gguf(&golden("qwen25vl_tiny_q8_0.gguf"));
    let weights = candle_core::safetensors::load(dir().join("model.safetensors"), &Device::Cpu).unwrap();
    let cfg = LocalModel::load(&dir(), DType::F32, &Device::Cpu).unwrap().model.config;
    let mut quantized = 0;
    for hf in decoder_names(&cfg) {
        let name = gguf_name(&hf).unwrap();
        let stored = gguf.get(&name).unwrap_or_else(|| panic!("the golden has no {name} (for {hf})"));
        let source = &weights[&hf];
        assert_eq!(stored.shape().dims(), source.dims(), "{name}: shape");
        match stored.dtype() {
            GgmlDType::Q8_0 => {
                let mine = QTensor::quantize(source, GgmlDType::Q8_0).unwrap();
                assert!(mine.data().unwrap() == stored.data().unwrap(), "{name}: candle's Q8_0 blocks differ from gguf-py's");
                quantized += 1;
            }
            GgmlDType::F32 => assert_eq!(max_abs_diff(&stored.dequantize(&Device::Cpu).unwrap(), source), 0.0, "{name}"),
            other => panic!("{name}: unexpected {other:?}"),
        }
    }
    assert_eq!(quantized, 2 + 7 * cfg.text.num_hidden_layers, "the embedding, the head and seven projections a layer");
}

#[test]
fn candle_reads_q4_k_blocks_as_gguf_py_does() {
    let gguf = read_gguf(&golden("q4k_blocks.gguf"));
    let blocks = &gguf["blocks"];
    assert_eq!(blocks.dtype(), GgmlDType::Q4K);
    let mine = blocks.dequantize(&Device::Cpu).unwrap();
    let want = gguf["values"].dequantize(&Device::Cpu).unwrap();
    assert_eq!(mine.dims(), want.dims());
    let diff = max_abs_diff(&mine, &want);
    let scale = want.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(diff <= 1e-6 * scale, "Q4_K dequantization differs from gguf-py's by {diff} (values up to {scale})");
}

/// Reference inputs and transformers' logits of the fixture's two cases.
fn cases() -> Vec<(Vec<u32>, Tensor, [usize; 3], Tensor)> {
    let r = candle_core::safetensors::load(dir().join("reference.safetensors"), &Device::Cpu).unwrap();
    (0..2)
        .map(|c| {
            let ids = r[&format!("case{c}.input_ids")].to_vec1::<i64>().unwrap().into_iter().map(|x| x as u32).collect();
            let g: Vec<i64> = r[&format!("case{c}.image_grid_thw")].flatten_all().unwrap().to_vec1().unwrap();
            (ids, r[&format!("case{c}.pixel_values")].clone(), [g[0] as usize, g[1] as usize, g[2] as usize], r[&format!("case{c}.logits")].clone())
        })
        .collect()
}

fn prefill(m: &LocalModel, ids: &[u32], pv: &Tensor, grid: [usize; 3]) -> Tensor {
    m.model.prefill(ids, Some(pv), &[grid], &mut Cache::default(), true).unwrap()
}

fn p_yes(logits: &Tensor, yes: usize, no: usize) -> Vec<f64> {
    logits
        .to_vec2::<f32>()
        .unwrap()
        .iter()
        .map(|row| {
            let (y, n) = (row[yes] as f64, row[no] as f64);
            1.0 / (1.0 + (n - y).exp())
        })
        .collect()
}

#[test]
fn a_gguf_decoder_gives_the_logits_of_quant_q8_0_within_the_bound_of_f32() {
    let from_gguf = LocalModel::load_gguf(&dir(), &golden("qwen25vl_tiny_q8_0.gguf"), DType::F32, &Device::Cpu).unwrap();
    let mut quantized = LocalModel::load(&dir(), DType::F32, &Device::Cpu).unwrap();
    let summary = quantized.model.quantize(Quant::Q8_0).unwrap();
    assert_eq!(summary.tensors.get("q8_0"), Some(&16), "{summary}");
    assert!(from_gguf.model.is_quantized() && quantized.model.is_quantized());
    let dense = LocalModel::load(&dir(), DType::F32, &Device::Cpu).unwrap();
    let (yes, no) = (dense.single_token(" Yes").unwrap() as usize, dense.single_token(" No").unwrap() as usize);
    for (case, (ids, pv, grid, transformers)) in cases().into_iter().enumerate() {
        let g = prefill(&from_gguf, &ids, &pv, grid);
        let q = prefill(&quantized, &ids, &pv, grid);
        assert_eq!(max_abs_diff(&g, &q), 0.0, "case {case}: the GGUF decoder and quant=q8_0 hold the same weights");
        let f = prefill(&dense, &ids, &pv, grid);
        let (to_f32, to_hf) = (max_abs_diff(&q, &f), max_abs_diff(&q, &transformers));
        let range = f.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        let dp = p_yes(&q, yes, no).iter().zip(p_yes(&f, yes, no)).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let (qa, fa) = (q.argmax(1).unwrap().to_vec1::<u32>().unwrap(), f.argmax(1).unwrap().to_vec1::<u32>().unwrap());
        let same = qa.iter().zip(&fa).filter(|(a, b)| a == b).count() as f64 / qa.len() as f64;
        eprintln!(
            "case {case}: q8_0 logits vs f32 max |Δ| {to_f32:.2e} (logits up to {range:.2}), vs transformers {to_hf:.2e}; p(Yes) at every position max |Δ| {dp:.2e}; the same next token at {:.1} % of positions",
            100.0 * same
        );
        // The bound: q8_0 rounds weights and activations to 8 bits in blocks of 32; on this
        // 64-wide random model that moves a logit by up to ~3 % of the largest.
        assert!(to_f32 < 0.05 * range && to_hf < 0.05 * range, "case {case}: q8_0 logits {to_f32} from f32, {to_hf} from transformers");
        assert!(dp < 0.02, "case {case}: p(Yes) moved by {dp}");
    }
}

#[test]
fn quantized_weights_refuse_training_and_merges() {
    let mut m = LocalModel::load(&dir(), DType::F32, &Device::Cpu).unwrap();
    m.model.quantize(Quant::Q8_0).unwrap();
    let ids: Vec<u32> = (1..20).collect();
    let seq = SeqInput { ids: &ids, pixel_values: None, grids: &[] };
    let err = m.model.logits_at(&[seq], &[vec![3]], Mode::train(0)).unwrap_err().to_string();
    assert!(err.contains("quantized weights are for inference"), "{err}");
    assert!(m.model.logits_at(&[seq], &[vec![3]], Mode::INFER).is_ok());
}

#[test]
fn a_gguf_file_of_another_shape_is_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    for f in ["config.json", "model.safetensors", "tokenizer.json", "preprocessor_config.json", "generation_config.json"] {
        std::fs::copy(dir().join(f), tmp.path().join(f)).unwrap();
    }
    let cfg = std::fs::read_to_string(tmp.path().join("config.json")).unwrap().replace("\"num_hidden_layers\": 2", "\"num_hidden_layers\": 3");
    std::fs::write(tmp.path().join("config.json"), cfg).unwrap();
    let gguf = golden("qwen25vl_tiny_q8_0.gguf");
    let err = LocalModel::load_gguf(tmp.path(), &gguf, DType::F32, &Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("qwen25vl_tiny_q8_0.gguf") && err.contains("qwen2vl.block_count is 2, but config.json says 3"), "{err}");
    let err = LocalModel::load_gguf(&dir(), &golden("q4k_blocks.gguf"), DType::F32, &Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("general.architecture is \"q4k_blocks\""), "{err}");
}
