//! precritic's `phash` against `imagehash.phash` on the 249 shipped simulator screenshots
//! (goldens made by `scripts/golden_phash.py`, which runs imagehash itself).
//!
//! The resize differs from Pillow's by at most a level on a few pixels (see
//! harness/tests/image_parity.rs), so two coefficients either side of the median can trade places
//! (two bits, as the hash always has 32 ones): the test demands the exact hash on at least 98 % of
//! the screens (measured: 247 of 249) and at most one such swap on any.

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
    assert!(worst <= 2, "{off:#?}");
    assert!(exact * 100 >= hashes.len() * 98, "only {exact} of {} exact: {off:#?}", hashes.len());
    eprintln!("{exact} of {} hashes exact; {off:?}", hashes.len());
}
