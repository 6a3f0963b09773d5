//! `precritic flywheel [filter|report]`: judge agent runs, filter, export the agent's training
//! data. The prompt formats live here because they wire two crates: the agents' conversation
//! builders and the trainer's exporter.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use agents::common::{Segment, Turn};
use anyhow::{bail, Context, Result};
use clap::Parser;
use harness::geometry::{smart_resize, ResizeParams};
use harness::replay::{replay as replay_run, ReplayOptions};
use harness::rundir::RunDir;
use harness::Size;
use trainer::flywheel::export::{self, ChatSample, ExportOptions, ImageNamer, PromptFormat};
use trainer::flywheel::policy::Policy;
use trainer::flywheel::report::{render, Report};
use trainer::flywheel::{judged_episodes, FlywheelError, Judge, JudgedAttempt, JudgedEpisode};

use super::bench::{cores, runtime, Bar};
use crate::cli::{AgentFormat, Cli, Command, FlywheelArgs, FlywheelCommand, FlywheelFilterArgs, FlywheelReportArgs, FlywheelTasksArgs, ModelArgs};
use crate::registry;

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
            let rt = runtime(cores())?;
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
    let mut judged = Vec::new();
    for judge in &judges {
        let mut episodes = Vec::new();
        for run in &plan.runs {
            episodes.extend(judged_episodes(run, judge)?);
        }
        judged.push((judge, episodes));
    }
    let uitars = UiTarsFormat { language: "English".into(), window: 5 };
    let format: &dyn PromptFormat = match plan.format {
        AgentFormat::UiTars => &uitars,
        AgentFormat::Qwen => &QwenFormat,
    };
    std::fs::create_dir_all(&plan.out).with_context(|| format!("creating {}", plan.out.display()))?;
    let opts = ExportOptions { out: plan.out.clone(), format, repeat: plan.repeat, renderers: envs::scene_renderer };
    let mut filters = Vec::new();
    for (judge, episodes) in &judged {
        filters.extend(export::export(&opts, judge, &plan.policies, episodes)?);
    }
    let report = Report {
        precritic_version: env!("CARGO_PKG_VERSION").to_string(),
        runs: plan.runs.iter().map(|r| r.display().to_string()).collect(),
        format: format.name().to_string(),
        repeat: plan.repeat,
        filters,
    };
    let info = export::dataset_info(&judges, &plan.policies);
    harness::rundir::write_file_atomic(&plan.out.join("dataset_info.json"), format!("{}\n", serde_json::to_string_pretty(&info)?).as_bytes(), false)?;
    harness::rundir::write_file_atomic(&plan.out.join("report.json"), format!("{}\n", serde_json::to_string_pretty(&report)?).as_bytes(), false)?;
    harness::rundir::write_file_atomic(&plan.out.join("report.md"), render(&report).as_bytes(), false)?;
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
    let run_text = run_dir.display().to_string();
    let cli =
        Cli::try_parse_from(["precritic", "run", "--env", "sim", "--critics", "none", "--seeds", args.sim_seeds.as_str(), "--run-dir", run_text.as_str()])
            .context("building the default simulator run")?;
    let Command::Run(run_args) = cli.command else { bail!("building the default simulator run") };
    if !quiet {
        eprintln!("no subcommand: the flywheel on a simulator run ({run_text}, scripted agent, no critic, seeds {})", args.sim_seeds);
    }
    let executed = super::run::execute_run(&run_args, quiet)?;
    if executed.report.run.errored > 0 {
        bail!("the simulator run in {run_text} had errored episodes; re-run to retry them");
    }
    let models = ModelArgs { config: None, no_cache: false };
    let plan = FilterPlan {
        runs: vec![run_dir],
        critics: Some("none,rules,oracle".into()),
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

/// `flywheel tasks`: ask the model for tasks app by app, round-robin, until `--count` new ones
/// exist; each accepted task is appended at once, so a killed run continues where it stopped.
fn generate_tasks(args: FlywheelTasksArgs, quiet: bool) -> Result<ExitCode> {
    use harness::model::{ChatMessage, ChatRequest, Generation, Role};
    use trainer::flywheel::tasks::{parse_tasks, task_prompt, GeneratedTask, TaskSet};
    if args.per_call == 0 {
        bail!("--per-call must be at least 1");
    }
    let env = registry::environment(&args.env, &args.real)?.provider;
    let all = env.tasks();
    let mut apps: Vec<(String, harness::Platform)> = Vec::new();
    for t in &all {
        if !apps.iter().any(|(a, _)| *a == t.app) {
            apps.push((t.app.clone(), t.platform));
        }
    }
    if let Some(want) = &args.apps {
        let want: Vec<&str> = want.split(',').map(str::trim).filter(|a| !a.is_empty()).collect();
        for w in &want {
            if !apps.iter().any(|(a, _)| a.eq_ignore_ascii_case(w)) {
                let names: Vec<&str> = apps.iter().map(|(a, _)| a.as_str()).collect();
                bail!("--apps: {w:?} is not an app of {} (apps: {})", args.env, names.join(", "));
            }
        }
        apps.retain(|(a, _)| want.iter().any(|w| a.eq_ignore_ascii_case(w)));
    }
    let spec = harness::Spec::parse(&args.model).map_err(|e| anyhow::anyhow!("--model: {e}"))?;
    let Some((_, family, default_model, _, _)) = critics::api::KINDS.iter().find(|k| k.0 == spec.name) else {
        let names: Vec<&str> = critics::api::KINDS.iter().map(|k| k.0).collect();
        bail!("--model {:?}: a model spec: {}", args.model, names.join(", "));
    };
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let generation = Generation { temperature: Some(args.temperature), max_tokens: Some(2048), ..Generation::default() };
    let (endpoint, generation) =
        harness::model::backends::resolve(&spec, *family, *default_model, &backends.config, harness::model::ImagePolicy::NATIVE_PNG, generation)
            .map_err(|e| anyhow::anyhow!("--model: {e}"))?;

    // What exists: the environment's own task titles and the file's tasks.
    let mut existing: Vec<GeneratedTask> = Vec::new();
    if args.out.is_file() {
        let text = std::fs::read_to_string(&args.out).with_context(|| format!("reading {}", args.out.display()))?;
        for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            existing.push(serde_json::from_str(line).with_context(|| format!("{}, line {}: not a generated task", args.out.display(), i + 1))?);
        }
    }
    let mut seen = TaskSet::new(all.iter().map(|t| t.title.as_str()).chain(existing.iter().map(|t| t.instruction.as_str())));
    let rt = runtime(2)?;
    let log = harness::jsonl::AppendLog::open(&args.out, true, |_, _| Ok(()))?.0;
    let mut made = existing.len();
    let mut dry_rounds = 0;
    let mut round = 0usize;
    while made < args.count {
        let (app, platform) = &apps[round % apps.len()];
        let examples: Vec<String> = all.iter().filter(|t| t.app == *app).map(|t| t.title.clone()).collect();
        let mine: Vec<String> = existing.iter().filter(|t| t.app == *app).map(|t| t.instruction.clone()).collect();
        let prompt = task_prompt(platform.as_str(), app, &examples, &mine, args.per_call.min(args.count - made));
        let request = ChatRequest { messages: vec![ChatMessage::text(Role::User, prompt)], generation: generation.clone() };
        let key = format!("flywheel-tasks|{}|{}|{round}", args.seed, mine.len());
        let answer = rt.block_on(backends.client.chat(&endpoint, &request, &key)).map_err(|e| anyhow::anyhow!("the task model's call failed: {e}"))?;
        let mut added = 0;
        for instruction in parse_tasks(&answer.text) {
            if made >= args.count || !seen.insert(&instruction) {
                continue;
            }
            let n = existing.iter().filter(|t| t.app == *app).count();
            let task = GeneratedTask {
                id: format!("gen/{app}/{n}"),
                env: args.env.clone(),
                app: app.clone(),
                platform: platform.as_str().to_string(),
                instruction,
                model: args.model.clone(),
            };
            log.append(&task, true)?;
            existing.push(task);
            made += 1;
            added += 1;
        }
        // A model that keeps repeating itself stops the loop rather than spinning.
        dry_rounds = if added == 0 { dry_rounds + 1 } else { 0 };
        if dry_rounds >= 3 * apps.len().max(1) {
            bail!("the model gave no new task in {dry_rounds} calls in a row; {made} of {} written to {}", args.count, args.out.display());
        }
        round += 1;
    }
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
