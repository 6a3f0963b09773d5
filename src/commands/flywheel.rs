//! `precritic flywheel [filter|report]`: judge agent runs, filter, export the agent's training
//! data. The prompt formats live here because they wire two crates: the agents' conversation
//! builders and the trainer's exporter.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use agents::common::{Segment, Turn};
use anyhow::{bail, Context, Result};
use harness::geometry::{smart_resize, ResizeParams};
use harness::replay::{replay as replay_run, ReplayOptions};
use harness::rundir::RunDir;
use harness::Size;
use trainer::flywheel::agent_data::{ChatSample, ExportOptions, ImageNamer, PromptFormat};
use trainer::flywheel::policy::Policy;
use trainer::flywheel::report::{render, Report};
use trainer::flywheel::{FlywheelError, Judge, JudgedAttempt, JudgedEpisode};

use super::bench::{cores, Bar};
use crate::cli::ModelArgs;
use crate::cli::RealEnvArgs;
use crate::registry;
use clap::{Args, Subcommand};

// ---- flags ----

#[derive(Debug, Args)]
pub(crate) struct FlywheelArgs {
    #[command(subcommand)]
    pub command: Option<FlywheelCommand>,
    /// (The default) output directory (default: flywheel/<time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// (The default) seeds of its simulator run (a count, list or range, as `run --seeds`).
    #[arg(long, default_value = "3")]
    pub sim_seeds: String,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Subcommand)]
pub(crate) enum FlywheelCommand {
    /// Judge the executed steps of finished runs and write the kept ones as the agent's training
    /// data (LLaMA-Factory ShareGPT, ms-swift JSONL, DPO pairs, configs) with a quality report.
    Filter(FlywheelFilterArgs),
    /// Print the report of a flywheel output directory.
    Report(FlywheelReportArgs),
    /// Have a model write diverse, feasible instructions for an environment's apps (a tasks
    /// JSONL for `run --tasks-file`); de-duplicated, resumable.
    Tasks(Box<FlywheelTasksArgs>),
}

#[derive(Debug, Args)]
pub(crate) struct FlywheelTasksArgs {
    /// The model that writes the tasks (`gpt-4o`, `openai:MODEL@URL`, ...).
    #[arg(long)]
    pub model: String,
    /// The environment whose apps the tasks are for.
    #[arg(long, default_value = "sim")]
    pub env: String,
    #[command(flatten)]
    pub real: RealEnvArgs,
    /// Only these apps (comma-separated; default: every app of the environment).
    #[arg(long)]
    pub apps: Option<String>,
    /// How many tasks in all.
    #[arg(short = 'n', long, default_value_t = 50)]
    pub count: usize,
    /// Tasks asked for per model call.
    #[arg(long, default_value_t = 10)]
    pub per_call: usize,
    /// The tasks JSONL; an existing file is continued, not overwritten.
    #[arg(long)]
    pub out: PathBuf,
    /// Varies the calls (part of each request's cache key).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sampling temperature.
    #[arg(long, default_value_t = 1.0)]
    pub temperature: f64,
    #[command(flatten)]
    pub models: ModelArgs,
}

#[derive(Debug, Args)]
pub(crate) struct FlywheelFilterArgs {
    /// Run directories (finished episodes are read; any environment).
    #[arg(required = true)]
    pub run_dirs: Vec<PathBuf>,
    /// Critic spec(s), comma-separated, that judge every recorded proposal afresh (through
    /// `replay`: same prompts, cache, concurrency; resumable). Default: the verdicts each run's
    /// online critic recorded.
    #[arg(long, alias = "critics")]
    pub critic: Option<String>,
    /// Filter policies, comma-separated: steps, all, share=X, cut, each optionally +success or
    /// +judged-success (the outcome critic judged the episode completed).
    #[arg(long, default_value = "steps")]
    pub policy: String,
    /// Outcome critic spec that judges each finished episode (the instruction, the actions, the
    /// last screens): what `+judged-success` policies read, and what scores instruction-only runs.
    /// Resumable (`RUN_DIR/outcomes/<critic>.jsonl`); see `run --outcome-critic`.
    #[arg(long, value_name = "SPEC")]
    pub outcome_critic: Option<String>,
    /// The agent prompt format of the exports (whatever agent rolled the runs out).
    #[arg(long, value_enum, default_value = "qwen2.5-vl")]
    pub format: AgentFormat,
    /// Write each kept sample this many times (the paper trained the filtered set for 2 epochs).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Output directory (default: flywheel/<time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Judgements at once (default: 8 per CPU core).
    #[arg(long, short = 'j')]
    pub jobs: Option<usize>,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// An agent prompt format for flywheel exports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum AgentFormat {
    /// UI-TARS-1.5's messages with its screenshot history.
    #[value(name = "ui-tars")]
    UiTars,
    /// The Qwen2.5-VL function-call agent's messages.
    #[value(name = "qwen2.5-vl")]
    Qwen,
}

#[derive(Debug, Args)]
pub(crate) struct FlywheelReportArgs {
    /// A flywheel output directory.
    pub out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// A conversation of the agents' builders, images as their stored paths.
fn chat_sample(turns: Vec<Turn<String>>) -> ChatSample {
    let mut sample = ChatSample::default();
    for t in turns {
        let mut text = String::new();
        for seg in t.content {
            match seg {
                Segment::Text(s) => text.push_str(&s),
                Segment::Image(path) => {
                    text.push_str("<image>");
                    sample.images.push(path);
                }
            }
        }
        sample.turns.push((t.role, text));
    }
    sample
}

fn screen(ep: &JudgedEpisode, i: usize) -> Size {
    let s = &ep.steps[i].screenshot;
    Size::new(s.width, s.height)
}

/// UI-TARS-1.5 (`agents::uitars`): its prompt, earlier responses with the last screenshots, and
/// its `Thought: … Action: …` answers. Rollouts of UI-TARS keep their raw responses; other
/// agents' actions are written in UI-TARS's action language.
struct UiTarsFormat {
    language: String,
    window: usize,
}

impl UiTarsFormat {
    fn response(&self, ep: &JudgedEpisode, i: usize, a: &JudgedAttempt) -> Result<String, FlywheelError> {
        if ep.cell.agent.starts_with("ui-tars") {
            return Ok(a.raw.clone());
        }
        agents::uitars::render_response(&a.action, a.thought.as_deref(), ep.platform, screen(ep, i)).map_err(FlywheelError::Unrepresentable)
    }
}

impl PromptFormat for UiTarsFormat {
    fn name(&self) -> &str {
        "ui-tars"
    }

    fn prompt(&self, ep: &JudgedEpisode, i: usize, image: &mut ImageNamer<'_>) -> Result<ChatSample, FlywheelError> {
        let responses: Vec<String> = (0..i).map(|j| self.response(ep, j, &ep.steps[j].executed)).collect::<Result<_, _>>()?;
        let history: Vec<(&str, Option<String>)> = responses
            .iter()
            .enumerate()
            .map(|(j, r)| (r.as_str(), agents::uitars::history_has_image(j, i, self.window).then(|| image(&ep.steps[j].screenshot))))
            .collect();
        let current = image(&ep.steps[i].screenshot);
        Ok(chat_sample(agents::uitars::conversation(ep.platform, &ep.instruction, &self.language, history, current, None)))
    }

    fn answer(&self, ep: &JudgedEpisode, i: usize, attempt: &JudgedAttempt) -> Result<String, FlywheelError> {
        self.response(ep, i, attempt)
    }

    fn image_bounds(&self) -> ResizeParams {
        agents::uitars::RESIZE
    }

    fn base_model(&self) -> &str {
        "ByteDance-Seed/UI-TARS-1.5-7B"
    }
}

/// The Qwen2.5-VL function-call agent (`agents::function_call`): system prompt with the tool,
/// the query and progress, the screenshot; answers as `<tool_call>` in the resized image's pixels.
struct QwenFormat;

impl PromptFormat for QwenFormat {
    fn name(&self) -> &str {
        "qwen2.5-vl"
    }

    fn prompt(&self, ep: &JudgedEpisode, i: usize, image: &mut ImageNamer<'_>) -> Result<ChatSample, FlywheelError> {
        let screen = screen(ep, i);
        let sent = smart_resize(screen, agents::function_call::IMAGE_BOUNDS).map_err(|e| FlywheelError::Usage(e.to_string()))?;
        let history: Vec<&harness::Action> = ep.steps[..i].iter().map(|s| &s.executed.action).collect();
        let current = image(&ep.steps[i].screenshot);
        Ok(chat_sample(agents::function_call::conversation(ep.platform, &ep.instruction, &history, screen, current, sent, None)))
    }

    fn answer(&self, ep: &JudgedEpisode, i: usize, attempt: &JudgedAttempt) -> Result<String, FlywheelError> {
        if ep.cell.agent.starts_with("qwen2.5-vl") {
            return Ok(attempt.raw.clone());
        }
        let screen = screen(ep, i);
        let sent = smart_resize(screen, agents::function_call::IMAGE_BOUNDS).map_err(|e| FlywheelError::Usage(e.to_string()))?;
        Ok(agents::function_call::render_answer(&attempt.action, screen, sent))
    }

    fn image_bounds(&self) -> ResizeParams {
        agents::function_call::IMAGE_BOUNDS
    }

    fn base_model(&self) -> &str {
        "Qwen/Qwen2.5-VL-7B-Instruct"
    }
}

/// What one filtering does.
struct FilterPlan<'a> {
    runs: Vec<PathBuf>,
    critics: Option<String>,
    outcome_critic: Option<String>,
    policies: Vec<Policy>,
    format: AgentFormat,
    repeat: usize,
    out: PathBuf,
    jobs: Option<usize>,
    models: &'a ModelArgs,
}

fn filter_runs(plan: &FilterPlan<'_>, quiet: bool) -> Result<Report> {
    // Every input is checked before anything is written.
    for run in &plan.runs {
        RunDir::open(run).with_context(|| format!("{} is not a run directory precritic can read", run.display()))?;
    }
    if plan.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let mut judges = Vec::new();
    match &plan.critics {
        None => judges.push(Judge::Recorded),
        Some(specs) => {
            let backends = registry::backends(plan.models.config.as_deref(), plan.models.no_cache)?;
            let critics = registry::critics(specs, &backends)?;
            let rt = crate::runtime::get()?;
            let jobs = plan.jobs.unwrap_or(8 * cores());
            for critic in critics {
                let spec = critic.info().spec;
                for run in &plan.runs {
                    let (dir, manifest) = RunDir::open(run)?;
                    let bar = Arc::new(Bar::new(quiet, &format!("proposals judged by {spec}")));
                    let s = rt.block_on(replay_run(
                        Arc::new(dir),
                        &manifest,
                        critic.clone(),
                        envs::scene_renderer,
                        &ReplayOptions { jobs, sync: true },
                        bar.clone(),
                    ));
                    bar.0.finish_and_clear();
                    let s = s?;
                    if s.failed > 0 {
                        bail!("{}: {} judgement(s) by {spec} failed after retries; re-running the same command retries them", run.display(), s.failed);
                    }
                }
                judges.push(Judge::Replayed { critic: spec });
            }
        }
    }
    let mut outcome_spec = None;
    if let Some(spec) = &plan.outcome_critic {
        let backends = registry::backends(plan.models.config.as_deref(), plan.models.no_cache)?;
        let critic = registry::outcome_critic(&harness::Spec::parse(spec)?, &backends)?;
        let jobs = plan.jobs.unwrap_or(8 * cores());
        for run in &plan.runs {
            let (dir, manifest) = RunDir::open(run)?;
            super::run::judge_outcomes(&Arc::new(dir), &manifest, std::slice::from_ref(&critic), jobs, None, quiet)?;
        }
        outcome_spec = Some(critic.info().spec);
    }
    let uitars = UiTarsFormat { language: "English".into(), window: 5 };
    let format: &dyn PromptFormat = match plan.format {
        AgentFormat::UiTars => &uitars,
        AgentFormat::Qwen => &QwenFormat,
    };
    let opts = ExportOptions { out: plan.out.clone(), format, repeat: plan.repeat, renderers: envs::scene_renderer };
    let report = trainer::flywheel::filter_into(&opts, &plan.runs, &judges, &plan.policies, outcome_spec.as_deref())?;
    Ok(report)
}

fn parse_policies(s: &str) -> Result<Vec<Policy>> {
    let policies: Vec<Policy> = s.split(',').filter(|p| !p.trim().is_empty()).map(|p| Policy::parse(p.trim())).collect::<Result<_, _>>()?;
    if policies.is_empty() {
        bail!("--policy: name at least one policy (steps, all, share=X, cut)");
    }
    Ok(policies)
}

fn print(report: &Report, out: &Path, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"out": out, "report": report}))?);
    } else {
        print!("{}", render(report));
        println!("\nWritten to {} (dataset_info.json for LLaMA-Factory; report.json).", out.display());
    }
    Ok(())
}

fn filter(args: FlywheelFilterArgs, quiet: bool) -> Result<ExitCode> {
    let out = args.out.clone().unwrap_or_else(|| super::timestamped_dir("flywheel"));
    let plan = FilterPlan {
        runs: args.run_dirs.clone(),
        critics: args.critic.clone(),
        outcome_critic: args.outcome_critic.clone(),
        policies: parse_policies(&args.policy)?,
        format: args.format,
        repeat: args.repeat,
        out: out.clone(),
        jobs: args.jobs,
        models: &args.models,
    };
    let report = filter_runs(&plan, quiet)?;
    print(&report, &out, args.json)?;
    Ok(ExitCode::SUCCESS)
}

fn report(args: FlywheelReportArgs) -> Result<ExitCode> {
    let path = args.out.join("report.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("{} is not a flywheel output (no report.json)", args.out.display()))?;
    let report: Report = serde_json::from_str(&text).with_context(|| format!("{}: not a flywheel report", path.display()))?;
    print(&report, &args.out, args.json)?;
    Ok(ExitCode::SUCCESS)
}

/// The embedded default: the scripted agent on the simulator without a critic, judged by `none`,
/// `rules` and `oracle`, filtered with `steps` and `all`, exported in the Qwen2.5-VL format.
fn default_flywheel(args: FlywheelArgs, quiet: bool) -> Result<ExitCode> {
    let out = args.out.clone().unwrap_or_else(|| super::timestamped_dir("flywheel"));
    let run_dir = out.join("sim-run");
    if !quiet {
        eprintln!("no subcommand: the flywheel on a simulator run ({}, scripted agent, no critic, seeds {})", run_dir.display(), args.sim_seeds);
    }
    let executed = super::run::scripted_sim_run(&run_dir, super::parse_seeds(&args.sim_seeds)?, None, quiet)?;
    if executed.report.run.errored > 0 {
        bail!("the simulator run in {} had errored episodes; re-run to retry them", run_dir.display());
    }
    let models = ModelArgs { config: None, no_cache: false };
    let plan = FilterPlan {
        runs: vec![run_dir],
        critics: Some("none,rules,oracle".into()),
        outcome_critic: None,
        policies: parse_policies("steps,all")?,
        format: AgentFormat::Qwen,
        repeat: 1,
        out: out.clone(),
        jobs: None,
        models: &models,
    };
    let report = filter_runs(&plan, quiet)?;
    print(&report, &out, args.json)?;
    Ok(ExitCode::SUCCESS)
}

/// `flywheel tasks`: flags to `trainer::flywheel::tasks::generate`.
fn generate_tasks(args: FlywheelTasksArgs, quiet: bool) -> Result<ExitCode> {
    use trainer::flywheel::tasks::{apps_of, generate, TaskGeneration, TaskModel};
    let tasks = registry::environment(&args.env, &args.real)?.provider.tasks();
    let wanted: Option<Vec<&str>> = args.apps.as_deref().map(|w| w.split(',').map(str::trim).filter(|a| !a.is_empty()).collect());
    let apps = apps_of(&tasks, wanted.as_deref(), &args.env)?;
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let model = TaskModel::new(&args.model, &backends, args.temperature)?;
    let job = TaskGeneration { env: args.env.clone(), out: args.out.clone(), count: args.count, per_call: args.per_call, seed: args.seed };
    let made = generate(&job, &apps, &tasks, &model, crate::runtime::get()?.handle())?;
    if !quiet {
        eprintln!("{made} tasks in {} ({} apps)", args.out.display(), apps.len());
    }
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn flywheel(args: FlywheelArgs, quiet: bool) -> Result<ExitCode> {
    match args.command {
        Some(FlywheelCommand::Filter(a)) => filter(a, quiet),
        Some(FlywheelCommand::Report(a)) => report(a),
        Some(FlywheelCommand::Tasks(a)) => generate_tasks(*a, quiet),
        None => default_flywheel(args, quiet),
    }
}
