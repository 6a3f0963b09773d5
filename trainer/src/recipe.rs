//! The recipe on the embedded default: what `precritic train` does when no model, data or bench
//! is named. The base is the small random Qwen2.5-VL of `trainer/assets/critic_base` (embedded,
//! so nothing downloads; `scripts/critic_base.py` made it: a tokenizer trained on critic samples,
//! so one sample is ~1 400 tokens rather than the parity fixture's ~3 600), the data a synthesis from a simulator run of seeds 0–2, the
//! held-out benches OS-Critic-Bench-format benches from runs of seeds the data never saw — one on
//! the data's task templates, one on templates it never saw ([`template_split`]) — and the
//! figures printed after training those critics' accuracy on them beside two baselines.
//!
//! The trainer runs no environment and builds no critic from a spec itself: the binary, which
//! knows every constructor, lends those through [`RecipeHost`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use critics::bench::dataset::Bench;
use critics::bench::BadRowPolicy;
use harness::rundir::SceneRenderers;
use harness::Spec;
use serde::Serialize;

use crate::synth::annotate::TemplateAnnotator;
use crate::synth::readers::SourceSpec;
use crate::synth::{synthesize, Models, SynthOptions};

/// The default base: a small random Qwen2.5-VL shaped for the critic job (made by
/// `scripts/critic_base.py`), embedded.
const DEFAULT_BASE: [(&str, &[u8]); 5] = [
    ("config.json", include_bytes!("../assets/critic_base/config.json")),
    ("generation_config.json", include_bytes!("../assets/critic_base/generation_config.json")),
    ("model.safetensors", include_bytes!("../assets/critic_base/model.safetensors")),
    ("preprocessor_config.json", include_bytes!("../assets/critic_base/preprocessor_config.json")),
    ("tokenizer.json", include_bytes!("../assets/critic_base/tokenizer.json")),
];

/// Where the defaults live, relative to the working directory.
pub const DEFAULT_ROOT: &str = "train";
/// Image bound of small models: 64 image tokens per screenshot, so a sample stays within a
/// couple of thousand tokens for a 2-layer model on a laptop.
pub const SMALL_MAX_PIXELS: u64 = 64 * 28 * 28;
/// Seeds of the default data's simulator run.
pub const DATA_SEEDS: std::ops::Range<u64> = 0..3;
/// Seeds of the held-out bench's simulator run, disjoint from [`DATA_SEEDS`].
pub const HELDOUT_SEEDS: std::ops::Range<u64> = 100..103;
/// Rows per platform of each held-out bench.
pub const HELDOUT_ROWS_PER_PLATFORM: usize = 40;

/// How much simulator data the recipe makes.
#[derive(Debug, Clone)]
pub struct RecipeScale {
    /// Seeds of the training data's run.
    pub data_seeds: std::ops::Range<u64>,
    /// Seeds of the held-out benches' runs.
    pub heldout_seeds: std::ops::Range<u64>,
    /// Rows per platform of each held-out bench.
    pub rows_per_platform: usize,
}

impl RecipeScale {
    /// What `precritic train` makes: [`DATA_SEEDS`], [`HELDOUT_SEEDS`],
    /// [`HELDOUT_ROWS_PER_PLATFORM`].
    pub fn full() -> RecipeScale {
        RecipeScale { data_seeds: DATA_SEEDS, heldout_seeds: HELDOUT_SEEDS, rows_per_platform: HELDOUT_ROWS_PER_PLATFORM }
    }

    /// One seed each and three rows a platform: the pipeline end to end in tests.
    pub fn quick() -> RecipeScale {
        RecipeScale { data_seeds: 0..1, heldout_seeds: 100..101, rows_per_platform: 3 }
    }
}
/// A checkpoint this narrow (hidden size) is a laptop-sized model: the small defaults apply.
const SMALL_HIDDEN_SIZE: usize = 256;

/// A recipe stage that failed.
#[derive(Debug, thiserror::Error)]
pub enum RecipeError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// What the host lent failed (a simulator run, a critic spec).
    #[error("{0}")]
    Host(String),
    /// Synthesis failed.
    #[error(transparent)]
    Synth(#[from] crate::synth::SynthError),
    /// Reading, judging or scoring a bench failed.
    #[error(transparent)]
    Bench(#[from] critics::bench::BenchError),
    /// A checkpoint did not load.
    #[error("{path}: {message}")]
    Checkpoint {
        /// The checkpoint.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A critic named by the recipe was not scored.
    #[error("no scores for {spec} in {}", out.display())]
    NotScored {
        /// The critic's spec.
        spec: String,
        /// The bench run's outputs.
        out: PathBuf,
    },
}

/// What the recipe borrows from the binary: simulator runs (the trainer runs no environment),
/// critics by spec and bench judging (the binary knows every constructor and owns the progress
/// bars), and the simulator's scene renderers.
pub trait RecipeHost {
    /// The simulator's task ids.
    fn sim_tasks(&self) -> Vec<String>;
    /// The scripted agent on the simulator tasks `tasks` without a critic, one episode per (task,
    /// seed), into `run_dir` (resumed when it exists); an errored episode is an error.
    fn scripted_sim_run(&self, run_dir: &Path, seeds: Vec<u64>, tasks: &[String]) -> Result<(), String>;
    /// Judge every row of `bench` with the critics `specs` name into `out` (resumable) and score
    /// the outputs as `bench score` does.
    fn judge_and_score(&self, bench: Bench, specs: &[Spec], out: &Path) -> Result<critics::bench::score::ScoreReport, String>;
    /// Renders scene screenshots of run directories.
    fn renderers(&self) -> SceneRenderers;
    /// Says what the recipe is doing (unless quiet).
    fn note(&self, line: &str);
}

/// Write the embedded default base into `root/base` (again if a file differs).
pub fn default_base(root: &Path) -> Result<PathBuf, RecipeError> {
    let dir = root.join("base");
    std::fs::create_dir_all(&dir).map_err(|source| RecipeError::Io { path: dir.clone(), source })?;
    for (name, bytes) in DEFAULT_BASE {
        let path = dir.join(name);
        if std::fs::read(&path).ok().as_deref() != Some(bytes) {
            std::fs::write(&path, bytes).map_err(|source| RecipeError::Io { path: path.clone(), source })?;
        }
    }
    Ok(dir)
}

/// The simulator's task templates split in two: the default data and the held-out-seeds bench
/// use the first, the held-out-templates bench the second (every fourth id in sorted order, so
/// every app keeps most of its templates on the training side and loses some).
pub fn template_split(mut tasks: Vec<String>) -> (Vec<String>, Vec<String>) {
    tasks.sort();
    let (mut train, mut held_out) = (Vec::new(), Vec::new());
    for (i, t) in tasks.into_iter().enumerate() {
        if i % 4 == 3 {
            held_out.push(t);
        } else {
            train.push(t);
        }
    }
    (train, held_out)
}

/// `root/data`: a synthesis with every default from a simulator run of the scale's data seeds on
/// the training side of [`template_split`], made once.
pub fn default_data(root: &Path, host: &dyn RecipeHost, scale: &RecipeScale) -> Result<PathBuf, RecipeError> {
    let dir = root.join("data");
    if dir.join("stats.json").is_file() {
        return Ok(dir);
    }
    host.note(&format!("no --data: synthesizing training data from a simulator run into {}", dir.display()));
    std::fs::create_dir_all(&dir).map_err(|source| RecipeError::Io { path: dir.clone(), source })?;
    let run = dir.join("sim-run");
    let (train, _) = template_split(host.sim_tasks());
    host.scripted_sim_run(&run, scale.data_seeds.clone().collect(), &train).map_err(RecipeError::Host)?;
    let sources = vec![SourceSpec { kind: "run".into(), path: run, params: vec![] }];
    let options = SynthOptions::new(sources, dir.clone(), host.renderers());
    let models = Models { annotator: &TemplateAnnotator, positive_filter: None, elements: None };
    synthesize(&options, models, &crate::synth::Quiet)?;
    Ok(dir)
}

/// The two held-out benches of the default recipe.
#[derive(Debug, Clone)]
pub struct HeldOutBenches {
    /// `root/heldout-bench`: the training templates at seeds the data never saw.
    pub seeds: PathBuf,
    /// `root/heldout-templates-bench`: templates the data never saw (the harder split: no app
    /// layout or task learned by heart carries over).
    pub templates: PathBuf,
}

/// The held-out benches (OS-Critic-Bench format, the scale's rows a platform where there are that
/// many) from simulator runs of the scale's held-out seeds, made once.
pub fn default_benches(root: &Path, host: &dyn RecipeHost, scale: &RecipeScale) -> Result<HeldOutBenches, RecipeError> {
    let (train, held_out) = template_split(host.sim_tasks());
    let make = |name: &str, tasks: &[String]| -> Result<PathBuf, RecipeError> {
        let dir = root.join(name);
        if dir.join("bench.json").is_file() {
            return Ok(dir);
        }
        let run_dir = root.join(format!("{name}-run"));
        host.note(&format!("making {} from a simulator run of seeds {:?} on {} tasks", dir.display(), scale.heldout_seeds, tasks.len()));
        host.scripted_sim_run(&run_dir, scale.heldout_seeds.clone().collect(), tasks).map_err(RecipeError::Host)?;
        let opts = critics::bench::make::MakeOptions { out: dir.clone(), per_platform: scale.rows_per_platform, seed: 0, history_images: false };
        critics::bench::make::make(&run_dir, &opts, host.renderers())?;
        Ok(dir)
    };
    Ok(HeldOutBenches { seeds: make("heldout-bench", &train)?, templates: make("heldout-templates-bench", &held_out)? })
}

/// An accuracy with its 95 % Wilson interval.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Accuracy {
    /// Correct rows over all rows.
    pub accuracy: f64,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// Rows.
    pub rows: u64,
}

impl Accuracy {
    /// `correct` of `rows`.
    pub fn of(correct: u64, rows: u64) -> Accuracy {
        let i = harness::stats::wilson(correct, rows, 1.96);
        Accuracy { accuracy: correct as f64 / rows.max(1) as f64, lo: i.lo, hi: i.hi, rows }
    }
}

/// One critic's, or one baseline's, figures on a bench: overall and per platform.
#[derive(Debug, Clone, Serialize)]
pub struct Figures {
    /// All rows.
    pub overall: Accuracy,
    /// Per platform (`desktop`, `mobile`, `web`).
    pub platforms: BTreeMap<String, Accuracy>,
    /// F1 of the Yes class (critics only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub f1: Option<f64>,
    /// Rows whose critique had no readable verdict (critics only; counted wrong, as `cal_acc.py`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unreadable: Option<u64>,
}

impl Figures {
    /// Figures of per-row correctness `(platform, correct)`.
    fn of_rows(rows: impl Iterator<Item = (String, bool)>) -> Figures {
        let mut per: BTreeMap<String, (u64, u64)> = BTreeMap::new();
        let (mut correct, mut total) = (0, 0);
        for (platform, ok) in rows {
            let e = per.entry(platform).or_default();
            e.0 += u64::from(ok);
            e.1 += 1;
            correct += u64::from(ok);
            total += 1;
        }
        Figures {
            overall: Accuracy::of(correct, total),
            platforms: per.into_iter().map(|(k, (c, n))| (k, Accuracy::of(c, n))).collect(),
            f1: None,
            unreadable: None,
        }
    }
}

/// The held-out figures printed after training.
#[derive(Debug, Clone, Serialize)]
pub struct BenchFigures {
    /// The bench directory.
    pub bench: PathBuf,
    /// Its rows.
    pub rows: usize,
    /// Per critic, by the name the recipe gives it, in the order they were named.
    pub critics: Vec<(String, Figures)>,
    /// Always answering the bench's majority label.
    pub majority_class: Figures,
    /// The training data's majority label per action type.
    pub action_type_baseline: Option<Figures>,
}

impl BenchFigures {
    /// The figures of the critic the recipe named `name`.
    pub fn critic(&self, name: &str) -> Option<&Figures> {
        self.critics.iter().find(|(n, _)| n == name).map(|(_, f)| f)
    }
}

/// The baseline that sees only the action type: the training split's majority label per type
/// (ties: Yes), the overall majority for types the training split lacks.
pub fn action_type_baseline(data: &Path, bench: &Bench) -> Option<Figures> {
    let train = Bench::load(data, BadRowPolicy::Skip).ok()?;
    let mut votes: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut overall = (0usize, 0usize);
    for row in train.rows.iter().filter(|r| r.record.get("split").and_then(|s| s.as_str()) != Some(crate::synth::Side::Validation.as_str())) {
        let v = votes.entry(row.action_type().unwrap_or_default()).or_default();
        if row.gold {
            v.0 += 1;
            overall.0 += 1;
        } else {
            v.1 += 1;
            overall.1 += 1;
        }
    }
    if overall.0 + overall.1 == 0 || bench.rows.is_empty() {
        return None;
    }
    Some(Figures::of_rows(bench.rows.iter().map(|r| {
        let (yes, no) = votes.get(&r.action_type().unwrap_or_default()).copied().unwrap_or(overall);
        (r.domain.as_str().to_string(), (yes >= no) == r.gold)
    })))
}

/// Judge `bench_dir` with each named critic into `out` and gather their figures beside the
/// majority-class baseline and, given the training `data`, the action-type baseline.
pub fn score_bench(bench_dir: &Path, critics: &[(String, Spec)], out: &Path, data: Option<&Path>, host: &dyn RecipeHost) -> Result<BenchFigures, RecipeError> {
    let bench = Bench::load(bench_dir, BadRowPolicy::Error)?;
    let rows = bench.rows.len();
    let positives = bench.rows.iter().filter(|r| r.gold).count();
    let majority = positives * 2 >= rows;
    let majority_class = Figures::of_rows(bench.rows.iter().map(|r| (r.domain.as_str().to_string(), r.gold == majority)));
    let action_type = data.and_then(|d| action_type_baseline(d, &bench));
    // A plain critic listed beside its forced twin is not judged again: its outputs are the
    // twin's critiques as generated (`write_as_generated`), half the generation.
    let derived: Vec<(&Spec, Spec)> = critics
        .iter()
        .filter(|(_, s)| derivable_from_forced_twin(s))
        .map(|(_, s)| (s, with_forced_verdict(s)))
        .filter(|(_, twin)| critics.iter().any(|(_, t)| t == twin))
        .collect();
    let specs: Vec<Spec> = critics.iter().map(|(_, s)| s.clone()).filter(|s| !derived.iter().any(|(plain, _)| *plain == s)).collect();
    let mut report = host.judge_and_score(bench, &specs, out).map_err(RecipeError::Host)?;
    if !derived.is_empty() {
        let mut paths = Vec::new();
        for (plain, twin) in &derived {
            let info = harness::ComponentInfo::new(plain.to_string(), format!("{twin}'s critiques as generated, verdicts not forced"));
            paths.push(critics::bench::run::write_as_generated(out, &twin.to_string(), &info)?.display().to_string());
        }
        let scored = critics::bench::score::score(&critics::bench::score::collect_paths(&paths)?, &critics::bench::score::ScoreOptions::default())?;
        report.critics.extend(scored.critics);
    }
    let mut scored = Vec::new();
    for (name, spec) in critics {
        // The outputs name their critic by its spec in canonical form.
        let canonical = spec.to_string();
        let Some(c) = report.critics.iter().find(|c| c.critic == canonical) else {
            return Err(RecipeError::NotScored { spec: canonical, out: out.to_path_buf() });
        };
        let of = |d: &critics::bench::score::DomainScore| {
            let k = &d.confusion;
            Accuracy::of(k.tp + k.tn, d.total_with_gold)
        };
        let figures = Figures {
            overall: of(&c.overall),
            platforms: c.domains.iter().map(|(d, s)| (d.as_str().to_string(), of(s))).collect(),
            f1: Some(c.overall.metrics().f1),
            unreadable: Some(c.overall.invalid),
        };
        scored.push((name.clone(), figures));
    }
    Ok(BenchFigures { bench: bench_dir.to_path_buf(), rows, critics: scored, majority_class, action_type_baseline: action_type })
}

/// A `local:PATH(...)` critic spec with these parameters, in order.
pub fn local_critic(path: &Path, params: &[(&str, String)]) -> Spec {
    Spec {
        name: "local".into(),
        arg: Some(path.display().to_string()),
        params: params.iter().map(|(k, v)| ((*k).to_string(), v.clone())).collect(),
        children: vec![],
    }
}

/// `spec` with its verdict forced (`force_verdict=true`): the p(Yes) read after the critique.
pub fn with_forced_verdict(spec: &Spec) -> Spec {
    let mut forced = spec.clone();
    forced.params.retain(|(k, _)| k != "force_verdict");
    forced.params.push(("force_verdict".into(), "true".into()));
    forced
}

/// A local critic decoding greedily without forced verdicts: its twin with `force_verdict=true`
/// writes the same critiques and keeps each as generated where it forces the verdict.
fn derivable_from_forced_twin(spec: &Spec) -> bool {
    spec.name == "local" && spec.param("force_verdict").is_none_or(|v| v == "false") && spec.param("temperature").is_none_or(|t| t.parse::<f64>() == Ok(0.0))
}

/// The critics scored after a stage: each named checkpoint as generated, then each with its
/// verdict forced.
pub fn stage_critics(named: &[(&str, Spec)]) -> Vec<(String, Spec)> {
    let plain = named.iter().map(|(n, s)| ((*n).to_string(), s.clone()));
    let forced = named.iter().map(|(n, s)| (format!("{n}, forced verdict"), with_forced_verdict(s)));
    plain.chain(forced).collect()
}

/// What the recipe reads off a checkpoint before training it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckpointProbe {
    /// The image bounds it was trained at (`precritic.json`), or the processor's.
    pub min_pixels: u64,
    /// See `min_pixels`.
    pub max_pixels: u64,
    /// A laptop-sized model: the small defaults apply.
    pub small: bool,
}

/// Load `model` once on the CPU to read its image bounds and size.
pub fn probe_checkpoint(model: &Path) -> Result<CheckpointProbe, RecipeError> {
    let probe = critics::local::LocalModel::load(model, candle_core::DType::F32, &candle_core::Device::Cpu)
        .map_err(|e| RecipeError::Checkpoint { path: model.to_path_buf(), message: e.to_string() })?;
    Ok(CheckpointProbe { min_pixels: probe.min_pixels, max_pixels: probe.max_pixels, small: probe.model.config.text.hidden_size <= SMALL_HIDDEN_SIZE })
}

/// SFT's defaults for a base: [`SftConfig::default`](crate::native::sft::SftConfig), and on
/// small models full-parameter training (LoRA on a random base learns too little: on the
/// embedded base its validation loss fell from 7.9 to 6.7 in 40 steps, full training's to 1.8 in
/// 50), a larger step, 150 steps validated every 50, 32 validation samples and
/// [`SMALL_MAX_PIXELS`].
pub fn sft_defaults(small: bool) -> crate::native::sft::SftConfig {
    let defaults = crate::native::sft::SftConfig::default();
    if !small {
        return defaults;
    }
    crate::native::sft::SftConfig {
        full: true,
        learning_rate: 3e-3,
        max_steps: 150,
        eval_every: 50,
        eval_samples: 32,
        max_pixels: SMALL_MAX_PIXELS,
        ..defaults
    }
}

/// CP-GRPO's defaults for a checkpoint: [`GrpoConfig::default`](crate::native::grpo::GrpoConfig)
/// at the image bounds it was trained at, and on a small model a few minutes' worth (8 steps of one
/// prompt, 256-token responses, a larger step).
pub fn grpo_defaults(probe: &CheckpointProbe) -> crate::native::grpo::GrpoConfig {
    let defaults = crate::native::grpo::GrpoConfig { min_pixels: probe.min_pixels, max_pixels: probe.max_pixels, ..Default::default() };
    if !probe.small {
        return defaults;
    }
    crate::native::grpo::GrpoConfig { learning_rate: 1e-3, steps: 8, prompts_per_step: 1, max_new_tokens: 256, ..defaults }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_template_split_is_disjoint_complete_and_independent_of_order() {
        let ids: Vec<String> = (0..41).map(|i| format!("app{}.task{i:02}", i % 9)).collect();
        let (train, held_out) = template_split(ids.clone());
        let mut reversed = ids.clone();
        reversed.reverse();
        assert_eq!(template_split(reversed), (train.clone(), held_out.clone()), "the order tasks come in decides nothing");
        assert_eq!(train.len() + held_out.len(), ids.len());
        assert!(train.iter().all(|t| !held_out.contains(t)), "a template on both sides");
        assert_eq!(held_out.len(), 10, "every fourth of 41");
    }

    #[test]
    fn figures_count_rows_per_platform_with_wilson_intervals() {
        let rows = [("mobile", true), ("mobile", false), ("web", true), ("web", true)];
        let f = Figures::of_rows(rows.iter().map(|(p, ok)| ((*p).to_string(), *ok)));
        assert_eq!((f.overall.rows, f.overall.accuracy), (4, 0.75));
        assert_eq!(f.platforms["mobile"].accuracy, 0.5);
        assert_eq!(f.platforms["web"].accuracy, 1.0);
        assert!(f.platforms["web"].lo < 1.0 && f.platforms["web"].hi == 1.0, "two of two is not certainty");
    }
}
