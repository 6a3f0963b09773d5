//! The mini-batch GRPO update against verl's own functions (goldens from
//! `scripts/golden_grpo_minibatch.py`, verl 0.9.1 on torch): one rollout of two prompts x four
//! responses, two mini-batches of two micro-batches, two epochs, on a toy linear-softmax policy
//! both sides compute alike. Per micro-batch the policy loss, KL loss, clip fraction and
//! `ppo_kl`; per update the gradient norm and the weights after AdamW — so the ratios against the
//! old policy, the clipping (which the large step makes bite from the second update on) and the
//! mini-batch token-mean are all verl's.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use candle_core::{Device, Tensor, Var, D};
use serde_json::Value;
use trainer::native::algos::{grpo_advantages, Clip, KlEstimator};
use trainer::native::grpo::{update_policy, RolloutBatch, UpdatePlan};
use trainer::native::optim::{AdamW, AdamWConfig};
use trainer::native::TrainError;

fn golden() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/grpo_minibatch.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

fn close(what: &str, ours: f64, theirs: f64, tol: f64) {
    assert!((ours - theirs).abs() <= tol * (1.0 + theirs.abs()), "{what}: precritic {ours}, verl {theirs}");
}

#[test]
fn two_mini_batches_of_one_rollout_update_as_verl_does() {
    let g = golden();
    let d = Device::Cpu;
    let shape = &g["shape"];
    let n = |k: &str| shape[k].as_u64().unwrap() as usize;
    let (rows, horizon, dim, vocab) = (n("rows"), n("horizon"), n("dim"), n("vocab"));
    let s = &g["settings"];
    let f = |k: &str| s[k].as_f64().unwrap();
    let u = |k: &str| s[k].as_u64().unwrap() as usize;
    let lengths: Vec<usize> = g["lengths"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();
    let features = Tensor::from_vec(floats(&g["features"]), (rows, horizon, dim), &d).unwrap();
    let tokens: Vec<u32> = g["tokens"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect();

    // Advantages: precritic's own (parity with verl's function is pinned elsewhere), checked here too.
    let scores: Vec<f64> = g["scores"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let groups: Vec<usize> = (0..rows).map(|r| r / u("group_size")).collect();
    let advantages = grpo_advantages(&scores, &groups, 1e-6);
    for (r, (ours, theirs)) in advantages.iter().zip(floats(&g["advantages"])).enumerate() {
        close(&format!("advantage {r}"), *ours, theirs as f64, 1e-6);
    }
    let per_row = |key: &str| -> Vec<Vec<f32>> { g[key].as_array().unwrap().iter().map(floats).collect() };
    let batch = RolloutBatch { old_logp: per_row("old_log_prob"), ref_logp: per_row("ref_log_prob"), advantages };

    let w = Var::from_tensor(&Tensor::from_vec(floats(&g["w0"]), (dim, vocab), &d).unwrap()).unwrap();
    let vars = vec![w.clone()];
    let mut opt = AdamW::new(vars.clone(), AdamWConfig::default()).unwrap();
    let plan = UpdatePlan {
        mini_batches: u("mini_batches"),
        ppo_epochs: u("ppo_epochs"),
        micro_batch: u("micro_batch"),
        clip: Clip { low: f("clip_low"), high: f("clip_high"), dual: f("clip_dual") },
        kl_coef: f("kl_coef"),
        kl_estimator: KlEstimator::LowVarKl,
        max_grad_norm: f("max_grad_norm"),
        learning_rate: f("lr"),
    };
    // The toy policy: response r's token t has logits features[r, t] · W.
    let mut logp_of = |chunk: &[usize]| -> Result<Tensor, TrainError> {
        let mut parts = Vec::new();
        for &r in chunk {
            let x = features.get(r)?.narrow(0, 0, lengths[r])?;
            let logp = candle_nn::ops::log_softmax(&x.matmul(w.as_tensor())?, D::Minus1)?;
            let idx = Tensor::from_vec(tokens[r * horizon..r * horizon + lengths[r]].to_vec(), (lengths[r], 1), &d)?;
            parts.push(logp.gather(&idx, 1)?.squeeze(1)?);
        }
        Ok(Tensor::cat(&parts, 0)?)
    };
    let updates = update_policy(&batch, &plan, &vars, &mut opt, &mut logp_of).unwrap();
    let expected = g["updates"].as_array().unwrap();
    assert_eq!(updates.len(), expected.len(), "optimizer steps");
    let mut clipped_after_first = 0;
    for (k, (ours, theirs)) in updates.iter().zip(expected).enumerate() {
        assert_eq!(ours.epoch as u64, theirs["epoch"].as_u64().unwrap());
        let micro = theirs["micro"].as_array().unwrap();
        assert_eq!(ours.micro.len(), micro.len(), "update {k}: micro-batches");
        for (m, (a, b)) in ours.micro.iter().zip(micro).enumerate() {
            let rows: Vec<usize> = b["rows"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();
            assert_eq!(a.rows, rows, "update {k} micro {m}: responses");
            close(&format!("update {k} micro {m} pg_loss"), a.pg_loss, b["pg_loss"].as_f64().unwrap(), 1e-5);
            close(&format!("update {k} micro {m} kl_loss"), a.kl, b["kl"].as_f64().unwrap(), 1e-5);
            close(&format!("update {k} micro {m} pg_clipfrac"), a.clip_fraction, b["clip_fraction"].as_f64().unwrap(), 1e-6);
            close(&format!("update {k} micro {m} ppo_kl"), a.ppo_kl, b["ppo_kl"].as_f64().unwrap(), 1e-5);
            if k > 0 {
                clipped_after_first += usize::from(a.clip_fraction > 0.0);
            }
        }
        close(&format!("update {k} grad_norm"), ours.grad_norm, theirs["grad_norm"].as_f64().unwrap(), 1e-5);
    }
    // Each update's figures already depend on the weights the previous ones left; the last
    // update's weights are the one state left to compare.
    let w_last: Vec<f32> = w.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
    let theirs = floats(&expected[expected.len() - 1]["w"]);
    for (i, (a, b)) in w_last.iter().zip(theirs).enumerate() {
        close(&format!("W[{i}] after the last update"), *a as f64, b as f64, 1e-5);
    }
    assert!(clipped_after_first > 0, "the goldens were meant to clip after the first update");
}
