//! LoRA adapters on the local Qwen2.5-VL's decoder, stored the way PEFT stores them, so an
//! adapter precritic trains loads in PEFT (and vLLM's `--enable-lora`), and one PEFT trained loads
//! here.
//!
//! - `adapter_model.safetensors`: `base_model.model.model.layers.{i}.{self_attn|mlp}.{proj}.lora_A.weight`
//!   `[r, in]` and `...lora_B.weight` `[out, r]` (f32), the names PEFT gives a
//!   `Qwen2_5_VLForConditionalGeneration` of transformers 4.51 (newer transformers nest the
//!   decoder under `model.language_model.`; both are read);
//! - `adapter_config.json`: `peft_type` LORA, `r`, `lora_alpha`, `lora_dropout`,
//!   `target_modules` (module names, matched as PEFT matches a list: the name or a `.name` suffix),
//!   `exclude_modules` `.*visual.*` (the vision tower stays frozen, as EasyR1 configures it),
//!   `base_model_name_or_path`.
//!
//! Initialisation is PEFT's default: `A` Kaiming-uniform with `a = √5` (bound `1/√in`), `B` zero,
//! scale `α/r` (`α/√r` with `use_rslora`). Only the decoder's projections take adapters here; a
//! configuration that targets other modules is refused rather than half-applied.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Tensor, Var};
use serde::{Deserialize, Serialize};

use super::model::{Lora, QwenVl};
use super::LocalError;

type Result<T> = std::result::Result<T, LocalError>;

/// The decoder projections PEFT's `target_modules` can name here.
pub const DECODER_MODULES: [&str; 7] = ["q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"];

/// The adapter file PEFT writes and reads.
pub const ADAPTER_WEIGHTS: &str = "adapter_model.safetensors";
/// The adapter configuration PEFT writes and reads.
pub const ADAPTER_CONFIG: &str = "adapter_config.json";

/// Rank, scale, dropout and targets of the adapters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoraConfig {
    /// Rank `r`.
    pub r: usize,
    /// `lora_alpha`.
    pub alpha: f64,
    /// Dropout on the adapter's input while training.
    pub dropout: f64,
    /// Module names (from [`DECODER_MODULES`]).
    pub target_modules: Vec<String>,
    /// Scale `α/√r` instead of `α/r`.
    pub use_rslora: bool,
}

impl Default for LoraConfig {
    /// LLaMA-Factory's defaults with `lora_target: all` on the decoder: r 8, α 16, no dropout.
    fn default() -> Self {
        LoraConfig { r: 8, alpha: 16.0, dropout: 0.0, target_modules: DECODER_MODULES.iter().map(|s| s.to_string()).collect(), use_rslora: false }
    }
}

impl LoraConfig {
    /// The factor on `B A x`.
    pub fn scale(&self) -> f64 {
        if self.use_rslora {
            self.alpha / (self.r as f64).sqrt()
        } else {
            self.alpha / self.r as f64
        }
    }

    /// Check ranges and targets.
    pub fn validate(&self) -> Result<()> {
        if self.r == 0 {
            return Err(LocalError::Config("LoRA rank `r` must be at least 1".into()));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(LocalError::Config(format!("`lora_dropout` {} is not in [0, 1)", self.dropout)));
        }
        if self.target_modules.is_empty() {
            return Err(LocalError::Config("no LoRA target modules".into()));
        }
        for t in &self.target_modules {
            if !DECODER_MODULES.contains(&t.as_str()) {
                return Err(LocalError::Config(format!(
                    "LoRA target module {t:?}: only the decoder's projections take adapters here ({})",
                    DECODER_MODULES.join(", ")
                )));
            }
        }
        Ok(())
    }

    fn targets(&self, module_path: &str) -> bool {
        self.target_modules.iter().any(|t| module_path == t || module_path.ends_with(&format!(".{t}")))
    }
}

/// `adapter_config.json`, the fields PEFT's `LoraConfig` has that matter here (PEFT fills the
/// rest with its defaults).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct PeftConfig {
    peft_type: String,
    #[serde(default)]
    task_type: Option<String>,
    #[serde(default)]
    base_model_name_or_path: Option<String>,
    r: usize,
    lora_alpha: f64,
    #[serde(default)]
    lora_dropout: f64,
    target_modules: serde_json::Value,
    #[serde(default)]
    exclude_modules: Option<serde_json::Value>,
    #[serde(default = "none_bias")]
    bias: String,
    #[serde(default)]
    use_rslora: bool,
    #[serde(default)]
    use_dora: bool,
    #[serde(default)]
    fan_in_fan_out: bool,
    #[serde(default)]
    rank_pattern: serde_json::Map<String, serde_json::Value>,
    #[serde(default)]
    alpha_pattern: serde_json::Map<String, serde_json::Value>,
    #[serde(default)]
    modules_to_save: Option<serde_json::Value>,
    #[serde(default)]
    layers_to_transform: Option<serde_json::Value>,
    #[serde(default)]
    inference_mode: bool,
    #[serde(default)]
    init_lora_weights: serde_json::Value,
}

fn none_bias() -> String {
    "none".into()
}

/// An adapter directory as read from disk.
#[derive(Debug, Clone)]
pub struct AdapterFiles {
    /// Where it was read from.
    pub dir: PathBuf,
    /// Its configuration.
    pub config: LoraConfig,
    /// `base_model_name_or_path`, when given.
    pub base_model: Option<String>,
    /// `lora_A` / `lora_B` tensors by module path (`model.layers.0.self_attn.q_proj`).
    pub tensors: BTreeMap<String, (Tensor, Tensor)>,
}

fn io(path: &Path, e: impl std::fmt::Display) -> LocalError {
    LocalError::Io(format!("{}: {e}", path.display()))
}

/// The module path of a PEFT tensor name and whether it is `lora_A`, for the naming of
/// transformers 4.51 and of newer ones.
fn parse_peft_name(name: &str) -> Option<(String, bool)> {
    let rest = name.strip_prefix("base_model.model.")?;
    let (module, is_a) = if let Some(m) = rest.strip_suffix(".lora_A.weight") { (m, true) } else { (rest.strip_suffix(".lora_B.weight")?, false) };
    let module = module.strip_prefix("model.language_model.").map(|m| format!("model.{m}")).unwrap_or_else(|| module.to_string());
    Some((module, is_a))
}

/// PEFT's tensor name for a module path.
pub fn peft_name(module_path: &str, a: bool) -> String {
    format!("base_model.model.{module_path}.lora_{}.weight", if a { "A" } else { "B" })
}

impl AdapterFiles {
    /// Read `adapter_config.json` and `adapter_model.safetensors` from `dir`.
    pub fn read(dir: &Path) -> Result<Self> {
        let cfg_path = dir.join(ADAPTER_CONFIG);
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| io(&cfg_path, e))?;
        let peft: PeftConfig = serde_json::from_str(&text).map_err(|e| LocalError::Config(format!("{}: {e}", cfg_path.display())))?;
        let bad = |field: &str, why: &str| LocalError::Config(format!("{}: `{field}`: {why}", cfg_path.display()));
        if peft.peft_type != "LORA" {
            return Err(bad("peft_type", &format!("{:?} is not LORA", peft.peft_type)));
        }
        if peft.use_dora {
            return Err(bad("use_dora", "DoRA adapters are not supported"));
        }
        if peft.bias != "none" {
            return Err(bad("bias", "only adapters without trained biases are supported"));
        }
        if peft.fan_in_fan_out {
            return Err(bad("fan_in_fan_out", "not used by Qwen2.5-VL's linear layers"));
        }
        if !peft.rank_pattern.is_empty() || !peft.alpha_pattern.is_empty() {
            return Err(bad("rank_pattern", "per-module ranks or alphas are not supported"));
        }
        if peft.modules_to_save.as_ref().is_some_and(|m| !m.is_null()) {
            return Err(bad("modules_to_save", "fully trained extra modules are not supported"));
        }
        if peft.layers_to_transform.as_ref().is_some_and(|m| !m.is_null()) {
            return Err(bad("layers_to_transform", "not supported"));
        }
        let target_modules = match &peft.target_modules {
            serde_json::Value::Array(items) => {
                items.iter().map(|v| v.as_str().map(str::to_string).ok_or_else(|| bad("target_modules", "not a list of names"))).collect::<Result<Vec<_>>>()?
            }
            serde_json::Value::String(_) => return Err(bad("target_modules", "a regular expression; give the module names as a list")),
            _ => return Err(bad("target_modules", "not a list of names")),
        };
        let weights_path = dir.join(ADAPTER_WEIGHTS);
        let raw = candle_core::safetensors::load(&weights_path, &candle_core::Device::Cpu).map_err(|e| io(&weights_path, e))?;
        let mut halves: BTreeMap<String, (Option<Tensor>, Option<Tensor>)> = BTreeMap::new();
        for (name, t) in raw {
            let (module, is_a) =
                parse_peft_name(&name).ok_or_else(|| LocalError::Config(format!("{}: tensor {name:?} is not a LoRA A/B weight", weights_path.display())))?;
            if module.contains("visual") {
                return Err(LocalError::Config(format!("{}: tensor {name:?}: adapters on the vision tower are not supported", weights_path.display())));
            }
            let slot = halves.entry(module).or_default();
            if is_a {
                slot.0 = Some(t.to_dtype(DType::F32)?);
            } else {
                slot.1 = Some(t.to_dtype(DType::F32)?);
            }
        }
        let mut tensors = BTreeMap::new();
        for (module, pair) in halves {
            match pair {
                (Some(a), Some(b)) => {
                    tensors.insert(module, (a, b));
                }
                _ => return Err(LocalError::Config(format!("{}: {module} has only one of lora_A and lora_B", weights_path.display()))),
            }
        }
        let config = LoraConfig { r: peft.r, alpha: peft.lora_alpha, dropout: peft.lora_dropout, target_modules, use_rslora: peft.use_rslora };
        config.validate().map_err(|e| LocalError::Config(format!("{}: {e}", cfg_path.display())))?;
        Ok(AdapterFiles { dir: dir.to_path_buf(), config, base_model: peft.base_model_name_or_path, tensors })
    }
}

/// The adapters attached to a model: the trainable `Var`s by module path, in a fixed order.
#[derive(Debug, Clone)]
pub struct Adapters {
    /// Their configuration.
    pub config: LoraConfig,
    /// `(module path, A, B)`, ordered by layer then projection.
    pub modules: Vec<(String, Var, Var)>,
}

impl Adapters {
    /// Every trainable variable, `A` then `B` per module.
    pub fn vars(&self) -> Vec<Var> {
        self.modules.iter().flat_map(|(_, a, b)| [a.clone(), b.clone()]).collect()
    }

    /// Parameters in the adapters.
    pub fn parameters(&self) -> usize {
        self.modules.iter().map(|(_, a, b)| a.elem_count() + b.elem_count()).sum()
    }

    /// The tensors by PEFT name.
    pub fn named_tensors(&self) -> Vec<(String, Tensor)> {
        self.modules.iter().flat_map(|(m, a, b)| [(peft_name(m, true), a.as_tensor().clone()), (peft_name(m, false), b.as_tensor().clone())]).collect()
    }

    /// Write `adapter_model.safetensors` and `adapter_config.json` into `dir` (each through a
    /// temporary file and a rename, so a kill never leaves half a file).
    pub fn save(&self, dir: &Path, base_model: &str) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let tensors: HashMap<String, Tensor> = self.named_tensors().into_iter().collect();
        let weights = dir.join(ADAPTER_WEIGHTS);
        let tmp = dir.join(format!("{ADAPTER_WEIGHTS}.tmp"));
        candle_core::safetensors::save(&tensors, &tmp).map_err(|e| io(&tmp, e))?;
        std::fs::rename(&tmp, &weights).map_err(|e| io(&weights, e))?;
        let peft = PeftConfig {
            peft_type: "LORA".into(),
            task_type: Some("CAUSAL_LM".into()),
            base_model_name_or_path: Some(base_model.to_string()),
            r: self.config.r,
            lora_alpha: self.config.alpha,
            lora_dropout: self.config.dropout,
            target_modules: serde_json::json!(self.config.target_modules),
            exclude_modules: Some(serde_json::json!(".*visual.*")),
            bias: "none".into(),
            use_rslora: self.config.use_rslora,
            use_dora: false,
            fan_in_fan_out: false,
            rank_pattern: Default::default(),
            alpha_pattern: Default::default(),
            modules_to_save: None,
            layers_to_transform: None,
            inference_mode: true,
            init_lora_weights: serde_json::json!(true),
        };
        let cfg = dir.join(ADAPTER_CONFIG);
        let text = serde_json::to_string_pretty(&peft).map_err(|e| LocalError::Config(e.to_string()))?;
        let tmp = dir.join(format!("{ADAPTER_CONFIG}.tmp"));
        std::fs::write(&tmp, text + "\n").map_err(|e| io(&tmp, e))?;
        std::fs::rename(&tmp, &cfg).map_err(|e| io(&cfg, e))?;
        Ok(())
    }

    /// Overwrite the adapters' values with `files`' (a checkpoint being resumed).
    pub fn load_values(&self, files: &AdapterFiles) -> Result<()> {
        for (module, a, b) in &self.modules {
            let (fa, fb) = files.tensors.get(module).ok_or_else(|| LocalError::Config(format!("{}: no adapter for {module}", files.dir.display())))?;
            a.set(&fa.to_device(a.device())?)?;
            b.set(&fb.to_device(b.device())?)?;
        }
        Ok(())
    }
}

/// How fresh adapters start.
#[derive(Debug, Clone, Copy)]
pub enum Init {
    /// PEFT's default (`A` Kaiming-uniform, `B` zero), from this seed.
    Fresh(u64),
}

impl QwenVl {
    /// Attach fresh trainable adapters to the targeted decoder projections.
    pub fn attach_lora(&mut self, config: &LoraConfig, init: Init) -> Result<Adapters> {
        config.validate()?;
        let Init::Fresh(seed) = init;
        let device = self.device().clone();
        let mut modules = Vec::new();
        for (salt, (path, linear)) in self.projections_mut().into_iter().enumerate() {
            if !config.targets(&path) {
                continue;
            }
            let (fan_in, fan_out) = linear.shape()?;
            let mut rng = harness::rng::Rng::from_parts(&["lora-init", &seed.to_string(), &path]);
            let bound = 1.0 / (fan_in as f64).sqrt();
            let values: Vec<f32> = (0..config.r * fan_in).map(|_| ((rng.next_f64() * 2.0 - 1.0) * bound) as f32).collect();
            let a = Var::from_tensor(&Tensor::from_vec(values, (config.r, fan_in), &device)?)?;
            let b = Var::zeros((fan_out, config.r), DType::F32, &device)?;
            linear.lora = Some(Lora { a: a.as_tensor().clone(), b: b.as_tensor().clone(), scale: config.scale(), dropout: config.dropout, salt: salt as u64 });
            modules.push((path, a, b));
        }
        if modules.is_empty() {
            return Err(LocalError::Config(format!("no decoder projection matches the LoRA targets {:?}", config.target_modules)));
        }
        Ok(Adapters { config: config.clone(), modules })
    }

    /// Attach an adapter read from disk as trainable variables (to resume or to go on training).
    pub fn attach_adapter_files(&mut self, files: &AdapterFiles) -> Result<Adapters> {
        let adapters = self.attach_lora(&files.config, Init::Fresh(0))?;
        let mine: Vec<&String> = adapters.modules.iter().map(|m| &m.0).collect();
        if let Some(extra) = files.tensors.keys().find(|k| !mine.contains(k)) {
            return Err(LocalError::Config(format!("{}: an adapter for {extra}, which its target_modules do not name", files.dir.display())));
        }
        for (module, a, b) in &adapters.modules {
            let (fa, fb) = files.tensors.get(module).ok_or_else(|| LocalError::Config(format!("{}: no adapter for {module}", files.dir.display())))?;
            if fa.dims() != a.dims() || fb.dims() != b.dims() {
                return Err(LocalError::Config(format!(
                    "{}: {module}: lora_A {:?} / lora_B {:?} do not fit the model's {:?} / {:?}",
                    files.dir.display(),
                    fa.dims(),
                    fb.dims(),
                    a.dims(),
                    b.dims()
                )));
            }
        }
        adapters.load_values(files)?;
        Ok(adapters)
    }

    /// Fold the attached adapters into the base weights (`W + (α/r) B A`) and drop them.
    pub fn merge_lora(&mut self) -> Result<()> {
        for (_, linear) in self.projections_mut() {
            if let Some(lora) = linear.lora.take() {
                let dtype = linear.weight_t()?.dtype();
                let delta_t = (lora.a.t()?.matmul(&lora.b.t()?)? * lora.scale)?;
                // Detached: the merged weight is a constant, not a function of the adapter's `Var`s.
                linear.set_weight_t((linear.weight_t()?.to_dtype(DType::F32)? + delta_t)?.to_dtype(dtype)?.detach());
            }
        }
        Ok(())
    }
}

/// Write `base_dir`'s checkpoint with `adapter` merged into it under `out`: every file of the
/// base (config, tokenizer, processor settings) copied, and `model.safetensors` with the adapted
/// weights replaced by `W + (α/r) B A` in the base's dtype and naming — a plain checkpoint that
/// `local:OUT` and transformers' `from_pretrained` load.
pub fn merge_into_checkpoint(base_dir: &Path, adapter: &AdapterFiles, out: &Path) -> Result<usize> {
    let scale = adapter.config.scale();
    let mut merged = 0;
    rewrite_checkpoint(base_dir, out, &mut |name, t| match name.strip_suffix(".weight").and_then(|m| adapter.tensors.get(m)) {
        Some((a, b)) => {
            merged += 1;
            let delta = (b.matmul(a)? * scale)?;
            Ok((t.to_dtype(DType::F32)? + delta)?.to_dtype(t.dtype())?)
        }
        None => Ok(t),
    })?;
    if merged != adapter.tensors.len() {
        return Err(LocalError::Config(format!(
            "{}: {} adapted modules, but {merged} of them found in {}",
            adapter.dir.display(),
            adapter.tensors.len(),
            base_dir.display()
        )));
    }
    Ok(merged)
}

/// Write `base_dir`'s checkpoint under `out` with the tensors full-parameter training updated in
/// place of the base's (each in the base's dtype): a full checkpoint `local:OUT` and transformers
/// load. Returns how many tensors were replaced; every trained tensor must be found.
pub fn write_trained_checkpoint(base_dir: &Path, trained: &[super::model::TrainableTensor], out: &Path) -> Result<usize> {
    let by_name: HashMap<&str, &super::model::TrainableTensor> = trained.iter().map(|t| (t.name.as_str(), t)).collect();
    let mut replaced = 0;
    rewrite_checkpoint(base_dir, out, &mut |name, t| match by_name.get(name) {
        Some(tt) => {
            replaced += 1;
            Ok(tt.checkpoint_value()?.to_device(&candle_core::Device::Cpu)?.to_dtype(t.dtype())?)
        }
        None => Ok(t),
    })?;
    if replaced != trained.len() {
        return Err(LocalError::Config(format!("{}: {} trained tensors, but {replaced} of them found", base_dir.display(), trained.len())));
    }
    Ok(replaced)
}

/// Copy `base_dir`'s checkpoint to `out`: its settings files as they are, and one
/// `model.safetensors` (renamed into place whole) whose tensors `map(name, tensor)` gives, `name`
/// in the loader's one naming (`model.layers.*`, whichever prefix the base used).
fn rewrite_checkpoint(base_dir: &Path, out: &Path, map: &mut dyn FnMut(&str, Tensor) -> Result<Tensor>) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let mut weights: Vec<PathBuf> = Vec::new();
    for entry in std::fs::read_dir(base_dir).map_err(|e| io(base_dir, e))?.flatten() {
        let path = entry.path();
        let Some(name) = path.file_name().map(|n| n.to_string_lossy().to_string()) else { continue };
        if !path.is_file() {
            continue;
        }
        if name.starts_with("model") && name.ends_with(".safetensors") {
            weights.push(path);
        } else if name.ends_with(".json") && name != "model.safetensors.index.json" || name.ends_with(".txt") || name.ends_with(".jinja") {
            std::fs::copy(&path, out.join(&name)).map_err(|e| io(&path, e))?;
        }
    }
    weights.sort();
    if weights.is_empty() {
        return Err(LocalError::Io(format!("{}: no model*.safetensors", base_dir.display())));
    }
    let mut all: HashMap<String, Tensor> = HashMap::new();
    for f in &weights {
        for (name, t) in candle_core::safetensors::load(f, &candle_core::Device::Cpu).map_err(|e| io(f, e))? {
            let canonical = name.strip_prefix("model.language_model.").map(|r| format!("model.{r}")).unwrap_or_else(|| name.clone());
            let t = map(&canonical, t)?;
            all.insert(name, t);
        }
    }
    let target = out.join("model.safetensors");
    let tmp = out.join("model.safetensors.tmp");
    candle_core::safetensors::save(&all, &tmp).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, &target).map_err(|e| io(&target, e))?;
    Ok(())
}
