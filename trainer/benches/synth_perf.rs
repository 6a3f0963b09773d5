//! Synthesis speed, as ratios measured in one command:
//!
//! 1. perceptual hashing (decode + `phash`) of the 249 shipped simulator screenshots, against
//!    Python's `imagehash.phash(Image.open(path))` on the same files, one core each;
//! 2. retrieval of every hash within IESR's radius among 300k hashes: the multi-index hash
//!    against brute force (the same answers, checked).
//!
//!     PRECRITIC_PIL_PYTHON=/tmp/pil/bin/python cargo bench -p precritic-trainer --bench synth_perf
//!
//! The Python needs Pillow, scipy and imagehash (`pip install pillow scipy imagehash`); without
//! them the first ratio is skipped. The whole pipeline's rows/s is measured with the binary on a
//! large simulator run (README, "Synthesizing critic data").

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::{Path, PathBuf};
use std::time::Instant;

use harness::rng::Rng;
use trainer::synth::phash::{decode_luma, phash, phash_of_luma, HashIndex};

fn screenshots(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.join("bench/sim/images")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "png") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

const PYTHON_HASHER: &str = r#"
import sys, time
import imagehash
from PIL import Image
paths = [l.strip() for l in sys.stdin if l.strip()]
rounds = int(sys.argv[1])
start = time.perf_counter()
for _ in range(rounds):
    for p in paths:
        imagehash.phash(Image.open(p))
whole = time.perf_counter() - start
decoded = [Image.open(p) for p in paths]
for im in decoded:
    im.load()
start = time.perf_counter()
for _ in range(rounds):
    for im in decoded:
        imagehash.phash(im)
print(whole, time.perf_counter() - start)
"#;

/// Seconds for imagehash on the files (decoding included) and on decoded images.
fn python_seconds(python: &str, paths: &[PathBuf], rounds: usize) -> Option<(f64, f64)> {
    use std::io::Write;
    let mut child = std::process::Command::new(python)
        .args(["-c", PYTHON_HASHER, &rounds.to_string()])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .ok()?;
    let list: String = paths.iter().map(|p| format!("{}\n", p.display())).collect();
    child.stdin.take()?.write_all(list.as_bytes()).ok()?;
    let out = child.wait_with_output().ok()?;
    if !out.status.success() {
        eprintln!("python: {}", String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or(""));
        return None;
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut it = text.split_whitespace().map(|x| x.parse::<f64>().ok());
    Some((it.next()??, it.next()??))
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let paths = screenshots(&root);
    let files: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let rounds = 4;

    // 1. Hashing: files read beforehand on our side; Python opens them (Pillow decodes lazily,
    // inside the timed loop, as ours does).
    let start = Instant::now();
    let mut hashes = Vec::new();
    for _ in 0..rounds {
        hashes = files.iter().map(|b| phash(b).unwrap()).collect();
    }
    let ours = start.elapsed().as_secs_f64();
    let decoded: Vec<(Vec<u8>, harness::Size)> = files.iter().map(|b| decode_luma(b).unwrap()).collect();
    let start = Instant::now();
    for _ in 0..rounds {
        for (luma, size) in &decoded {
            phash_of_luma(luma, *size).unwrap();
        }
    }
    let ours_decoded = start.elapsed().as_secs_f64();
    let n = (files.len() * rounds) as f64;
    println!("| measurement | precritic | baseline | ratio |\n|---|---:|---:|---:|");
    let python = std::env::var("PRECRITIC_PIL_PYTHON").unwrap_or_else(|_| "python3".into());
    match python_seconds(&python, &paths, rounds) {
        Some((whole, from_decoded)) => {
            println!(
                "| phash of PNG files, {} screenshots x {rounds} (images/s; baseline imagehash in {python}) | {:.0} | {:.0} | {:.1}x |",
                files.len(),
                n / ours,
                n / whole,
                whole / ours
            );
            println!(
                "| phash of decoded images (images/s; imagehash on loaded PIL images) | {:.0} | {:.0} | {:.1}x |",
                n / ours_decoded,
                n / from_decoded,
                from_decoded / ours_decoded
            );
        }
        None => println!("| phash (images/s; imagehash not importable by {python}: skipped) | {:.0} | - | - |", n / ours),
    }

    // 2. Retrieval among 300k hashes: real screen hashes with 0-20 bits flipped, so neighbours
    // cluster as screens of one app do.
    let mut rng = Rng::new(12);
    let corpus: Vec<u64> = (0..300_000)
        .map(|_| {
            let mut h = hashes[rng.below(hashes.len())];
            for _ in 0..rng.below(21) {
                h ^= 1 << rng.below(64);
            }
            h
        })
        .collect();
    let queries: Vec<u64> = (0..2_000).map(|_| corpus[rng.below(corpus.len())] ^ (1 << rng.below(64))).collect();
    let build = Instant::now();
    let index = HashIndex::new(corpus, 8);
    let built = build.elapsed().as_secs_f64();
    let start = Instant::now();
    let fast: Vec<_> = queries.iter().map(|&q| index.within(q)).collect();
    let t_fast = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let slow: Vec<_> = queries.iter().map(|&q| index.within_brute_force(q)).collect();
    let t_slow = start.elapsed().as_secs_f64();
    assert_eq!(fast, slow, "the index and brute force disagree");
    let found: usize = fast.iter().map(Vec::len).sum();
    println!(
        "| radius-8 search among {} hashes (queries/s; baseline brute force; index built in {:.2} s, {:.0} hits/query) | {:.0} | {:.0} | {:.1}x |",
        index.len(),
        built,
        found as f64 / queries.len() as f64,
        queries.len() as f64 / t_fast,
        queries.len() as f64 / t_slow,
        t_slow / t_fast
    );
}
