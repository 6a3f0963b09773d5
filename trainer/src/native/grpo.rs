//! CP-GRPO on the local Qwen2.5-VL, as EasyR1 runs it at small scale: per step, sample a group
//! of responses for each of a few prompts from the current policy (batched generation: every
//! sample of every prompt decoded in one batch), score them with the CP-GRPO reward
//! ([`crate::reward`]), normalise within each group, and update fresh LoRA adapters with the
//! dual-clip ratio loss plus `kl_coef ·` low-var-KL to the reference — the starting (SFT)
//! checkpoint, which is the same model with its adapters switched off, so no second copy is held.
//! As the engines update: the rollout's old (behaviour) and reference log-probabilities come from
//! separate passes without gradients, then the responses are split in order into
//! [`GrpoConfig::mini_batches`] mini-batches, each one optimizer step ([`update_policy`]), for
//! [`GrpoConfig::ppo_epochs`] passes — so from the second update on the ratio to the old policy
//! moves and clipping bites. Token-mean over each mini-batch's response tokens, micro-batches
//! scaled so their gradients sum to it (verl's `agg_loss` with the mini-batch's token count).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use critics::local::device::WeightDtype;
use critics::local::lora::{AdapterFiles, Init, LoraConfig};
use critics::local::model::{Mode, SeqInput};
use critics::local::{BatchOptions, LocalModel, Prompt, Sampling};
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::algos::{grpo_advantages, kl_penalty, policy_loss, token_mean_part, Clip, KlEstimator};
use super::checkpoint::{io, latest_checkpoint, save_checkpoint, settings_guard, RunKind, Trainable};
use super::data::{self, ChatRecord};
use super::metrics::{MetricsLog, RecordKind};
use super::optim::{clip_grad_norm, AdamW, AdamWConfig};
use super::{accumulate, target_logprobs, token_entropy, TrainError};
use crate::progress::Progress;
use crate::reward::{score, PolarityJudge, Weights};

/// GRPO settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GrpoConfig {
    /// The fresh adapters: rank, alpha, target projections (dropout is not used: rollouts and
    /// the update see the same policy).
    pub lora: LoraConfig,
    /// Learning rate (constant).
    pub learning_rate: f64,
    /// Optimizer steps (one rollout each).
    pub steps: u64,
    /// Prompts per rollout.
    pub prompts_per_step: usize,
    /// Responses per prompt (the paper: 16).
    pub group_size: usize,
    /// Rollout temperature.
    pub temperature: f64,
    /// Rollout nucleus mass.
    pub top_p: f64,
    /// Longest response.
    pub max_new_tokens: usize,
    /// Ratio clip.
    pub clip_low: f64,
    /// Ratio clip.
    pub clip_high: f64,
    /// Dual clip.
    pub clip_dual: f64,
    /// KL coefficient (the paper: 3e-5).
    pub kl_coef: f64,
    /// KL estimator.
    pub kl_estimator: KlEstimator,
    /// Policy updates per rollout and epoch: the rollout's responses split, in order, into this
    /// many mini-batches of equal size (verl's `ppo_mini_batch_size × n` is `prompts_per_step ×
    /// group_size / mini_batches`; EasyR1's defaults, rollout 512 and global batch 128, give 4).
    pub mini_batches: usize,
    /// Passes over the rollout's mini-batches (`ppo_epochs`).
    pub ppo_epochs: usize,
    /// Sequences per forward/backward pass.
    pub micro_batch: usize,
    /// Global gradient-norm bound.
    pub max_grad_norm: f64,
    /// Reward weights.
    pub weights: Weights,
    /// Prompt order, adapter initialisation, sampling.
    pub seed: u64,
    /// Checkpoint every this many steps (0: only at the end).
    pub save_every: u64,
    /// Image bounds.
    pub min_pixels: u64,
    /// Image bounds.
    pub max_pixels: u64,
    /// Frozen weights' dtype.
    pub dtype: WeightDtype,
}

impl Default for GrpoConfig {
    /// The paper's group of 16, KL 3e-5 and reward weights; EasyR1's clips (0.2 / 0.3 / 3.0),
    /// low-var-KL, rollout temperature 1.0, clip norm 1.0, four updates a rollout, one epoch.
    fn default() -> Self {
        GrpoConfig {
            lora: LoraConfig::default(),
            learning_rate: 1e-5,
            steps: 20,
            prompts_per_step: 2,
            group_size: 16,
            temperature: 1.0,
            top_p: 1.0,
            max_new_tokens: 512,
            clip_low: 0.2,
            clip_high: 0.3,
            clip_dual: 3.0,
            kl_coef: 3e-5,
            kl_estimator: KlEstimator::LowVarKl,
            mini_batches: 4,
            ppo_epochs: 1,
            micro_batch: 4,
            max_grad_norm: 1.0,
            weights: Weights::default(),
            seed: 0,
            save_every: 10,
            min_pixels: 3136,
            max_pixels: 2_007_040,
            dtype: WeightDtype::F32,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RunSettings {
    kind: RunKind,
    model: PathBuf,
    train: PathBuf,
    judge: Option<String>,
    config: GrpoConfig,
}

/// Everything `run_grpo` needs.
pub struct GrpoJob<'a> {
    /// The starting checkpoint (the merged SFT model): policy and reference.
    pub model: PathBuf,
    /// Prompts with labels (the SFT data's format; the answer's verdict is the label).
    pub train: PathBuf,
    /// Run directory.
    pub out: PathBuf,
    /// Settings.
    pub config: GrpoConfig,
    /// Where to run.
    pub device: Device,
    /// Breaks consistency ties (`None`: a tie earns 0).
    pub judge: Option<(&'a dyn PolarityJudge, String)>,
    /// Progress display.
    pub progress: &'a dyn Progress,
    /// Font for the plots.
    pub font: &'static [u8],
}

impl std::fmt::Debug for GrpoJob<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GrpoJob")
            .field("model", &self.model)
            .field("train", &self.train)
            .field("out", &self.out)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

/// One step's logged figures.
#[derive(Debug, Clone, Serialize)]
pub struct StepStats {
    /// 1-based step.
    pub step: u64,
    /// Mean overall reward.
    pub reward: f64,
    /// Mean accuracy component.
    pub accuracy: f64,
    /// Mean format component.
    pub format: f64,
    /// Mean consistency component.
    pub consistency: f64,
    /// Token-mean KL to the reference (the estimator the loss uses), averaged over the updates.
    pub kl: f64,
    /// Share of the updates' tokens whose clipped term was taken.
    pub clip_fraction: f64,
    /// verl's `ppo_kl`: token-mean `old − new` log-probability over the updates (0 on the first).
    pub ppo_kl: f64,
    /// Token-mean entropy of the rollout policy over the responses.
    pub entropy: f64,
    /// Mean response length in tokens.
    pub response_length: f64,
    /// Token-mean policy loss.
    pub pg_loss: f64,
    /// Gradient norm before clipping, averaged over the updates.
    pub grad_norm: f64,
    /// Optimizer steps this rollout fed (mini-batches × epochs).
    pub updates: usize,
    /// Groups whose rewards all tied (no signal).
    pub flat_groups: usize,
}

/// What a finished run reports.
#[derive(Debug, Clone, Serialize)]
pub struct GrpoSummary {
    /// The run directory (adapter on top, `merged/`).
    pub out: PathBuf,
    /// The merged checkpoint.
    pub merged: PathBuf,
    /// Steps in all.
    pub steps: u64,
    /// Steps already done before this invocation.
    pub resumed_from: u64,
    /// Mean reward over the first and the last quarter of the run's steps.
    pub reward_first_quarter: f64,
    /// Mean reward over the first and the last quarter of the run's steps.
    pub reward_last_quarter: f64,
    /// Seconds this invocation took.
    pub seconds: f64,
}

struct LabelledPrompt {
    record: ChatRecord,
    label: bool,
}

fn prompt_of(model: &LocalModel, rec: &ChatRecord) -> Result<Prompt, TrainError> {
    let (Some((_, user)), [image]) = (rec.turns.first(), rec.images.as_slice()) else {
        return Err(TrainError::Data(format!("{}: GRPO prompts are single-image critic samples", rec.origin)));
    };
    let user = user.strip_prefix("<image>").ok_or_else(|| TrainError::Data(format!("{}: the user turn does not start with <image>", rec.origin)))?;
    let bytes = std::fs::read(image).map_err(|e| io(image, e))?;
    Ok(model.prompt(rec.system.as_deref().unwrap_or(crate::sft_tokens::DEFAULT_SYSTEM), user, Some(&bytes), "")?)
}

/// The model inputs of rollout responses `chunk`: each its prompt's image with `sequences[i]`.
fn seq_inputs<'a>(built: &'a [Prompt], group_size: usize, chunk: &[usize], sequences: &'a [Vec<u32>]) -> Vec<SeqInput<'a>> {
    chunk
        .iter()
        .zip(sequences)
        .map(|(&r, ids)| {
            let p = &built[r / group_size];
            SeqInput { ids, pixel_values: p.pixel_values.as_ref(), grids: &p.grids }
        })
        .collect()
}

/// Train (or resume) a CP-GRPO run.
pub fn run_grpo(job: &GrpoJob<'_>) -> Result<GrpoSummary, TrainError> {
    let cfg = &job.config;
    if cfg.group_size < 2 {
        return Err(TrainError::Usage("--group-size must be at least 2: advantages compare responses within a group".into()));
    }
    if cfg.micro_batch == 0 || cfg.prompts_per_step == 0 || cfg.mini_batches == 0 || cfg.ppo_epochs == 0 {
        return Err(TrainError::Usage("--micro-batch, --prompts-per-step, --mini-batches and --ppo-epochs must be at least 1".into()));
    }
    let rollout_rows = cfg.prompts_per_step * cfg.group_size;
    if !rollout_rows.is_multiple_of(cfg.mini_batches) {
        return Err(TrainError::Usage(format!(
            "a rollout of {} prompts x {} responses = {rollout_rows} does not split into {} equal mini-batches",
            cfg.prompts_per_step, cfg.group_size, cfg.mini_batches
        )));
    }
    let settings = RunSettings {
        kind: RunKind::Grpo,
        model: job.model.clone(),
        train: job.train.clone(),
        judge: job.judge.as_ref().map(|j| j.1.clone()),
        config: cfg.clone(),
    };
    settings_guard(&job.out, &settings)?;
    let mut local = LocalModel::load(&job.model, cfg.dtype.dtype(), &job.device)?;
    local.min_pixels = cfg.min_pixels;
    local.max_pixels = cfg.max_pixels;
    let lora = LoraConfig { dropout: 0.0, ..cfg.lora.clone() };
    let adapters = Trainable::Lora(local.model.attach_lora(&lora, Init::Fresh(cfg.seed))?);
    let model = Arc::new(local);
    let prompts: Vec<LabelledPrompt> = data::read_sharegpt(&job.train)?
        .into_iter()
        .filter(|r| r.turns.len() == 2 && r.images.len() == 1)
        .filter_map(|r| r.label().map(|label| LabelledPrompt { record: r, label }))
        .collect();
    if prompts.is_empty() {
        return Err(TrainError::Data(format!("{}: no single-turn critic samples whose answer ends in a verdict", job.train.display())));
    }
    let vars = adapters.vars();
    let mut opt = AdamW::new(vars.clone(), AdamWConfig::default())?;
    let mut start = 0;
    if let Some((step, dir)) = latest_checkpoint(&job.out) {
        adapters.load_weights(&dir)?;
        opt.load(&dir.join("optimizer.safetensors"))?;
        start = step;
        job.progress.note(&format!("resuming {} from its checkpoint at step {step}", job.out.display()));
    }
    let log = MetricsLog::open(&job.out, start)?;
    let plan = UpdatePlan {
        mini_batches: cfg.mini_batches,
        ppo_epochs: cfg.ppo_epochs,
        micro_batch: cfg.micro_batch,
        clip: Clip { low: cfg.clip_low, high: cfg.clip_high, dual: cfg.clip_dual },
        kl_coef: cfg.kl_coef,
        kl_estimator: cfg.kl_estimator,
        max_grad_norm: cfg.max_grad_norm,
        learning_rate: cfg.learning_rate,
    };
    let weights = cfg.weights;
    let mut order: Vec<usize> = (0..prompts.len()).collect();
    harness::rng::Rng::from_parts(&["grpo-order", &cfg.seed.to_string()]).shuffle(&mut order);
    job.progress.stage("grpo steps", Some(cfg.steps));
    job.progress.update(start, "");
    let started = Instant::now();
    for step in start..cfg.steps {
        let picked: Vec<&LabelledPrompt> =
            (0..cfg.prompts_per_step).map(|k| &prompts[order[(step as usize * cfg.prompts_per_step + k) % order.len()]]).collect();
        let built: Vec<Prompt> = picked.iter().map(|p| prompt_of(&model, &p.record)).collect::<Result<_, _>>()?;
        let refs: Vec<&Prompt> = built.iter().collect();
        let rows = refs.len() * cfg.group_size;
        let seeds: Vec<u64> =
            (0..rows).map(|r| harness::rng::derive_seed(&["grpo-sample", &cfg.seed.to_string(), &step.to_string(), &r.to_string()])).collect();
        let sampling = Sampling { temperature: cfg.temperature, top_p: cfg.top_p, max_new_tokens: cfg.max_new_tokens, seed: 0 };
        let generated = model.generate_batch(&refs, cfg.group_size, &sampling, &seeds, BatchOptions::default())?;
        let texts: Vec<String> = generated.iter().map(|g| model.decode(&g.ids)).collect::<Result<_, _>>()?;
        let labels: Vec<bool> = (0..rows).map(|r| picked[r / cfg.group_size].label).collect();
        let text_refs: Vec<&str> = texts.iter().map(String::as_str).collect();
        let rewards = score(&text_refs, &labels, weights, job.judge.as_ref().map(|j| j.0));
        let overall: Vec<f64> = rewards.iter().map(|r| r.overall).collect();
        let groups: Vec<usize> = (0..rows).map(|r| r / cfg.group_size).collect();
        let adv = grpo_advantages(&overall, &groups, 1e-6);
        let flat_groups = (0..refs.len()).filter(|&g| overall[g * cfg.group_size..(g + 1) * cfg.group_size].windows(2).all(|w| w[0] == w[1])).count();
        let total_tokens: usize = generated.iter().map(|g| g.ids.len()).sum();
        let row_ids: Vec<usize> = (0..rows).filter(|&r| !generated[r].ids.is_empty()).collect();
        // The engines' order: old and reference log-probabilities for the whole rollout in passes
        // without gradients, then the updates.
        let inputs = |chunk: &[usize]| -> (Vec<Vec<u32>>, Vec<Vec<usize>>, Vec<u32>) {
            let sequences = chunk.iter().map(|&r| [built[r / cfg.group_size].ids.as_slice(), generated[r].ids.as_slice()].concat()).collect();
            let positions = chunk
                .iter()
                .map(|&r| {
                    let start = built[r / cfg.group_size].ids.len() - 1;
                    (start..start + generated[r].ids.len()).collect()
                })
                .collect();
            let targets = chunk.iter().flat_map(|&r| generated[r].ids.iter().copied()).collect();
            (sequences, positions, targets)
        };
        let mut old_logp: Vec<Vec<f32>> = vec![Vec::new(); rows];
        let mut ref_logp: Vec<Vec<f32>> = vec![Vec::new(); rows];
        let mut entropy_sum = 0.0;
        for chunk in row_ids.chunks(cfg.micro_batch) {
            let (sequences, positions, targets) = inputs(chunk);
            let seqs = seq_inputs(&built, cfg.group_size, chunk, &sequences);
            let logits = model.model.logits_at(&seqs, &positions, Mode::INFER)?;
            let old: Vec<f32> = target_logprobs(&logits, &targets, cfg.temperature)?.to_vec1()?;
            entropy_sum += token_entropy(&logits, cfg.temperature)?.sum_all()?.to_scalar::<f32>()? as f64;
            let reference: Vec<f32> = target_logprobs(&model.model.logits_at(&seqs, &positions, Mode::BASE)?, &targets, cfg.temperature)?.to_vec1()?;
            let mut at = 0;
            for &r in chunk {
                let n = generated[r].ids.len();
                old_logp[r] = old[at..at + n].to_vec();
                ref_logp[r] = reference[at..at + n].to_vec();
                at += n;
            }
        }
        let batch = RolloutBatch { old_logp, ref_logp, advantages: adv.clone() };
        let updates = update_policy(&batch, &plan, &vars, &mut opt, &mut |chunk: &[usize]| {
            let (sequences, positions, targets) = inputs(chunk);
            let seqs = seq_inputs(&built, cfg.group_size, chunk, &sequences);
            target_logprobs(&model.model.logits_at(&seqs, &positions, Mode::train(0))?, &targets, cfg.temperature)
        })?;
        let mean = |f: &dyn Fn(&crate::reward::Reward) -> f64| rewards.iter().map(f).sum::<f64>() / rows.max(1) as f64;
        let over_updates = |f: &dyn Fn(&MiniBatchStats) -> f64| updates.iter().map(f).sum::<f64>() / updates.len().max(1) as f64;
        let updated_tokens: usize = updates.iter().map(|u| u.tokens).sum();
        let stats = StepStats {
            step: step + 1,
            reward: mean(&|r| r.overall),
            accuracy: mean(&|r| r.accuracy),
            format: mean(&|r| r.format),
            consistency: mean(&|r| r.consistency),
            kl: over_updates(&|u| u.kl),
            clip_fraction: updates.iter().map(|u| u.clipped as f64).sum::<f64>() / updated_tokens.max(1) as f64,
            ppo_kl: updates.iter().map(|u| u.ppo_kl * u.tokens as f64).sum::<f64>() / updated_tokens.max(1) as f64,
            entropy: entropy_sum / total_tokens.max(1) as f64,
            response_length: total_tokens as f64 / rows.max(1) as f64,
            pg_loss: over_updates(&|u| u.pg_loss),
            grad_norm: over_updates(&|u| u.grad_norm),
            updates: updates.len(),
            flat_groups,
        };
        log.write(RecordKind::Train, serde_json::to_value(&stats).map_err(|e| TrainError::Usage(e.to_string()))?)?;
        job.progress.update(step + 1, &format!("reward {:.3} · kl {:.2e} · len {:.0}", stats.reward, stats.kl, stats.response_length));
        let done = step + 1;
        if cfg.save_every > 0 && done % cfg.save_every == 0 && done < cfg.steps {
            save_checkpoint(&job.out, done, &adapters, &opt, &job.model, json!({}))?;
        }
    }
    job.progress.end();
    if start < cfg.steps {
        save_checkpoint(&job.out, cfg.steps, &adapters, &opt, &job.model, json!({}))?;
    }
    let model_abs = std::fs::canonicalize(&job.model).map_err(|e| io(&job.model, e))?;
    let Trainable::Lora(lora) = &adapters else { return Err(TrainError::Usage("CP-GRPO trains LoRA adapters".into())) };
    lora.save(&job.out, &model_abs.display().to_string())?;
    model.write_settings(&job.out)?;
    let merged = job.out.join("merged");
    critics::local::lora::merge_into_checkpoint(&job.model, &AdapterFiles::read(&job.out)?, &merged)?;
    model.write_settings(&merged)?;
    log.plot(
        &job.out,
        "reward",
        "reward",
        &[(RecordKind::Train, "reward"), (RecordKind::Train, "accuracy"), (RecordKind::Train, "format"), (RecordKind::Train, "consistency")],
        job.font,
    )?;
    log.plot(&job.out, "kl", "KL to the reference", &[(RecordKind::Train, "kl")], job.font)?;
    log.plot(&job.out, "response_length", "response length (tokens)", &[(RecordKind::Train, "response_length")], job.font)?;
    log.plot(&job.out, "clip_fraction", "clip fraction and ppo_kl", &[(RecordKind::Train, "clip_fraction"), (RecordKind::Train, "ppo_kl")], job.font)?;
    log.plot(&job.out, "entropy", "rollout entropy (nats per token)", &[(RecordKind::Train, "entropy")], job.font)?;
    let rewards: Vec<f64> = log.read()?.iter().filter_map(|r| r.get("reward").and_then(|x| x.as_f64())).collect();
    let q = (rewards.len() / 4).max(1);
    let avg = |xs: &[f64]| if xs.is_empty() { 0.0 } else { xs.iter().sum::<f64>() / xs.len() as f64 };
    Ok(GrpoSummary {
        out: job.out.clone(),
        merged,
        steps: cfg.steps,
        resumed_from: start,
        reward_first_quarter: avg(&rewards[..q.min(rewards.len())]),
        reward_last_quarter: avg(&rewards[rewards.len().saturating_sub(q)..]),
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// One rollout as the update reads it: per response (in rollout order), the old policy's and the
/// reference's log-probability of each response token, and the response's advantage.
#[derive(Debug, Clone)]
pub struct RolloutBatch {
    /// Behaviour log-probabilities, from a pass before any update.
    pub old_logp: Vec<Vec<f32>>,
    /// Reference log-probabilities.
    pub ref_logp: Vec<Vec<f32>>,
    /// Group-normalised advantages.
    pub advantages: Vec<f64>,
}

/// How a rollout updates the policy.
#[derive(Debug, Clone, Copy)]
pub struct UpdatePlan {
    /// Mini-batches per epoch (one optimizer step each).
    pub mini_batches: usize,
    /// Passes over the mini-batches.
    pub ppo_epochs: usize,
    /// Responses per forward/backward pass.
    pub micro_batch: usize,
    /// Ratio clip.
    pub clip: Clip,
    /// KL coefficient.
    pub kl_coef: f64,
    /// KL estimator.
    pub kl_estimator: KlEstimator,
    /// Gradient-norm bound.
    pub max_grad_norm: f64,
    /// Learning rate.
    pub learning_rate: f64,
}

/// One micro-batch of an update, as verl's `ppo_loss` reports it.
#[derive(Debug, Clone, Serialize)]
pub struct MicroBatchStats {
    /// Responses (rollout indices).
    pub rows: Vec<usize>,
    /// Its part of the mini-batch's token-mean policy loss.
    pub pg_loss: f64,
    /// Its part of the mini-batch's token-mean KL.
    pub kl: f64,
    /// `pg_clipfrac` over its tokens.
    pub clip_fraction: f64,
    /// `ppo_kl` over its tokens.
    pub ppo_kl: f64,
}

/// One optimizer step.
#[derive(Debug, Clone, Serialize)]
pub struct MiniBatchStats {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Token-mean policy loss over the mini-batch.
    pub pg_loss: f64,
    /// Token-mean KL over the mini-batch.
    pub kl: f64,
    /// Tokens whose clipped term was taken.
    pub clipped: usize,
    /// Token-mean `old − new` log-probability.
    pub ppo_kl: f64,
    /// Response tokens.
    pub tokens: usize,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Its micro-batches.
    pub micro: Vec<MicroBatchStats>,
}

/// The policy update of one rollout: for each epoch, the responses in rollout order split into
/// `plan.mini_batches` equal mini-batches; per mini-batch, micro-batches of `plan.micro_batch`
/// responses with tokens, each contributing `Σ(pg + kl_coef · kl) / mini-batch tokens` to the
/// gradient; then global-norm clipping and one AdamW step. `logp_of(rows)` is the current policy's
/// log-probability of those responses' tokens, concatenated, with gradients to `vars`.
pub fn update_policy(
    batch: &RolloutBatch,
    plan: &UpdatePlan,
    vars: &[Var],
    opt: &mut AdamW,
    logp_of: &mut dyn FnMut(&[usize]) -> Result<Tensor, TrainError>,
) -> Result<Vec<MiniBatchStats>, TrainError> {
    let rows = batch.advantages.len();
    if plan.mini_batches == 0 || !rows.is_multiple_of(plan.mini_batches) || batch.old_logp.len() != rows || batch.ref_logp.len() != rows {
        return Err(TrainError::Usage(format!("{rows} responses do not split into {} equal mini-batches", plan.mini_batches)));
    }
    let size = rows / plan.mini_batches;
    let device = vars.first().map(|v| v.device().clone()).unwrap_or(Device::Cpu);
    let mut out = Vec::with_capacity(plan.mini_batches * plan.ppo_epochs);
    for epoch in 0..plan.ppo_epochs {
        for mini in 0..plan.mini_batches {
            let members: Vec<usize> = (mini * size..(mini + 1) * size).filter(|&r| !batch.old_logp[r].is_empty()).collect();
            let tokens: usize = members.iter().map(|&r| batch.old_logp[r].len()).sum();
            let mut grads: Vec<Option<Tensor>> = vec![None; vars.len()];
            let mut stats = MiniBatchStats { epoch, pg_loss: 0.0, kl: 0.0, clipped: 0, ppo_kl: 0.0, tokens, grad_norm: 0.0, micro: Vec::new() };
            for chunk in members.chunks(plan.micro_batch.max(1)) {
                let flat = |v: &[Vec<f32>]| -> Vec<f32> { chunk.iter().flat_map(|&r| v[r].iter().copied()).collect() };
                let n: usize = chunk.iter().map(|&r| batch.old_logp[r].len()).sum();
                let old = Tensor::from_vec(flat(&batch.old_logp), n, &device)?;
                let reference = Tensor::from_vec(flat(&batch.ref_logp), n, &device)?;
                let adv: Vec<f32> = chunk.iter().flat_map(|&r| std::iter::repeat_n(batch.advantages[r] as f32, batch.old_logp[r].len())).collect();
                let adv = Tensor::from_vec(adv, n, &device)?;
                let logp = logp_of(chunk)?;
                let (pg, clipped) = policy_loss(&logp, &old, &adv, plan.clip)?;
                let kl = kl_penalty(&logp, &reference, plan.kl_estimator)?;
                let pg_part = token_mean_part(&pg, tokens)?;
                let kl_part = token_mean_part(&kl, tokens)?;
                let loss = (&pg_part + (&kl_part * plan.kl_coef)?)?;
                accumulate(&mut grads, vars, &loss.backward()?)?;
                let clipped_here = clipped.sum_all()?.to_scalar::<f32>()? as f64;
                let ppo_kl = (&old - &logp.detach())?.sum_all()?.to_scalar::<f32>()? as f64;
                let micro = MicroBatchStats {
                    rows: chunk.to_vec(),
                    pg_loss: pg_part.to_scalar::<f32>()? as f64,
                    kl: kl_part.to_scalar::<f32>()? as f64,
                    clip_fraction: clipped_here / n.max(1) as f64,
                    ppo_kl: ppo_kl / n.max(1) as f64,
                };
                stats.pg_loss += micro.pg_loss;
                stats.kl += micro.kl;
                stats.clipped += clipped_here as usize;
                stats.ppo_kl += ppo_kl / tokens.max(1) as f64;
                stats.micro.push(micro);
            }
            stats.grad_norm = clip_grad_norm(&mut grads, plan.max_grad_norm)?;
            opt.step(&grads, plan.learning_rate)?;
            out.push(stats);
        }
    }
    Ok(out)
}
