//! A local critic: Qwen2.5-VL (the OS-Oracle-7B architecture) running in candle, with the HF
//! processor's preprocessing and chat template, greedy or sampled generation, and a scoring mode
//! that reads p(Yes) at the verdict (and full-sequence log-probabilities, for training).
//!
//! `config.rs` reads the checkpoint's configuration, `preprocess.rs` turns a screenshot into
//! `pixel_values`, `model.rs` is the network. Verified against transformers on a tiny random model
//! (`critics/tests/local_parity.rs`, fixture made by `scripts/qwen25vl_fixture.py`).

pub mod config;
pub mod model;
pub mod preprocess;
pub mod qwen3;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use async_trait::async_trait;
use candle_core::{DType, Device, Tensor};
use harness::rng::Rng;
use harness::{ComponentError, ComponentInfo, Critic, CriticContext, Critique, Proposal, Spec, SpecError, Usage};

use self::model::{Cache, QwenVl};
use crate::prompts::PromptStyle;

/// Why the local model failed.
#[derive(Debug, thiserror::Error)]
pub enum LocalError {
    /// A file is missing or unreadable.
    #[error("{0}")]
    Io(String),
    /// `config.json` is not a Qwen2.5-VL configuration.
    #[error("{0}")]
    Config(String),
    /// The checkpoint lacks a tensor.
    #[error("{dir}: the checkpoint has no tensor `{name}`")]
    MissingTensor {
        /// The checkpoint directory.
        dir: String,
        /// The tensor.
        name: String,
    },
    /// The tokenizer failed.
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    /// An image could not be read or resized.
    #[error("image: {0}")]
    Image(String),
    /// Inconsistent inputs (placeholders vs images).
    #[error("{0}")]
    Input(String),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

/// Sampling settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampling {
    /// 0 means greedy.
    pub temperature: f64,
    /// Nucleus mass.
    pub top_p: f64,
    /// Longest generation.
    pub max_new_tokens: usize,
    /// Seed for sampling.
    pub seed: u64,
}

impl Default for Sampling {
    fn default() -> Self {
        Sampling { temperature: 0.0, top_p: 1.0, max_new_tokens: 1024, seed: 0 }
    }
}

/// A prepared prompt: token ids with the image placeholders expanded, and the image inputs.
#[derive(Debug, Clone)]
pub struct Prompt {
    /// Token ids.
    pub ids: Vec<u32>,
    /// `[patches, patch_dim]`, when the prompt has an image.
    pub pixel_values: Option<Tensor>,
    /// Grids of the images.
    pub grids: Vec<[usize; 3]>,
    /// The rendered chat text (one `<|image_pad|>` per image).
    pub rendered: String,
}

/// Model + tokenizer + preprocessing settings.
pub struct LocalModel {
    /// The network.
    pub model: QwenVl,
    tokenizer: tokenizers::Tokenizer,
    /// Pixel bounds for smart_resize.
    pub min_pixels: u64,
    /// Pixel bounds for smart_resize.
    pub max_pixels: u64,
    /// Which Pillow's resampling pass order to reproduce (`pillow=13|12` on the spec).
    pub pass_order: preprocess::PassOrder,
    im_end: u32,
    endoftext: Option<u32>,
    dir: PathBuf,
}

impl std::fmt::Debug for LocalModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalModel").field("dir", &self.dir).field("min_pixels", &self.min_pixels).field("max_pixels", &self.max_pixels).finish_non_exhaustive()
    }
}

/// The chat template for system + user(image, text), with the generation prompt: Qwen2.5-VL's.
pub fn render_chat(system: &str, user_text: &str, with_image: bool) -> String {
    let image = if with_image { "<|vision_start|><|image_pad|><|vision_end|>" } else { "" };
    format!("<|im_start|>system\n{system}<|im_end|>\n<|im_start|>user\n{image}{user_text}<|im_end|>\n<|im_start|>assistant\n")
}

/// `ln softmax(logits)[i]` in f64.
fn log_softmax_at(logits: &[f32], i: usize) -> f64 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let sum: f64 = logits.iter().map(|&l| (l as f64 - max).exp()).sum();
    logits[i] as f64 - max - sum.ln()
}

impl LocalModel {
    /// Load a checkpoint directory (`config.json`, `model*.safetensors`, `tokenizer.json`).
    pub fn load(dir: &Path, dtype: DType, device: &Device) -> Result<Self, LocalError> {
        let model = QwenVl::load(dir, dtype, device)?;
        let tok_path = dir.join("tokenizer.json");
        if !tok_path.exists() {
            return Err(LocalError::Io(format!("{}: missing (the model's tokenizer)", tok_path.display())));
        }
        let tokenizer = tokenizers::Tokenizer::from_file(&tok_path).map_err(|e| LocalError::Tokenizer(format!("{}: {e}", tok_path.display())))?;
        let im_end = tokenizer.token_to_id("<|im_end|>").ok_or_else(|| LocalError::Tokenizer(format!("{}: no <|im_end|> token", tok_path.display())))?;
        let endoftext = tokenizer.token_to_id("<|endoftext|>");
        // OS-Oracle's evaluation bounds (inferencer.py): 4*28*28 and 2560*28*28.
        Ok(LocalModel {
            model,
            tokenizer,
            min_pixels: 3136,
            max_pixels: 2_007_040,
            pass_order: preprocess::PassOrder::default(),
            im_end,
            endoftext,
            dir: dir.to_path_buf(),
        })
    }

    /// Token ids of `text` (special tokens in the text are recognised, none are added).
    pub fn encode(&self, text: &str) -> Result<Vec<u32>, LocalError> {
        Ok(self.tokenizer.encode(text, false).map_err(|e| LocalError::Tokenizer(e.to_string()))?.get_ids().to_vec())
    }

    /// The text of `ids`, special tokens dropped.
    pub fn decode(&self, ids: &[u32]) -> Result<String, LocalError> {
        self.tokenizer.decode(ids, true).map_err(|e| LocalError::Tokenizer(e.to_string()))
    }

    /// The prompt for system + user(image, text), `assistant_prefix` appended after the
    /// generation prompt (for scoring).
    pub fn prompt(&self, system: &str, user_text: &str, image: Option<&[u8]>, assistant_prefix: &str) -> Result<Prompt, LocalError> {
        let cfg = &self.model.config.vision;
        let rendered = render_chat(system, user_text, image.is_some()) + assistant_prefix;
        let ids = self.encode(&rendered)?;
        let (pixel_values, grids, tokens) = match image {
            None => (None, vec![], 0),
            Some(bytes) => {
                let p = preprocess::preprocess(
                    bytes,
                    self.min_pixels,
                    self.max_pixels,
                    cfg.patch_size,
                    cfg.spatial_merge_size,
                    cfg.temporal_patch_size,
                    self.pass_order,
                )?;
                let tokens = p.tokens(cfg.spatial_merge_size);
                let rows = p.pixel_values.len() / cfg.patch_dim();
                let t = Tensor::from_vec(p.pixel_values, (rows, cfg.patch_dim()), self.model.device())?;
                (Some(t), vec![p.grid_thw], tokens)
            }
        };
        let pad = self.model.config.image_token_id;
        let mut expanded = Vec::with_capacity(ids.len() + tokens);
        for id in ids {
            if id == pad {
                expanded.extend(std::iter::repeat_n(pad, tokens));
            } else {
                expanded.push(id);
            }
        }
        Ok(Prompt { ids: expanded, pixel_values, grids, rendered })
    }

    fn pick(&self, logits: &[f32], s: &Sampling, rng: &mut Rng) -> u32 {
        if s.temperature <= 0.0 {
            // First maximum, as torch.argmax.
            let mut best = 0;
            for (i, &l) in logits.iter().enumerate() {
                if l > logits[best] {
                    best = i;
                }
            }
            return best as u32;
        }
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        let mut probs: Vec<(usize, f64)> = logits.iter().enumerate().map(|(i, &l)| (i, ((l as f64 - max) / s.temperature).exp())).collect();
        let total: f64 = probs.iter().map(|p| p.1).sum();
        probs.iter_mut().for_each(|p| p.1 /= total);
        probs.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut kept = 0;
        let mut mass = 0.0;
        for p in &probs {
            kept += 1;
            mass += p.1;
            if mass >= s.top_p {
                break;
            }
        }
        let r = rng.next_f64() * mass;
        let mut acc = 0.0;
        for p in &probs[..kept] {
            acc += p.1;
            if acc >= r {
                return p.0 as u32;
            }
        }
        probs[kept - 1].0 as u32
    }

    /// Generate after `prompt` until `<|im_end|>` or `max_new_tokens`; the new token ids.
    pub fn generate(&self, prompt: &Prompt, s: &Sampling) -> Result<(Vec<u32>, Cache), LocalError> {
        let mut cache = Cache::default();
        let mut logits = self.model.prefill(&prompt.ids, prompt.pixel_values.as_ref(), &prompt.grids, &mut cache, false)?;
        let mut rng = Rng::new(s.seed);
        let mut out = Vec::new();
        for _ in 0..s.max_new_tokens {
            let row: Vec<f32> = logits.squeeze(0)?.to_vec1()?;
            let next = self.pick(&row, s, &mut rng);
            out.push(next);
            if next == self.im_end || Some(next) == self.endoftext {
                break;
            }
            logits = self.model.extend(&[next], &mut cache, false)?;
        }
        Ok((out, cache))
    }

    /// p(Yes) for the next token after `prompt`: the probabilities of `yes` and `no` renormalised.
    pub fn p_yes_next(&self, prompt: &Prompt, yes: u32, no: u32) -> Result<f64, LocalError> {
        let mut cache = Cache::default();
        let logits: Vec<f32> = self.model.prefill(&prompt.ids, prompt.pixel_values.as_ref(), &prompt.grids, &mut cache, false)?.squeeze(0)?.to_vec1()?;
        let (ly, ln) = (log_softmax_at(&logits, yes as usize), log_softmax_at(&logits, no as usize));
        Ok(1.0 / (1.0 + (ln - ly).exp()))
    }

    /// Log-probabilities of `continuation` after `prompt`, token by token.
    pub fn sequence_logprobs(&self, prompt: &Prompt, continuation: &[u32]) -> Result<Vec<f64>, LocalError> {
        if continuation.is_empty() {
            return Ok(vec![]);
        }
        let mut cache = Cache::default();
        let first: Vec<f32> = self.model.prefill(&prompt.ids, prompt.pixel_values.as_ref(), &prompt.grids, &mut cache, false)?.squeeze(0)?.to_vec1()?;
        let mut out = vec![log_softmax_at(&first, continuation[0] as usize)];
        if continuation.len() > 1 {
            let rest: Vec<Vec<f32>> = self.model.extend(&continuation[..continuation.len() - 1], &mut cache, true)?.to_vec2()?;
            for (row, &tok) in rest.iter().zip(&continuation[1..]) {
                out.push(log_softmax_at(row, tok as usize));
            }
        }
        Ok(out)
    }

    /// The single token of `text`, if it is one.
    pub fn single_token(&self, text: &str) -> Option<u32> {
        match self.encode(text).ok()?.as_slice() {
            [t] => Some(*t),
            _ => None,
        }
    }
}

/// The question the critique ends with; p(Yes) is read right after it.
const VERDICT_QUESTION: &str = "Does this action contribute to the completion of the task? (Yes/No)";

/// `local:PATH`, `local-os-oracle:PATH`: a critic running the model in-process.
pub struct LocalCritic {
    spec: String,
    model: Arc<std::sync::Mutex<LocalModel>>,
    sampling: Sampling,
}

impl std::fmt::Debug for LocalCritic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalCritic").field("spec", &self.spec).finish_non_exhaustive()
    }
}

/// Parameters `local:PATH` takes.
pub const PARAMS: &[&str] = &["dtype", "device", "max_new_tokens", "temperature", "top_p", "min_pixels", "max_pixels", "pillow"];

fn spec_err(spec: &Spec, message: impl Into<String>) -> SpecError {
    SpecError { input: spec.to_string(), message: message.into() }
}

impl LocalCritic {
    /// Build from `local:PATH(...)`; loads the model now, so that a bad path fails before work.
    pub fn from_spec(spec: &Spec) -> Result<Self, SpecError> {
        spec.expect_params(PARAMS)?;
        let dir = spec.arg.as_deref().ok_or_else(|| spec_err(spec, "give the checkpoint directory: `local:PATH`"))?;
        let device = match spec.param("device").unwrap_or("cpu") {
            "cpu" => Device::Cpu,
            "cuda" => Device::new_cuda(0).map_err(|e| spec_err(spec, format!("no CUDA device ({e}); build with --features cuda")))?,
            other => return Err(spec_err(spec, format!("`device`: {other:?} is not cpu or cuda"))),
        };
        let dtype = match spec.param("dtype").unwrap_or(if device.is_cpu() { "f32" } else { "bf16" }) {
            "f32" => DType::F32,
            "bf16" => DType::BF16,
            "f16" => DType::F16,
            other => return Err(spec_err(spec, format!("`dtype`: {other:?} is not f32, bf16 or f16"))),
        };
        let num = |k: &str, range: std::ops::RangeInclusive<f64>, d: f64| -> Result<f64, SpecError> { Ok(spec.number(k, range)?.unwrap_or(d)) };
        let pixels = 1.0..=1e10;
        let (min_pixels, max_pixels) = (num("min_pixels", pixels.clone(), -1.0)?, num("max_pixels", pixels, -1.0)?);
        let sampling = Sampling {
            temperature: num("temperature", 0.0..=10.0, 0.0)?,
            top_p: num("top_p", 0.0..=1.0, 1.0)?,
            max_new_tokens: num("max_new_tokens", 1.0..=1e6, 1024.0)? as usize,
            seed: 0,
        };
        let mut model = LocalModel::load(Path::new(dir), dtype, &device).map_err(|e| spec_err(spec, e.to_string()))?;
        if min_pixels > 0.0 {
            model.min_pixels = min_pixels as u64;
        }
        if max_pixels > 0.0 {
            model.max_pixels = max_pixels as u64;
        }
        model.pass_order = match spec.param("pillow") {
            None | Some("13") => preprocess::PassOrder::Pillow13,
            Some("12") => preprocess::PassOrder::Pillow12,
            Some(other) => return Err(spec_err(spec, format!("`pillow`: {other:?} is not 13 (the default) or 12 (the pass order of Pillow <= 12.3)"))),
        };
        Ok(LocalCritic { spec: spec.to_string(), model: Arc::new(std::sync::Mutex::new(model)), sampling })
    }

    fn judge_blocking(model: &LocalModel, system: &str, user_text: &str, png: &[u8], sampling: &Sampling) -> Result<Critique, LocalError> {
        let started = std::time::Instant::now();
        let prompt = model.prompt(system, user_text, Some(png), "")?;
        let (ids, _) = model.generate(&prompt, sampling)?;
        let text = model.decode(&ids)?;
        // p(Yes) where the critique asks the verdict question: score the next token after it.
        let p_yes = match (text.rfind(VERDICT_QUESTION), model.single_token(" Yes"), model.single_token(" No")) {
            (Some(at), Some(y), Some(n)) => {
                let prefix = &text[..at + VERDICT_QUESTION.len()];
                let scored = model.prompt(system, user_text, Some(png), prefix)?;
                Some(model.p_yes_next(&scored, y, n)?)
            }
            _ => None,
        };
        let usage = Usage {
            calls: 1,
            cached_calls: 0,
            input_tokens: prompt.ids.len() as u64,
            output_tokens: ids.len() as u64,
            latency_ms: started.elapsed().as_secs_f64() * 1000.0,
            cost_usd: 0.0,
        };
        Ok(Critique { verdict: crate::verdict::parse(&text), p_yes, text, usage, faults: Vec::new() })
    }
}

#[async_trait]
impl Critic for LocalCritic {
    fn info(&self) -> ComponentInfo {
        let dir = self.model.lock().map(|m| m.dir.display().to_string()).unwrap_or_default();
        ComponentInfo::new(self.spec.clone(), format!("Qwen2.5-VL in-process (candle) from {dir}, OS-Oracle unified prompt"))
    }

    async fn judge(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Critique, ComponentError> {
        let obs = ctx.observation;
        let prompt = crate::api::context_prompt(ctx, proposal, PromptStyle::Standard)?;
        let png = obs.screenshot.png().map_err(|e| ComponentError::fatal(format!("rendering the screenshot: {e}")))?.to_vec();
        let (model, sampling) = (self.model.clone(), Sampling { seed: ctx.seed, ..self.sampling.clone() });
        tokio::task::spawn_blocking(move || {
            let m = model.lock().map_err(|_| ComponentError::fatal("the local model's lock was poisoned"))?;
            Self::judge_blocking(&m, &prompt.system, &prompt.user_text, &png, &sampling).map_err(|e| ComponentError::fatal(e.to_string()))
        })
        .await
        .map_err(|e| ComponentError::fatal(format!("the local critic's task failed: {e}")))?
    }
}
