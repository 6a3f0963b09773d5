//! SFT of the local Qwen2.5-VL, LoRA or full-parameter (`full`): the paper's loss
//! (`−log P(rationale, verdict | prompt)`: the answer's tokens trained, the prompt's masked),
//! token-mean over each optimizer step's samples as transformers' Trainer computes it under
//! gradient accumulation, AdamW with linear warm-up and cosine decay, global-norm clipping,
//! checkpoints every N steps that a killed run resumes from to the same weights, validation loss
//! and verdict accuracy on the validation split, and a metrics log with plots.
//!
//! Run directory:
//! - `train.json`: the settings (a resumed run must have the same);
//! - `checkpoints/step-NNNNNN/`: adapter (PEFT files), `optimizer.safetensors`, `state.json`;
//! - `metrics.jsonl`, `plots/loss.png`;
//! - when done: the adapter at the top (`adapter_config.json`, `adapter_model.safetensors`,
//!   `precritic.json` with the image bounds), so `local:OUT` loads it onto its base, and
//!   `merged/`, the full checkpoint with the adapter folded in (GRPO starts from it); with `full`,
//!   the trained full checkpoint at the top and in `merged/` (checkpoints hold
//!   `trained.safetensors` instead of an adapter).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use candle_core::{Device, Tensor};
use critics::local::device::WeightDtype;
use critics::local::lora::{merge_into_checkpoint, write_trained_checkpoint, AdapterFiles, Init, LoraConfig};
use critics::local::model::{Mode, SeqInput};
use critics::local::{BatchOptions, LocalModel, Sampling};
use harness::geometry::{smart_resize, ResizeParams, Size};
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::checkpoint::{io, latest_checkpoint, save_checkpoint, settings_guard, RunKind, Trainable};
use super::data::{self, ChatRecord, DataFiles, TokenizedSample};
use super::metrics::{MetricsLog, RecordKind};
use super::optim::{clip_grad_norm, cosine_with_warmup, AdamW, AdamWConfig};
use super::{accumulate, target_logprobs, TrainError};
use crate::progress::Progress;

/// SFT settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SftConfig {
    /// The adapters: rank, alpha, dropout, target projections (unused when `full`).
    pub lora: LoraConfig,
    /// Train every decoder weight (embedding, norms, projections, LM head) instead of LoRA
    /// adapters; the run directory is then a full checkpoint. For small models: the optimizer
    /// holds two moments per weight.
    #[serde(default)]
    pub full: bool,
    /// Peak learning rate.
    pub learning_rate: f64,
    /// Passes over the training data (the paper: 1).
    pub epochs: f64,
    /// Stop after this many optimizer steps (0: the epochs decide).
    pub max_steps: u64,
    /// Sequences per forward pass.
    pub micro_batch: usize,
    /// Forward passes per optimizer step.
    pub grad_accum: usize,
    /// Share of the steps spent warming up.
    pub warmup_ratio: f64,
    /// Global gradient-norm bound.
    pub max_grad_norm: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Data order, adapter initialisation and dropout masks.
    pub seed: u64,
    /// Checkpoint every this many steps (0: only at the end).
    pub save_every: u64,
    /// Validate every this many steps (0: only at the start and the end).
    pub eval_every: u64,
    /// Validation samples used (0: all).
    pub eval_samples: usize,
    /// Longest generated critique when measuring accuracy.
    pub eval_max_new_tokens: usize,
    /// LLaMA-Factory's `cutoff_len`.
    pub cutoff_len: usize,
    /// Use at most this many training samples (0: all).
    pub max_samples: usize,
    /// Image bounds (smart_resize).
    pub min_pixels: u64,
    /// Image bounds (smart_resize).
    pub max_pixels: u64,
    /// The frozen weights' dtype (adapters are always f32).
    pub dtype: WeightDtype,
}

impl Default for SftConfig {
    /// LLaMA-Factory's LoRA SFT defaults where the paper gives none: lr 1e-4, warm-up 10 %,
    /// cosine, clip 1.0, one epoch, 4 sequences per step.
    fn default() -> Self {
        SftConfig {
            lora: LoraConfig::default(),
            full: false,
            learning_rate: 1e-4,
            epochs: 1.0,
            max_steps: 0,
            micro_batch: 1,
            grad_accum: 4,
            warmup_ratio: 0.1,
            max_grad_norm: 1.0,
            weight_decay: 0.0,
            seed: 0,
            save_every: 50,
            eval_every: 0,
            eval_samples: 64,
            eval_max_new_tokens: 256,
            cutoff_len: 8192,
            max_samples: 0,
            min_pixels: 3136,
            max_pixels: 2_007_040,
            dtype: WeightDtype::F32,
        }
    }
}

/// What the run directory's `train.json` records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RunSettings {
    kind: RunKind,
    base: PathBuf,
    train: PathBuf,
    validation: Option<PathBuf>,
    config: SftConfig,
}

/// What a finished run reports.
#[derive(Debug, Clone, Serialize)]
pub struct SftSummary {
    /// The run directory (a `local:` critic spec's path).
    pub out: PathBuf,
    /// The merged checkpoint.
    pub merged: PathBuf,
    /// Optimizer steps in all.
    pub steps: u64,
    /// Steps already done by an earlier, interrupted invocation.
    pub resumed_from: u64,
    /// Training samples.
    pub train_samples: usize,
    /// Trainable parameters.
    pub trainable_parameters: usize,
    /// Validation before training and after.
    pub first_eval: Option<Eval>,
    /// Validation after training.
    pub last_eval: Option<Eval>,
    /// Trained (answer) tokens per second over this invocation's steps.
    pub tokens_per_second: f64,
    /// Sequence tokens (prompt and answer) per second over this invocation's steps.
    pub sequence_tokens_per_second: f64,
    /// Seconds this invocation trained.
    pub seconds: f64,
}

/// Validation figures.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Eval {
    /// Token-mean loss on the validation samples.
    pub loss: f64,
    /// Share of validation critiques whose verdict equals the label (`None`: no labelled samples).
    pub accuracy: Option<f64>,
    /// Samples whose generated critique had no readable verdict.
    pub unreadable: usize,
    /// Accuracy when unreadable verdicts are forced (the verification question answered by
    /// p(Yes); `local:...(force_verdict=true)`).
    pub forced_accuracy: Option<f64>,
    /// Samples scored.
    pub samples: usize,
}

/// A training sample ready for the model: token ids with the record it came from.
struct Prepared {
    records: Vec<ChatRecord>,
    samples: Vec<TokenizedSample>,
}

/// Image tokens of a record's images at `model`'s bounds (from the image headers; no decode).
fn image_token_counts(model: &LocalModel, rec: &ChatRecord) -> Result<Vec<usize>, TrainError> {
    let v = &model.model.config.vision;
    let factor = (v.patch_size * v.spatial_merge_size) as u32;
    rec.images
        .iter()
        .map(|img| {
            let (w, h) = image::image_dimensions(img).map_err(|e| TrainError::Data(format!("{}: image {}: {e}", rec.origin, img.display())))?;
            let resized = smart_resize(Size::new(w, h), ResizeParams { factor, min_pixels: model.min_pixels, max_pixels: model.max_pixels })
                .map_err(|e| TrainError::Data(format!("{}: image {}: {e}", rec.origin, img.display())))?;
            let patch = v.patch_size as u32;
            Ok(((resized.width / patch) * (resized.height / patch)) as usize / (v.spatial_merge_size * v.spatial_merge_size))
        })
        .collect()
}

fn prepare(model: &LocalModel, path: &Path, cutoff: usize, limit: usize) -> Result<Prepared, TrainError> {
    let mut records = data::read_sharegpt(path)?;
    if limit > 0 {
        records.truncate(limit);
    }
    let pad = model.model.config.image_token_id;
    let mut samples = Vec::with_capacity(records.len());
    for (i, rec) in records.iter().enumerate() {
        let counts = image_token_counts(model, rec)?;
        let s = data::tokenize(model, rec, i, &counts, cutoff)?;
        let pads = s.ids.iter().filter(|&&t| t == pad).count();
        if pads != counts.iter().sum::<usize>() {
            return Err(TrainError::Data(format!("{}: cutoff_len {cutoff} cuts into an image; raise --cutoff-len or lower --max-pixels", rec.origin)));
        }
        if s.targets.is_empty() {
            return Err(TrainError::Data(format!("{}: no trained tokens left after cutoff_len {cutoff}", rec.origin)));
        }
        samples.push(s);
    }
    Ok(Prepared { records, samples })
}

/// The token-mean loss of `batch` (the sum of its trained tokens' negative log-likelihood divided
/// by `denominator`), in `mode`.
pub fn batch_loss(model: &LocalModel, records: &[ChatRecord], batch: &[&TokenizedSample], denominator: usize, mode: Mode) -> Result<Tensor, TrainError> {
    let mut images = Vec::with_capacity(batch.len());
    for s in batch {
        images.push(data::image_inputs(model, &records[s.record])?);
    }
    let seqs: Vec<SeqInput<'_>> =
        batch.iter().zip(&images).map(|(s, img)| SeqInput { ids: &s.ids, pixel_values: img.pixel_values.as_ref(), grids: &img.grids }).collect();
    sequences_loss(model, &seqs, batch, denominator, mode)
}

/// [`batch_loss`] on sequences whose images are already prepared: `seqs[i]` carries
/// `batch[i]`'s ids and pixels, and only `batch[i]`'s trained positions are scored.
pub fn sequences_loss(model: &LocalModel, seqs: &[SeqInput<'_>], batch: &[&TokenizedSample], denominator: usize, mode: Mode) -> Result<Tensor, TrainError> {
    let positions: Vec<Vec<usize>> = batch.iter().map(|s| s.predict_at.clone()).collect();
    let targets: Vec<u32> = batch.iter().flat_map(|s| s.targets.iter().copied()).collect();
    let logits = model.model.logits_at(seqs, &positions, mode)?;
    let logp = target_logprobs(&logits, &targets, 1.0)?;
    Ok((logp.sum_all()?.neg()? / denominator.max(1) as f64)?)
}

/// Validation loss and verdict accuracy of `model` on `samples` (greedy critiques, batched).
pub fn evaluate(model: &LocalModel, prepared_records: &[ChatRecord], samples: &[TokenizedSample], max_new_tokens: usize) -> Result<Eval, TrainError> {
    let mut nll = 0.0;
    let mut tokens = 0usize;
    for s in samples {
        let loss = batch_loss(model, prepared_records, &[s], 1, Mode::INFER)?;
        nll += loss.to_scalar::<f32>()? as f64;
        tokens += s.targets.len();
    }
    // Accuracy on single-turn, single-image critic samples with a verdict in the answer.
    struct Labelled {
        prompt: critics::local::Prompt,
        system: String,
        user: String,
        image: Vec<u8>,
        label: bool,
    }
    let mut items = Vec::new();
    for s in samples {
        let rec = &prepared_records[s.record];
        let (Some(label), [(_, user), _], [image]) = (rec.label(), rec.turns.as_slice(), rec.images.as_slice()) else { continue };
        let Some(user) = user.strip_prefix("<image>") else { continue };
        let bytes = std::fs::read(image).map_err(|e| io(image, e))?;
        let system = rec.system.clone().unwrap_or_else(|| crate::sft_tokens::DEFAULT_SYSTEM.to_string());
        items.push(Labelled { prompt: model.prompt(&system, user, Some(&bytes), "")?, system, user: user.to_string(), image: bytes, label });
    }
    let (mut accuracy, mut forced_accuracy, mut unreadable) = (None, None, 0usize);
    if !items.is_empty() {
        let sampling = Sampling { temperature: 0.0, top_p: 1.0, max_new_tokens, seed: 0 };
        let (mut correct, mut forced_correct) = (0usize, 0usize);
        for chunk in items.chunks(16) {
            let refs: Vec<&critics::local::Prompt> = chunk.iter().map(|i| &i.prompt).collect();
            let out = model.generate_batch(&refs, 1, &sampling, &vec![0; refs.len()], BatchOptions::default())?;
            for (g, item) in out.iter().zip(chunk) {
                let text = model.decode(&g.ids)?;
                let verdict = match critics::verdict::parse(&text) {
                    harness::Verdict::Yes => Some(true),
                    harness::Verdict::No => Some(false),
                    _ => None,
                };
                correct += usize::from(verdict == Some(item.label));
                let forced = match verdict {
                    Some(v) => Some(v),
                    None => {
                        unreadable += 1;
                        model.forced_verdict(&item.system, &item.user, Some(&item.image), &text)?.map(|(_, p)| p >= 0.5)
                    }
                };
                forced_correct += usize::from(forced == Some(item.label));
            }
        }
        accuracy = Some(correct as f64 / items.len() as f64);
        forced_accuracy = Some(forced_correct as f64 / items.len() as f64);
    }
    Ok(Eval { loss: nll / tokens.max(1) as f64, accuracy, unreadable, forced_accuracy, samples: samples.len() })
}

/// Everything `run_sft` needs.
pub struct SftJob<'a> {
    /// Base checkpoint.
    pub base: PathBuf,
    /// Data files.
    pub data: DataFiles,
    /// Run directory.
    pub out: PathBuf,
    /// Settings.
    pub config: SftConfig,
    /// Where to run.
    pub device: Device,
    /// Progress display.
    pub progress: &'a dyn Progress,
    /// Font for the plots.
    pub font: &'static [u8],
    /// Abort the process right after saving this step's checkpoint (crash tests).
    pub crash_after_step: Option<u64>,
}

impl std::fmt::Debug for SftJob<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SftJob")
            .field("base", &self.base)
            .field("data", &self.data)
            .field("out", &self.out)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

/// Train (or resume) a LoRA SFT run.
pub fn run_sft(job: &SftJob<'_>) -> Result<SftSummary, TrainError> {
    let cfg = &job.config;
    if cfg.micro_batch == 0 || cfg.grad_accum == 0 {
        return Err(TrainError::Usage("--micro-batch and --grad-accum must be at least 1".into()));
    }
    let settings =
        RunSettings { kind: RunKind::Sft, base: job.base.clone(), train: job.data.train.clone(), validation: job.data.validation.clone(), config: cfg.clone() };
    settings_guard(&job.out, &settings)?;
    let dtype = cfg.dtype.dtype();
    let mut local = LocalModel::load(&job.base, dtype, &job.device)?;
    local.min_pixels = cfg.min_pixels;
    local.max_pixels = cfg.max_pixels;
    let trained =
        if cfg.full { Trainable::Full(local.model.trainable_decoder()?) } else { Trainable::Lora(local.model.attach_lora(&cfg.lora, Init::Fresh(cfg.seed))?) };
    let model = Arc::new(local);
    let train = prepare(&model, &job.data.train, cfg.cutoff_len, cfg.max_samples)?;
    if train.samples.is_empty() {
        return Err(TrainError::Data(format!("{}: no training samples", job.data.train.display())));
    }
    let val = match &job.data.validation {
        Some(p) => Some(prepare(&model, p, cfg.cutoff_len, cfg.eval_samples)?),
        None => None,
    };
    let per_step = cfg.micro_batch * cfg.grad_accum;
    let total_steps = if cfg.max_steps > 0 { cfg.max_steps } else { ((train.samples.len() as f64 * cfg.epochs) / per_step as f64).ceil().max(1.0) as u64 };
    let warmup = (total_steps as f64 * cfg.warmup_ratio).ceil() as u64;
    let vars = trained.vars();
    let mut opt = AdamW::new(vars.clone(), AdamWConfig { weight_decay: cfg.weight_decay, ..Default::default() })?;
    let mut start = 0;
    if let Some((step, dir)) = latest_checkpoint(&job.out) {
        trained.load_weights(&dir)?;
        opt.load(&dir.join("optimizer.safetensors"))?;
        start = step;
        job.progress.note(&format!("resuming {} from its checkpoint at step {step}", job.out.display()));
    }
    let log = MetricsLog::open(&job.out, start)?;
    // The sample order: a seeded shuffle per epoch, so step k reads the same samples in every run.
    let order_of_epoch = |epoch: u64| -> Vec<usize> {
        let mut idx: Vec<usize> = (0..train.samples.len()).collect();
        harness::rng::Rng::from_parts(&["sft-order", &cfg.seed.to_string(), &epoch.to_string()]).shuffle(&mut idx);
        idx
    };
    let eval = |step: u64| -> Result<Option<Eval>, TrainError> {
        let Some(v) = &val else { return Ok(None) };
        let e = evaluate(&model, &v.records, &v.samples, cfg.eval_max_new_tokens)?;
        log.write(RecordKind::Eval, json!({"step": step, "loss": e.loss, "accuracy": e.accuracy, "forced_accuracy": e.forced_accuracy, "unreadable": e.unreadable, "samples": e.samples}))?;
        Ok(Some(e))
    };
    let first_eval = if start == 0 {
        job.progress.note("validating the untrained model");
        eval(0)?
    } else {
        None
    };
    job.progress.stage("sft steps", Some(total_steps));
    job.progress.update(start, "");
    let started = Instant::now();
    let mut trained_tokens = 0usize;
    let mut sequence_tokens = 0usize;
    let mut epoch_cache: Option<(u64, Vec<usize>)> = None;
    for step in start..total_steps {
        let step_started = Instant::now();
        let mut picks = Vec::with_capacity(per_step);
        for k in 0..per_step as u64 {
            let global = step * per_step as u64 + k;
            let (epoch, pos) = (global / train.samples.len() as u64, (global % train.samples.len() as u64) as usize);
            if epoch_cache.as_ref().is_none_or(|c| c.0 != epoch) {
                epoch_cache = Some((epoch, order_of_epoch(epoch)));
            }
            if let Some((_, order)) = &epoch_cache {
                picks.push(&train.samples[order[pos]]);
            }
        }
        let step_tokens: usize = picks.iter().map(|s| s.targets.len()).sum();
        let mut grads: Vec<Option<Tensor>> = vec![None; vars.len()];
        let mut loss_sum = 0.0;
        for (micro, chunk) in picks.chunks(cfg.micro_batch).enumerate() {
            let seed = harness::rng::derive_seed(&["sft-dropout", &cfg.seed.to_string(), &step.to_string(), &micro.to_string()]);
            let loss = batch_loss(&model, &train.records, chunk, step_tokens, Mode::train(seed))?;
            loss_sum += loss.to_scalar::<f32>()? as f64;
            accumulate(&mut grads, &vars, &loss.backward()?)?;
        }
        let grad_norm = clip_grad_norm(&mut grads, cfg.max_grad_norm)?;
        let lr = cosine_with_warmup(cfg.learning_rate, step, warmup, total_steps);
        opt.step(&grads, lr)?;
        trained_tokens += step_tokens;
        let secs = step_started.elapsed().as_secs_f64();
        let tps = step_tokens as f64 / secs.max(1e-9);
        let seq_tokens: usize = picks.iter().map(|s| s.ids.len()).sum();
        sequence_tokens += seq_tokens;
        log.write(
            RecordKind::Train,
            json!({
                "step": step + 1, "loss": loss_sum, "lr": lr, "grad_norm": grad_norm,
                "trained_tokens": step_tokens, "sequence_tokens": seq_tokens, "tokens_per_second": seq_tokens as f64 / secs.max(1e-9),
                "trained_tokens_per_second": tps, "seconds": secs,
            }),
        )?;
        job.progress.update(step + 1, &format!("loss {loss_sum:.4} · {:.0} tok/s", seq_tokens as f64 / secs.max(1e-9)));
        let done = step + 1;
        if cfg.eval_every > 0 && done % cfg.eval_every == 0 && done < total_steps {
            eval(done)?;
        }
        if cfg.save_every > 0 && done % cfg.save_every == 0 && done < total_steps {
            save_checkpoint(&job.out, done, &trained, &opt, &job.base, json!({}))?;
            if job.crash_after_step == Some(done) {
                std::process::abort();
            }
        }
    }
    job.progress.end();
    let seconds = started.elapsed().as_secs_f64();
    // Final artefacts: a checkpoint, the adapter at the top, the merged model, the last eval.
    if start < total_steps {
        save_checkpoint(&job.out, total_steps, &trained, &opt, &job.base, json!({}))?;
    }
    let merged = job.out.join("merged");
    match &trained {
        Trainable::Lora(adapters) => {
            let base_abs = std::fs::canonicalize(&job.base).map_err(|e| io(&job.base, e))?;
            adapters.save(&job.out, &base_abs.display().to_string())?;
            merge_into_checkpoint(&job.base, &AdapterFiles::read(&job.out)?, &merged)?;
        }
        Trainable::Full(tensors) => {
            // The run directory itself is the trained checkpoint (`local:OUT`), and `merged/`
            // too, where GRPO and the LoRA runs' readers look for it.
            write_trained_checkpoint(&job.base, tensors, &job.out)?;
            write_trained_checkpoint(&job.base, tensors, &merged)?;
        }
    }
    model.write_settings(&job.out)?;
    model.write_settings(&merged)?;
    let last_eval = if start < total_steps || first_eval.is_some() { eval(total_steps)? } else { last_logged_eval(&log)? };
    log.plot(&job.out, "loss", "loss", &[(RecordKind::Train, "loss"), (RecordKind::Eval, "loss")], job.font)?;
    if val.as_ref().is_some_and(|v| v.records.iter().any(|r| r.label().is_some())) {
        log.plot(&job.out, "accuracy", "validation accuracy", &[(RecordKind::Eval, "accuracy"), (RecordKind::Eval, "forced_accuracy")], job.font)?;
    }
    let first_eval = first_eval.or(first_logged_eval(&log)?);
    Ok(SftSummary {
        out: job.out.clone(),
        merged,
        steps: total_steps,
        resumed_from: start,
        train_samples: train.samples.len(),
        trainable_parameters: trained.parameters(),
        first_eval,
        last_eval,
        tokens_per_second: trained_tokens as f64 / seconds.max(1e-9),
        sequence_tokens_per_second: sequence_tokens as f64 / seconds.max(1e-9),
        seconds,
    })
}

fn logged_evals(log: &MetricsLog) -> Result<Vec<Eval>, TrainError> {
    Ok(log
        .read()?
        .into_iter()
        .filter(|r| RecordKind::Eval.matches(r))
        .filter_map(|r| {
            Some(Eval {
                loss: r.get("loss")?.as_f64()?,
                accuracy: r.get("accuracy").and_then(|a| a.as_f64()),
                forced_accuracy: r.get("forced_accuracy").and_then(|a| a.as_f64()),
                unreadable: r.get("unreadable")?.as_u64()? as usize,
                samples: r.get("samples")?.as_u64()? as usize,
            })
        })
        .collect())
}

fn first_logged_eval(log: &MetricsLog) -> Result<Option<Eval>, TrainError> {
    Ok(logged_evals(log)?.first().copied())
}

fn last_logged_eval(log: &MetricsLog) -> Result<Option<Eval>, TrainError> {
    Ok(logged_evals(log)?.last().copied())
}
