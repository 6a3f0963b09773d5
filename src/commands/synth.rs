//! `precritic synth`: critic training data from datasets and runs (the pipeline is
//! `trainer::synth`), and `--validate`: the samples of simulator runs checked against the
//! simulator's own labeler.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;
use critics::bench::BadRowPolicy;
use harness::{Action, Environment, TaskInfo};
use serde::Serialize;
use serde_json::Value;
use trainer::synth::annotate::TemplateAnnotator;
use trainer::synth::readers::SourceSpec;
use trainer::synth::transforms::Rates;
use trainer::synth::{synthesize, SynthOptions};

use crate::cli::{Cli, Command, OnBadRow, SynthArgs};
use crate::progress::StageBar;

fn default_out() -> PathBuf {
    let stamp = chrono::Utc::now().format("%Y%m%d-%H%M%S").to_string();
    let base = Path::new("synth").join(&stamp);
    if !base.exists() {
        return base;
    }
    (2..).map(|n| Path::new("synth").join(format!("{stamp}-{n}"))).find(|p| !p.exists()).unwrap_or(base)
}

/// `--rates OF=1,IESR=0.5,...` over the defaults.
fn parse_rates(s: &str, iel_per_step: usize) -> Result<Rates> {
    let mut rates = Rates { iel_per_step, ..Rates::default() };
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').with_context(|| format!("--rates: {part:?} is not TYPE=P"))?;
        let p: f64 = v.trim().parse().with_context(|| format!("--rates: {v:?} is not a number"))?;
        match k.trim().to_ascii_uppercase().as_str() {
            "OF" => rates.of = p,
            "IESR" => rates.iesr = p,
            "MTT" => rates.mtt = p,
            "IEL" => rates.iel = p,
            other => bail!("--rates: unknown type {other:?} (OF, IESR, MTT, IEL)"),
        }
    }
    if !(1..=4).contains(&rates.iel_per_step) {
        bail!("--iel-per-step must be 1 to 4 (one per cell of a 2x2 grid)");
    }
    Ok(rates)
}

/// The simulator run `synth` makes when no source is named.
fn default_sim_run(out: &Path, seeds: &str, quiet: bool) -> Result<PathBuf> {
    let dir = out.join("sim-run");
    let dir_text = dir.display().to_string();
    let cli = Cli::try_parse_from(["precritic", "run", "--env", "sim", "--critics", "none", "--seeds", seeds, "--run-dir", dir_text.as_str()])
        .context("building the default simulator run")?;
    let Command::Run(args) = cli.command else { bail!("building the default simulator run") };
    if !quiet {
        eprintln!("no --from: synthesizing from a simulator run ({dir_text}, scripted agent, seeds {seeds})");
    }
    let executed = super::run::execute_run(&args, quiet)?;
    if executed.report.run.errored > 0 {
        bail!("the simulator run in {dir_text} had errored episodes; re-run to retry them");
    }
    Ok(dir)
}

pub(crate) fn synth(args: SynthArgs, quiet: bool) -> Result<ExitCode> {
    if args.annotator != "template" {
        bail!("--annotator {:?}: only `template` is available in this version (model annotation through the model client is not built yet)", args.annotator);
    }
    let rates = parse_rates(&args.rates, args.iel_per_step)?;
    let out = args.out.clone().unwrap_or_else(default_out);
    let mut sources: Vec<SourceSpec> = args.from.iter().map(|s| SourceSpec::parse(s)).collect::<Result<_, _>>()?;
    if sources.is_empty() {
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        let run = default_sim_run(&out, &args.sim_seeds, quiet)?;
        sources.push(SourceSpec { kind: "run".into(), path: run, params: vec![] });
    }
    let opts = SynthOptions {
        sources,
        out: out.clone(),
        seed: args.seed,
        rates,
        max_per_type: args.max_per_type,
        iesr_radius: args.iesr_radius,
        validation_fraction: args.validation_fraction,
        allow_test_splits: args.allow_test_splits,
        on_bad_row: match args.on_bad_row {
            OnBadRow::Error => BadRowPolicy::Error,
            OnBadRow::Skip => BadRowPolicy::Skip,
        },
        dedup: !args.no_dedup,
        renderers: envs::scene_renderer,
    };
    let bar = StageBar::new(quiet);
    let summary = synthesize(&opts, &TemplateAnnotator, &bar);
    bar.finish();
    let summary = summary?;
    let validation = if args.validate { Some(validate(&out)?) } else { None };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"out": out, "stats": summary.stats, "validation": validation}))?);
    } else {
        print!("{}", trainer::synth::output::render_stats(&summary.stats));
        if let Some(v) = &validation {
            print!("\n{}", render_validation(v));
        }
        println!(
            "\nwritten to {}: mobile/desktop/web.jsonl + images/ (OS-Critic Bench layout), llamafactory_*.jsonl + dataset_info.json, swift_*.jsonl, stats.md",
            out.display()
        );
        if summary.resumed_trajectories > 0 {
            println!("(resumed: {} trajectories were already done)", summary.resumed_trajectories);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Agreement of one group of samples with the simulator's labeler.
#[derive(Debug, Default, Clone, Serialize)]
pub(crate) struct Agreement {
    /// Samples checked.
    pub samples: usize,
    /// Where the labeler's acceptable/unacceptable equals the sample's label.
    pub agree: usize,
    /// Of the negatives the labeler also rejects, how many it files under the same error type.
    pub same_error_type: usize,
    /// Share agreeing.
    pub rate: f64,
}

/// Per transform and per error type (`positive` for positives).
#[derive(Debug, Default, Clone, Serialize)]
pub(crate) struct Validation {
    pub by_transform: BTreeMap<String, Agreement>,
    pub by_error_type: BTreeMap<String, Agreement>,
    /// Rows without a simulator state to restore (other sources).
    pub not_restorable: usize,
    /// The first disagreements: where, which transform, and what the labeler said.
    pub disagreements: Vec<String>,
}

/// Restore every simulator sample's state (reset the task with its seed, execute the recorded
/// actions) and ask the simulator's labeler about the candidate.
pub(crate) fn validate(out: &Path) -> Result<Validation> {
    let tasks: BTreeMap<String, TaskInfo> = envs::sim::tasks().into_iter().map(|t| (t.id.clone(), t)).collect();
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let mut v = Validation::default();
    for (name, _) in critics::bench::dataset::DOMAIN_FILES {
        let path = out.join(name);
        let Ok(text) = std::fs::read_to_string(&path) else { continue };
        for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let row: Value = serde_json::from_str(line).with_context(|| format!("{}, line {}", path.display(), i + 1))?;
            let Some(restore) = row.get("restore").filter(|r| !r.is_null()) else {
                v.not_restorable += 1;
                continue;
            };
            let at = || format!("{}, line {}", path.display(), i + 1);
            let task_id = restore.get("task").and_then(Value::as_str).with_context(|| format!("{}: restore.task", at()))?;
            let Some(task) = tasks.get(task_id) else {
                v.not_restorable += 1;
                continue;
            };
            let seed = restore.get("seed").and_then(Value::as_u64).with_context(|| format!("{}: restore.seed", at()))?;
            let actions: Vec<Action> = serde_json::from_value(restore.get("actions").cloned().unwrap_or(Value::Array(vec![])))
                .with_context(|| format!("{}: restore.actions", at()))?;
            let candidate: Action =
                serde_json::from_value(restore.get("candidate").cloned().unwrap_or(Value::Null)).with_context(|| format!("{}: restore.candidate", at()))?;
            let label = runtime.block_on(async {
                let mut env = envs::sim::SimEnvironment::default();
                env.reset(task, seed).await?;
                for a in &actions {
                    env.step(a).await?;
                }
                Ok::<_, harness::ComponentError>(env.label(&candidate))
            })?;
            let Some(label) = label else { continue };
            let gold = row.get("pred_label").and_then(Value::as_bool).unwrap_or(false);
            let error = row.get("error_type").and_then(Value::as_str).unwrap_or("positive").to_string();
            let transform = row.get("transform").and_then(Value::as_str).unwrap_or("?").to_string();
            let same_type = !gold && !label.acceptable && label.error.map(|e| e.code()) == Some(error.as_str());
            if label.acceptable != gold && v.disagreements.len() < 50 {
                let verdict = if label.acceptable { "acceptable" } else { "unacceptable" };
                v.disagreements.push(format!("{} ({transform}): the labeler finds it {verdict}: {}", at(), label.reason));
            }
            for a in [v.by_transform.entry(transform).or_default(), v.by_error_type.entry(error).or_default()] {
                a.samples += 1;
                a.agree += usize::from(label.acceptable == gold);
                a.same_error_type += usize::from(same_type);
                a.rate = a.agree as f64 / a.samples as f64;
            }
        }
    }
    Ok(v)
}

fn render_validation(v: &Validation) -> String {
    let mut s = String::from("## Checked against the simulator's labeler\n\n| group | samples | labeler agrees | same error type |\n|---|---:|---:|---:|\n");
    for (title, map) in [("type", &v.by_error_type), ("transform", &v.by_transform)] {
        for (k, a) in map {
            s.push_str(&format!("| {title} {k} | {} | {:.1}% | {} |\n", a.samples, a.rate * 100.0, a.same_error_type));
        }
    }
    if v.not_restorable > 0 {
        s.push_str(&format!("\n{} rows come from sources the simulator cannot restore.\n", v.not_restorable));
    }
    s
}
