//! The local Qwen2.5-VL's speed on CPU, prefill and decode tokens/s, on the tiny fixture model
//! (`tests/data/qwen25vl_tiny`), against HF transformers on the same machine in the same command
//! when `PRECRITIC_HF_PYTHON` names a Python with torch and transformers (it runs
//! `scripts/qwen25vl_fixture.py --time`, which measures HF the same way).
//!
//! `PRECRITIC_HF_PYTHON=/tmp/hf/bin/python cargo bench -p precritic-critics --bench local_qwen`

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::time::Instant;

use candle_core::{DType, Device};
use critics::local::model::Cache;
use critics::local::LocalModel;

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/qwen25vl_tiny");
    let m = LocalModel::load(&dir, DType::F32, &Device::Cpu).unwrap();
    let refs = candle_core::safetensors::load(dir.join("reference.safetensors"), &Device::Cpu).unwrap();
    let ids: Vec<u32> = refs["case0.input_ids"].to_vec1::<i64>().unwrap().into_iter().map(|x| x as u32).collect();
    let pv = refs["case0.pixel_values"].clone();
    let g: Vec<i64> = refs["case0.image_grid_thw"].flatten_all().unwrap().to_vec1().unwrap();
    let grids = [[g[0] as usize, g[1] as usize, g[2] as usize]];
    let l = ids.len();
    let mut cache = Cache::default();
    m.model.prefill(&ids, Some(&pv), &grids, &mut cache, false).unwrap();
    let n = 20;
    let t = Instant::now();
    for _ in 0..n {
        m.model.prefill(&ids, Some(&pv), &grids, &mut cache, false).unwrap();
    }
    let prefill = (n * l) as f64 / t.elapsed().as_secs_f64();
    let new = 64;
    let mut logits = m.model.prefill(&ids, Some(&pv), &grids, &mut cache, false).unwrap();
    let t = Instant::now();
    for _ in 0..new {
        let next = logits.squeeze(0).unwrap().argmax(0).unwrap().to_scalar::<u32>().unwrap();
        logits = m.model.extend(&[next], &mut cache, false).unwrap();
    }
    let decode = new as f64 / t.elapsed().as_secs_f64();
    println!("tiny Qwen2.5-VL, f32, CPU, {l}-token prompt with one 308x224 image");
    println!("precritic (candle): prefill {prefill:.0} tokens/s, decode {decode:.0} tokens/s");
    if let Ok(py) = std::env::var("PRECRITIC_HF_PYTHON") {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/qwen25vl_fixture.py");
        let out = std::process::Command::new(py).arg(script).arg("--time").arg(&dir).output().expect("run the HF timing");
        let text = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value =
            serde_json::from_str(text.lines().last().unwrap_or("{}")).unwrap_or_else(|_| panic!("HF timing: {text}{}", String::from_utf8_lossy(&out.stderr)));
        let (hp, hd) = (v["hf_prefill_tokens_per_s"].as_f64().unwrap(), v["hf_decode_tokens_per_s"].as_f64().unwrap());
        println!("HF transformers (torch): prefill {hp:.0} tokens/s, decode {hd:.0} tokens/s");
        println!("ratio precritic / HF: prefill {:.2}x, decode {:.2}x", prefill / hp, decode / hd);
    }
}
