//! precritic's `phash` against `imagehash.phash` on the 249 shipped simulator screenshots
//! (goldens made by `scripts/golden_phash.py`, which runs imagehash itself).
//!
//! The reduction to 32x32 is Pillow's own integer arithmetic (its taps, its 8-bit rounding
//! between the passes, Pillow 13's pass order), so every hash must be exact; a DCT coefficient
//! that ties the median could still flip a pair of bits, which would show here as a failure
//! naming the screen.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

#[test]
fn phash_matches_imagehash_on_the_shipped_screens() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let golden: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(root.join("trainer/tests/golden/phash.json")).unwrap()).unwrap();
    let hashes = golden["hashes"].as_object().unwrap();
    assert!(hashes.len() >= 200);
    let (mut exact, mut worst) = (0, 0);
    let mut off = Vec::new();
    for (path, want) in hashes {
        let bytes = std::fs::read(root.join(path)).unwrap();
        let got = trainer::synth::phash::phash(&bytes).unwrap();
        let want = u64::from_str_radix(want.as_str().unwrap(), 16).unwrap();
        let d = trainer::synth::phash::distance(got, want);
        if d == 0 {
            exact += 1;
        } else {
            off.push(format!("{path}: {got:016x} vs {want:016x} ({d} bits)"));
        }
        worst = worst.max(d);
    }
    assert!(off.is_empty(), "{exact} of {} exact, worst {worst} bits: {off:#?}", hashes.len());
}
