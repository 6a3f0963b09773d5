//! Native training of the local Qwen2.5-VL critic in candle: LoRA SFT ([`sft`]) and CP-GRPO
//! ([`grpo`]) for runs that fit one machine — the recipe end to end on a laptop with the tiny
//! fixture model, or small real checkpoints on a GPU box (`cuda` feature). 7B runs go through
//! the engines [`crate::engines`] writes for.
//!
//! The model, its LoRA adapters (PEFT's format) and batched generation are the local critic's
//! own (`critics::local`); the SFT samples are LLaMA-Factory's ids and labels ([`crate::sft_tokens`]);
//! the reward is [`crate::reward`]. What this module adds is the optimisation: [`optim`] (AdamW,
//! schedule, clipping), [`algos`] (GRPO advantages, ratio loss, KL), checkpoints that resume to
//! the same weights, metrics logs and plots.

pub mod algos;
pub mod checkpoint;
pub mod data;
pub mod grpo;
pub mod metrics;
pub mod optim;
pub mod sft;

use candle_core::{Tensor, Var, D};

/// What can go wrong training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A file could not be read or written.
    #[error("{0}")]
    Io(String),
    /// A training line is malformed (the message names file, line and field).
    #[error("{0}")]
    Data(String),
    /// Settings that cannot work together.
    #[error("{0}")]
    Usage(String),
    /// The model failed.
    #[error("model: {0}")]
    Model(#[from] critics::local::LocalError),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

/// `log softmax(logits / temperature)` at `targets`: per-row log-probabilities `[rows]`, built from
/// differentiable ops.
pub fn target_logprobs(logits: &Tensor, targets: &[u32], temperature: f64) -> Result<Tensor, TrainError> {
    let logits = if (temperature - 1.0).abs() > f64::EPSILON { (logits / temperature)? } else { logits.clone() };
    let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
    let index = Tensor::from_vec(targets.to_vec(), (targets.len(), 1), logits.device())?;
    Ok(logp.gather(&index, 1)?.squeeze(1)?)
}

/// The entropy of `softmax(logits / temperature)` per row `[rows]` (verl's `entropy_from_logits`:
/// `logsumexp(z) − Σ softmax(z)·z`), for logging the rollout policy's spread.
pub fn token_entropy(logits: &Tensor, temperature: f64) -> Result<Tensor, TrainError> {
    let z = if (temperature - 1.0).abs() > f64::EPSILON { (logits / temperature)? } else { logits.clone() };
    let logp = candle_nn::ops::log_softmax(&z, D::Minus1)?;
    Ok((logp.exp()? * logp)?.sum(D::Minus1)?.neg()?)
}

/// Sum `grads` of `vars` from one backward pass into `acc` (gradient accumulation).
pub fn accumulate(acc: &mut [Option<Tensor>], vars: &[Var], grads: &candle_core::backprop::GradStore) -> Result<(), TrainError> {
    for (slot, var) in acc.iter_mut().zip(vars) {
        if let Some(g) = grads.get(var.as_tensor()) {
            // Detached: a gradient computed through trainable weights records the ops that made it,
            // and kept in the optimizer's moments it would hold every step's graph alive.
            let g = g.detach();
            *slot = Some(match slot.take() {
                Some(prev) => (prev + g)?,
                None => g,
            });
        }
    }
    Ok(())
}
