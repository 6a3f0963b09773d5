//! A local critic: Qwen2.5-VL (the OS-Oracle-7B architecture) running in candle, with the HF
//! processor's preprocessing and chat template, greedy or sampled generation, and a scoring mode
//! that reads p(Yes) at the verdict (and full-sequence log-probabilities, for training).
//!
//! `config.rs` reads the checkpoint's configuration, `preprocess.rs` turns a screenshot into
//! `pixel_values`, `model.rs` is the network (single-sequence and batched decoding, teacher-forced
//! logits for training), `attention.rs` its fused causal attention (forward and backward),
//! `lora.rs` PEFT-format adapters and merges. Concurrent judges share one decoding thread that
//! batches every sequence in flight and keeps recent prompts' prefix states ([`PrefixStore`]).
//! Verified against transformers on a tiny random model (`critics/tests/local_parity.rs`,
//! fixture made by `scripts/qwen25vl_fixture.py`).

mod attention;
pub mod config;
pub mod device;
pub mod lora;
pub mod model;
pub mod preprocess;
pub mod quant;
pub mod qwen3;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use async_trait::async_trait;
use candle_core::{DType, Device, Tensor};
use harness::rng::Rng;
use harness::{AsGenerated, ComponentError, ComponentInfo, Critic, CriticContext, Critique, Proposal, Spec, SpecError, Usage};

use self::model::{BatchCache, Cache, Mode, QwenVl};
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

/// One image as the model takes it.
#[derive(Debug, Clone)]
pub struct ImageInputs {
    /// `[patches, patch_dim]`.
    pub pixel_values: Tensor,
    /// `(t, h, w)` in patches.
    pub grid: [usize; 3],
    /// `<|image_pad|>` tokens it takes.
    pub tokens: usize,
}

/// What [`LocalModel::generate_batch`] records besides the tokens.
#[derive(Debug, Clone, Copy)]
pub struct BatchOptions {
    /// Keep every step's logits (parity checks).
    pub record_logits: bool,
    /// With or without the adapters.
    pub mode: Mode,
}

impl Default for BatchOptions {
    fn default() -> Self {
        BatchOptions { record_logits: false, mode: Mode::INFER }
    }
}

/// One generated continuation.
#[derive(Debug, Clone, Default)]
pub struct Generated {
    /// The new token ids (the stop token included when one was produced).
    pub ids: Vec<u32>,
    /// The logits each token was picked from, when recorded.
    pub logits: Vec<Vec<f32>>,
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
    /// Token positions (ascending, after every image, before the end) where the prompt is split
    /// for prefilling; the key/value state at each is kept and reused by a later prompt that
    /// starts with the same tokens and images ([`PrefixStore`]). Empty: one prefill.
    pub reuse_points: Vec<usize>,
    /// SHA-256 of the images' encoded bytes, in order (empty without images or reuse points):
    /// with the tokens, what a reused prefix must match.
    pub images_digest: String,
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
    /// Image and video placeholder tokens, never generated.
    placeholders: Vec<u32>,
    dir: PathBuf,
}

impl std::fmt::Debug for LocalModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalModel").field("dir", &self.dir).field("min_pixels", &self.min_pixels).field("max_pixels", &self.max_pixels).finish_non_exhaustive()
    }
}

/// The chat template for system + user(image, text), with the generation prompt: Qwen2.5-VL's.
pub fn render_chat(system: &str, user_text: &str, with_image: bool) -> String {
    render_chat_images(system, user_text, usize::from(with_image))
}

/// The chat template for system + user(`images` images, then text), with the generation prompt:
/// Qwen2.5-VL's rendering of a content list of images followed by a text.
pub fn render_chat_images(system: &str, user_text: &str, images: usize) -> String {
    let image = "<|vision_start|><|image_pad|><|vision_end|>".repeat(images);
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
        Self::with_model(model, dir)
    }

    /// Load the vision tower, tokenizer and settings from `dir` and the decoder from a GGUF file
    /// (see [`QwenVl::load_gguf`]).
    pub fn load_gguf(dir: &Path, gguf: &Path, dtype: DType, device: &Device) -> Result<Self, LocalError> {
        let model = QwenVl::load_gguf(dir, gguf, dtype, device)?;
        Self::with_model(model, dir)
    }

    /// Load `base` with the PEFT adapter in `adapter` merged into it (for inference).
    pub fn load_adapted(base: &Path, adapter: &Path, dtype: DType, device: &Device) -> Result<Self, LocalError> {
        let files = lora::AdapterFiles::read(adapter)?;
        let mut model = QwenVl::load(base, dtype, device)?;
        model.attach_adapter_files(&files)?;
        model.merge_lora()?;
        Self::with_model(model, base)
    }

    /// `dir` as a checkpoint, or as a PEFT adapter directory whose `base_model_name_or_path`
    /// names the checkpoint (relative to the working directory, else to the adapter's own).
    pub fn load_any(dir: &Path, dtype: DType, device: &Device) -> Result<Self, LocalError> {
        if !dir.join(lora::ADAPTER_CONFIG).exists() {
            return Self::load(dir, dtype, device);
        }
        let files = lora::AdapterFiles::read(dir)?;
        let base = files.base_model.clone().ok_or_else(|| {
            LocalError::Config(format!(
                "{}: no base_model_name_or_path; name the base as local:BASE(adapter={})",
                dir.join(lora::ADAPTER_CONFIG).display(),
                dir.display()
            ))
        })?;
        let base = [PathBuf::from(&base), dir.join(&base)].into_iter().find(|p| p.join("config.json").exists()).ok_or_else(|| {
            LocalError::Io(format!(
                "{}: base_model_name_or_path {base:?} is not a checkpoint directory here (nor relative to the adapter)",
                dir.join(lora::ADAPTER_CONFIG).display()
            ))
        })?;
        let mut model = QwenVl::load(&base, dtype, device)?;
        model.attach_adapter_files(&files)?;
        model.merge_lora()?;
        let mut local = Self::with_model(model, &base)?;
        local.apply_settings(dir)?;
        Ok(local)
    }

    /// Read the image bounds a precritic-trained checkpoint or adapter was trained with
    /// ([`SETTINGS_FILE`] in `dir`, when there is one).
    pub fn apply_settings(&mut self, dir: &Path) -> Result<(), LocalError> {
        let path = dir.join(SETTINGS_FILE);
        let Ok(text) = std::fs::read_to_string(&path) else { return Ok(()) };
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| LocalError::Config(format!("{}: {e}", path.display())))?;
        for (field, slot) in [("min_pixels", &mut self.min_pixels), ("max_pixels", &mut self.max_pixels)] {
            if let Some(x) = v.get(field) {
                *slot = x.as_u64().ok_or_else(|| LocalError::Config(format!("{}: `{field}` is not a whole number", path.display())))?;
            }
        }
        Ok(())
    }

    /// Write the image bounds into `dir` ([`SETTINGS_FILE`]), so the critic a training run writes
    /// sees screenshots as it was trained on them.
    pub fn write_settings(&self, dir: &Path) -> Result<(), LocalError> {
        let path = dir.join(SETTINGS_FILE);
        let text = serde_json::json!({"min_pixels": self.min_pixels, "max_pixels": self.max_pixels}).to_string();
        std::fs::write(&path, text + "\n").map_err(|e| LocalError::Io(format!("{}: {e}", path.display())))
    }

    /// Wrap a loaded network with the tokenizer of `dir`.
    pub fn with_model(model: QwenVl, dir: &Path) -> Result<Self, LocalError> {
        let tok_path = dir.join("tokenizer.json");
        if !tok_path.exists() {
            return Err(LocalError::Io(format!("{}: missing (the model's tokenizer)", tok_path.display())));
        }
        let tokenizer = tokenizers::Tokenizer::from_file(&tok_path).map_err(|e| LocalError::Tokenizer(format!("{}: {e}", tok_path.display())))?;
        let im_end = tokenizer.token_to_id("<|im_end|>").ok_or_else(|| LocalError::Tokenizer(format!("{}: no <|im_end|> token", tok_path.display())))?;
        let endoftext = tokenizer.token_to_id("<|endoftext|>");
        let cfg = &model.config;
        let mut placeholders = vec![cfg.image_token_id];
        placeholders.extend(tokenizer.token_to_id("<|video_pad|>"));
        // OS-Oracle's evaluation bounds (inferencer.py): 4*28*28 and 2560*28*28.
        let mut local = LocalModel {
            model,
            tokenizer,
            min_pixels: 3136,
            max_pixels: 2_007_040,
            pass_order: preprocess::PassOrder::default(),
            im_end,
            endoftext,
            placeholders,
            dir: dir.to_path_buf(),
        };
        local.apply_settings(dir)?;
        Ok(local)
    }

    /// An encoded image (PNG/JPEG bytes) as the processor prepares it at this model's bounds.
    pub fn image_inputs(&self, bytes: &[u8]) -> Result<ImageInputs, LocalError> {
        let cfg = &self.model.config.vision;
        let p =
            preprocess::preprocess(bytes, self.min_pixels, self.max_pixels, cfg.patch_size, cfg.spatial_merge_size, cfg.temporal_patch_size, self.pass_order)?;
        let tokens = p.tokens(cfg.spatial_merge_size);
        let rows = p.pixel_values.len() / cfg.patch_dim();
        let pixel_values = Tensor::from_vec(p.pixel_values, (rows, cfg.patch_dim()), self.model.device())?;
        Ok(ImageInputs { pixel_values, grid: p.grid_thw, tokens })
    }

    /// The tokenizer.
    pub fn tokenizer(&self) -> &tokenizers::Tokenizer {
        &self.tokenizer
    }

    /// The checkpoint directory.
    pub fn dir(&self) -> &Path {
        &self.dir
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
        self.prompt_images(system, user_text, image.as_slice(), assistant_prefix)
    }

    /// The prompt for system + user(images in order, then text), `assistant_prefix` appended
    /// after the generation prompt. Each image's placeholder expands to its own token count; the
    /// patches are concatenated in order, as the processor does for a list of images.
    pub fn prompt_images(&self, system: &str, user_text: &str, images: &[&[u8]], assistant_prefix: &str) -> Result<Prompt, LocalError> {
        self.prompt_split(system, user_text, images, assistant_prefix, &[])
    }

    /// [`LocalModel::prompt_images`], split for prefilling just before the first occurrence of
    /// each of `markers` after the last image (in order; a marker not found is skipped), so that
    /// prompts alike up to a marker share its prefill ([`Prompt::reuse_points`]).
    pub fn prompt_split(&self, system: &str, user_text: &str, images: &[&[u8]], assistant_prefix: &str, markers: &[&str]) -> Result<Prompt, LocalError> {
        let rendered = render_chat_images(system, user_text, images.len()) + assistant_prefix;
        let encoding = self.tokenizer.encode(rendered.as_str(), false).map_err(|e| LocalError::Tokenizer(e.to_string()))?;
        let ids = encoding.get_ids().to_vec();
        // Byte offsets where a prefill segment ends: past the last image's placeholder, each
        // marker's first occurrence after the previous one.
        let mut split_bytes = Vec::new();
        let mut from = rendered.rfind("<|image_pad|>").map_or(0, |at| at + "<|image_pad|>".len());
        for marker in markers {
            if let Some(at) = rendered[from..].find(marker) {
                split_bytes.push(from + at);
                from += at + marker.len();
            }
        }
        let mut pixels = Vec::with_capacity(images.len());
        let (mut grids, mut tokens) = (Vec::with_capacity(images.len()), Vec::with_capacity(images.len()));
        for bytes in images {
            let img = self.image_inputs(bytes)?;
            pixels.push(img.pixel_values);
            grids.push(img.grid);
            tokens.push(img.tokens);
        }
        let pixel_values = match pixels.len() {
            0 => None,
            1 => pixels.pop(),
            _ => Some(Tensor::cat(&pixels, 0)?),
        };
        // A segment ends after the last token that ends at or before its byte offset, counted in
        // the expanded ids (each placeholder widened to its image's tokens).
        let pad = self.model.config.image_token_id;
        let mut reuse_points = Vec::with_capacity(split_bytes.len());
        let (mut expanded, mut next_image, mut last_image_end) = (0usize, 0usize, 0usize);
        let mut splits = split_bytes.iter().peekable();
        for (&id, &(_, end)) in ids.iter().zip(encoding.get_offsets()) {
            while let Some(&&at) = splits.peek() {
                if end <= at {
                    break;
                }
                if expanded > last_image_end && reuse_points.last() != Some(&expanded) {
                    reuse_points.push(expanded);
                }
                splits.next();
            }
            if id == pad {
                expanded += tokens.get(next_image).copied().unwrap_or(1);
                next_image += 1;
                last_image_end = expanded;
            } else {
                expanded += 1;
            }
        }
        reuse_points.retain(|&p| p > last_image_end && p < expanded);
        // Only a prompt that may be reused needs its images named.
        let images_digest = if images.is_empty() || reuse_points.is_empty() { String::new() } else { harness::observation::hex_sha256(&images.concat()) };
        let ids = self.expand_image_pads(ids, &tokens)?;
        Ok(Prompt { ids, pixel_values, grids, rendered, reuse_points, images_digest })
    }

    /// `prompt` with `more` appended to its rendered text (an assistant prefix after the
    /// generation prompt): tokenized afresh as [`LocalModel::prompt`] would, its images reused
    /// as they were prepared rather than decoded and resampled again.
    pub fn continued(&self, prompt: &Prompt, more: &str) -> Result<Prompt, LocalError> {
        let rendered = format!("{}{more}", prompt.rendered);
        let merge = self.model.config.vision.spatial_merge_size;
        let tokens: Vec<usize> = prompt.grids.iter().map(|&grid| preprocess::image_tokens(grid, merge)).collect();
        let ids = self.expand_image_pads(self.encode(&rendered)?, &tokens)?;
        // Prefilled afresh in one piece: its prefix's state comes from the prompt's own cache.
        Ok(Prompt {
            ids,
            pixel_values: prompt.pixel_values.clone(),
            grids: prompt.grids.clone(),
            rendered,
            reuse_points: Vec::new(),
            images_digest: prompt.images_digest.clone(),
        })
    }

    /// Each `<|image_pad|>` of `ids` widened to its image's token count, in order.
    fn expand_image_pads(&self, ids: Vec<u32>, tokens: &[usize]) -> Result<Vec<u32>, LocalError> {
        let pad = self.model.config.image_token_id;
        let mut expanded = Vec::with_capacity(ids.len() + tokens.iter().sum::<usize>());
        let mut next_image = 0;
        for id in ids {
            if id == pad {
                let n = *tokens
                    .get(next_image)
                    .ok_or_else(|| LocalError::Input(format!("the prompt text holds more image placeholders than the {} image(s) given", tokens.len())))?;
                expanded.extend(std::iter::repeat_n(pad, n));
                next_image += 1;
            } else {
                expanded.push(id);
            }
        }
        if next_image != tokens.len() {
            return Err(LocalError::Input(format!("{next_image} image placeholder(s) in the prompt but {} image(s) given", tokens.len())));
        }
        Ok(expanded)
    }

    /// The next token from `logits`: the first maximum when greedy, else a nucleus sample.
    /// Never an image or video placeholder (`<|image_pad|>`, `<|video_pad|>`): a critique has no
    /// images, and a sampled placeholder would make the sequence unreadable to every Qwen2.5-VL
    /// implementation — transformers' forward, too, refuses placeholders that do not match the
    /// images — when the response is scored, as GRPO scores it. (`<|vision_start|>` and
    /// `<|vision_end|>` stay allowed: alone they change nothing, and HF's greedy decoding of the
    /// fixture emits them.)
    pub fn pick(&self, logits: &[f32], s: &Sampling, rng: &mut Rng) -> u32 {
        let allowed = |i: usize| !self.placeholders.contains(&(i as u32));
        if s.temperature <= 0.0 {
            // First maximum, as torch.argmax.
            let mut best: Option<usize> = None;
            for (i, &l) in logits.iter().enumerate() {
                if allowed(i) && best.is_none_or(|b| l > logits[b]) {
                    best = Some(i);
                }
            }
            return best.unwrap_or(0) as u32;
        }
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        let mut probs: Vec<(usize, f64)> =
            logits.iter().enumerate().filter(|(i, _)| allowed(*i)).map(|(i, &l)| (i, ((l as f64 - max) / s.temperature).exp())).collect();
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

    /// Whether `token` ends a generation.
    pub fn is_stop(&self, token: u32) -> bool {
        token == self.im_end || Some(token) == self.endoftext
    }

    /// Sample `samples_per_prompt` continuations of each prompt, all of them decoded together in
    /// one batch: each prompt is prefilled once, its cache shared by its samples' rows, the rows
    /// left-padded to one length with the padding masked, and a row leaves the batch when it
    /// stops. `seeds` gives each row's sampling seed (prompt-major); results come in that order.
    pub fn generate_batch(
        &self,
        prompts: &[&Prompt],
        samples_per_prompt: usize,
        s: &Sampling,
        seeds: &[u64],
        options: BatchOptions,
    ) -> Result<Vec<Generated>, LocalError> {
        let rows = prompts.len() * samples_per_prompt;
        if seeds.len() != rows {
            return Err(LocalError::Input(format!("{} seeds for {rows} rows", seeds.len())));
        }
        let mut out: Vec<Generated> = (0..rows).map(|_| Generated::default()).collect();
        if rows == 0 || s.max_new_tokens == 0 {
            return Ok(out);
        }
        let mut rngs: Vec<Rng> = seeds.iter().map(|&seed| Rng::new(seed)).collect();
        let mut caches = Vec::with_capacity(prompts.len());
        let mut next = Vec::with_capacity(rows);
        let mut live = Vec::with_capacity(rows);
        for (i, p) in prompts.iter().enumerate() {
            let mut cache = Cache::default();
            let first: Vec<f32> = self.model.prefill_with(&p.ids, p.pixel_values.as_ref(), &p.grids, &mut cache, false, options.mode)?.squeeze(0)?.to_vec1()?;
            for j in 0..samples_per_prompt {
                let r = i * samples_per_prompt + j;
                let token = self.pick(&first, s, &mut rngs[r]);
                out[r].ids.push(token);
                if options.record_logits {
                    out[r].logits.push(first.clone());
                }
                if !self.is_stop(token) && s.max_new_tokens > 1 {
                    live.push(r);
                    next.push(token);
                }
            }
            caches.push(cache);
        }
        if live.is_empty() {
            return Ok(out);
        }
        let members: Vec<&Cache> = live.iter().map(|&r| &caches[r / samples_per_prompt]).collect();
        let mut batch = BatchCache::stack(&members)?;
        drop(caches);
        while !live.is_empty() {
            let logits: Vec<Vec<f32>> = self.model.decode_batch(&next, &mut batch, options.mode)?.to_vec2()?;
            let mut keep = Vec::with_capacity(live.len());
            let (mut still, mut tokens) = (Vec::with_capacity(live.len()), Vec::with_capacity(live.len()));
            for (k, (&r, row)) in live.iter().zip(&logits).enumerate() {
                let token = self.pick(row, s, &mut rngs[r]);
                out[r].ids.push(token);
                if options.record_logits {
                    out[r].logits.push(row.clone());
                }
                if !self.is_stop(token) && out[r].ids.len() < s.max_new_tokens {
                    keep.push(k);
                    still.push(r);
                    tokens.push(token);
                }
            }
            if still.is_empty() {
                break;
            }
            if still.len() < live.len() {
                batch.retain(&keep)?;
            }
            live = still;
            next = tokens;
        }
        Ok(out)
    }

    /// p(Yes) for the next token after `prompt`: the probabilities of `yes` and `no` renormalised.
    pub fn p_yes_next(&self, prompt: &Prompt, yes: u32, no: u32) -> Result<f64, LocalError> {
        let mut cache = Cache::default();
        let logits: Vec<f32> = self.model.prefill(&prompt.ids, prompt.pixel_values.as_ref(), &prompt.grids, &mut cache, false)?.squeeze(0)?.to_vec1()?;
        Ok(p_yes_of(&logits, yes, no))
    }

    /// [`LocalModel::p_yes_next`] after `scored`, sharing the work already done for `prompt`
    /// (whose key/value cache `prompt_cache` is): when `scored` begins with `prompt`'s tokens
    /// and images (a critique's prompt followed by the critique), only the tokens after them
    /// are run, instead of prefilling the image and the whole prompt again. Otherwise the whole
    /// of `scored` is prefilled.
    pub fn p_yes_after(&self, prompt: &Prompt, prompt_cache: &Cache, scored: &Prompt, yes: u32, no: u32) -> Result<f64, LocalError> {
        if !self.shares_prefix(prompt, prompt_cache, scored) {
            return self.p_yes_next(scored, yes, no);
        }
        let mut cache = prompt_cache.clone();
        let logits: Vec<f32> = self.model.extend(&scored.ids[prompt.ids.len()..], &mut cache, false)?.squeeze(0)?.to_vec1()?;
        Ok(p_yes_of(&logits, yes, no))
    }

    /// Whether [`LocalModel::p_yes_after`] can start from `prompt_cache`: it caches all of
    /// `prompt`, and `scored` is `prompt`'s tokens and images followed by text only.
    pub fn shares_prefix(&self, prompt: &Prompt, prompt_cache: &Cache, scored: &Prompt) -> bool {
        prompt_cache.len == prompt.ids.len()
            && scored.ids.len() > prompt.ids.len()
            && scored.ids.starts_with(&prompt.ids)
            && scored.grids == prompt.grids
            && scored.ids[prompt.ids.len()..].iter().all(|&id| id != self.model.config.image_token_id)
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

    /// Finish a critique whose verdict cannot be read: append the verification line's question
    /// and answer it with the likelier of " Yes" / " No" (constrained decoding of the verdict);
    /// the completed text and p(Yes). `None` when the tokenizer has no single-token answers.
    pub fn forced_verdict(&self, system: &str, user_text: &str, image: Option<&[u8]>, critique: &str) -> Result<Option<(String, f64)>, LocalError> {
        self.forced_verdict_after(&self.prompt(system, user_text, image, "")?, None, critique)
    }

    /// [`LocalModel::forced_verdict`] of a critique generated after `prompt`; with the prompt's
    /// key/value cache, only the critique and the question are run ([`LocalModel::p_yes_after`]).
    pub fn forced_verdict_after(&self, prompt: &Prompt, prompt_cache: Option<&Cache>, critique: &str) -> Result<Option<(String, f64)>, LocalError> {
        let (Some(yes), Some(no)) = (self.single_token(" Yes"), self.single_token(" No")) else { return Ok(None) };
        let trimmed = critique.trim_end();
        let prefix = if trimmed.is_empty() { format!("Verification: {VERDICT_QUESTION}") } else { format!("{trimmed}\nVerification: {VERDICT_QUESTION}") };
        let scored = self.continued(prompt, &prefix)?;
        let p = match prompt_cache {
            Some(cache) => self.p_yes_after(prompt, cache, &scored, yes, no)?,
            None => self.p_yes_next(&scored, yes, no)?,
        };
        Ok(Some((format!("{prefix}{}", if p >= 0.5 { " Yes" } else { " No" }), p)))
    }

    /// The single token of `text`, if it is one.
    pub fn single_token(&self, text: &str) -> Option<u32> {
        match self.encode(text).ok()?.as_slice() {
            [t] => Some(*t),
            _ => None,
        }
    }
}

/// p(Yes) from next-token logits: the probabilities of `yes` and `no` renormalised.
fn p_yes_of(logits: &[f32], yes: u32, no: u32) -> f64 {
    let (ly, ln) = (log_softmax_at(logits, yes as usize), log_softmax_at(logits, no as usize));
    1.0 / (1.0 + (ln - ly).exp())
}

/// Key/value states of prompt prefixes, kept so that a prompt which starts as an earlier one did
/// (the same tokens and images up to one of its [`Prompt::reuse_points`]) prefills only the rest.
/// A critic's prompts share the header and action space with every prompt on the same
/// screenshot, and the task and history with every attempt at the same step (the agent's
/// regenerations after a No). One entry a prompt, its state at its last point; an earlier point
/// is read from it truncated. Past the entry limit the least recently used goes first.
///
/// A count, not bytes: a state's size follows the model and the prompt (the tiny fixture's
/// ~2 MB, the 7B shape's ~340 MB at 6 000 tokens in bf16), and what the store must hold is the
/// steps in flight, each until its retries are judged.
#[derive(Debug)]
pub struct PrefixStore {
    max_entries: usize,
    clock: u64,
    entries: Vec<PrefixEntry>,
    hits: u64,
    misses: u64,
}

#[derive(Debug)]
struct PrefixEntry {
    images_digest: String,
    points: Vec<usize>,
    ids: Vec<u32>,
    cache: Cache,
    used_at: u64,
}

impl PrefixEntry {
    /// Whether this entry holds `prompt`'s state at its reuse point `point`.
    fn covers(&self, prompt: &Prompt, point: usize) -> bool {
        let end = prompt.reuse_points[point];
        self.images_digest == prompt.images_digest
            && self.points.get(..=point) == Some(&prompt.reuse_points[..=point])
            && self.ids.get(..end) == Some(&prompt.ids[..end])
    }
}

impl PrefixStore {
    /// A store that keeps at most `max_entries` prompts' states (0 keeps nothing).
    pub fn new(max_entries: usize) -> Self {
        PrefixStore { max_entries, clock: 0, entries: Vec::new(), hits: 0, misses: 0 }
    }

    /// Prompts that found a kept prefix, and prompts that had reuse points but found none.
    pub fn hits_and_misses(&self) -> (u64, u64) {
        (self.hits, self.misses)
    }

    /// The longest kept prefix of `prompt`: which reuse point it reaches, and its state.
    fn longest(&mut self, prompt: &Prompt) -> Option<(usize, Cache)> {
        self.clock += 1;
        for point in (0..prompt.reuse_points.len()).rev() {
            if let Some(entry) = self.entries.iter_mut().find(|e| e.covers(prompt, point)) {
                entry.used_at = self.clock;
                let end = prompt.reuse_points[point];
                let state = if entry.cache.len == end { Ok(entry.cache.clone()) } else { entry.cache.truncated(end) };
                return state.ok().map(|cache| (point, cache));
            }
        }
        None
    }

    /// Keep `cache`, `prompt`'s state at its last reuse point.
    fn keep(&mut self, prompt: &Prompt, cache: &Cache) {
        let Some(point) = prompt.reuse_points.len().checked_sub(1) else { return };
        if self.max_entries == 0 || self.entries.iter().any(|e| e.covers(prompt, point)) {
            return;
        }
        if self.entries.len() >= self.max_entries {
            if let Some(oldest) = self.entries.iter().enumerate().min_by_key(|(_, e)| e.used_at).map(|(i, _)| i) {
                self.entries.swap_remove(oldest);
            }
        }
        self.clock += 1;
        self.entries.push(PrefixEntry {
            images_digest: prompt.images_digest.clone(),
            points: prompt.reuse_points[..=point].to_vec(),
            ids: prompt.ids[..prompt.reuse_points[point]].to_vec(),
            cache: cache.clone(),
            used_at: self.clock,
        });
    }
}

impl LocalModel {
    /// Prefill `prompt` into a fresh cache segment by segment, split at its reuse points,
    /// starting after the longest prefix `store` keeps and keeping the state at each point it
    /// computes; the last position's logits `[1, vocab]` and the whole prompt's cache.
    ///
    /// The segments are the same whether a prefix is found or not, so what the store held
    /// changes the time taken, never the numbers: `--jobs 8` and `--jobs 1` judge alike.
    pub fn prefill_reusing(&self, prompt: &Prompt, store: &mut PrefixStore) -> Result<(Tensor, Cache), LocalError> {
        let mut cache = Cache::default();
        if prompt.reuse_points.is_empty() {
            let logits = self.model.prefill(&prompt.ids, prompt.pixel_values.as_ref(), &prompt.grids, &mut cache, false)?;
            return Ok((logits, cache));
        }
        let (mut segment, mut start) = match store.longest(prompt) {
            Some((point, kept)) => {
                store.hits += 1;
                cache = kept;
                (point + 1, prompt.reuse_points[point])
            }
            None => {
                store.misses += 1;
                (0, 0)
            }
        };
        loop {
            let end = prompt.reuse_points.get(segment).copied().unwrap_or(prompt.ids.len());
            let logits = if start == 0 {
                self.model.prefill(&prompt.ids[..end], prompt.pixel_values.as_ref(), &prompt.grids, &mut cache, false)?
            } else {
                self.model.extend(&prompt.ids[start..end], &mut cache, false)?
            };
            if segment == prompt.reuse_points.len() {
                return Ok((logits, cache));
            }
            if segment + 1 == prompt.reuse_points.len() {
                store.keep(prompt, &cache);
            }
            (segment, start) = (segment + 1, end);
        }
    }
}

/// Image bounds of a precritic-trained checkpoint or adapter (`{"min_pixels", "max_pixels"}`).
pub const SETTINGS_FILE: &str = "precritic.json";

/// The question the critique ends with; p(Yes) is read right after it.
const VERDICT_QUESTION: &str = "Does this action contribute to the completion of the task? (Yes/No)";

/// A generation asked of the batching worker.
struct Job {
    prompt: Prompt,
    sampling: Sampling,
    reply: tokio::sync::oneshot::Sender<Result<Generation, String>>,
}

/// What the batching worker hands back: the new tokens, and the prompt with its key/value cache
/// (the prompt's tokens only), so that reading p(Yes) after the critique runs only the critique's
/// tokens ([`LocalModel::p_yes_after`]).
struct Generation {
    ids: Vec<u32>,
    prompt: Prompt,
    prompt_cache: Cache,
}

/// A row of the worker's running batch.
struct Row {
    job: Job,
    rng: Rng,
    ids: Vec<u32>,
    prompt_cache: Cache,
}

impl Row {
    fn finish(self) {
        let Row { job, ids, prompt_cache, .. } = self;
        let _ = job.reply.send(Ok(Generation { ids, prompt: job.prompt, prompt_cache }));
    }
}

/// The thread that owns decoding for a [`LocalCritic`]: concurrent judges (`run --jobs N`) send
/// their prompts here, and every sequence in flight is decoded in one batch, a new request
/// joining at the next step (continuous batching) instead of waiting for the others to finish.
fn batch_worker(model: Arc<LocalModel>, jobs: std::sync::mpsc::Receiver<Job>, max_rows: usize, mut prefixes: PrefixStore) {
    let mut rows: Vec<Row> = Vec::new();
    let mut batch: Option<BatchCache> = None;
    let mut next: Vec<u32> = Vec::new();
    loop {
        // Admit: block when idle, else take whatever is waiting.
        let mut arrived = Vec::new();
        if rows.is_empty() {
            match jobs.recv() {
                Ok(job) => arrived.push(job),
                Err(_) => {
                    let (hits, misses) = prefixes.hits_and_misses();
                    tracing::debug!(hits, misses, "local critic: prompts that started from a kept prefix, and that found none");
                    return;
                }
            }
        }
        while rows.len() + arrived.len() < max_rows {
            match jobs.try_recv() {
                Ok(job) => arrived.push(job),
                Err(_) => break,
            }
        }
        for job in arrived {
            let first = model.prefill_reusing(&job.prompt, &mut prefixes).and_then(|(l, cache)| Ok((l.squeeze(0)?.to_vec1::<f32>()?, cache)));
            let (first, cache) = match first {
                Ok(f) => f,
                Err(e) => {
                    let _ = job.reply.send(Err(e.to_string()));
                    continue;
                }
            };
            let mut rng = Rng::new(job.sampling.seed);
            let token = model.pick(&first, &job.sampling, &mut rng);
            if model.is_stop(token) || job.sampling.max_new_tokens <= 1 {
                let _ = job.reply.send(Ok(Generation { ids: vec![token], prompt: job.prompt, prompt_cache: cache }));
                continue;
            }
            let joined = BatchCache::stack(&[&cache]).and_then(|one| match batch.as_mut() {
                Some(b) => b.append(one),
                None => {
                    batch = Some(one);
                    Ok(())
                }
            });
            if let Err(e) = joined {
                let _ = job.reply.send(Err(e.to_string()));
                continue;
            }
            rows.push(Row { job, rng, ids: vec![token], prompt_cache: cache });
            next.push(token);
        }
        let Some(cache) = batch.as_mut() else { continue };
        if rows.is_empty() {
            continue;
        }
        let logits = model.model.decode_batch(&next, cache, Mode::INFER).and_then(|l| Ok(l.to_vec2::<f32>()?));
        let logits = match logits {
            Ok(l) => l,
            Err(e) => {
                for row in rows.drain(..) {
                    let _ = row.job.reply.send(Err(e.to_string()));
                }
                batch = None;
                next.clear();
                continue;
            }
        };
        let mut keep = Vec::with_capacity(rows.len());
        let mut kept_rows = Vec::with_capacity(rows.len());
        next.clear();
        for (k, (mut row, logit)) in rows.drain(..).zip(&logits).enumerate() {
            let token = model.pick(logit, &row.job.sampling, &mut row.rng);
            row.ids.push(token);
            if model.is_stop(token) || row.ids.len() >= row.job.sampling.max_new_tokens {
                row.finish();
            } else {
                keep.push(k);
                next.push(token);
                kept_rows.push(row);
            }
        }
        rows = kept_rows;
        if rows.is_empty() {
            batch = None;
        } else if keep.len() < logits.len() {
            if let Some(Err(e)) = batch.as_mut().map(|b| b.retain(&keep)) {
                for row in rows.drain(..) {
                    let _ = row.job.reply.send(Err(e.to_string()));
                }
                batch = None;
                next.clear();
            }
        }
    }
}

/// `local:PATH`, `local-os-oracle:PATH`: a critic running the model in-process.
pub struct LocalCritic {
    spec: String,
    model: Arc<LocalModel>,
    jobs: std::sync::mpsc::Sender<Job>,
    /// Bounds the prompt preparations and p(Yes) prefills running beside the batching thread:
    /// each holds a prompt's activations, and `--jobs 32` of them at once would exhaust memory.
    heavy: tokio::sync::Semaphore,
    sampling: Sampling,
    /// `force_verdict=true`: answer the verification question by p(Yes) when the critique ends
    /// without a readable verdict (see [`LocalModel::forced_verdict`]).
    force_verdict: bool,
}

impl std::fmt::Debug for LocalCritic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalCritic").field("spec", &self.spec).finish_non_exhaustive()
    }
}

/// Parameters `local:PATH` takes.
pub const PARAMS: &[&str] = &[
    "dtype",
    "device",
    "max_new_tokens",
    "temperature",
    "top_p",
    "min_pixels",
    "max_pixels",
    "pillow",
    "adapter",
    "max_batch",
    "prefix_cache",
    "force_verdict",
    "quant",
    "gguf",
];

fn spec_err(spec: &Spec, message: impl Into<String>) -> SpecError {
    SpecError { input: spec.to_string(), message: message.into() }
}

impl LocalCritic {
    /// Build from `local:PATH(...)`; loads the model now, so that a bad path fails before work.
    /// `PATH` is a checkpoint or a PEFT adapter directory (its base from
    /// `base_model_name_or_path`); `adapter=DIR` puts an adapter on the checkpoint `PATH`.
    pub fn from_spec(spec: &Spec) -> Result<Self, SpecError> {
        spec.expect_params(PARAMS)?;
        let dir = spec.arg.as_deref().ok_or_else(|| spec_err(spec, "give the checkpoint directory: `local:PATH`"))?;
        let device_kind: device::DeviceKind = spec.param("device").unwrap_or("cpu").parse().map_err(|e| spec_err(spec, format!("`device`: {e}")))?;
        let device = device_kind.open().map_err(|e| spec_err(spec, e.to_string()))?;
        let dtype = match spec.param("dtype") {
            None => device_kind.default_dtype(),
            Some(d) => d.parse::<device::WeightDtype>().map_err(|e| spec_err(spec, format!("`dtype`: {e}")))?,
        }
        .dtype();
        let num = |k: &str, range: std::ops::RangeInclusive<f64>, d: f64| -> Result<f64, SpecError> { Ok(spec.number(k, range)?.unwrap_or(d)) };
        let pixels = 1.0..=1e10;
        let (min_pixels, max_pixels) = (num("min_pixels", pixels.clone(), -1.0)?, num("max_pixels", pixels, -1.0)?);
        let sampling = Sampling {
            temperature: num("temperature", 0.0..=10.0, 0.0)?,
            top_p: num("top_p", 0.0..=1.0, 1.0)?,
            max_new_tokens: num("max_new_tokens", 1.0..=1e6, 1024.0)? as usize,
            seed: 0,
        };
        let max_batch = num("max_batch", 1.0..=1024.0, 16.0)? as usize;
        let prefix_cache = num("prefix_cache", 0.0..=1e6, 8.0)? as usize;
        let force_verdict = match spec.param("force_verdict") {
            None | Some("false") => false,
            Some("true") => true,
            Some(other) => return Err(spec_err(spec, format!("`force_verdict`: {other:?} is not true or false"))),
        };
        let quant = spec.param("quant").map(str::parse::<quant::Quant>).transpose().map_err(|e| spec_err(spec, format!("`quant`: {e}")))?;
        let loaded = match (spec.param("gguf"), spec.param("adapter")) {
            (Some(_), _) if quant.is_some() => return Err(spec_err(spec, "`quant` and `gguf` both given: a GGUF file's weights are quantized already")),
            // Nothing merges into quantized weights: the adapter runs beside them.
            (Some(gguf), adapter) => LocalModel::load_gguf(Path::new(dir), Path::new(gguf), dtype, &device).and_then(|mut m| {
                if let Some(adapter) = adapter {
                    m.model.attach_adapter_files(&lora::AdapterFiles::read(Path::new(adapter))?)?;
                }
                Ok(m)
            }),
            (None, Some(adapter)) => LocalModel::load_adapted(Path::new(dir), Path::new(adapter), dtype, &device),
            (None, None) => LocalModel::load_any(Path::new(dir), dtype, &device),
        };
        let mut model = loaded.map_err(|e| spec_err(spec, e.to_string()))?;
        if let Some(quant) = quant {
            let summary = model.model.quantize(quant).map_err(|e| spec_err(spec, e.to_string()))?;
            tracing::info!(critic = %spec, "decoder quantized to {quant}: {summary}");
        }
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
        let model = Arc::new(model);
        let (tx, rx) = std::sync::mpsc::channel();
        let worker_model = model.clone();
        std::thread::Builder::new()
            .name("local-critic-batch".into())
            .spawn(move || batch_worker(worker_model, rx, max_batch, PrefixStore::new(prefix_cache)))
            .map_err(|e| spec_err(spec, format!("starting the batching thread: {e}")))?;
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        Ok(LocalCritic { spec: spec.to_string(), model, jobs: tx, heavy: tokio::sync::Semaphore::new(cores), sampling, force_verdict })
    }

    /// Generate through the batching worker.
    async fn generate(&self, prompt: Prompt, sampling: Sampling) -> Result<Generation, ComponentError> {
        let (reply, answer) = tokio::sync::oneshot::channel();
        self.jobs.send(Job { prompt, sampling, reply }).map_err(|_| ComponentError::fatal("the local critic's batching thread stopped"))?;
        answer.await.map_err(|_| ComponentError::fatal("the local critic's batching thread stopped"))?.map_err(ComponentError::fatal)
    }
}

/// `local:PATH` as an outcome critic: the same in-process model (and batching thread), shown the
/// last K screens in one prompt with the outcome question.
#[derive(Debug)]
pub struct LocalOutcomeCritic {
    critic: LocalCritic,
    spec: String,
    screenshots: usize,
}

impl LocalOutcomeCritic {
    /// Wrap a loaded local critic; `spec` is the outcome spec (with its `screenshots=K`).
    pub fn new(critic: LocalCritic, spec: String, screenshots: usize) -> Self {
        LocalOutcomeCritic { critic, spec, screenshots }
    }
}

#[async_trait]
impl harness::OutcomeCritic for LocalOutcomeCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new(self.spec.clone(), format!("Qwen2.5-VL in-process (candle) from {}, precritic's outcome prompt", self.critic.model.dir.display()))
    }

    fn max_screenshots(&self) -> usize {
        self.screenshots
    }

    async fn judge_outcome(&self, ctx: &harness::OutcomeContext<'_>) -> Result<harness::OutcomeJudgement, ComponentError> {
        let started = std::time::Instant::now();
        let (system, user) = crate::outcome::outcome_prompt(ctx);
        let mut pngs = Vec::with_capacity(ctx.screenshots.len());
        for shot in ctx.screenshots {
            pngs.push(shot.png().map_err(|e| ComponentError::fatal(format!("rendering the screenshot: {e}")))?.to_vec());
        }
        let model = self.critic.model.clone();
        let user_text = user.clone();
        let permit = self.critic.heavy.acquire().await.map_err(|_| ComponentError::fatal("the local critic is shutting down"))?;
        let prompt = tokio::task::spawn_blocking(move || {
            let images: Vec<&[u8]> = pngs.iter().map(Vec::as_slice).collect();
            model.prompt_images(&system, &user_text, &images, "")
        })
        .await
        .map_err(|e| ComponentError::fatal(format!("the local critic's task failed: {e}")))?
        .map_err(|e| ComponentError::fatal(e.to_string()))?;
        drop(permit);
        let input_tokens = prompt.ids.len() as u64;
        let ids = self.critic.generate(prompt, Sampling { seed: ctx.seed, ..self.critic.sampling.clone() }).await?.ids;
        let output_tokens = ids.len() as u64;
        let text = self.critic.model.decode(&ids).map_err(|e| ComponentError::fatal(e.to_string()))?;
        let usage = Usage { calls: 1, cached_calls: 0, input_tokens, output_tokens, latency_ms: started.elapsed().as_secs_f64() * 1000.0, cost_usd: 0.0 };
        Ok(harness::OutcomeJudgement { completed: crate::outcome::parse_outcome(&text), text, prompt: user, usage, faults: Vec::new() })
    }
}

#[async_trait]
impl Critic for LocalCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new(self.spec.clone(), format!("Qwen2.5-VL in-process (candle) from {}, OS-Oracle unified prompt", self.model.dir.display()))
    }

    async fn judge(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Critique, ComponentError> {
        let started = std::time::Instant::now();
        let obs = ctx.observation;
        let text_prompt = crate::api::context_prompt(ctx, proposal, PromptStyle::Standard)?;
        let png = obs.screenshot.png().map_err(|e| ComponentError::fatal(format!("rendering the screenshot: {e}")))?.to_vec();
        let sampling = Sampling { seed: ctx.seed, ..self.sampling.clone() };
        let model = self.model.clone();
        let (system, user_text) = (text_prompt.system, text_prompt.user_text);
        let permit = self.heavy.acquire().await.map_err(|_| ComponentError::fatal("the local critic is shutting down"))?;
        let prompt = tokio::task::spawn_blocking(move || model.prompt_split(&system, &user_text, &[&png], "", crate::prompts::REUSE_MARKERS))
            .await
            .map_err(|e| ComponentError::fatal(format!("the local critic's task failed: {e}")))?
            .map_err(|e| ComponentError::fatal(e.to_string()))?;
        drop(permit);
        let input_tokens = prompt.ids.len() as u64;
        let Generation { ids, prompt, prompt_cache } = self.generate(prompt, sampling).await?;
        let permit = self.heavy.acquire().await.map_err(|_| ComponentError::fatal("the local critic is shutting down"))?;
        let model = self.model.clone();
        let output_tokens = ids.len() as u64;
        let force = self.force_verdict;
        let (text, p_yes, as_generated) = tokio::task::spawn_blocking(move || -> Result<(String, Option<f64>, Option<AsGenerated>), LocalError> {
            let text = model.decode(&ids)?;
            // p(Yes) where the critique asks the verdict question: score the next token after it.
            let p_yes = match (text.rfind(VERDICT_QUESTION), model.single_token(" Yes"), model.single_token(" No")) {
                (Some(at), Some(y), Some(n)) => {
                    let prefix = &text[..at + VERDICT_QUESTION.len()];
                    let scored = model.continued(&prompt, prefix)?;
                    Some(model.p_yes_after(&prompt, &prompt_cache, &scored, y, n)?)
                }
                _ => None,
            };
            if force && !matches!(crate::verdict::parse(&text), harness::Verdict::Yes | harness::Verdict::No) {
                if let Some((forced, p)) = model.forced_verdict_after(&prompt, Some(&prompt_cache), &text)? {
                    return Ok((forced, Some(p), Some(AsGenerated { text, p_yes })));
                }
            }
            Ok((text, p_yes, None))
        })
        .await
        .map_err(|e| ComponentError::fatal(format!("the local critic's task failed: {e}")))?
        .map_err(|e| ComponentError::fatal(e.to_string()))?;
        drop(permit);
        let usage = Usage { calls: 1, cached_calls: 0, input_tokens, output_tokens, latency_ms: started.elapsed().as_secs_f64() * 1000.0, cost_usd: 0.0 };
        Ok(Critique { verdict: crate::verdict::parse(&text), p_yes, text, usage, faults: Vec::new(), as_generated })
    }
}
