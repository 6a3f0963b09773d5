//! `precritic bench run|score|make|perf` and `precritic replay`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use critics::bench::dataset::Bench;
use critics::bench::make::{make, MakeOptions};
use critics::bench::run::{RunObserver, RunOptions};
use critics::bench::score::{collect_paths, render_cal_acc, render_text, score, Fallback, ScoreOptions, ScoreReport};
use critics::bench::BadRowPolicy;
use harness::replay::{render_summary, replay as replay_run, ReplayObserver, ReplayOptions};
use harness::rundir::RunDir;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

use crate::cli::ModelArgs;
use crate::cli::OnBadRow;
use crate::registry;
use clap::{Args, Subcommand, ValueEnum};

// ---- flags ----

#[derive(Debug, Args)]
pub(crate) struct BenchArgs {
    #[command(subcommand)]
    pub command: BenchCommand,
}

/// How `bench score` prints.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub(crate) enum ScoreFormat {
    /// Tables per critic, breakdowns and comparisons.
    Text,
    /// Everything, as JSON.
    Json,
    /// Exactly what OS-Oracle's cal_acc.py prints (all inputs pooled).
    #[value(name = "cal-acc")]
    CalAcc,
    /// Exactly what GUI-Critic-R1's statistic.py prints, per output file (`--benchmark
    /// gui-critic-test`; a `# FILE` line before each when there are several).
    Statistic,
}

/// Which benchmark's outputs `bench score` reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum BenchmarkKind {
    /// OS-Critic Bench (OS-Oracle's output format, scored as cal_acc.py).
    #[value(name = "os-critic-bench")]
    OsCriticBench,
    /// GUI-Critic-Test (test.py's `*_output.jsonl`, scored as statistic.py).
    #[value(name = "gui-critic-test")]
    GuiCriticTest,
    /// AgentRewardBench (a judgments directory in the release layout, scored as
    /// score_judgments.py against `--annotations DIR`'s annotations.csv and splits.csv).
    #[value(name = "agent-reward-bench")]
    AgentRewardBench,
    /// CUARewardBench (the verdict files `bench run --data CHECKOUT` writes: ORM and PRM,
    /// precision / NPV / recall / specificity / OA / F1 by task type, model setting, length).
    #[value(name = "cua-reward-bench")]
    CuaRewardBench,
}

#[derive(Debug, Subcommand)]
pub(crate) enum BenchCommand {
    /// Judge every row of a benchmark with one or more critics, side by side, then score them.
    Run(BenchRunArgs),
    /// Score critic outputs (files, directories, globs) exactly as cal_acc.py, and more.
    Score(BenchScoreArgs),
    /// Make an OS-Critic-Bench-format benchmark from a run's labelled proposals.
    Make(BenchMakeArgs),
    /// Measure `bench score` on generated outputs, optionally against cal_acc.py on the same file.
    Perf(BenchPerfArgs),
    /// Write an HTML viewer of benchmark outputs: per row the screenshot with the action drawn,
    /// the critique, the verdict and the gold label.
    Report(BenchReportArgs),
}

#[derive(Debug, Args)]
pub(crate) struct BenchRunArgs {
    /// Benchmark directory (mobile.jsonl, desktop.jsonl, web.jsonl, images/); default: the
    /// simulator benchmark shipped in bench/sim.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Critic specs, comma-separated (default: none,rules,oracle on OS-Critic Bench; none on
    /// CUARewardBench, whose step verdicts need a step critic). GUI-Critic-Test rows carry their
    /// own prompt and take model specs (gpt-4o, os-oracle:URL, gui-critic-r1:URL, ...).
    #[arg(long, alias = "critic")]
    pub critics: Option<String>,
    /// CUARewardBench: outcome critic specs, comma-separated, for its outcome (ORM) verdicts
    /// (`self-report`, `gpt-4o`, `openai:MODEL@URL`, `local:PATH`; `screenshots=K`).
    #[arg(long, value_name = "SPECS")]
    pub outcome_critic: Option<String>,
    /// GUI-Critic-Test: the directory the rows' screenshot paths are relative to (its images are
    /// not in the release; supply your own copy).
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// Output directory; re-running the same command on it resumes (default: bench-runs/<time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Rows judged at once (default: 8 per CPU core; model calls are mostly waiting).
    #[arg(long, short = 'j')]
    pub jobs: Option<usize>,
    /// What to do with a malformed row.
    #[arg(long, value_enum, default_value = "error")]
    pub on_bad_row: OnBadRow,
    /// Count rows whose call failed as invalid-as-error in the scores.
    #[arg(long)]
    pub strict: bool,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Print the scores as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct BenchScoreArgs {
    /// Output files, directories (walked for *.jsonl) or glob patterns, as cal_acc.py --jsonl.
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Domain of rows without one: auto|filename (guess from the file name), desktop, mobile, web, unknown.
    #[arg(long, default_value = "auto")]
    pub fallback_domain: String,
    /// Count rows whose call failed (failed-rows.ndjson beside an output) as invalid-as-error.
    #[arg(long)]
    pub strict: bool,
    /// What to do with a malformed line.
    #[arg(long, value_enum, default_value = "error")]
    pub on_bad_row: OnBadRow,
    /// Bootstrap resamples for the intervals (0: none).
    #[arg(long, default_value_t = 2000)]
    pub bootstrap: u32,
    /// Bootstrap seed.
    #[arg(long, default_value_t = 20_251_218)]
    pub seed: u64,
    /// Parsing threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    pub format: ScoreFormat,
    /// The benchmark the outputs are of.
    #[arg(long, value_enum, default_value = "os-critic-bench")]
    pub benchmark: BenchmarkKind,
    /// AgentRewardBench: the directory with its annotations.csv and splits.csv.
    #[arg(long, value_name = "DIR")]
    pub annotations: Option<PathBuf>,
    /// AgentRewardBench: the split scored (test or dev).
    #[arg(long, default_value = "test")]
    pub split: String,
    /// AgentRewardBench: write metrics_<split>.csv and success_rates_<split>.csv here (default:
    /// print the metrics).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// GUI-Critic-Test: the model that judges suggestions without a `suggestion_score`, as
    /// statistic.py's (upstream qwen2.5-72b-instruct), e.g. `openai:qwen2.5-72b-instruct@URL`.
    #[arg(long, value_name = "SPEC")]
    pub judge: Option<String>,
    /// Same as --format json.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct BenchMakeArgs {
    /// The run directory whose recorded proposals become rows.
    #[arg(long)]
    pub from_run: PathBuf,
    /// The benchmark directory to write (new or empty).
    #[arg(long)]
    pub out: PathBuf,
    /// At most this many rows per platform (half correct, half mistakes).
    #[arg(long, default_value_t = 100)]
    pub per_platform: usize,
    /// Fixes which candidates are drawn.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write earlier steps' screens and list them in history_images (about twice the size).
    #[arg(long)]
    pub history_images: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct BenchPerfArgs {
    /// Output rows to generate and score.
    #[arg(long, default_value_t = 1_000_000)]
    pub rows: usize,
    /// Where to write the generated file (default: a temporary directory, deleted afterwards).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Also time this cal_acc.py (OS-Oracle's os-critic-bench/cal_acc.py) on the same file.
    #[arg(long)]
    pub cal_acc: Option<PathBuf>,
    /// The Python that runs cal_acc.py.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Parsing threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct ReplayArgs {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Critic spec(s), comma-separated: each re-judges every recorded proposal.
    #[arg(long, alias = "critics")]
    pub critic: String,
    /// Judgements at once (default: 8 per CPU core).
    #[arg(long, short = 'j')]
    pub jobs: Option<usize>,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Print the summaries as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct BenchReportArgs {
    /// `bench run` output directories, of any benchmark (OS-Critic Bench, GUI-Critic-Test,
    /// CUARewardBench, AgentRewardBench judgments). Each OS-Critic Bench one gets its HTML viewer;
    /// all of them together, one comparison table.
    #[arg(required = true)]
    pub outs: Vec<PathBuf>,
    /// AgentRewardBench: the directory with its annotations.csv and splits.csv.
    #[arg(long, value_name = "DIR")]
    pub annotations: Option<PathBuf>,
    /// AgentRewardBench: the split compared.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Print the comparison table as JSON.
    #[arg(long)]
    pub json: bool,
}

pub(crate) fn bench(args: BenchArgs, quiet: bool) -> Result<ExitCode> {
    match args.command {
        BenchCommand::Run(a) => bench_run(a, quiet),
        BenchCommand::Score(a) => bench_score(a),
        BenchCommand::Make(a) => bench_make(a),
        BenchCommand::Perf(a) => bench_perf(a, quiet),
        BenchCommand::Report(a) => bench_report(a),
    }
}

/// `bench report`: the viewer of each OS-Critic Bench output, and one table of every critic on
/// every benchmark given.
fn bench_report(args: BenchReportArgs) -> Result<ExitCode> {
    use critics::bench::table;
    let columns = table::read(&args.outs, &table::TableOptions { annotations: args.annotations.clone(), split: args.split.clone() })?;
    for col in columns.iter().filter(|c| c.benchmark == "OS-Critic Bench") {
        let s = critics::bench::report::write(&col.source)?;
        if !args.json {
            println!("{} rows; open {}", s.rows, s.page.display());
        }
    }
    let t = table::build(&columns);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&t)?);
    } else {
        println!("\n{}", table::render(&t));
    }
    Ok(ExitCode::SUCCESS)
}

/// The benchmark shipped with precritic: `bench/sim` under the working directory, else in the
/// source tree this binary was built from.
fn default_bench() -> Result<PathBuf> {
    let candidates = [PathBuf::from("bench/sim"), Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/sim")];
    candidates
        .into_iter()
        .find(|p| p.join("mobile.jsonl").exists())
        .context("no --data given and the shipped benchmark (bench/sim) is not here; pass --data DIR (an OS-Critic-Bench-format directory)")
}

fn policy(p: OnBadRow) -> BadRowPolicy {
    match p {
        OnBadRow::Error => BadRowPolicy::Error,
        OnBadRow::Skip => BadRowPolicy::Skip,
    }
}

pub(super) fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2)
}

pub(crate) struct Bar(pub(crate) ProgressBar);

impl Bar {
    pub(super) fn new(quiet: bool, what: &str) -> Bar {
        let bar = ProgressBar::with_draw_target(Some(0), if quiet { ProgressDrawTarget::hidden() } else { ProgressDrawTarget::stderr() });
        if let Ok(style) =
            ProgressStyle::with_template(&format!("{{spinner}} [{{elapsed_precise}}] {{bar:36}} {{pos}}/{{len}} {what}  {{per_sec}}  eta {{eta}}  {{msg}}"))
        {
            bar.set_style(style.progress_chars("=> "));
        }
        Bar(bar)
    }
}

impl RunObserver for Bar {
    fn planned(&self, total: usize, already_done: usize) {
        self.0.set_length(total as u64);
        self.0.set_position(already_done as u64);
        if already_done > 0 {
            self.0.println(format!("resuming: {already_done} of {total} judgements already done"));
        }
    }
    fn judged(&self, critic: &str, ok: bool) {
        self.0.inc(1);
        if !ok {
            self.0.println(format!("a call of {critic} failed (recorded in failed-rows.ndjson; re-run to retry)"));
        }
    }
}

impl ReplayObserver for Bar {
    fn planned(&self, total: usize, done: usize) {
        self.0.set_length(total as u64);
        self.0.set_position(done as u64);
    }
    fn judged(&self) {
        self.0.inc(1);
    }
}

fn bench_run(args: BenchRunArgs, quiet: bool) -> Result<ExitCode> {
    let data = match &args.data {
        Some(d) => d.clone(),
        None => default_bench()?,
    };
    if critics::bench::gui_critic::is_gui_critic_dir(&data) {
        return gui_critic_run(&args, &data, quiet);
    }
    if critics::bench::cua_reward::is_release(&data) {
        return cua_reward_run(&args, &data, quiet);
    }
    if critics::bench::agent_reward_run::is_release(&data) {
        return agent_reward_run(&args, &data, quiet);
    }
    if args.outcome_critic.is_some() {
        bail!("--outcome-critic judges trajectories: CUARewardBench (a checkout with data/annotations and data/trajectories), not {}", data.display());
    }
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let critics = registry::critics(args.critics.as_deref().unwrap_or("none,rules,oracle"), &backends)?;
    let bench = Bench::load(&data, policy(args.on_bad_row))?;
    if bench.rows.is_empty() {
        bail!("{}: no valid rows", data.display());
    }
    let counts = bench.counts();
    eprintln!(
        "{}: {} rows ({}){}",
        data.display(),
        bench.rows.len(),
        counts.iter().map(|(p, n)| format!("{p} {n}")).collect::<Vec<_>>().join(", "),
        if bench.skipped.is_empty() { String::new() } else { format!("; {} bad rows skipped", bench.skipped.len()) }
    );
    for s in &bench.skipped {
        eprintln!("  skipped: {}", s.reason);
    }
    let out = args.out.clone().unwrap_or_else(|| super::timestamped_dir("bench-runs"));
    let jobs = args.jobs.unwrap_or(8 * cores());
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let (summaries, report) = judge_and_score(bench, critics, &out, jobs, args.strict, quiet)?;
    let failed: usize = summaries.iter().map(|s| s.failed).sum();
    if args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            runs: &'a [critics::bench::run::CriticRunSummary],
            scores: &'a ScoreReport,
        }
        println!("{}", serde_json::to_string_pretty(&Out { runs: &summaries, scores: &report })?);
    } else {
        for s in &summaries {
            println!(
                "{:<28} {} rows: {} judged now, {} done before, {} failed -> {}",
                s.critic,
                s.rows,
                s.judged,
                s.already_done,
                s.failed,
                s.output.display()
            );
        }
        print!("{}", render_text(&report));
        println!("\noutputs in {} (score again with `precritic bench score {}`; upstream cal_acc.py reads them unchanged)", out.display(), out.display());
    }
    if failed > 0 {
        eprintln!("{failed} row(s) failed after retries; re-running the same command retries them");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// Judge every row of `bench` with `critics` into `out` (resumable) and score the outputs, with
/// a progress bar.
pub(crate) fn judge_and_score(
    bench: Bench,
    critics: Vec<Arc<dyn harness::Critic>>,
    out: &std::path::Path,
    jobs: usize,
    strict: bool,
    quiet: bool,
) -> Result<(Vec<critics::bench::run::CriticRunSummary>, ScoreReport)> {
    let opts = RunOptions { out: out.to_path_buf(), jobs, sync: true };
    let bar = Arc::new(Bar::new(quiet, "judgements"));
    let scored = crate::runtime::get()?.block_on(critics::bench::run::judge_and_score(
        Arc::new(bench),
        critics,
        &opts,
        bar.clone(),
        &ScoreOptions { strict, ..ScoreOptions::default() },
    ));
    bar.0.finish_and_clear();
    Ok(scored?)
}

fn score_options(args: &BenchScoreArgs) -> Result<ScoreOptions> {
    Ok(ScoreOptions {
        fallback: args.fallback_domain.parse::<Fallback>().map_err(|e| anyhow::anyhow!("--fallback-domain {e}"))?,
        strict: args.strict,
        on_bad_row: policy(args.on_bad_row),
        bootstrap: args.bootstrap,
        seed: args.seed,
        threads: args.threads.unwrap_or(0),
        ..ScoreOptions::default()
    })
}

fn bench_score(args: BenchScoreArgs) -> Result<ExitCode> {
    if args.benchmark == BenchmarkKind::GuiCriticTest {
        return gui_critic_score(&args);
    }
    if args.benchmark == BenchmarkKind::CuaRewardBench {
        return cua_reward_score(&args);
    }
    if args.benchmark == BenchmarkKind::AgentRewardBench {
        return agent_reward_score(&args);
    }
    if args.format == ScoreFormat::Statistic {
        bail!("--format statistic is GUI-Critic-R1's printout: add --benchmark gui-critic-test");
    }
    let opts = score_options(&args)?;
    let paths = collect_paths(&args.inputs)?;
    let report = score(&paths, &opts)?;
    let format = if args.json { ScoreFormat::Json } else { args.format };
    let mut stdout = std::io::stdout().lock();
    match format {
        ScoreFormat::Json => writeln!(stdout, "{}", serde_json::to_string_pretty(&report)?)?,
        ScoreFormat::CalAcc => write!(stdout, "{}", render_cal_acc(&report))?,
        ScoreFormat::Text => write!(stdout, "{}", render_text(&report))?,
        ScoreFormat::Statistic => unreachable!("refused above"),
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench run` on a CUARewardBench checkout: outcome verdicts by the outcome critics, step
/// verdicts on the annotated key steps by the step critics, then the scores.
fn cua_reward_run(args: &BenchRunArgs, data: &Path, quiet: bool) -> Result<ExitCode> {
    use critics::bench::cua_reward::{self, Judge};
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let mut judges = Vec::new();
    if let Some(list) = &args.outcome_critic {
        judges.extend(registry::outcome_critics(list, &backends)?.into_iter().map(Judge::Outcome));
    }
    if let Some(list) = &args.critics {
        judges.extend(registry::critics(list, &backends)?.into_iter().map(Judge::Step));
    }
    if judges.is_empty() {
        bail!("{}: CUARewardBench needs judges: --outcome-critic SPECS for its outcome verdicts, --critics SPECS for its step verdicts", data.display());
    }
    let file = cua_reward::annotation_file(data)?;
    let items = cua_reward::read_items(&file)?;
    let steps: usize = items.iter().map(|i| i.key_steps.len()).sum();
    eprintln!("{}: CUARewardBench, {} trajectories, {} annotated key steps", file.display(), items.len(), steps);
    let out = args.out.clone().unwrap_or_else(|| super::timestamped_dir("bench-runs"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let jobs = args.jobs.unwrap_or(8 * cores());
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let bar = Arc::new(Bar::new(quiet, "verdicts"));
    let summaries = crate::runtime::get()?.block_on(cua_reward::judge(data, Arc::new(items), &judges, &out, jobs, bar.clone()));
    bar.0.finish_and_clear();
    let summaries = summaries?;
    let mut scores = Vec::new();
    for s in &summaries {
        scores.extend(cua_reward::score_file(&s.output)?);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"runs": summaries, "scores": scores}))?);
    } else {
        for s in &summaries {
            println!("{:<28} {} judged now, {} done before, {} failed -> {}", s.critic, s.judged, s.already_done, s.failed, s.output.display());
        }
        println!();
        print!("{}", cua_reward::render(&scores));
        println!("outputs in {} (score again with `precritic bench score --benchmark cua-reward-bench {}`)", out.display(), out.display());
    }
    let failed: usize = summaries.iter().map(|s| s.failed).sum();
    if failed > 0 {
        eprintln!("{failed} verdict(s) failed after retries; re-running the same command retries them");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench run` on the AgentRewardBench release: its trajectories judged by outcome critics into
/// judgments in the release layout, which `bench score --benchmark agent-reward-bench` scores.
fn agent_reward_run(args: &BenchRunArgs, data: &Path, quiet: bool) -> Result<ExitCode> {
    use critics::bench::agent_reward_run as arb;
    let Some(list) = &args.outcome_critic else {
        bail!("{}: AgentRewardBench judges whole trajectories: name outcome critics with --outcome-critic SPECS", data.display())
    };
    if args.critics.is_some() {
        bail!("AgentRewardBench has no step labels: judge it with --outcome-critic, not --critics");
    }
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let critics = registry::outcome_critics(list, &backends)?;
    let trajectories = arb::find(data)?;
    if trajectories.is_empty() {
        bail!("{}: no trajectory under trajectories/cleaned/<benchmark>/<agent>/<experiment>/", data.display());
    }
    eprintln!("{}: AgentRewardBench, {} trajectories", data.display(), trajectories.len());
    let out = args.out.clone().unwrap_or_else(|| super::timestamped_dir("bench-runs"));
    let jobs = args.jobs.unwrap_or(8 * cores());
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let bar = Arc::new(Bar::new(quiet, "trajectories"));
    let summaries = crate::runtime::get()?.block_on(arb::judge(data, &trajectories, &critics, &out, jobs, bar.clone()));
    bar.0.finish_and_clear();
    let summaries = summaries?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summaries)?);
    } else {
        for s in &summaries {
            println!("{:<28} judge `{}`: {} judged now, {} done before, {} failed", s.critic, s.judge, s.judged, s.already_done, s.failed);
        }
        println!("judgments in {} (score them with `precritic bench score --benchmark agent-reward-bench {} --annotations DIR`)", out.display(), out.display());
    }
    let failed: usize = summaries.iter().map(|s| s.failed).sum();
    if failed > 0 {
        eprintln!("{failed} judgment(s) failed after retries; re-running the same command retries them");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench score --benchmark cua-reward-bench`: the verdict files of `bench run`, scored.
fn cua_reward_score(args: &BenchScoreArgs) -> Result<ExitCode> {
    let mut files = Vec::new();
    for input in &args.inputs {
        let p = PathBuf::from(input);
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(&p)
                .with_context(|| format!("reading {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    f.extension().is_some_and(|x| x == "jsonl")
                        && f.file_name().is_some_and(|n| n.to_string_lossy().starts_with("orm_") || n.to_string_lossy().starts_with("prm_"))
                })
                .collect();
            found.sort();
            files.extend(found);
        } else {
            files.push(p);
        }
    }
    if files.is_empty() {
        bail!("no CUARewardBench verdict files (orm_*.jsonl, prm_*.jsonl) in {}", args.inputs.join(", "));
    }
    let mut scores = Vec::new();
    for f in &files {
        scores.extend(critics::bench::cua_reward::score_file(f)?);
    }
    if args.json || args.format == ScoreFormat::Json {
        println!("{}", serde_json::to_string_pretty(&scores)?);
    } else {
        print!("{}", critics::bench::cua_reward::render(&scores));
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench run` on GUI-Critic-Test: its rows judged by model critics into test.py's outputs, then
/// scored as statistic.py scores them.
fn gui_critic_run(args: &BenchRunArgs, data: &Path, quiet: bool) -> Result<ExitCode> {
    use critics::bench::gui_critic::{self, Subset};
    use critics::bench::gui_critic_run::{run, RowModel, RowRunOptions};
    let rows = gui_critic::load(data)?;
    let Some(images) = &args.images else {
        bail!("{}: GUI-Critic-Test's screenshots are not in its release; give the directory its rows' image paths are under with --images DIR", data.display())
    };
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let Some(specs) = &args.critics else {
        bail!("GUI-Critic-Test rows carry their own prompt: name the models that answer them with --critics (gpt-4o, gui-critic-r1:URL, ...)")
    };
    let models = harness::Spec::parse_list(specs)?.iter().map(|s| RowModel::from_spec(s, &backends).map(Arc::new)).collect::<Result<Vec<_>, _>>()?;
    let out = args.out.clone().unwrap_or_else(|| super::timestamped_dir("bench-runs"));
    let jobs = args.jobs.unwrap_or(8 * cores());
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let count = |s: Subset| rows.iter().filter(|r| r.subset == s).count();
    eprintln!(
        "{}: GUI-Critic-Test, {} rows (GUI-I {}, GUI-S {}, GUI-W {})",
        data.display(),
        rows.len(),
        count(Subset::GuiI),
        count(Subset::GuiS),
        count(Subset::GuiW)
    );
    let opts = RowRunOptions { out: out.clone(), images: images.clone(), jobs };
    let bar = Arc::new(Bar::new(quiet, "judgements"));
    let summaries = crate::runtime::get()?.block_on(run(Arc::new(rows), models, &opts, bar.clone()));
    bar.0.finish_and_clear();
    let summaries = summaries?;
    let mut scores = Vec::new();
    for s in &summaries {
        for path in &s.outputs {
            scores.push(gui_critic::score_rows(path, &gui_critic::read_outputs(path)?));
        }
    }
    let failed: usize = summaries.iter().map(|s| s.failed).sum();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"runs": summaries, "scores": scores}))?);
    } else {
        for s in &summaries {
            println!("{:<28} {} judged now, {} done before, {} failed -> {}", s.critic, s.judged, s.already_done, s.failed, s.dir.display());
        }
        print!("{}", gui_critic::render_table(&scores));
        println!("\noutputs in {} (GUI-Critic-R1's statistic.py reads them unchanged; `precritic bench score --benchmark gui-critic-test` too)", out.display());
    }
    if failed > 0 {
        eprintln!("{failed} row(s) failed after retries; re-running the same command retries them");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench score --benchmark agent-reward-bench`: judgments scored as score_judgments.py does.
fn agent_reward_score(args: &BenchScoreArgs) -> Result<ExitCode> {
    let Some(annotations) = &args.annotations else { bail!("--benchmark agent-reward-bench needs --annotations DIR (its annotations.csv and splits.csv)") };
    let [judgments] = args.inputs.as_slice() else { bail!("give one judgments directory (<benchmark>/<model>/<judge>/<task_id>.json)") };
    let (metrics, rates) =
        critics::bench::agent_reward::score_dir(&annotations.join("annotations.csv"), &annotations.join("splits.csv"), Path::new(judgments), &args.split)?;
    match &args.out {
        Some(out) => {
            std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            let (m, r) = (out.join(format!("metrics_{}.csv", args.split)), out.join(format!("success_rates_{}.csv", args.split)));
            std::fs::write(&m, metrics).with_context(|| format!("writing {}", m.display()))?;
            std::fs::write(&r, rates).with_context(|| format!("writing {}", r.display()))?;
            println!("written: {}, {}", m.display(), r.display());
        }
        None => print!("{metrics}"),
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench score --benchmark gui-critic-test`: test.py outputs scored as statistic.py scores them.
fn gui_critic_score(args: &BenchScoreArgs) -> Result<ExitCode> {
    use critics::bench::gui_critic;
    let paths = collect_paths(&args.inputs)?;
    let judge = match &args.judge {
        Some(spec) => Some(gui_critic::SuggestionJudge::from_spec(&harness::Spec::parse(spec)?, &registry::backends(None, false)?)?),
        None => None,
    };
    let mut scores = Vec::new();
    for path in &paths {
        let mut rows = gui_critic::read_outputs(path)?;
        if let Some(judge) = &judge {
            crate::runtime::get()?.block_on(judge.score(path, &mut rows, 5))?;
        }
        scores.push(gui_critic::score_rows(path, &rows));
    }
    let format = if args.json { ScoreFormat::Json } else { args.format };
    let mut stdout = std::io::stdout().lock();
    match format {
        ScoreFormat::Json => writeln!(stdout, "{}", serde_json::to_string_pretty(&scores)?)?,
        ScoreFormat::Text => write!(stdout, "{}", gui_critic::render_table(&scores))?,
        ScoreFormat::Statistic => {
            for f in &scores {
                if scores.len() > 1 {
                    writeln!(stdout, "# {}", f.path.display())?;
                }
                if f.metrics.reference_fails {
                    eprintln!("{}: one class only among labels and predictions; statistic.py stops here with an error", f.path.display());
                    continue;
                }
                write!(stdout, "{}", gui_critic::render_statistic(&f.metrics, f.rows, f.suggestion_mean))?;
                if f.suggestion_mean.is_none() {
                    eprintln!(
                        "{}: {} rows have no suggestion_score, so no suggestion score is printed (--judge SPEC scores them)",
                        f.path.display(),
                        f.unjudged_suggestions
                    );
                }
            }
        }
        ScoreFormat::CalAcc => bail!("--format cal-acc is OS-Oracle's printout; GUI-Critic-Test's is --format statistic"),
    }
    Ok(ExitCode::SUCCESS)
}

fn bench_make(args: BenchMakeArgs) -> Result<ExitCode> {
    if args.per_platform < 2 {
        bail!("--per-platform must be at least 2 (one correct and one mistaken proposal)");
    }
    let opts = MakeOptions { out: args.out.clone(), per_platform: args.per_platform, seed: args.seed, history_images: args.history_images };
    let summary = make(&args.from_run, &opts, envs::scene_renderer)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{:<8} {:>10} {:>9}  negatives by error type", "platform", "candidates", "positives");
    for (p, rows) in &summary.platforms {
        let negs: Vec<String> = rows.negatives.iter().map(|(e, n)| format!("{e} {n}")).collect();
        println!("{p:<8} {:>10} {:>9}  {}", summary.candidates.get(p).copied().unwrap_or(0), rows.positives, negs.join(", "));
    }
    println!("{} images; benchmark written to {} (run it with `precritic bench run --data {}`)", summary.images, summary.out.display(), summary.out.display());
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn replay(args: ReplayArgs, quiet: bool) -> Result<ExitCode> {
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let critics = registry::critics(&args.critic, &backends)?;
    let (dir, manifest) = RunDir::open(&args.run_dir)?;
    let dir = Arc::new(dir);
    let jobs = args.jobs.unwrap_or(8 * cores());
    let rt = crate::runtime::get()?;
    let mut summaries = Vec::new();
    let mut failed = 0;
    for critic in critics {
        let bar = Arc::new(Bar::new(quiet, "proposals"));
        let opts = ReplayOptions { jobs, sync: true };
        let s = rt.block_on(replay_run(dir.clone(), &manifest, critic, envs::scene_renderer, &opts, bar.clone()));
        bar.0.finish_and_clear();
        let s = s?;
        failed += s.failed;
        if !args.json {
            println!("{}", render_summary(&s));
        }
        summaries.push(s);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summaries)?);
    }
    if failed > 0 {
        eprintln!("{failed} judgement(s) failed after retries; re-running the same command retries them");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

fn bench_perf(args: BenchPerfArgs, quiet: bool) -> Result<ExitCode> {
    let tmp;
    let dir = match &args.dir {
        Some(d) => {
            std::fs::create_dir_all(d)?;
            d.clone()
        }
        None => {
            tmp = tempfile::tempdir()?;
            tmp.path().to_path_buf()
        }
    };
    let threads = args.threads.unwrap_or_else(cores);
    let upstream = args.cal_acc.as_ref().map(|script| critics::bench::perf::Upstream { python: args.python.clone(), script: script.clone() });
    let perf = critics::bench::perf::measure(args.rows, threads, &dir, upstream.as_ref(), &mut |m: &str| {
        if !quiet {
            eprintln!("{m}");
        }
    })?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&perf)?);
    } else {
        println!("{} rows ({:.1} MB) on {} thread(s)", perf.rows, perf.bytes as f64 / 1e6, threads);
        println!("precritic bench score: {:.2} s, {:.0} rows/s", perf.precritic_seconds, perf.precritic_rows_per_second);
        if let (Some(s), Some(r), Some(x)) = (perf.cal_acc_seconds, perf.cal_acc_rows_per_second, perf.speedup) {
            println!("cal_acc.py:            {s:.2} s, {r:.0} rows/s");
            println!("ratio: precritic is {x:.1}x faster; identical cal-acc output: {}", perf.identical_output.unwrap_or(false));
        }
    }
    Ok(ExitCode::SUCCESS)
}
