//! Reusing a kept prompt prefix (`LocalModel::prefill_reusing`) on the tiny fixture model: a
//! critic's prompt is split before the task and before the current action; a second attempt at
//! the same step (the same screenshot, task and history, another action) starts from the first
//! attempt's state at the current action, a prompt on the same screenshot for another task from
//! its state at the task, and a prompt on another screenshot (the same size, so the same tokens) from nothing. Whether a prefix was
//! found never changes a number: the logits and the whole prompt's cache equal those of the same
//! prompt prefilled with an empty store, bit for bit, and stay within 1e-4 of one prefill.

#![cfg(feature = "candle")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use critics::local::model::Cache;
use critics::local::{LocalModel, PrefixStore, Prompt};
use critics::prompts::REUSE_MARKERS;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/qwen25vl_tiny")
}

fn model() -> LocalModel {
    let mut m = LocalModel::load(&dir(), DType::F32, &Device::Cpu).unwrap();
    m.max_pixels = 200_704;
    m
}

/// A critic prompt in the paper's shape: header, task, history, current action.
fn user_text(task: &str, action: &str) -> String {
    format!(
        "You are an expert GUI task evaluator.\n\nTask Instruction:\n{task}\n\nAction History:\nStep 1: click(start_box='(10,20)')\n\nCurrent Action:\n{action}\n\nNow please generate critiques and evaluate correctness."
    )
}

fn prompt(m: &LocalModel, image: &[u8], task: &str, action: &str) -> Prompt {
    m.prompt_split("You are a helpful assistant.", &user_text(task, action), &[image], "", REUSE_MARKERS).unwrap()
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

/// The cache's keys and values, layer by layer.
fn cache_values(c: &Cache) -> Vec<f32> {
    assert!(c.layers().count() > 0);
    c.layers().flat_map(|(k, v)| values(k).into_iter().chain(values(v))).collect()
}

/// The same prompt prefilled with nothing kept: the reference a reused prefix must equal.
fn alone(m: &LocalModel, p: &Prompt) -> (Vec<f32>, Vec<f32>) {
    let (logits, cache) = m.prefill_reusing(p, &mut PrefixStore::new(0)).unwrap();
    (values(&logits), cache_values(&cache))
}

#[test]
fn a_reused_prefix_changes_the_time_not_the_numbers() {
    let m = model();
    let shot = std::fs::read(dir().join("image_0.png")).unwrap();
    // Another screen of the same size: the same tokens, only the pixels differ.
    let other_shot = {
        let mut img = image::load_from_memory(&shot).unwrap().to_rgb8();
        img.pixels_mut().for_each(|p| p.0 = p.0.map(|c| 255 - c));
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        png
    };
    let first = prompt(&m, &shot, "Open the settings", "click(start_box='(30,40)')");
    assert_eq!(first.reuse_points.len(), 2, "split before the task and before the current action");
    let pad = m.model.config.image_token_id;
    let last_image = first.ids.iter().rposition(|&t| t == pad).unwrap();
    assert!(first.reuse_points[0] > last_image && first.reuse_points[1] < first.ids.len());

    let retry = prompt(&m, &shot, "Open the settings", "press_back()");
    let other_task = prompt(&m, &shot, "Add a contact named Ann", "click(start_box='(30,40)')");
    let other_screen = prompt(&m, &other_shot, "Open the settings", "click(start_box='(30,40)')");
    assert_eq!(first.ids[..first.reuse_points[1]], retry.ids[..retry.reuse_points[1]]);
    assert_eq!(first.ids, other_screen.ids, "the other screen differs in its pixels only");

    let mut store = PrefixStore::new(8);
    m.prefill_reusing(&first, &mut store).unwrap();
    assert_eq!(store.hits_and_misses(), (0, 1));
    for (p, hits) in [(&retry, 1), (&other_task, 2), (&other_screen, 2)] {
        let (logits, cache) = m.prefill_reusing(p, &mut store).unwrap();
        assert_eq!(store.hits_and_misses().0, hits, "hits after {:?}", &p.rendered[p.rendered.len() - 80..]);
        let (want_logits, want_cache) = alone(&m, p);
        assert_eq!(values(&logits), want_logits, "logits after a reused prefix");
        assert_eq!(cache_values(&cache), want_cache, "the prompt's cache after a reused prefix");
        assert_eq!(cache.len, p.ids.len());
    }

    // Split or not, the model computes the same function: within float noise of one prefill.
    let (split, _) = alone(&m, &retry);
    let mut one = Cache::default();
    let whole = values(&m.model.prefill(&retry.ids, retry.pixel_values.as_ref(), &retry.grids, &mut one, false).unwrap());
    let max = split.iter().zip(&whole).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(max <= 1e-4, "split prefill vs one prefill: {max}");
}

#[test]
fn the_store_keeps_to_its_limit_and_a_prompt_without_points_prefills_once() {
    let m = model();
    let shot = std::fs::read(dir().join("image_0.png")).unwrap();
    let a = prompt(&m, &shot, "Open the settings", "click(start_box='(30,40)')");
    let b = prompt(&m, &shot, "Open the settings", "press_back()");
    let mut none = PrefixStore::new(0);
    m.prefill_reusing(&a, &mut none).unwrap();
    m.prefill_reusing(&b, &mut none).unwrap();
    assert_eq!(none.hits_and_misses(), (0, 2), "a limit of 0 keeps nothing");

    // Room for one entry: the second screen's state pushes out the first's.
    let other = prompt(&m, &std::fs::read(dir().join("image_1.png")).unwrap(), "Open the settings", "press_back()");
    let mut small = PrefixStore::new(1);
    m.prefill_reusing(&a, &mut small).unwrap();
    m.prefill_reusing(&b, &mut small).unwrap();
    assert_eq!(small.hits_and_misses(), (1, 1), "the retry finds the first attempt's state");
    m.prefill_reusing(&other, &mut small).unwrap();
    m.prefill_reusing(&b, &mut small).unwrap();
    assert_eq!(small.hits_and_misses(), (1, 3), "the other screen's state took the only room");

    let plain = m.prompt_images("You are a helpful assistant.", &user_text("Open the settings", "press_back()"), &[&shot], "").unwrap();
    assert!(plain.reuse_points.is_empty());
    let mut store = PrefixStore::new(8);
    let (logits, cache) = m.prefill_reusing(&plain, &mut store).unwrap();
    assert_eq!(store.hits_and_misses(), (0, 0));
    let mut one = Cache::default();
    let want = m.model.prefill(&plain.ids, plain.pixel_values.as_ref(), &plain.grids, &mut one, false).unwrap();
    assert_eq!(values(&logits), values(&want));
    assert_eq!(cache_values(&cache), cache_values(&one));
}

/// What a kept prefix saves, on the fixture at a critic prompt's length (release build:
/// `cargo test -p precritic-critics --release --test prefix_reuse -- --ignored --nocapture`).
#[test]
#[ignore = "timing, not a check"]
fn timing() {
    let m = model();
    let shot = std::fs::read(dir().join("image_0.png")).unwrap();
    let task = "Open the settings and turn on the dark theme. ".repeat(4);
    let header = "You are an expert GUI task evaluator. The following is the action space specification. ".repeat(120);
    let text = |action: &str| {
        format!("{header}\n\nTask Instruction:\n{task}\n\nAction History:\nStep 1: click(start_box='(10,20)')\n\nCurrent Action:\n{action}\n\nNow please generate critiques and evaluate correctness.")
    };
    let p = m.prompt_split("You are a helpful assistant.", &text("press_back()"), &[&shot], "", REUSE_MARKERS).unwrap();
    let plain = m.prompt_images("You are a helpful assistant.", &text("press_back()"), &[&shot], "").unwrap();
    let best = |f: &mut dyn FnMut()| {
        (0..8)
            .map(|_| {
                let t = std::time::Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .fold(f64::INFINITY, f64::min)
    };
    let one = best(&mut || {
        m.model.prefill(&plain.ids, plain.pixel_values.as_ref(), &plain.grids, &mut Cache::default(), false).unwrap();
    });
    let split = best(&mut || {
        m.prefill_reusing(&p, &mut PrefixStore::new(0)).unwrap();
    });
    let mut store = PrefixStore::new(8);
    m.prefill_reusing(&p, &mut store).unwrap();
    let retry = best(&mut || {
        m.prefill_reusing(&p, &mut store).unwrap();
    });
    // A first visit each time: another task on the same screen.
    let others: Vec<Prompt> = (0..8)
        .map(|n| {
            m.prompt_split("You are a helpful assistant.", &text("press_back()").replace("dark theme", &format!("theme {n}")), &[&shot], "", REUSE_MARKERS)
                .unwrap()
        })
        .collect();
    let mut others = others.iter();
    let same_screen = best(&mut || {
        m.prefill_reusing(others.next().unwrap(), &mut store).unwrap();
    });
    eprintln!("{} tokens (points {:?}): one prefill {one:.1} ms, split with nothing kept {split:.1} ms, a retry of the step {retry:.1} ms, another task on the screen {same_screen:.1} ms", p.ids.len(), p.reuse_points);
}
