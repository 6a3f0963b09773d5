//! `precritic train`: engine exports, native SFT (LoRA or full) and CP-GRPO, adapter merges and
//! the whole loop — flags to `trainer::{engines, native, recipe, pipeline}` configs, and what
//! they print.
//!
//! With no flags, `train sft` and then `train grpo` run the recipe on the embedded default
//! (`trainer::recipe`): the small random Qwen2.5-VL of `trainer/assets/critic_base` (written to
//! `train/base`), data synthesized from a simulator run (`train/data`), two held-out simulator
//! benches (`train/heldout-bench`: other seeds; `train/heldout-templates-bench`: other task
//! templates), and run directories `train/sft` and `train/grpo`, each resumable by running the
//! command again. `train loop` runs all of it and the online stage, with one report.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, bail, Result};
use clap::{Args, Subcommand};
use critics::bench::dataset::Bench;
use critics::local::device::{DeviceKind, WeightDtype};
use critics::local::lora::LoraConfig;
use harness::rundir::SceneRenderers;
use harness::Spec;
use trainer::native::algos::KlEstimator;
use trainer::native::grpo::{run_grpo, GrpoConfig, GrpoJob};
use trainer::native::sft::{run_sft, SftConfig, SftJob};
use trainer::recipe::{self, BenchFigures, RecipeHost};

use crate::cli::ModelArgs;
use crate::progress::StageBar;
use crate::registry;

// ---- flags ----

#[derive(Debug, Args)]
pub(crate) struct TrainArgs {
    #[command(subcommand)]
    pub command: TrainCommand,
}

#[derive(Debug, Subcommand)]
pub(crate) enum TrainCommand {
    /// Write what an engine needs from a `precritic synth` corpus: datasets, a launch script or
    /// config with the paper's recipe, the reward plug-ins, a README.
    Export(TrainExportArgs),
    /// LoRA SFT of a local Qwen2.5-VL critic in candle. With no flags: the small embedded base on
    /// data synthesized from a simulator run, scored on a held-out simulator bench.
    Sft(Box<TrainSftArgs>),
    /// CP-GRPO of a local Qwen2.5-VL critic in candle, from a merged SFT checkpoint. With no
    /// flags: continues `train sft`'s default run.
    Grpo(Box<TrainGrpoArgs>),
    /// Fold a PEFT LoRA adapter into its base: a full checkpoint `local:PATH` and transformers load.
    Merge(TrainMergeArgs),
    /// The whole recipe on the embedded default: synthesize, SFT, CP-GRPO, score the untrained,
    /// SFT and GRPO critics on both held-out sim benches, run them online against none and rules
    /// on sim tasks the data never saw, and write one report (DIR/index.html, DIR/loop.json).
    Loop(TrainLoopArgs),
}

#[derive(Debug, Args)]
pub(crate) struct TrainLoopArgs {
    /// Where everything goes; re-running on it resumes each stage.
    #[arg(long, default_value = recipe::DEFAULT_ROOT)]
    pub out: PathBuf,
    /// A few steps of every stage: the pipeline end to end, not a measurement (for tests).
    #[arg(long)]
    pub quick: bool,
    /// cpu or cuda (needs a `--features cuda` build).
    #[arg(long, default_value_t = DeviceKind::Cpu)]
    pub device: DeviceKind,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// LoRA settings shared by `train sft` and `train grpo`.
#[derive(Debug, Args)]
pub(crate) struct LoraArgs {
    /// LoRA rank.
    #[arg(long, default_value_t = LoraConfig::default().r)]
    pub lora_r: usize,
    /// LoRA alpha (scale alpha / r).
    #[arg(long, default_value_t = LoraConfig::default().alpha)]
    pub lora_alpha: f64,
    /// Decoder projections that get adapters (the vision tower stays frozen).
    #[arg(long, default_value_t = LoraConfig::default().target_modules.join(","))]
    pub lora_targets: String,
}

#[derive(Debug, Args)]
pub(crate) struct TrainSftArgs {
    /// Base checkpoint directory (default: the small embedded base, written to train/base).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// A `precritic synth` directory or a ShareGPT .jsonl (a flywheel export); default: data
    /// synthesized from a simulator run into train/data.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Run directory; re-running on it resumes from its last checkpoint (default: train/sft).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// After training, score the untrained and the trained critic on this OS-Critic-Bench
    /// directory (default, with the default data: a simulator bench of seeds the data never saw).
    #[arg(long)]
    pub bench: Option<PathBuf>,
    #[command(flatten)]
    pub lora: LoraArgs,
    /// Train every decoder weight instead of LoRA adapters: the run directory becomes a full
    /// checkpoint and the --lora-* flags are unused (the default for small models, hidden size at
    /// most 256, such as the embedded base).
    #[arg(long, conflicts_with = "lora_adapters")]
    pub full: bool,
    /// Train LoRA adapters (the default for models wider than 256).
    #[arg(long = "lora")]
    pub lora_adapters: bool,
    /// LoRA dropout.
    #[arg(long, default_value_t = SftConfig::default().lora.dropout)]
    pub lora_dropout: f64,
    /// Peak learning rate (linear warm-up, cosine decay).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Passes over the data.
    #[arg(long, default_value_t = SftConfig::default().epochs)]
    pub epochs: f64,
    /// Stop after this many optimizer steps (0: the epochs decide).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Sequences per forward pass.
    #[arg(long, default_value_t = SftConfig::default().micro_batch)]
    pub micro_batch: usize,
    /// Forward passes per optimizer step.
    #[arg(long, default_value_t = SftConfig::default().grad_accum)]
    pub grad_accum: usize,
    /// Share of steps warming up.
    #[arg(long, default_value_t = SftConfig::default().warmup_ratio)]
    pub warmup_ratio: f64,
    /// Gradient-norm clip.
    #[arg(long, default_value_t = SftConfig::default().max_grad_norm)]
    pub max_grad_norm: f64,
    /// AdamW weight decay.
    #[arg(long, default_value_t = SftConfig::default().weight_decay)]
    pub weight_decay: f64,
    /// Checkpoint every N steps.
    #[arg(long, default_value_t = SftConfig::default().save_every)]
    pub save_every: u64,
    /// Validate every N steps (0: at the start and the end only; default 0, 50 for small models).
    #[arg(long)]
    pub eval_every: Option<u64>,
    /// Validation samples (0: all).
    #[arg(long)]
    pub eval_samples: Option<usize>,
    /// Longest critique generated when measuring accuracy.
    #[arg(long)]
    pub eval_max_new_tokens: Option<usize>,
    /// LLaMA-Factory's cutoff_len.
    #[arg(long, default_value_t = SftConfig::default().cutoff_len)]
    pub cutoff_len: usize,
    /// Use at most N training samples (0: all).
    #[arg(long)]
    pub max_samples: Option<usize>,
    /// Image bounds (default: OS-Oracle's 3136 / 2007040; small models (hidden size at most 256) use 50176).
    #[arg(long)]
    pub min_pixels: Option<u64>,
    /// Image bounds.
    #[arg(long)]
    pub max_pixels: Option<u64>,
    /// Frozen weights' dtype: f32, bf16 or f16 (adapters are f32).
    #[arg(long, default_value_t = SftConfig::default().dtype)]
    pub dtype: WeightDtype,
    /// cpu or cuda (needs a `--features cuda` build).
    #[arg(long, default_value_t = DeviceKind::Cpu)]
    pub device: DeviceKind,
    /// Seed of data order, adapter initialisation and dropout.
    #[arg(long, default_value_t = SftConfig::default().seed)]
    pub seed: u64,
    /// Abort right after saving this step's checkpoint (for crash tests).
    #[arg(long, hide = true)]
    pub crash_after_step: Option<u64>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct TrainGrpoArgs {
    /// The merged SFT checkpoint to start from; also the KL reference (default: train/sft/merged).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Prompts with labels: a `precritic synth` directory (its training split) or a ShareGPT
    /// .jsonl (default: train/data).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Run directory; re-running on it resumes (default: train/grpo).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Score the starting and the trained critic on this bench afterwards (default with the
    /// default data: train/heldout-bench).
    #[arg(long)]
    pub bench: Option<PathBuf>,
    #[command(flatten)]
    pub lora: LoraArgs,
    /// Learning rate (constant).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Optimizer steps, one rollout each (default 20; 8 for small models).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Prompts per rollout (default 2; 1 for small models).
    #[arg(long)]
    pub prompts_per_step: Option<usize>,
    /// Responses per prompt (the paper's group size: 16).
    #[arg(long, default_value_t = GrpoConfig::default().group_size)]
    pub group_size: usize,
    /// Rollout temperature.
    #[arg(long, default_value_t = GrpoConfig::default().temperature)]
    pub temperature: f64,
    /// Rollout nucleus mass.
    #[arg(long, default_value_t = GrpoConfig::default().top_p)]
    pub top_p: f64,
    /// Longest response.
    #[arg(long)]
    pub max_new_tokens: Option<usize>,
    /// Ratio clip, low side.
    #[arg(long, default_value_t = GrpoConfig::default().clip_low)]
    pub clip_low: f64,
    /// Ratio clip, high side.
    #[arg(long, default_value_t = GrpoConfig::default().clip_high)]
    pub clip_high: f64,
    /// Dual clip for negative advantages.
    #[arg(long, default_value_t = GrpoConfig::default().clip_dual)]
    pub clip_dual: f64,
    /// KL coefficient (the paper: 3e-5).
    #[arg(long, default_value_t = GrpoConfig::default().kl_coef)]
    pub kl_coef: f64,
    /// KL estimator: low_var_kl (k3), kl (k1), abs, mse (k2).
    #[arg(long, default_value_t = GrpoConfig::default().kl_estimator)]
    pub kl_estimator: KlEstimator,
    /// Policy updates per rollout: the responses split in order into this many mini-batches,
    /// one optimizer step each (verl's ppo_mini_batch_size x n = prompts x group size / this).
    #[arg(long, default_value_t = GrpoConfig::default().mini_batches)]
    pub mini_batches: usize,
    /// Passes over the rollout's mini-batches.
    #[arg(long, default_value_t = GrpoConfig::default().ppo_epochs)]
    pub ppo_epochs: usize,
    /// Sequences per forward/backward pass.
    #[arg(long, default_value_t = GrpoConfig::default().micro_batch)]
    pub micro_batch: usize,
    /// Gradient-norm clip.
    #[arg(long, default_value_t = GrpoConfig::default().max_grad_norm)]
    pub max_grad_norm: f64,
    #[command(flatten)]
    pub weights: super::reward::WeightArgs,
    /// Breaks consistency ties: an OpenAI-compatible model spec or `qwen3-local:DIR`.
    #[arg(long, value_name = "SPEC")]
    pub judge: Option<String>,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Checkpoint every N steps.
    #[arg(long, default_value_t = GrpoConfig::default().save_every)]
    pub save_every: u64,
    /// Image bounds (default: the SFT run's, from the checkpoint's precritic.json).
    #[arg(long)]
    pub min_pixels: Option<u64>,
    /// Image bounds.
    #[arg(long)]
    pub max_pixels: Option<u64>,
    /// Frozen weights' dtype: f32, bf16 or f16.
    #[arg(long, default_value_t = GrpoConfig::default().dtype)]
    pub dtype: WeightDtype,
    /// cpu or cuda.
    #[arg(long, default_value_t = DeviceKind::Cpu)]
    pub device: DeviceKind,
    /// Seed of prompt order, initialisation and sampling.
    #[arg(long, default_value_t = GrpoConfig::default().seed)]
    pub seed: u64,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct TrainMergeArgs {
    /// The PEFT adapter directory.
    #[arg(long)]
    pub adapter: PathBuf,
    /// Its base checkpoint (default: the adapter's base_model_name_or_path).
    #[arg(long)]
    pub base: Option<PathBuf>,
    /// Where the merged checkpoint goes.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub(crate) struct TrainExportArgs {
    /// The engine.
    #[arg(long, value_enum)]
    pub engine: EngineArg,
    /// A `precritic synth` output directory.
    #[arg(long)]
    pub data: PathBuf,
    /// The export directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Engines `train export` writes for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum EngineArg {
    /// EasyR1 (CP-GRPO).
    #[value(name = "easyr1")]
    EasyR1,
    /// verl (CP-GRPO).
    #[value(name = "verl")]
    Verl,
    /// LLaMA-Factory (SFT).
    #[value(name = "llamafactory")]
    LlamaFactory,
    /// ms-swift (SFT).
    #[value(name = "ms-swift")]
    MsSwift,
}

pub(crate) fn train(args: TrainArgs, quiet: bool) -> Result<ExitCode> {
    match args.command {
        TrainCommand::Export(a) => export(a),
        TrainCommand::Sft(a) => sft(*a, quiet),
        TrainCommand::Grpo(a) => grpo(*a, quiet),
        TrainCommand::Merge(a) => merge(a),
        TrainCommand::Loop(a) => train_loop(a, quiet),
    }
}

fn export(a: TrainExportArgs) -> Result<ExitCode> {
    use trainer::engines::Engine;
    let engine = match a.engine {
        EngineArg::EasyR1 => Engine::EasyR1,
        EngineArg::Verl => Engine::Verl,
        EngineArg::LlamaFactory => Engine::LlamaFactory,
        EngineArg::MsSwift => Engine::MsSwift,
    };
    let summary = trainer::engines::export(engine, &a.data, &a.out)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let counts: Vec<String> = summary.samples.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!("{} export in {} ({}): {}; see its README.md", summary.engine, summary.out.display(), counts.join(", "), summary.files.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}

/// What the recipe borrows from the binary: simulator runs, critics by spec, the renderers.
struct Host {
    quiet: bool,
}

/// [`Host`] with a progress bar for the loop's training stages.
struct LoopHostImpl {
    host: Host,
    bar: StageBar,
}

impl RecipeHost for LoopHostImpl {
    fn sim_tasks(&self) -> Vec<String> {
        self.host.sim_tasks()
    }
    fn scripted_sim_run(&self, run_dir: &Path, seeds: Vec<u64>, tasks: &[String]) -> Result<(), String> {
        self.host.scripted_sim_run(run_dir, seeds, tasks)
    }
    fn judge_and_score(&self, bench: Bench, specs: &[Spec], out: &Path) -> Result<critics::bench::score::ScoreReport, String> {
        self.host.judge_and_score(bench, specs, out)
    }
    fn renderers(&self) -> SceneRenderers {
        self.host.renderers()
    }
    fn note(&self, line: &str) {
        self.host.note(line)
    }
}

impl trainer::pipeline::LoopHost for LoopHostImpl {
    fn online_run(&self, run_dir: &Path, critics: &[Spec], tasks: &[String], seeds: Vec<u64>) -> Result<harness::report::Report, String> {
        self.host.note(&format!("online: {} tasks x {} seeds x {} critics into {}", tasks.len(), seeds.len(), critics.len(), run_dir.display()));
        // Four episodes at a time: the local critics' judgements batch in one decoding thread.
        let executed = super::run::scripted_sim_run_with(run_dir, seeds, Some(tasks), critics, 4, true).map_err(|e| format!("{e:#}"))?;
        Ok(executed.report)
    }
    fn progress(&self) -> &dyn trainer::progress::Progress {
        &self.bar
    }
    fn font(&self) -> &'static [u8] {
        envs::font()
    }
}

fn train_loop(a: TrainLoopArgs, quiet: bool) -> Result<ExitCode> {
    let host = LoopHostImpl { host: Host { quiet }, bar: StageBar::new(quiet) };
    let options = trainer::pipeline::LoopOptions { root: a.out.clone(), quick: a.quick, device: a.device.open()? };
    let report = trainer::pipeline::run_loop(&options, &host)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    for (title, f) in &report.benches {
        print_figures(title, f);
    }
    let rr = &report.reward_rise;
    println!(
        "\nCP-GRPO mean reward {:.3} (first quarter) -> {:.3} (last quarter), difference {:+.3} [95% {:+.3}, {:+.3}]",
        rr.first_quarter, rr.last_quarter, rr.difference, rr.ci95.lo, rr.ci95.hi
    );
    for p in &report.grpo_vs_sft {
        println!("GRPO vs SFT on {}: {} rows, GRPO alone right {}, SFT alone right {}, McNemar p {:.3}", p.bench, p.rows, p.grpo_only, p.sft_only, p.mcnemar_p);
    }
    println!("\nonline ({}):", report.online_run.display());
    for o in &report.online {
        let vs = o
            .vs_none
            .as_ref()
            .map(|v| format!("{:+.1} pts vs none [{:+.1}, {:+.1}]", v.difference * 100.0, v.ci95.lo * 100.0, v.ci95.hi * 100.0))
            .unwrap_or_default();
        let rate = |x: Option<f64>| x.map(|v| format!("{:.1}%", v * 100.0)).unwrap_or_else(|| "–".into());
        println!("  {:<48} success {:5.1}% of {:3}  {vs}  TPR {} TNR {}", o.critic, o.success_rate * 100.0, o.episodes, rate(o.tpr), rate(o.tnr));
    }
    let total: f64 = report.stages.iter().map(|s| s.seconds).sum();
    let stages: Vec<String> = report.stages.iter().map(|s| format!("{} {:.0} s", s.stage, s.seconds)).collect();
    println!("\n{:.0} s: {}", total, stages.join(", "));
    println!("report: {} (and loop.json beside it)", report.html.display());
    Ok(ExitCode::SUCCESS)
}

impl RecipeHost for Host {
    fn sim_tasks(&self) -> Vec<String> {
        envs::sim::tasks().into_iter().map(|t| t.id).collect()
    }

    fn scripted_sim_run(&self, run_dir: &Path, seeds: Vec<u64>, tasks: &[String]) -> Result<(), String> {
        let executed = super::run::scripted_sim_run(run_dir, seeds, Some(tasks), true).map_err(|e| format!("{e:#}"))?;
        if executed.report.run.errored > 0 {
            return Err(format!("the simulator run in {} had errored episodes; re-run to retry them", run_dir.display()));
        }
        Ok(())
    }

    fn judge_and_score(&self, bench: Bench, specs: &[Spec], out: &Path) -> Result<critics::bench::score::ScoreReport, String> {
        let scored = || -> Result<_> {
            let backends = registry::backends(None, true)?;
            let critics = specs.iter().map(|s| registry::critic(s, &backends)).collect::<Result<Vec<_>>>()?;
            Ok(super::bench::judge_and_score(bench, critics, out, 16, false, self.quiet)?.1)
        };
        scored().map_err(|e| format!("{e:#}"))
    }

    fn renderers(&self) -> SceneRenderers {
        envs::scene_renderer
    }

    fn note(&self, line: &str) {
        if !self.quiet {
            eprintln!("{line}");
        }
    }
}

impl LoraArgs {
    /// The adapters these flags name, with `dropout`.
    fn config(&self, dropout: f64) -> LoraConfig {
        let target_modules = self.lora_targets.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
        LoraConfig { r: self.lora_r, alpha: self.lora_alpha, dropout, target_modules, ..LoraConfig::default() }
    }
}

/// The benches scored after a stage: `--bench`, or with the default data both default benches.
fn held_out_benches(explicit: Option<&PathBuf>, defaults: bool, root: &Path, host: &Host) -> Result<Vec<(&'static str, PathBuf)>> {
    Ok(match (explicit, defaults) {
        (Some(b), _) => vec![("held-out bench", b.clone())],
        (None, true) => {
            let b = recipe::default_benches(root, host, &recipe::RecipeScale::full())?;
            vec![("held-out seeds", b.seeds), ("held-out templates", b.templates)]
        }
        (None, false) => vec![],
    })
}

/// Judge each bench with `critics` into `out/<bench name>-run`.
fn score_benches(
    benches: &[(&'static str, PathBuf)],
    critics: &[(String, Spec)],
    out: &Path,
    data: &Path,
    host: &Host,
) -> Result<Vec<(&'static str, BenchFigures)>> {
    benches
        .iter()
        .map(|(title, b)| {
            let name = b.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "bench".into());
            Ok((*title, recipe::score_bench(b, critics, &out.join(format!("{name}-run")), Some(data), host)?))
        })
        .collect()
}

/// `{"held-out seeds": figures, ...}` for `--json`.
fn figures_json(figures: &[(&'static str, BenchFigures)]) -> serde_json::Value {
    serde_json::Value::Object(figures.iter().map(|(t, f)| ((*t).to_string(), serde_json::to_value(f).unwrap_or_default())).collect())
}

fn print_figures(title: &str, f: &BenchFigures) {
    println!("\n{title} {} ({} rows), accuracy [95% Wilson]:", f.bench.display(), f.rows);
    let pct = |a: &recipe::Accuracy| format!("{:5.1}% [{:4.1}, {:4.1}]", a.accuracy * 100.0, a.lo * 100.0, a.hi * 100.0);
    let platforms: Vec<String> = f.majority_class.platforms.keys().cloned().collect();
    println!("  {:<28} {:<22} {}", "", "overall", platforms.iter().map(|p| format!("{p:<22}")).collect::<String>());
    let line = |name: &str, fig: &recipe::Figures| {
        let per: String = platforms.iter().map(|p| format!("{:<22}", fig.platforms.get(p).map(pct).unwrap_or_else(|| "–".into()))).collect();
        let extra = fig.unreadable.map(|u| format!("  ({u} unreadable)")).unwrap_or_default();
        println!("  {name:<28} {:<22} {per}{extra}", pct(&fig.overall));
    };
    for (name, fig) in &f.critics {
        line(name, fig);
    }
    line("majority class", &f.majority_class);
    if let Some(a) = &f.action_type_baseline {
        line("action type only", a);
    }
}

fn sft(a: TrainSftArgs, quiet: bool) -> Result<ExitCode> {
    let host = Host { quiet };
    let root = Path::new(recipe::DEFAULT_ROOT);
    let small = a.model.is_none();
    let base = match &a.model {
        Some(m) => m.clone(),
        None => recipe::default_base(root)?,
    };
    let default_data_used = a.data.is_none();
    let data_dir = match &a.data {
        Some(d) => d.clone(),
        None => recipe::default_data(root, &host, &recipe::RecipeScale::full())?,
    };
    let benches = held_out_benches(a.bench.as_ref(), default_data_used, root, &host)?;
    let out = a.out.clone().unwrap_or_else(|| root.join("sft"));
    let defaults = recipe::sft_defaults(small);
    let config = SftConfig {
        lora: a.lora.config(a.lora_dropout),
        full: a.full || (defaults.full && !a.lora_adapters),
        learning_rate: a.lr.unwrap_or(defaults.learning_rate),
        epochs: a.epochs,
        max_steps: a.max_steps.unwrap_or(defaults.max_steps),
        micro_batch: a.micro_batch,
        grad_accum: a.grad_accum,
        warmup_ratio: a.warmup_ratio,
        max_grad_norm: a.max_grad_norm,
        weight_decay: a.weight_decay,
        seed: a.seed,
        save_every: a.save_every,
        eval_every: a.eval_every.unwrap_or(defaults.eval_every),
        eval_samples: a.eval_samples.unwrap_or(defaults.eval_samples),
        eval_max_new_tokens: a.eval_max_new_tokens.unwrap_or(defaults.eval_max_new_tokens),
        cutoff_len: a.cutoff_len,
        max_samples: a.max_samples.unwrap_or(defaults.max_samples),
        min_pixels: a.min_pixels.unwrap_or(defaults.min_pixels),
        max_pixels: a.max_pixels.unwrap_or(defaults.max_pixels),
        dtype: a.dtype,
    };
    let files = trainer::native::data::resolve(&data_dir)?;
    let bar = StageBar::new(quiet);
    let job = SftJob {
        base: base.clone(),
        data: files,
        out: out.clone(),
        config: config.clone(),
        device: a.device.open()?,
        progress: &bar,
        font: envs::font(),
        crash_after_step: a.crash_after_step,
    };
    let summary = run_sft(&job)?;
    let tokens = ("max_new_tokens", config.eval_max_new_tokens.to_string());
    let untrained = recipe::local_critic(&base, &[("max_pixels", config.max_pixels.to_string()), tokens.clone()]);
    let trained = recipe::local_critic(&out, &[tokens]);
    let critics = recipe::stage_critics(&[("untrained", untrained), ("sft", trained)]);
    let figures = score_benches(&benches, &critics, &out, &data_dir, &host)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"summary": summary, "heldout": figures_json(&figures)}))?);
        return Ok(ExitCode::SUCCESS);
    }
    if summary.resumed_from > 0 {
        println!("resumed at step {} of {}", summary.resumed_from, summary.steps);
    }
    println!(
        "SFT: {} steps on {} samples, {} trainable parameters, {:.0} tokens/s ({:.0} of them trained), {:.1} s",
        summary.steps, summary.train_samples, summary.trainable_parameters, summary.sequence_tokens_per_second, summary.tokens_per_second, summary.seconds
    );
    let pct = |a: Option<f64>| a.map(|a| format!("{:.1}%", a * 100.0)).unwrap_or_else(|| "–".into());
    let fmt = |e: &Option<trainer::native::sft::Eval>| match e {
        Some(e) => format!(
            "loss {:.4}, accuracy {} ({} unreadable of {}; {} with forced verdicts)",
            e.loss,
            pct(e.accuracy),
            e.unreadable,
            e.samples,
            pct(e.forced_accuracy)
        ),
        None => "–".into(),
    };
    println!("validation before: {}; after: {}", fmt(&summary.first_eval), fmt(&summary.last_eval));
    for (title, f) in &figures {
        print_figures(title, f);
    }
    let what = if config.full { "full checkpoint" } else { "adapter (PEFT)" };
    println!(
        "\n{what} in {}, merged checkpoint in {}, metrics.jsonl and plots/ beside them; use it as `--critics local:{}`",
        out.display(),
        summary.merged.display(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn grpo(a: TrainGrpoArgs, quiet: bool) -> Result<ExitCode> {
    let host = Host { quiet };
    let root = Path::new(recipe::DEFAULT_ROOT);
    let defaults_chain = a.model.is_none();
    let model = a.model.clone().unwrap_or_else(|| root.join("sft").join("merged"));
    if !model.join("config.json").is_file() {
        bail!("{}: no checkpoint (run `precritic train sft` first, or give --model)", model.display());
    }
    let data_dir = a.data.clone().unwrap_or_else(|| root.join("data"));
    let files = trainer::native::data::resolve(&data_dir)?;
    let benches = held_out_benches(a.bench.as_ref(), defaults_chain && a.data.is_none(), root, &host)?;
    let out = a.out.clone().unwrap_or_else(|| root.join("grpo"));
    // The SFT run's image bounds and the model's size decide the defaults.
    let defaults = recipe::grpo_defaults(&recipe::probe_checkpoint(&model)?);
    let config = GrpoConfig {
        lora: a.lora.config(0.0),
        learning_rate: a.lr.unwrap_or(defaults.learning_rate),
        steps: a.steps.unwrap_or(defaults.steps),
        prompts_per_step: a.prompts_per_step.unwrap_or(defaults.prompts_per_step),
        group_size: a.group_size,
        temperature: a.temperature,
        top_p: a.top_p,
        max_new_tokens: a.max_new_tokens.unwrap_or(defaults.max_new_tokens),
        clip_low: a.clip_low,
        clip_high: a.clip_high,
        clip_dual: a.clip_dual,
        kl_coef: a.kl_coef,
        kl_estimator: a.kl_estimator,
        mini_batches: a.mini_batches,
        ppo_epochs: a.ppo_epochs,
        micro_batch: a.micro_batch,
        max_grad_norm: a.max_grad_norm,
        weights: a.weights.weights(),
        seed: a.seed,
        save_every: a.save_every,
        min_pixels: a.min_pixels.unwrap_or(defaults.min_pixels),
        max_pixels: a.max_pixels.unwrap_or(defaults.max_pixels),
        dtype: a.dtype,
    };
    let judge = match &a.judge {
        Some(spec) => Some((super::reward::polarity_judge(spec, &a.models, crate::runtime::get()?)?, spec.clone())),
        None => None,
    };
    let bar = StageBar::new(quiet);
    let job = GrpoJob {
        model: model.clone(),
        train: files.train,
        out: out.clone(),
        config: config.clone(),
        device: a.device.open()?,
        judge: judge.as_ref().map(|(j, s)| (j.as_ref(), s.clone())),
        progress: &bar,
        font: envs::font(),
    };
    let summary = run_grpo(&job)?;
    let tokens = [("max_new_tokens", config.max_new_tokens.to_string())];
    let critics = recipe::stage_critics(&[("sft", recipe::local_critic(&model, &tokens)), ("grpo", recipe::local_critic(&out, &tokens))]);
    let figures = score_benches(&benches, &critics, &out, &data_dir, &host)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"summary": summary, "heldout": figures_json(&figures)}))?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "CP-GRPO: {} steps ({} prompts x {} samples each), {:.1} s; mean reward {:.3} over the first quarter of steps, {:.3} over the last",
        summary.steps, config.prompts_per_step, config.group_size, summary.seconds, summary.reward_first_quarter, summary.reward_last_quarter
    );
    for (title, f) in &figures {
        print_figures(title, f);
    }
    println!("\nadapter (PEFT) in {}, merged checkpoint in {}; use it as `--critics local:{}`", out.display(), summary.merged.display(), out.display());
    Ok(ExitCode::SUCCESS)
}

fn merge(a: TrainMergeArgs) -> Result<ExitCode> {
    let files = critics::local::lora::AdapterFiles::read(&a.adapter)?;
    let base = match &a.base {
        Some(b) => b.clone(),
        None => PathBuf::from(files.base_model.clone().ok_or_else(|| anyhow!("{}: no base_model_name_or_path; give --base", a.adapter.display()))?),
    };
    let merged = critics::local::lora::merge_into_checkpoint(&base, &files, &a.out)?;
    let settings = a.adapter.join(critics::local::SETTINGS_FILE);
    if settings.is_file() {
        std::fs::copy(&settings, a.out.join(critics::local::SETTINGS_FILE))?;
    }
    println!("merged {merged} adapted projections of {} into {} (load it as local:{})", base.display(), a.out.display(), a.out.display());
    Ok(ExitCode::SUCCESS)
}
