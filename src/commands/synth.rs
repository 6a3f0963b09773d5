//! `precritic synth`: critic training data from datasets and runs (the pipeline is
//! `trainer::synth`), and `--validate`: the samples of simulator runs checked against the
//! simulator's own labeler.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use critics::bench::BadRowPolicy;
use envs::sim::validate::Validation;
use trainer::synth::annotate::{Annotator, TemplateAnnotator};
use trainer::synth::critic_filter::CriticFilter;
use trainer::synth::elements::{ElementDetector, OmniParser};
use trainer::synth::model_annotator::ModelAnnotator;
use trainer::synth::readers::SourceSpec;
use trainer::synth::transforms::Rates;
use trainer::synth::{synthesize, Models, PositiveFilter, SynthOptions};

use crate::cli::ModelArgs;
use crate::cli::OnBadRow;
use crate::progress::StageBar;
use clap::Args;

// ---- flags ----

#[derive(Debug, Args)]
pub(crate) struct SynthArgs {
    /// A source, KIND:PATH[,key=value...] (repeatable): run:DIR, aitz:DIR, agentnet:FILE[,images=DIR],
    /// scalecua:FILE[,root=DIR,platform=mobile|desktop|web,split=test]. Default: a simulator run
    /// made for the purpose (see --sim-seeds).
    #[arg(long = "from", value_name = "KIND:PATH")]
    pub from: Vec<String>,
    /// Output directory; re-running the same command on it resumes (default: synth/<time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Fixes every draw (transforms, split, IESR donors).
    #[arg(long, default_value_t = trainer::synth::defaults::SEED)]
    pub seed: u64,
    /// Per-type probabilities over the defaults (OF=1,IESR=0.5,MTT=1,IEL=0.5), e.g. IESR=1,IEL=0.25;
    /// unnamed types keep theirs.
    #[arg(long, default_value = "")]
    pub rates: String,
    /// At most this many IEL candidates per step (one per 2x2 grid cell).
    #[arg(long, default_value_t = Rates::default().iel_per_step)]
    pub iel_per_step: usize,
    /// At most this many samples per transform (positives included).
    #[arg(long)]
    pub max_per_type: Option<usize>,
    /// Hamming radius (of 64 pHash bits) within which two screens are "highly similar" (IESR).
    #[arg(long, default_value_t = trainer::synth::defaults::IESR_RADIUS)]
    pub iesr_radius: u32,
    /// Share of episode groups held out for validation.
    #[arg(long, default_value_t = trainer::synth::defaults::VALIDATION_FRACTION)]
    pub validation_fraction: f64,
    /// Keep trajectories of test splits (OS-Critic Bench was built from them).
    #[arg(long)]
    pub allow_test_splits: bool,
    /// What to do with a malformed record.
    #[arg(long, value_enum, default_value = "error")]
    pub on_bad_row: OnBadRow,
    /// Keep samples identical to an earlier one.
    #[arg(long)]
    pub no_dedup: bool,
    /// Who writes rationales: `template` (deterministic, offline; the default) or a model spec
    /// (`gpt-4o`, `openai:MODEL@URL`, `os-oracle:URL`, ...); samples whose rationale's verdict
    /// disagrees with the label are dropped and counted.
    #[arg(long, default_value = "template")]
    pub annotator: String,
    /// Detect elements where a step has none with OmniParser V2 (`omniparser:URL`, its `/parse/`
    /// server); where a step has a metadata list, the detections it confirms (IoU > 0.7) feed IEL.
    #[arg(long, value_name = "omniparser:URL")]
    pub elements: Option<String>,
    /// Keep only the dataset's own positive steps this critic accepts (any critic spec, e.g.
    /// `gpt-4o`): the paper's GPT-based filtering of positives.
    #[arg(long, value_name = "SPEC")]
    pub positive_filter: Option<String>,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Seeds of the default simulator run (a count, list or range, as `run --seeds`).
    #[arg(long, default_value = "3")]
    pub sim_seeds: String,
    /// After writing, restore every simulator sample's state in the simulator and report how
    /// often its labeler agrees with the sample's label, per transform.
    #[arg(long)]
    pub validate: bool,
    /// Print the stats (and the validation) as JSON.
    #[arg(long)]
    pub json: bool,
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
    if !quiet {
        eprintln!("no --from: synthesizing from a simulator run ({}, scripted agent, seeds {seeds})", dir.display());
    }
    let executed = super::run::scripted_sim_run(&dir, super::parse_seeds(seeds)?, None, quiet)?;
    if executed.report.run.errored > 0 {
        bail!("the simulator run in {} had errored episodes; re-run to retry them", dir.display());
    }
    Ok(dir)
}

pub(crate) fn synth(args: SynthArgs, quiet: bool) -> Result<ExitCode> {
    let needs_models = args.annotator != "template" || args.positive_filter.is_some();
    let backends = if needs_models { Some(crate::registry::backends(args.models.config.as_deref(), args.models.no_cache)?) } else { None };
    let runtime = crate::runtime::get()?.handle().clone();
    let annotator: Box<dyn Annotator> = match (args.annotator.as_str(), &backends) {
        ("template", _) | (_, None) => Box::new(TemplateAnnotator),
        (spec, Some(b)) => Box::new(ModelAnnotator::new(spec, b, runtime.clone())?),
    };
    let filter = match (&args.positive_filter, &backends) {
        (Some(spec), Some(b)) => {
            let mut critics = crate::registry::critics(spec, b)?;
            if critics.len() != 1 {
                bail!("--positive-filter {spec:?}: name one critic");
            }
            Some(CriticFilter::new(spec, critics.remove(0), runtime.clone()))
        }
        _ => None,
    };
    let rates = parse_rates(&args.rates, args.iel_per_step)?;
    let out = args.out.clone().unwrap_or_else(|| super::timestamped_dir("synth"));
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
    let detector = match &args.elements {
        Some(spec) => Some(OmniParser::new(spec, runtime.clone())?),
        None => None,
    };
    let models = Models {
        annotator: annotator.as_ref(),
        positive_filter: filter.as_ref().map(|f| f as &dyn PositiveFilter),
        elements: detector.as_ref().map(|d| d as &dyn ElementDetector),
    };
    let summary = synthesize(&opts, models, &bar);
    bar.finish();
    let summary = summary?;
    let validation = if args.validate { Some(validate(&out)?) } else { None };
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({"out": out, "stats": summary.stats, "seconds": summary.seconds, "validation": validation}))?
        );
    } else {
        print!("{}", trainer::synth::output::render_stats(&summary.stats));
        if let Some(v) = &validation {
            print!("\n{}", render_validation(v));
        }
        println!(
            "\nwritten to {}: mobile/desktop/web.jsonl + images/ (OS-Critic Bench layout), llamafactory_*.jsonl + dataset_info.json, swift_*.jsonl, stats.md",
            out.display()
        );
        let t = &summary.seconds;
        println!(
            "time: measure {:.1} s (loading screenshots {:.1} s, hashing {:.1} s, over threads), synthesize {:.1} s (transforms {:.1} s, images {:.1} s, annotation {:.1} s), write {:.1} s",
            t.measure, t.measure_load, t.measure_hash, t.synthesize, t.synthesize_transforms, t.synthesize_images, t.synthesize_annotation, t.write
        );
        if let Some(spent) = annotator.spent() {
            println!("annotation: {spent}");
        }
        if summary.resumed_trajectories > 0 {
            println!("(resumed: {} trajectories were already done)", summary.resumed_trajectories);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Check the corpus in `out` against the simulator's labeler (`envs::sim::validate`).
fn validate(out: &Path) -> Result<Validation> {
    let files: Vec<&str> = critics::bench::dataset::DOMAIN_FILES.iter().map(|(name, _)| *name).collect();
    Ok(crate::runtime::get()?.block_on(envs::sim::validate::validate(out, &files))?)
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
