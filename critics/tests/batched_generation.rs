//! Batched generation against one-at-a-time generation on the tiny fixture model: prompts of
//! different lengths (two images of different shapes, and one text-only prompt) decoded together
//! — each prompt's samples sharing its prefill, the rows left-padded to one length with the
//! padding masked, finished rows leaving the batch — give every row the logits (within 1e-4) and
//! the greedy tokens of decoding that sequence alone. Also: sampled rows are reproducible from
//! their seeds, and a row that stops early leaves the others' results unchanged.

#![cfg(feature = "candle")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use candle_core::{DType, Device};
use critics::local::model::Cache;
use critics::local::{BatchOptions, LocalModel, Prompt, Sampling};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/qwen25vl_tiny")
}

fn model() -> LocalModel {
    let mut m = LocalModel::load(&dir(), DType::F32, &Device::Cpu).unwrap();
    m.max_pixels = 200_704;
    m
}

fn prompts(m: &LocalModel) -> Vec<Prompt> {
    let img0 = std::fs::read(dir().join("image_0.png")).unwrap();
    let img1 = std::fs::read(dir().join("image_1.png")).unwrap();
    vec![
        m.prompt("You are a helpful assistant.", "Is the click on the blue box right?", Some(&img0), "").unwrap(),
        m.prompt("You are a GUI critic.", "Judge the swipe on this phone screen, please, with a critique.", Some(&img1), "").unwrap(),
        m.prompt("You are a helpful assistant.", "Verification: Does this action contribute?", None, "").unwrap(),
    ]
}

/// Greedy decoding of one sequence with its own cache, every step's logits kept.
fn alone(m: &LocalModel, p: &Prompt, n: usize) -> (Vec<u32>, Vec<Vec<f32>>) {
    let mut cache = Cache::default();
    let mut logits: Vec<f32> = m.model.prefill(&p.ids, p.pixel_values.as_ref(), &p.grids, &mut cache, false).unwrap().squeeze(0).unwrap().to_vec1().unwrap();
    let (mut ids, mut all) = (vec![], vec![]);
    let greedy = Sampling { temperature: 0.0, top_p: 1.0, max_new_tokens: n, seed: 0 };
    let mut rng = harness::rng::Rng::new(0);
    for _ in 0..n {
        let next = m.pick(&logits, &greedy, &mut rng);
        ids.push(next);
        all.push(logits.clone());
        if m.is_stop(next) {
            break;
        }
        logits = m.model.extend(&[next], &mut cache, false).unwrap().squeeze(0).unwrap().to_vec1().unwrap();
    }
    (ids, all)
}

#[test]
fn every_row_of_a_padded_batch_decodes_as_it_would_alone() {
    let m = model();
    let ps = prompts(&m);
    let lens: Vec<usize> = ps.iter().map(|p| p.ids.len()).collect();
    assert!(lens[0] != lens[1] && lens[1] != lens[2], "prompts of different lengths, so the batch is padded: {lens:?}");
    let n = 16;
    let greedy = Sampling { temperature: 0.0, top_p: 1.0, max_new_tokens: n, seed: 0 };
    let refs: Vec<&Prompt> = ps.iter().collect();
    let batch = m.generate_batch(&refs, 2, &greedy, &[0; 6], BatchOptions { record_logits: true, ..Default::default() }).unwrap();
    let mut worst = 0f32;
    for (r, got) in batch.iter().enumerate() {
        let (ids, logits) = alone(&m, &ps[r / 2], n);
        assert_eq!(got.ids, ids, "row {r}: tokens");
        assert_eq!(got.logits.len(), logits.len());
        for (a, b) in got.logits.iter().zip(&logits) {
            for (x, y) in a.iter().zip(b) {
                worst = worst.max((x - y).abs());
            }
        }
    }
    assert!(worst <= 1e-4, "largest logit difference {worst}");
}

#[test]
fn sampled_rows_follow_their_seeds_whatever_the_batch() {
    let m = model();
    let ps = prompts(&m);
    let s = Sampling { temperature: 1.0, top_p: 0.9, max_new_tokens: 10, seed: 0 };
    let refs: Vec<&Prompt> = ps.iter().collect();
    let seeds: Vec<u64> = (0..12).collect();
    let together = m.generate_batch(&refs, 4, &s, &seeds, BatchOptions::default()).unwrap();
    // The same rows alone, one prompt at a time, each with its own seed.
    for (r, row) in together.iter().enumerate() {
        let single = m.generate_batch(&refs[r / 4..r / 4 + 1], 1, &s, &[seeds[r]], BatchOptions::default()).unwrap();
        assert_eq!(row.ids, single[0].ids, "row {r}");
    }
    let distinct: std::collections::BTreeSet<&Vec<u32>> = together[..4].iter().map(|g| &g.ids).collect();
    assert!(distinct.len() > 1, "four samples of one prompt at temperature 1 should not all agree");
}

#[test]
fn image_placeholders_are_never_generated() {
    // A sampled <|image_pad|> would leave a response whose placeholders no longer match its
    // images, which no Qwen2.5-VL forward (GRPO's scoring pass) can read.
    let m = model();
    let pad = m.model.config.image_token_id as usize;
    let mut logits = vec![0f32; m.model.config.text.vocab_size];
    logits[pad] = 50.0;
    logits[7] = 1.0;
    let mut rng = harness::rng::Rng::new(3);
    assert_eq!(m.pick(&logits, &Sampling { temperature: 0.0, top_p: 1.0, max_new_tokens: 1, seed: 0 }, &mut rng), 7);
    for _ in 0..50 {
        assert_ne!(m.pick(&logits, &Sampling { temperature: 1.0, top_p: 1.0, max_new_tokens: 1, seed: 0 }, &mut rng) as usize, pad);
    }
}

/// An outcome critic shows several screens in one prompt: each image's placeholder expands to its
/// own token count, and the vision tower encodes each image on its own (no attention across
/// images), so the two-image embeddings are the one-image embeddings side by side.
#[test]
fn a_prompt_with_two_images_encodes_each_as_it_would_alone() {
    let m = model();
    let img0 = std::fs::read(dir().join("image_0.png")).unwrap();
    let img1 = std::fs::read(dir().join("image_1.png")).unwrap();
    let both = m.prompt_images("sys", "Has the task been completed?", &[&img0, &img1], "").unwrap();
    let (one, two) = (m.prompt("sys", "x", Some(&img0), "").unwrap(), m.prompt("sys", "x", Some(&img1), "").unwrap());
    let pad = m.model.config.image_token_id;
    let count = |p: &Prompt| p.ids.iter().filter(|&&t| t == pad).count();
    assert_eq!(count(&both), count(&one) + count(&two));
    assert_eq!(both.grids, vec![one.grids[0], two.grids[0]]);
    assert_eq!(both.rendered.matches("<|vision_start|><|image_pad|><|vision_end|>").count(), 2);
    let joint = m.model.encode_images(both.pixel_values.as_ref().unwrap(), &both.grids).unwrap();
    let a = m.model.encode_images(one.pixel_values.as_ref().unwrap(), &one.grids).unwrap();
    let b = m.model.encode_images(two.pixel_values.as_ref().unwrap(), &two.grids).unwrap();
    let apart = candle_core::Tensor::cat(&[&a, &b], 0).unwrap();
    let diff: f32 = (joint - apart).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap();
    assert!(diff < 1e-4, "max |joint - apart| = {diff}");
    // And the whole prompt runs through the model.
    let mut cache = Cache::default();
    let logits = m.model.prefill(&both.ids, both.pixel_values.as_ref(), &both.grids, &mut cache, false).unwrap();
    assert_eq!(logits.dims().last().copied(), Some(m.model.config.text.vocab_size));
    assert!(m.prompt_images("sys", "<|vision_start|><|image_pad|><|vision_end|>x", &[&img0], "").is_err(), "placeholders in the text beyond the images given");
}
