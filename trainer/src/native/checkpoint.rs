//! What every native training run shares on disk: checkpoints (adapter or trained tensors,
//! optimizer and state as one directory, renamed into place when whole, so a crash never leaves
//! half of one), the newest complete checkpoint to resume from, and the settings guard that
//! refuses to resume a run under other settings.

use std::path::{Path, PathBuf};

use candle_core::{Tensor, Var};
use critics::local::lora::{AdapterFiles, Adapters};
use critics::local::model::TrainableTensor;
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::optim::AdamW;
use super::TrainError;

/// Which trainer made a run directory (`train.json`'s `kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunKind {
    /// LoRA SFT.
    Sft,
    /// CP-GRPO.
    Grpo,
}

pub(crate) fn io(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io(format!("{}: {e}", path.display()))
}

/// Where checkpoint `step` lives.
fn checkpoint_dir(out: &Path, step: u64) -> PathBuf {
    out.join("checkpoints").join(format!("step-{step:06}"))
}

/// The newest complete checkpoint (a directory is renamed into place only when whole).
pub(crate) fn latest_checkpoint(out: &Path) -> Option<(u64, PathBuf)> {
    let dir = out.join("checkpoints");
    let mut best: Option<(u64, PathBuf)> = None;
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(step) = name.strip_prefix("step-").and_then(|s| s.parse::<u64>().ok()) else { continue };
        if e.path().join("state.json").is_file() && best.as_ref().is_none_or(|b| step > b.0) {
            best = Some((step, e.path()));
        }
    }
    best
}

/// What a run trains: LoRA adapters, or (SFT's `full`) the decoder's own weights.
pub(crate) enum Trainable {
    /// Adapters on frozen weights.
    Lora(Adapters),
    /// The decoder's tensors themselves.
    Full(Vec<TrainableTensor>),
}

/// A full-parameter checkpoint's trained tensors, as the model holds them.
const TRAINED_FILE: &str = "trained.safetensors";

impl Trainable {
    /// The optimizer's variables.
    pub(crate) fn vars(&self) -> Vec<Var> {
        match self {
            Trainable::Lora(a) => a.vars(),
            Trainable::Full(t) => t.iter().map(|t| t.var.clone()).collect(),
        }
    }

    /// Trainable parameters.
    pub(crate) fn parameters(&self) -> usize {
        match self {
            Trainable::Lora(a) => a.parameters(),
            Trainable::Full(t) => t.iter().map(|t| t.var.elem_count()).sum(),
        }
    }

    /// Write the trained values into a checkpoint directory.
    fn save_weights(&self, dir: &Path, base: &Path) -> Result<(), TrainError> {
        match self {
            Trainable::Lora(a) => Ok(a.save(dir, &base.display().to_string())?),
            Trainable::Full(t) => {
                std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
                let map: std::collections::HashMap<String, Tensor> = t.iter().map(|t| (t.name.clone(), t.var.as_tensor().detach())).collect();
                let path = dir.join(TRAINED_FILE);
                candle_core::safetensors::save(&map, &path).map_err(|e| io(&path, e))
            }
        }
    }

    /// Restore the trained values from a checkpoint directory (resuming).
    pub(crate) fn load_weights(&self, dir: &Path) -> Result<(), TrainError> {
        match self {
            Trainable::Lora(a) => Ok(a.load_values(&AdapterFiles::read(dir)?)?),
            Trainable::Full(t) => {
                let path = dir.join(TRAINED_FILE);
                let saved = candle_core::safetensors::load(&path, t.first().map_or(&candle_core::Device::Cpu, |t| t.var.device())).map_err(|e| io(&path, e))?;
                for tt in t {
                    let v = saved.get(&tt.name).ok_or_else(|| TrainError::Io(format!("{}: no tensor {}", path.display(), tt.name)))?;
                    tt.var.set(v)?;
                }
                Ok(())
            }
        }
    }
}

/// Save the trained weights + optimizer + state as one directory, renamed into place when complete.
pub(crate) fn save_checkpoint(out: &Path, step: u64, trained: &Trainable, opt: &AdamW, base: &Path, extra: serde_json::Value) -> Result<PathBuf, TrainError> {
    let target = checkpoint_dir(out, step);
    let tmp = out.join("checkpoints").join(format!(".step-{step:06}.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    trained.save_weights(&tmp, base)?;
    opt.save(&tmp.join("optimizer.safetensors"))?;
    let state = json!({"step": step, "optimizer_steps": opt.steps, "extra": extra});
    std::fs::write(tmp.join("state.json"), format!("{state}\n")).map_err(|e| io(&tmp, e))?;
    if target.exists() {
        std::fs::remove_dir_all(&target).map_err(|e| io(&target, e))?;
    }
    std::fs::rename(&tmp, &target).map_err(|e| io(&target, e))?;
    Ok(target)
}

/// Check or record the run's settings: a resumed run must have the same.
pub(crate) fn settings_guard<T: Serialize + for<'de> Deserialize<'de> + PartialEq>(out: &Path, settings: &T) -> Result<(), TrainError> {
    let path = out.join("train.json");
    if path.exists() {
        let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
        let old: T = serde_json::from_str(&text).map_err(|e| TrainError::Usage(format!("{}: {e}", path.display())))?;
        if &old != settings {
            return Err(TrainError::Usage(format!(
                "{} holds a run with other settings (see {}); give another --out, or the same settings to resume it",
                out.display(),
                path.display()
            )));
        }
        return Ok(());
    }
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let text = serde_json::to_string_pretty(settings).map_err(|e| TrainError::Usage(e.to_string()))?;
    harness::rundir::write_file_atomic(&path, format!("{text}\n").as_bytes(), true).map_err(|e| io(&path, e))
}
