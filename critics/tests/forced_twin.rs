//! A plain local critic's bench outputs derived from its forced twin's (`write_as_generated`)
//! equal the outputs of judging with the plain critic itself: on the tiny fixture model, a few
//! rows of the shipped sim bench judged by `local:M` and by `local:M(force_verdict=true)`, then
//! `local:M`'s file written again from the twin's — critique text, verdict and p(Yes) row for row.

#![cfg(feature = "candle")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use critics::bench::dataset::Bench;
use critics::bench::run::{run, write_as_generated, Quiet, RunOptions, OUTPUT_FILE};
use critics::bench::{slug, BadRowPolicy};
use critics::local::LocalCritic;
use harness::{Critic, Spec};
use serde_json::Value;

/// Two rows of each platform of the shipped bench, with their images.
fn small_bench(dir: &Path) {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/sim");
    for file in ["mobile.jsonl", "desktop.jsonl", "web.jsonl"] {
        let text = std::fs::read_to_string(shipped.join(file)).unwrap();
        let mut kept = String::new();
        for line in text.lines().take(2) {
            let row: Value = serde_json::from_str(line).unwrap();
            let img = row["image"].as_str().unwrap();
            std::fs::create_dir_all(dir.join(img).parent().unwrap()).unwrap();
            std::fs::copy(shipped.join(img), dir.join(img)).unwrap();
            kept.push_str(line);
            kept.push('\n');
        }
        std::fs::write(dir.join(file), kept).unwrap();
    }
}

fn rows(path: &Path) -> BTreeMap<String, Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str::<Value>(l).unwrap()).map(|v| (v["source"].to_string(), v)).collect()
}

#[test]
fn a_plain_critics_outputs_derived_from_its_forced_twin_equal_judging_with_it() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    small_bench(&data);
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/qwen25vl_tiny");
    // Eight new tokens never reach a verdict on random weights: every row is forced.
    let plain = Spec::parse(&format!("local:{}(max_new_tokens=8, max_pixels=50176)", model.display())).unwrap();
    let mut forced = plain.clone();
    forced.params.push(("force_verdict".into(), "true".into()));

    let judge = |specs: &[&Spec], out: &Path| {
        let critics: Vec<Arc<dyn Critic>> = specs.iter().map(|s| Arc::new(LocalCritic::from_spec(s).unwrap()) as Arc<dyn Critic>).collect();
        let bench = Arc::new(Bench::load(&data, BadRowPolicy::Error).unwrap());
        let opts = RunOptions { out: out.to_path_buf(), jobs: 4, sync: false };
        tokio::runtime::Runtime::new().unwrap().block_on(run(bench, critics, &opts, Arc::new(Quiet))).unwrap()
    };
    let both: PathBuf = tmp.path().join("both");
    judge(&[&plain, &forced], &both);
    let twin_only = tmp.path().join("twin-only");
    judge(&[&forced], &twin_only);

    let info = LocalCritic::from_spec(&plain).unwrap().info();
    let derived = write_as_generated(&twin_only, &forced.to_string(), &info).unwrap();
    let (judged, derived, twin) =
        (rows(&both.join(slug(&plain.to_string())).join(OUTPUT_FILE)), rows(&derived), rows(&twin_only.join(slug(&forced.to_string())).join(OUTPUT_FILE)));
    assert_eq!(judged.len(), 6);
    assert_eq!(judged.keys().collect::<Vec<_>>(), derived.keys().collect::<Vec<_>>());
    for (source, j) in &judged {
        let d = &derived[source];
        for field in ["critic", "critic_output", "verdict", "p_yes", "pred_label", "domain"] {
            assert_eq!(j[field], d[field], "{source}: field {field}");
        }
        assert!(d.get("as_generated").is_none(), "{d}");
        let t = &twin[source];
        assert!(t["as_generated"].is_object(), "the twin forced every row: {t}");
        assert_ne!(t["verdict"], d["verdict"], "forced Yes/No against Unparseable");
        assert!(t["critic_output"].as_str().unwrap().ends_with("(Yes/No) Yes") || t["critic_output"].as_str().unwrap().ends_with("(Yes/No) No"));
    }
    // The derived critic joins the manifest, so a later run of it finds every row done.
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(twin_only.join("bench-run.json")).unwrap()).unwrap();
    assert!(manifest["critics"].as_array().unwrap().iter().any(|c| c["info"]["spec"] == plain.to_string()), "{manifest}");
    let again = judge(&[&plain], &twin_only);
    assert_eq!(again[0].judged, 0, "{again:?}");
    assert_eq!(again[0].already_done, 6);
}
