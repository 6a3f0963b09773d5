//! `precritic run`: the main job.

use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use harness::outcome::{OutcomeCritic, OutcomeOptions, OutcomeSummary};
use harness::rundir::{Invocation, Manifest, RunDir, RunSettings, MANIFEST_FORMAT, MANIFEST_VERSION};
use harness::runner::{execute, RunPlan};
use harness::{AllRejectedPolicy, CriticErrorPolicy, LoopConfig, SeedScheme, TaskInfo, UnparseableVerdictPolicy};

use super::{parse_seeds, select_tasks};

use crate::cli::{ModelArgs, RealEnvArgs};
use crate::progress::Bar;
use crate::registry;
use clap::{Args, ValueEnum};
use std::path::PathBuf;

// ---- flags ----

/// What to execute when every attempt of a step is rejected.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum AllRejected {
    /// Execute the last proposal (the paper's setting).
    Last,
    /// Execute the first proposal.
    First,
    /// Execute nothing and end the episode.
    Stop,
}

/// What a critique without a readable verdict means.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum OnUnparseable {
    /// Treat it as Yes.
    Accept,
    /// Treat it as No.
    Reject,
}

/// What a critic call that failed for good (after its retries) means.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum OnCriticError {
    /// The episode errors; re-running the command retries it.
    Error,
    /// Record the failure on the attempt and execute the proposal.
    Accept,
    /// Record the failure on the attempt and regenerate.
    Reject,
}

#[derive(Debug, Args)]
pub(crate) struct RunArgs {
    /// Environment spec.
    #[arg(long, default_value = "sim")]
    pub env: String,
    /// Agent specs, comma-separated (e.g. `scripted`, `scripted(iel=0.2, heed=0.5)`).
    #[arg(long, alias = "agents", default_value = "scripted")]
    pub agent: String,
    /// Critic specs, comma-separated; `none` is the no-critic baseline.
    #[arg(long, alias = "critic", default_value = "none,rules,oracle")]
    pub critics: String,
    /// Tasks: `all`, ids, or patterns with `*` (e.g. `contacts.*,shop.checkout`).
    #[arg(long, default_value = "all")]
    pub tasks: String,
    /// Instruction-only tasks from a JSONL file (`flywheel tasks` writes one: `id`, `app`,
    /// `platform`, `instruction` per line) instead of the environment's own tasks. Nothing checks
    /// them: their episodes are recorded as unscored (simulator apps, AndroidWorld apps).
    #[arg(long, value_name = "FILE", conflicts_with = "tasks")]
    pub tasks_file: Option<PathBuf>,
    /// Only tasks of these platforms (comma-separated: mobile, desktop, web).
    #[arg(long)]
    pub platform: Option<String>,
    /// Seeds: a count (`3` = 0, 1, 2), a list (`0,4,7`) or a range (`2..5`, `2..=5`).
    #[arg(long, default_value = "3")]
    pub seeds: String,
    /// Cells run at once (default: the number of CPU cores).
    #[arg(long, short = 'j')]
    pub jobs: Option<usize>,
    /// Run directory; re-running a command on the same directory resumes it.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Step budget per episode (default: each task's own budget).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Proposals per step (the paper uses 3).
    #[arg(long, default_value_t = 3)]
    pub max_attempts: usize,
    /// What to execute when every attempt of a step is rejected.
    #[arg(long, value_enum, default_value = "last")]
    pub all_rejected: AllRejected,
    /// What a critique without a readable verdict means.
    #[arg(long, value_enum, default_value = "accept")]
    pub on_unparseable_verdict: OnUnparseable,
    /// What a critic call that failed after its retries means: the episode errors (and a re-run
    /// retries it), or the failure is recorded on the attempt and the loop accepts or rejects.
    #[arg(long, value_enum, default_value = "error")]
    pub on_critic_error: OnCriticError,
    /// Seconds to wait after each executed action (OSWorld's sleep_after_execution).
    #[arg(long, default_value_t = 0.0)]
    pub sleep_after_action: f64,
    /// Do not re-run cells whose last try errored.
    #[arg(long)]
    pub no_retry_errored: bool,
    /// Render every screenshot to PNG during the run (simulator scenes are otherwise stored and
    /// rendered on demand by `precritic render`).
    #[arg(long)]
    pub render_screenshots: bool,
    /// Outcome critic specs, comma-separated, that judge every finished episode afterwards from
    /// the instruction, the actions and the last screens (`self-report`, `gpt-4o`,
    /// `openai:MODEL@URL`, `local:PATH`; `screenshots=K`, default 3). Unscored episodes
    /// (`--tasks-file`) get a judged outcome, reported apart from scores; scored ones compare the
    /// judge with the environment. Resumable: `RUN_DIR/outcomes/<critic>.jsonl`.
    #[arg(long, value_name = "SPECS")]
    pub outcome_critic: Option<String>,
    /// Run one shard of the plan: `I/N` (0 ≤ I < N), or `N` with the index from
    /// `JOB_COMPLETION_INDEX` (a Kubernetes Indexed Job). Cells go to shards by a stable hash of
    /// task, seed and critic, so N shards are disjoint and complete; give each its own --run-dir
    /// and join them with `precritic merge`.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    #[command(flatten)]
    pub limits: LimitArgs,
    #[command(flatten)]
    pub real: RealEnvArgs,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Limits the run polices itself with (each stop is recorded in the journal and the report, and a
/// re-run resumes).
#[derive(Debug, Args)]
pub(crate) struct LimitArgs {
    /// Wall-clock limit per episode, in seconds: a longer one ends as errored (and, when its time
    /// ran out waiting on the environment, that instance is abandoned and the episode re-run on
    /// another, as for a VM that died).
    #[arg(long, value_name = "SECS")]
    pub episode_timeout: Option<f64>,
    /// Wall-clock limit per environment call (reset, step, evaluate), in seconds: a call past it
    /// is abandoned, its VM or emulator leaves the pool, and the episode re-runs on another.
    #[arg(long, value_name = "SECS")]
    pub env_call_timeout: Option<f64>,
    /// Stop scheduling new episodes when more than this share of this invocation's ended
    /// episodes errored (0.5 = half), judged once --error-rate-min-episodes ended; running
    /// episodes finish.
    #[arg(long, value_name = "SHARE")]
    pub max_error_rate: Option<f64>,
    /// Ended episodes needed before --max-error-rate is judged.
    #[arg(long, value_name = "N", default_value_t = harness::limits::DEFAULT_ERROR_RATE_MIN_EPISODES)]
    pub error_rate_min_episodes: usize,
    /// Stop when everything the run directory spent (its tries' calls and its outcome critics'
    /// judgements, by the price table) reaches this many US dollars: nothing new is scheduled,
    /// running episodes are cut off at their next model call or step (they resume when the
    /// command is re-run with a higher cap), running judgements finish.
    #[arg(long, value_name = "USD")]
    pub max_cost: Option<f64>,
}

impl LimitArgs {
    pub(crate) fn limits(&self) -> Result<harness::limits::RunLimits> {
        let seconds = |flag: &str, v: Option<f64>| -> Result<Option<std::time::Duration>> {
            v.map(|s| {
                std::time::Duration::try_from_secs_f64(s)
                    .ok()
                    .filter(|d| !d.is_zero())
                    .with_context(|| format!("{flag} must be a positive number of seconds, not {s}"))
            })
            .transpose()
        };
        let limits = harness::limits::RunLimits {
            episode: seconds("--episode-timeout", self.episode_timeout)?,
            env_call: seconds("--env-call-timeout", self.env_call_timeout)?,
            max_error_rate: self.max_error_rate,
            error_rate_min_episodes: self.error_rate_min_episodes,
            max_cost_usd: self.max_cost,
        };
        limits.validate()?;
        Ok(limits)
    }
}

/// The precritic version and git revision, for manifests.
pub(crate) fn invocation() -> Invocation {
    Invocation {
        time: chrono::Utc::now().to_rfc3339(),
        command: std::env::args().collect(),
        precritic_version: env!("CARGO_PKG_VERSION").to_string(),
        git_revision: env!("PRECRITIC_GIT_REVISION").to_string(),
        cells_planned: 0,
        cells_skipped: 0,
    }
}

pub(crate) fn loop_config(args: &RunArgs) -> Result<LoopConfig> {
    if args.max_attempts == 0 {
        bail!("--max-attempts must be at least 1");
    }
    if args.max_steps == Some(0) {
        bail!("--max-steps must be at least 1");
    }
    if !(0.0..=3600.0).contains(&args.sleep_after_action) {
        bail!("--sleep-after-action must be between 0 and 3600 seconds");
    }
    Ok(LoopConfig {
        max_steps: args.max_steps,
        max_attempts: args.max_attempts,
        all_rejected: match args.all_rejected {
            AllRejected::Last => AllRejectedPolicy::ExecuteLast,
            AllRejected::First => AllRejectedPolicy::ExecuteFirst,
            AllRejected::Stop => AllRejectedPolicy::Stop,
        },
        unparseable_verdict: match args.on_unparseable_verdict {
            OnUnparseable::Accept => UnparseableVerdictPolicy::Accept,
            OnUnparseable::Reject => UnparseableVerdictPolicy::Reject,
        },
        on_critic_error: match args.on_critic_error {
            OnCriticError::Error => CriticErrorPolicy::Error,
            OnCriticError::Accept => CriticErrorPolicy::Accept,
            OnCriticError::Reject => CriticErrorPolicy::Reject,
        },
        sleep_after_action_ms: (args.sleep_after_action * 1000.0).round() as u64,
        seed_scheme: SeedScheme::default(),
    })
}

/// Plan, execute and report a run: everything `precritic run` does but print.
pub(crate) fn execute_run(args: &RunArgs, quiet: bool) -> Result<Executed> {
    // Stage two of argument handling: build and validate everything before any work.
    let built = registry::environment(&args.env, &args.real)?;
    let (env_spec, environment) = (built.spec, built.provider);
    if built.servers == Some(0) {
        bail!("`--env {}` needs its servers: give --osworld-url URL / --osworld-urls-file FILE (repeat the URL for a pool)", env_spec.name);
    }
    let tasks = match &args.tasks_file {
        Some(file) => instruction_tasks(file, &environment.tasks(), &env_spec.name, args.platform.as_deref())?,
        None => select_tasks(environment.tasks(), &args.tasks, args.platform.as_deref())?,
    };
    let seeds = parse_seeds(&args.seeds)?;
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let agents = registry::agents(&args.agent, &backends)?;
    let critics = registry::critics(&args.critics, &backends)?;
    let outcome_critics = match &args.outcome_critic {
        Some(list) => registry::outcome_critics(list, &backends)?,
        None => Vec::new(),
    };
    let loop_config = loop_config(args)?;
    let shard = match &args.shard {
        Some(s) => Some(harness::shard::Shard::parse(s, std::env::var("JOB_COMPLETION_INDEX").ok().as_deref()).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    // Real environments: one episode per server; the simulator: one per core.
    let jobs = args.jobs.unwrap_or(built.servers.unwrap_or(cores));
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let plan = RunPlan {
        environment,
        tasks,
        seeds,
        agents,
        critics,
        loop_config,
        jobs,
        retry_errored: !args.no_retry_errored,
        render_screenshots: args.render_screenshots,
        durability: harness::journal::Durability::GroupCommit,
        shard,
        limits: args.limits.limits()?,
    };
    let run_dir = args.run_dir.clone().unwrap_or_else(|| super::timestamped_dir("runs"));
    execute_plan(plan, &env_spec, &run_dir, &outcome_critics, quiet)
}

/// The scripted agent on every simulator task without a critic, one episode per (task, seed), into
/// `run_dir` (resumed when it exists): the trajectories that `synth` and `train` make their data
/// and held-out benches from. The same run as `precritic run --env sim --critics none --seeds
/// SEEDS --run-dir DIR`.
pub(crate) fn scripted_sim_run(run_dir: &Path, seeds: Vec<u64>, only_tasks: Option<&[String]>, quiet: bool) -> Result<Executed> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    scripted_sim_run_with(run_dir, seeds, only_tasks, &[harness::Spec::parse("none")?], cores, quiet)
}

/// [`scripted_sim_run`] with each of `critics` judging the agent's proposals, `jobs` episodes at
/// a time.
pub(crate) fn scripted_sim_run_with(
    run_dir: &Path,
    seeds: Vec<u64>,
    only_tasks: Option<&[String]>,
    critics: &[harness::Spec],
    jobs: usize,
    quiet: bool,
) -> Result<Executed> {
    let backends = registry::backends(None, true)?;
    let tasks = envs::sim::tasks().into_iter().filter(|t| only_tasks.is_none_or(|only| only.contains(&t.id))).collect();
    let plan = RunPlan {
        environment: Arc::new(envs::sim::SimProvider),
        tasks,
        seeds,
        agents: registry::agents("scripted", &backends)?,
        critics: critics.iter().map(|c| registry::critic(c, &backends)).collect::<Result<Vec<_>>>()?,
        loop_config: LoopConfig::default(),
        jobs,
        retry_errored: true,
        render_screenshots: false,
        durability: harness::journal::Durability::GroupCommit,
        shard: None,
        limits: harness::limits::RunLimits::default(),
    };
    execute_plan(plan, &harness::Spec::parse("sim")?, run_dir, &[], quiet)
}

/// Execute a validated plan into `run_dir`, then write its report, viewer and the environment's
/// own files.
fn execute_plan(plan: RunPlan, env_spec: &harness::Spec, run_dir: &Path, outcome_critics: &[Arc<dyn OutcomeCritic>], quiet: bool) -> Result<Executed> {
    plan.validate()?;
    let fresh = Manifest {
        format: MANIFEST_FORMAT.into(),
        format_version: MANIFEST_VERSION,
        created: chrono::Utc::now().to_rfc3339(),
        settings: RunSettings { environment: env_spec.to_string(), loop_config: plan.loop_config.clone(), shard: plan.shard },
        environment: plan.environment.info(),
        tasks: vec![],
        seeds: vec![],
        agents: vec![],
        critics: vec![],
        invocations: vec![],
    };
    let (dir, manifest) = RunDir::open_or_create(run_dir, &fresh).with_context(|| format!("opening run directory {}", run_dir.display()))?;
    let dir = Arc::new(dir);

    let runtime = crate::runtime::get()?;
    let bar = Arc::new(Bar::new(quiet));
    let outcome = runtime.block_on(execute(&plan, dir.clone(), manifest, invocation(), bar.clone()));
    bar.finish();
    let outcome = outcome?;
    if let Some(torn) = &outcome.recovered_torn_line {
        eprintln!("note: recovered a torn journal line left by a crash; it was saved to {}", torn.display());
    }

    let (_, manifest) = RunDir::open(dir.root())?;
    let jobs = plan.jobs.max(1) * 4;
    // A run stopped at its spending cap judges nothing more until a re-run raises it.
    let at_cap = matches!(outcome.stopped, Some(harness::journal::RunStop::Cost { .. }));
    let judging_stop = if at_cap { None } else { judge_outcomes(&dir, &manifest, outcome_critics, jobs, plan.limits.max_cost_usd, quiet)? };
    let report = harness::report::load(&dir, &manifest)?;
    harness::report::write(&dir, &report)?;
    // The viewer without rendering (scenes render on demand: `report --html` or `--serve`).
    let viewer = super::write_viewer(&dir, &manifest, &report, plan.render_screenshots)?;
    let extras = match envs::run_extras(&env_spec.name) {
        Some(hook) => hook(&dir, &manifest, &report)?,
        None => Vec::new(),
    };
    Ok(Executed { dir, report, outcome, judging_stop, viewer, extras })
}

/// Judge every finished episode of `dir` with each outcome critic (resuming what an earlier pass
/// judged) until the run directory's spend reaches `max_cost_usd`; a judgement whose call failed
/// after its retries fails the command, and the next invocation retries it. Returns the summary
/// of the pass the cap stopped, if it stopped one (the critics after it did not run).
pub(crate) fn judge_outcomes(
    dir: &Arc<RunDir>,
    manifest: &Manifest,
    critics: &[Arc<dyn OutcomeCritic>],
    jobs: usize,
    max_cost_usd: Option<f64>,
    quiet: bool,
) -> Result<Option<OutcomeSummary>> {
    let runtime = crate::runtime::get()?;
    for critic in critics {
        let bar = Arc::new(super::bench::Bar::new(quiet, "episodes judged"));
        let opts = OutcomeOptions { jobs, sync: true, max_cost_usd };
        let summary = runtime.block_on(harness::outcome::judge_run(dir.clone(), manifest, critic.clone(), envs::scene_renderer, &opts, bar.clone()));
        bar.0.finish_and_clear();
        let summary = summary?;
        if summary.stopped.is_some() {
            return Ok(Some(summary));
        }
        if summary.failed > 0 {
            bail!(
                "{}: {} outcome judgement(s) by {} failed after retries; re-running the same command retries them",
                dir.root().display(),
                summary.failed,
                summary.critic
            );
        }
    }
    Ok(None)
}

/// A run carried out, before anything is printed.
pub(crate) struct Executed {
    pub(crate) dir: Arc<RunDir>,
    pub(crate) report: harness::report::Report,
    outcome: harness::runner::RunOutcome,
    /// The outcome critic's pass `--max-cost` stopped, if one was.
    judging_stop: Option<OutcomeSummary>,
    viewer: harness::viewer::ViewerSummary,
    extras: Vec<String>,
}

pub(crate) fn run(args: RunArgs, quiet: bool) -> Result<ExitCode> {
    let Executed { dir, report, outcome, judging_stop, viewer, extras } = execute_run(&args, quiet)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!();
        print!("{}", harness::report::summary_table(&report));
        if report.groups.iter().any(|g| g.critic_privileged) {
            println!("Privileged critics read the simulator's step labels: an upper bound, not a deployable critic.");
        }
        println!(
            "\n{} cells ({} run now, {} already done) · run directory {} · report.md, report.csv, report.json, viewer/index.html",
            outcome.planned,
            outcome.finished + outcome.errored,
            outcome.skipped,
            dir.root().display()
        );
        for o in &report.outcomes {
            print!("\n{}", harness::outcome::render_summary(o));
        }
        for line in &extras {
            println!("{line}");
        }
        if viewer.missing > 0 {
            println!(
                "(the viewer's {} screenshots render with `precritic report {} --html`, or on request with `--serve`)",
                viewer.missing,
                dir.root().display()
            );
        }
    }
    if let Some(stop) = &outcome.stopped {
        eprintln!(
            "the run stopped at a limit: {stop}; {} episode(s) cut off, {} not started (re-running the same command{} resumes)",
            outcome.cut,
            outcome.unscheduled,
            if matches!(stop, harness::journal::RunStop::Cost { .. }) { " with a higher --max-cost" } else { "" }
        );
        return Ok(ExitCode::from(3));
    }
    if let Some(judged) = &judging_stop {
        if let Some(stop) = &judged.stopped {
            eprintln!(
                "the run stopped at a limit while `{}` judged its episodes: {stop}; {} episode(s) not judged yet (re-running the same command with a higher --max-cost judges them)",
                judged.critic, judged.unjudged
            );
            return Ok(ExitCode::from(3));
        }
    }
    let errored_now = report.run.errored;
    if errored_now > 0 {
        eprintln!("{errored_now} episode(s) errored; see report.md (re-running the same command retries them)");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// The instruction-only tasks of a `--tasks-file`: each line names an app of the environment and
/// an instruction; the budget is that app's largest task budget.
fn instruction_tasks(file: &Path, known: &[TaskInfo], env: &str, platform: Option<&str>) -> Result<Vec<TaskInfo>> {
    if !matches!(env, "sim" | "androidworld") {
        bail!("--tasks-file: instruction-only tasks run on the simulator and AndroidWorld, not on `{env}` (its tasks need their own checkers)");
    }
    let text = std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let platforms = super::parse_platforms(platform)?;
    let mut out: Vec<TaskInfo> = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let at = |field: &str| format!("{}, line {}, field `{field}`", file.display(), i + 1);
        let v: serde_json::Value = serde_json::from_str(line).with_context(|| format!("{}, line {}: not JSON", file.display(), i + 1))?;
        let text_of = |field: &str| -> Result<String> {
            v.get(field)
                .and_then(serde_json::Value::as_str)
                .map(str::to_string)
                .filter(|s| !s.trim().is_empty())
                .with_context(|| format!("{}: missing, or not a string", at(field)))
        };
        let (id, app, instruction) = (text_of("id")?, text_of("app")?, text_of("instruction")?);
        let of_app: Vec<&TaskInfo> = known.iter().filter(|t| t.app.eq_ignore_ascii_case(&app)).collect();
        let Some(first) = of_app.first() else {
            let mut apps: Vec<&str> = known.iter().map(|t| t.app.as_str()).collect();
            apps.dedup();
            bail!("{}: {env} has no app {app:?} (apps: {})", at("app"), apps.join(", "));
        };
        if let Some(p) = v.get("platform").and_then(serde_json::Value::as_str) {
            if p != first.platform.as_str() {
                bail!("{}: {app} is a {} app, not {p}", at("platform"), first.platform);
            }
        }
        if out.iter().any(|t| t.id == id) || known.iter().any(|t| t.id == id) {
            bail!("{}: the id {id:?} is used twice", at("id"));
        }
        if platforms.as_ref().is_some_and(|ps| !ps.contains(&first.platform)) {
            continue;
        }
        out.push(TaskInfo {
            id,
            platform: first.platform,
            app: first.app.clone(),
            title: instruction.clone(),
            max_steps: of_app.iter().filter_map(|t| t.max_steps).max(),
            instruction: Some(instruction),
        });
    }
    if out.is_empty() {
        bail!("--tasks-file {}: no task (with --platform {:?})", file.display(), platform.unwrap_or("any"));
    }
    Ok(out)
}
