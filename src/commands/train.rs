//! `precritic train`: engine exports, native LoRA SFT and CP-GRPO, and adapter merges.
//!
//! With no flags, `train sft` and then `train grpo` run the whole recipe on the embedded default:
//! the tiny fixture Qwen2.5-VL (written to `train/base-tiny`), data synthesized from a simulator
//! run (`train/data`), a held-out simulator bench of other seeds (`train/heldout-bench`), and run
//! directories `train/sft` and `train/grpo`, each resumable by running the command again.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{anyhow, bail, Context, Result};
use candle_core::Device;
use clap::Parser;
use critics::bench::dataset::Bench;
use critics::bench::BadRowPolicy;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;
use trainer::native::grpo::{run_grpo, GrpoConfig, GrpoJob};
use trainer::native::sft::{run_sft, SftConfig, SftJob};
use trainer::native::Progress;

use crate::cli::{Cli, Command, EngineArg, LoraArgs, TrainArgs, TrainCommand, TrainExportArgs, TrainGrpoArgs, TrainMergeArgs, TrainSftArgs};
use crate::registry;

/// The tiny random Qwen2.5-VL of `critics/tests/data/qwen25vl_tiny` (made by
/// `scripts/qwen25vl_fixture.py`), embedded so the default needs no download.
const TINY_MODEL: [(&str, &[u8]); 5] = [
    ("config.json", include_bytes!("../../critics/tests/data/qwen25vl_tiny/config.json")),
    ("generation_config.json", include_bytes!("../../critics/tests/data/qwen25vl_tiny/generation_config.json")),
    ("model.safetensors", include_bytes!("../../critics/tests/data/qwen25vl_tiny/model.safetensors")),
    ("preprocessor_config.json", include_bytes!("../../critics/tests/data/qwen25vl_tiny/preprocessor_config.json")),
    ("tokenizer.json", include_bytes!("../../critics/tests/data/qwen25vl_tiny/tokenizer.json")),
];

/// Where the defaults live.
const DEFAULT_ROOT: &str = "train";
/// Image bound of the tiny default: 64 image tokens per screenshot, so a sample stays a few
/// thousand tokens for a 2-layer model on a laptop.
const TINY_MAX_PIXELS: u64 = 64 * 28 * 28;
/// Seeds of the held-out bench's simulator run: the default data's run uses 0, 1, 2.
const HELDOUT_SEEDS: &str = "100..103";

pub(crate) fn train(args: TrainArgs, quiet: bool) -> Result<ExitCode> {
    match args.command {
        TrainCommand::Export(a) => export(a),
        TrainCommand::Sft(a) => sft(*a, quiet),
        TrainCommand::Grpo(a) => grpo(*a, quiet),
        TrainCommand::Merge(a) => merge(a),
    }
}

fn export(a: TrainExportArgs) -> Result<ExitCode> {
    use trainer::export::Engine;
    let engine = match a.engine {
        EngineArg::EasyR1 => Engine::EasyR1,
        EngineArg::Verl => Engine::Verl,
        EngineArg::LlamaFactory => Engine::LlamaFactory,
        EngineArg::MsSwift => Engine::MsSwift,
    };
    let summary = trainer::export::export(engine, &a.data, &a.out)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let counts: Vec<String> = summary.samples.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!("{} export in {} ({}): {}; see its README.md", summary.engine, summary.out.display(), counts.join(", "), summary.files.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}

/// An indicatif bar for the trainer's stages.
struct TrainBar {
    bar: ProgressBar,
    quiet: bool,
}

impl TrainBar {
    fn new(quiet: bool) -> Self {
        TrainBar { bar: ProgressBar::with_draw_target(None, if quiet { ProgressDrawTarget::hidden() } else { ProgressDrawTarget::stderr() }), quiet }
    }
}

impl Progress for TrainBar {
    fn begin(&self, stage: &str, total: u64) {
        self.bar.reset();
        self.bar.set_length(total);
        if let Ok(style) = ProgressStyle::with_template("{prefix:>10} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}  eta {eta}") {
            self.bar.set_style(style.progress_chars("=> "));
        }
        self.bar.set_prefix(stage.to_string());
    }
    fn update(&self, done: u64, status: &str) {
        self.bar.set_position(done);
        self.bar.set_message(status.to_string());
    }
    fn end(&self) {
        self.bar.finish_and_clear();
    }
    fn note(&self, line: &str) {
        if !self.quiet {
            self.bar.suspend(|| eprintln!("{line}"));
        }
    }
}

fn device(name: &str) -> Result<Device> {
    match name {
        "cpu" => Ok(Device::Cpu),
        "cuda" => Device::new_cuda(0).map_err(|e| anyhow!("--device cuda: {e} (build with --features cuda)")),
        other => bail!("--device {other:?}: cpu or cuda"),
    }
}

fn targets(lora: &LoraArgs) -> Vec<String> {
    lora.lora_targets.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect()
}

/// Write the embedded tiny model into `root/base-tiny` (again if a file differs).
fn tiny_base(root: &Path) -> Result<PathBuf> {
    let dir = root.join("base-tiny");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    for (name, bytes) in TINY_MODEL {
        let path = dir.join(name);
        if std::fs::read(&path).ok().as_deref() != Some(bytes) {
            std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
        }
    }
    Ok(dir)
}

/// `root/data`: `precritic synth`'s default (a simulator run of seeds 0–2), made once.
fn default_data(root: &Path, quiet: bool) -> Result<PathBuf> {
    let dir = root.join("data");
    if dir.join("stats.json").is_file() {
        return Ok(dir);
    }
    let text = dir.display().to_string();
    let cli = Cli::try_parse_from(["precritic", "synth", "--out", text.as_str(), "--sim-seeds", "3"]).context("building the default synthesis")?;
    let Command::Synth(args) = cli.command else { bail!("building the default synthesis") };
    if !quiet {
        eprintln!("no --data: synthesizing training data from a simulator run into {text}");
    }
    super::synth::synth(args, true)?;
    Ok(dir)
}

/// `root/heldout-bench`: an OS-Critic-Bench-format bench from a simulator run of seeds the
/// default data never saw, made once.
fn default_bench(root: &Path, quiet: bool) -> Result<PathBuf> {
    let dir = root.join("heldout-bench");
    if dir.join("bench.json").is_file() {
        return Ok(dir);
    }
    let run_dir = root.join("heldout-run");
    let run_text = run_dir.display().to_string();
    let cli = Cli::try_parse_from(["precritic", "run", "--env", "sim", "--critics", "none", "--seeds", HELDOUT_SEEDS, "--run-dir", run_text.as_str()])
        .context("building the held-out simulator run")?;
    let Command::Run(args) = cli.command else { bail!("building the held-out simulator run") };
    if !quiet {
        eprintln!("making a held-out bench from a simulator run of seeds {HELDOUT_SEEDS} into {}", dir.display());
    }
    super::run::execute_run(&args, true)?;
    let opts = critics::bench::make::MakeOptions { out: dir.clone(), per_platform: 40, seed: 0, history_images: false };
    critics::bench::make::make(&run_dir, &opts, envs::scene_renderer)?;
    Ok(dir)
}

/// The held-out figures printed after training.
#[derive(Debug, Serialize)]
struct BenchFigures {
    bench: PathBuf,
    rows: usize,
    /// Accuracy per critic spec.
    accuracy: BTreeMap<String, f64>,
    /// Accuracy of always answering the bench's majority label.
    majority_class: f64,
    /// Accuracy of the training data's majority label per action type.
    action_type_baseline: Option<f64>,
}

/// The baseline that sees only the action type: the training split's majority label per type.
fn action_type_baseline(data: &Path, bench: &Bench) -> Option<f64> {
    let train = Bench::load(data, BadRowPolicy::Skip).ok()?;
    let mut votes: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut overall = (0usize, 0usize);
    for row in train.rows.iter().filter(|r| r.record.get("split").and_then(|s| s.as_str()) != Some("validation")) {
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
    let correct = bench
        .rows
        .iter()
        .filter(|r| {
            let (yes, no) = votes.get(&r.action_type().unwrap_or_default()).copied().unwrap_or(overall);
            (yes >= no) == r.gold
        })
        .count();
    Some(correct as f64 / bench.rows.len() as f64)
}

fn score_bench(bench_dir: &Path, specs: &[(String, String)], out: &Path, data: Option<&Path>, quiet: bool) -> Result<BenchFigures> {
    let bench = Bench::load(bench_dir, BadRowPolicy::Error)?;
    let rows = bench.rows.len();
    let positives = bench.rows.iter().filter(|r| r.gold).count();
    let majority_class = positives.max(rows - positives) as f64 / rows.max(1) as f64;
    let action_type = data.and_then(|d| action_type_baseline(d, &bench));
    let backends = registry::backends(None, true)?;
    let list: Vec<String> = specs.iter().map(|(_, s)| s.clone()).collect();
    let critics = registry::critics(&list.join(","), &backends)?;
    let (_, report) = super::bench::judge_and_score(bench, critics, out, 16, false, quiet)?;
    let mut accuracy = BTreeMap::new();
    for (name, spec) in specs {
        // The outputs name their critic by its spec in canonical form.
        let canonical = harness::Spec::parse(spec).map(|s| s.to_string()).unwrap_or_else(|_| spec.clone());
        if let Some(c) = report.critics.iter().find(|c| c.critic == canonical) {
            accuracy.insert(name.clone(), c.overall.metrics().accuracy);
        } else {
            bail!("no scores for {spec} in {}", out.display());
        }
    }
    Ok(BenchFigures { bench: bench_dir.to_path_buf(), rows, accuracy, majority_class, action_type_baseline: action_type })
}

fn print_figures(f: &BenchFigures) {
    println!("\nheld-out bench {} ({} rows):", f.bench.display(), f.rows);
    for (name, acc) in &f.accuracy {
        println!("  {name:<28} accuracy {:.1}%", acc * 100.0);
    }
    println!("  {:<28} accuracy {:.1}%", "majority class", f.majority_class * 100.0);
    if let Some(a) = f.action_type_baseline {
        println!("  {:<28} accuracy {:.1}%", "action type only", a * 100.0);
    }
}

fn sft(a: TrainSftArgs, quiet: bool) -> Result<ExitCode> {
    let root = Path::new(DEFAULT_ROOT);
    let tiny = a.model.is_none();
    let base = match &a.model {
        Some(m) => m.clone(),
        None => tiny_base(root)?,
    };
    let default_data_used = a.data.is_none();
    let data_dir = match &a.data {
        Some(d) => d.clone(),
        None => default_data(root, quiet)?,
    };
    let bench = match (&a.bench, default_data_used) {
        (Some(b), _) => Some(b.clone()),
        (None, true) => Some(default_bench(root, quiet)?),
        (None, false) => None,
    };
    let out = a.out.clone().unwrap_or_else(|| root.join("sft"));
    let defaults = SftConfig::default();
    let config = SftConfig {
        lora_r: a.lora.lora_r,
        lora_alpha: a.lora.lora_alpha,
        lora_dropout: a.lora_dropout,
        lora_targets: targets(&a.lora),
        // The tiny random model needs a larger step than a pretrained one to learn in minutes.
        learning_rate: a.lr.unwrap_or(if tiny { 1e-2 } else { defaults.learning_rate }),
        epochs: a.epochs,
        max_steps: a.max_steps.unwrap_or(if tiny { 40 } else { 0 }),
        micro_batch: a.micro_batch,
        grad_accum: a.grad_accum,
        warmup_ratio: a.warmup_ratio,
        max_grad_norm: a.max_grad_norm,
        weight_decay: a.weight_decay,
        seed: a.seed,
        save_every: a.save_every,
        eval_every: a.eval_every,
        eval_samples: a.eval_samples.unwrap_or(if tiny { 32 } else { defaults.eval_samples }),
        eval_max_new_tokens: a.eval_max_new_tokens.unwrap_or(defaults.eval_max_new_tokens),
        cutoff_len: a.cutoff_len,
        max_samples: a.max_samples.unwrap_or(0),
        min_pixels: a.min_pixels.unwrap_or(defaults.min_pixels),
        max_pixels: a.max_pixels.unwrap_or(if tiny { TINY_MAX_PIXELS } else { defaults.max_pixels }),
        dtype: a.dtype.clone(),
    };
    let files = trainer::native::data::resolve(&data_dir)?;
    let bar = TrainBar::new(quiet);
    let job = SftJob {
        base: base.clone(),
        data: files,
        out: out.clone(),
        config: config.clone(),
        device: device(&a.device)?,
        progress: &bar,
        font: envs::font(),
        crash_after_step: a.crash_after_step,
    };
    let summary = run_sft(&job)?;
    let figures = match &bench {
        Some(b) => {
            let n = config.eval_max_new_tokens;
            let untrained = format!("local:{}(max_pixels={},max_new_tokens={n})", base.display(), config.max_pixels);
            let trained = format!("local:{}(max_new_tokens={n})", out.display());
            let specs = vec![
                ("untrained".to_string(), untrained.clone()),
                ("sft".to_string(), trained.clone()),
                ("untrained, forced verdict".to_string(), untrained.replace(')', ",force_verdict=true)")),
                ("sft, forced verdict".to_string(), trained.replace(')', ",force_verdict=true)")),
            ];
            Some(score_bench(b, &specs, &out.join("heldout-bench-run"), Some(&data_dir), quiet)?)
        }
        None => None,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"summary": summary, "heldout": figures}))?);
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
    if let Some(f) = &figures {
        print_figures(f);
    }
    println!(
        "\nadapter (PEFT) in {}, merged checkpoint in {}, metrics.jsonl and plots/ beside them; use it as `--critics local:{}`",
        out.display(),
        summary.merged.display(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn grpo(a: TrainGrpoArgs, quiet: bool) -> Result<ExitCode> {
    let root = Path::new(DEFAULT_ROOT);
    let defaults_chain = a.model.is_none();
    let model = a.model.clone().unwrap_or_else(|| root.join("sft").join("merged"));
    if !model.join("config.json").is_file() {
        bail!("{}: no checkpoint (run `precritic train sft` first, or give --model)", model.display());
    }
    let data_dir = a.data.clone().unwrap_or_else(|| root.join("data"));
    let files = trainer::native::data::resolve(&data_dir)?;
    let bench = match (&a.bench, defaults_chain && a.data.is_none()) {
        (Some(b), _) => Some(b.clone()),
        (None, true) => Some(default_bench(root, quiet)?),
        (None, false) => None,
    };
    let out = a.out.clone().unwrap_or_else(|| root.join("grpo"));
    // The SFT run's image bounds, unless given.
    let probe = critics::local::LocalModel::load(&model, candle_core::DType::F32, &Device::Cpu).map_err(|e| anyhow!("{}: {e}", model.display()))?;
    let tiny = probe.model.config.text.hidden_size <= 256;
    let defaults = GrpoConfig::default();
    let config = GrpoConfig {
        lora_r: a.lora.lora_r,
        lora_alpha: a.lora.lora_alpha,
        lora_targets: targets(&a.lora),
        learning_rate: a.lr.unwrap_or(if tiny { 1e-3 } else { defaults.learning_rate }),
        // The tiny default: a few minutes on a laptop.
        steps: a.steps.unwrap_or(if tiny { 8 } else { defaults.steps }),
        prompts_per_step: a.prompts_per_step.unwrap_or(if tiny { 1 } else { defaults.prompts_per_step }),
        group_size: a.group_size,
        temperature: a.temperature,
        top_p: a.top_p,
        max_new_tokens: a.max_new_tokens.unwrap_or(if tiny { 256 } else { defaults.max_new_tokens }),
        clip_low: a.clip_low,
        clip_high: a.clip_high,
        clip_dual: a.clip_dual,
        kl_coef: a.kl_coef,
        kl_estimator: a.kl_estimator.clone(),
        micro_batch: a.micro_batch,
        max_grad_norm: a.max_grad_norm,
        weights: (a.alpha, a.beta, a.gamma),
        seed: a.seed,
        save_every: a.save_every,
        min_pixels: a.min_pixels.unwrap_or(probe.min_pixels),
        max_pixels: a.max_pixels.unwrap_or(probe.max_pixels),
        dtype: a.dtype.clone(),
    };
    drop(probe);
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let judge = match &a.judge {
        Some(spec) => Some((super::reward::polarity_judge(spec, &a.models, runtime.handle().clone())?, spec.clone())),
        None => None,
    };
    let bar = TrainBar::new(quiet);
    let job = GrpoJob {
        model: model.clone(),
        train: files.train,
        out: out.clone(),
        config: config.clone(),
        device: device(&a.device)?,
        judge: judge.as_ref().map(|(j, s): &(Arc<dyn trainer::reward::PolarityJudge>, String)| (j.as_ref(), s.clone())),
        progress: &bar,
        font: envs::font(),
    };
    let summary = run_grpo(&job)?;
    let figures = match &bench {
        Some(b) => {
            let n = config.max_new_tokens;
            let specs = vec![
                ("sft".to_string(), format!("local:{}(max_new_tokens={n})", model.display())),
                ("grpo".to_string(), format!("local:{}(max_new_tokens={n})", out.display())),
                ("sft, forced verdict".to_string(), format!("local:{}(max_new_tokens={n},force_verdict=true)", model.display())),
                ("grpo, forced verdict".to_string(), format!("local:{}(max_new_tokens={n},force_verdict=true)", out.display())),
            ];
            Some(score_bench(b, &specs, &out.join("heldout-bench-run"), Some(&data_dir), quiet)?)
        }
        None => None,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"summary": summary, "heldout": figures}))?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "CP-GRPO: {} steps ({} prompts x {} samples each), {:.1} s; mean reward {:.3} over the first quarter of steps, {:.3} over the last",
        summary.steps, config.prompts_per_step, config.group_size, summary.seconds, summary.reward_first_quarter, summary.reward_last_quarter
    );
    if let Some(f) = &figures {
        print_figures(f);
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
