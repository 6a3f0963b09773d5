//! Command-line flags (stage one: raw strings). `commands` turns them into validated plans before
//! any work starts.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// A harness for step-level pre-critics of GUI computer-use agents.
#[derive(Debug, Parser)]
#[command(name = "precritic", version, about, long_about = None, propagate_version = true)]
pub(crate) struct Cli {
    /// More log output (-v info, -vv debug); PRECRITIC_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// No progress bar and only errors in the log.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Run agents x critics over tasks and seeds through the pre-critic loop (the main job).
    Run(Box<RunArgs>),
    /// Synthesize critic training data (positives and OF/IESR/MTT/IEL negatives with rationales)
    /// from trajectory datasets and runs; with no --from, from a fresh simulator run.
    Synth(SynthArgs),
    /// The data flywheel: judge agent runs' steps with critics and filter them into the agent's
    /// SFT data and preference pairs; with no subcommand, the offline default on the simulator.
    Flywheel(FlywheelArgs),
    /// The CP-GRPO reward: a server the EasyR1 and verl plug-ins call, and scoring of a file.
    Reward(RewardArgs),
    /// Training: exports of a synthesized corpus for the engines that train 7B critics.
    Train(TrainArgs),
    /// Re-render the report of a run directory from its files alone.
    Report(ReportArgs),
    /// List the tasks an environment offers.
    Tasks(TasksArgs),
    /// List the environments, agents and critics precritic can build.
    Components,
    /// Render a run's stored scenes to PNG screenshots (simulator runs store scenes).
    Render(RenderArgs),
    /// Benchmark the simulator and the runner (steps per second, journaling cost).
    Perf(PerfArgs),
    /// OS-Critic Bench offline: judge rows with critics, score outputs (cal_acc.py parity), make
    /// benchmarks from runs, measure scoring speed.
    Bench(BenchArgs),
    /// Re-judge every proposal a finished run recorded with another critic (no environment).
    Replay(ReplayArgs),
    /// Debugging helpers for model backends: resize, parse, prompt.
    Inspect(InspectArgs),
    /// The response cache: stats, clear.
    Cache(CacheArgs),
    /// Real environments: a preflight check of servers, and installing OSWorld's sidecar.
    Env(EnvArgs),
}

#[derive(Debug, Args)]
pub(crate) struct EnvArgs {
    #[command(subcommand)]
    pub command: EnvCommand,
}

#[derive(Debug, Subcommand)]
pub(crate) enum EnvCommand {
    /// Say what works on the given servers (screenshot, action round trip, UI tree, sidecar,
    /// evaluation) before a paid run.
    Check(Box<EnvCheckArgs>),
    /// Install what an environment needs on this machine (OSWorld: desktop-env in a virtual
    /// environment, for the sidecar).
    Setup(EnvSetupArgs),
}

#[derive(Debug, Args)]
pub(crate) struct EnvCheckArgs {
    /// `osworld` or `androidworld`.
    #[arg(long)]
    pub env: String,
    /// The server(s) to check; the same as --osworld-url / --androidworld-url.
    #[arg(long = "url", value_name = "URL")]
    pub urls: Vec<String>,
    #[command(flatten)]
    pub real: RealEnvArgs,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct EnvSetupArgs {
    /// Which environment (only `osworld` needs an install).
    pub env: String,
    /// The virtual environment to create (default: precritic's cache directory).
    #[arg(long)]
    pub venv: Option<PathBuf>,
    /// The Python that creates it.
    #[arg(long, default_value = "python3")]
    pub python: PathBuf,
    /// The package to install.
    #[arg(long, default_value = "desktop-env==1.0.2")]
    pub package: String,
}

/// Flags of the real environments (`--env osworld`, `--env androidworld`).
#[derive(Debug, Args, Clone, Default)]
pub(crate) struct RealEnvArgs {
    /// An OSWorld VM server (`http://host:5000`); repeat it for a pool of VMs.
    #[arg(long = "osworld-url", value_name = "URL")]
    pub osworld_urls: Vec<String>,
    /// A file of OSWorld VM server URLs, one per line (`#` starts a comment).
    #[arg(long, value_name = "FILE")]
    pub osworld_urls_file: Option<PathBuf>,
    /// OSWorld's `evaluation_examples` directory.
    #[arg(long, default_value = "evaluation_examples")]
    pub osworld_examples: PathBuf,
    /// The meta file listing tasks by domain (default: EXAMPLES/test_all.json).
    #[arg(long, value_name = "FILE")]
    pub osworld_meta: Option<PathBuf>,
    /// OSWorld domains, comma-separated, or `all`.
    #[arg(long, default_value = "all")]
    pub osworld_domain: String,
    /// The Python with `desktop-env` for the sidecar (default: the one `precritic env setup
    /// osworld` made, when it exists). The VM password comes from OSWORLD_CLIENT_PASSWORD.
    #[arg(long, value_name = "PATH")]
    pub osworld_python: Option<PathBuf>,
    /// Seconds to wait after a task's setup before the first screenshot (OSWorld's runner: 60).
    #[arg(long, default_value_t = 60.0)]
    pub osworld_settle: f64,
    /// Seconds a WAIT without a time sleeps.
    #[arg(long, default_value_t = 2.0)]
    pub osworld_wait: f64,
    /// Do not read the accessibility tree (saves a call per step).
    #[arg(long)]
    pub osworld_no_a11y: bool,
    /// An AndroidWorld server (`http://localhost:5000`); repeat it for a pool.
    #[arg(long = "androidworld-url", value_name = "URL")]
    pub androidworld_urls: Vec<String>,
    /// AndroidWorld task family for the suite.
    #[arg(long, default_value = "android_world")]
    pub androidworld_family: String,
    /// Instances per AndroidWorld task (`n_task_combinations`).
    #[arg(long, default_value_t = 1)]
    pub androidworld_combinations: u32,
    /// The AndroidWorld suite's seed (its run.py: 30).
    #[arg(long, default_value_t = 30)]
    pub androidworld_seed: u64,
    /// AndroidWorld task metadata with complexities (default: the shipped copy).
    #[arg(long, value_name = "FILE")]
    pub androidworld_metadata: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub(crate) struct InspectArgs {
    #[command(subcommand)]
    pub command: InspectCommand,
}

/// Model output formats `inspect parse` reads.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ParseFormat {
    /// UI-TARS `Thought: / Action:` responses.
    #[value(name = "ui-tars")]
    UiTars,
    /// Qwen2.5-VL `<tool_call>` answers.
    #[value(name = "qwen2.5-vl")]
    Qwen,
}

#[derive(Debug, Subcommand)]
pub(crate) enum InspectCommand {
    /// What smart_resize makes of a size (defaults: OS-Oracle's critic bounds).
    Resize {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// Multiple both sides must have.
        #[arg(long, default_value_t = 28)]
        factor: u32,
        /// Lower bound on the area.
        #[arg(long)]
        min_pixels: Option<u64>,
        /// Upper bound on the area.
        #[arg(long)]
        max_pixels: Option<u64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Parse a model's output into the unified action and its screen-pixel target.
    Parse {
        /// The output format.
        #[arg(long, value_enum)]
        format: ParseFormat,
        /// Screen width in pixels.
        #[arg(long)]
        width: u32,
        /// Screen height in pixels.
        #[arg(long)]
        height: u32,
        /// Platform (mobile, desktop, web).
        #[arg(long, default_value = "desktop")]
        platform: String,
        /// The model's output.
        text: String,
    },
    /// Print the exact messages a critic would send on a simulator task's first screen.
    Prompt {
        /// Critic spec (e.g. `os-oracle:http://localhost:8000/v1`).
        #[arg(long)]
        critic: String,
        /// Simulator task id.
        #[arg(long, default_value = "contacts.add")]
        task: String,
        /// Seed of the variation.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The action to judge (tool-call JSON, screen pixels); default: the expert's.
        #[arg(long)]
        action: Option<String>,
        /// Model endpoints (default ./precritic.toml).
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

#[derive(Debug, Args)]
pub(crate) struct CacheArgs {
    /// Cache directory (default: $PRECRITIC_CACHE_DIR, else ~/.cache/precritic/responses).
    #[arg(long, global = true)]
    pub dir: Option<PathBuf>,
    #[command(subcommand)]
    pub command: CacheCommand,
}

#[derive(Debug, Subcommand)]
pub(crate) enum CacheCommand {
    /// How many responses are cached, and how much space they take.
    Stats {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Delete every cached response.
    Clear,
}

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
    #[command(flatten)]
    pub real: RealEnvArgs,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Where model endpoints come from, and the response cache.
#[derive(Debug, Args)]
pub(crate) struct ModelArgs {
    /// Model endpoints and prices (default: ./precritic.toml when it exists).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Do not read or write the response cache.
    #[arg(long)]
    pub no_cache: bool,
}

#[derive(Debug, Args)]
pub(crate) struct ReportArgs {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Print JSON instead of the Markdown summary.
    #[arg(long)]
    pub json: bool,
    /// Write the HTML viewer (viewer/index.html) with every screenshot it shows rendered.
    #[arg(long)]
    pub html: bool,
    /// Serve the run directory and its viewer on a loopback port (screenshots render on request).
    #[arg(long)]
    pub serve: bool,
    /// Port for --serve (0 picks a free one).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Address for --serve (loopback by default; `0.0.0.0` for every interface).
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: std::net::IpAddr,
    /// A host name --serve answers to besides its address (repeatable): what others type in the
    /// browser to reach it. Requests for any other name are refused (DNS rebinding).
    #[arg(long, value_name = "NAME")]
    pub allow_host: Vec<String>,
}

#[derive(Debug, Args)]
pub(crate) struct TasksArgs {
    /// Environment spec.
    #[arg(long, default_value = "sim")]
    pub env: String,
    #[command(flatten)]
    pub real: RealEnvArgs,
    /// Only tasks of these platforms.
    #[arg(long)]
    pub platform: Option<String>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct RenderArgs {
    /// The run directory.
    pub run_dir: PathBuf,
}

#[derive(Debug, Args)]
pub(crate) struct PerfArgs {
    /// Tasks to play (as for `run`).
    #[arg(long, default_value = "all")]
    pub tasks: String,
    /// Seeds to play (as for `run`).
    #[arg(long, default_value = "2")]
    pub seeds: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct BenchArgs {
    #[command(subcommand)]
    pub command: BenchCommand,
}

/// What to do with a malformed row.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum OnBadRow {
    /// Stop with an error naming the file, line and field.
    Error,
    /// Skip it, count it and report the reasons.
    Skip,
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
    /// Critic specs, comma-separated.
    #[arg(long, alias = "critic", default_value = "none,rules,oracle")]
    pub critics: String,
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
    /// A `bench run` output directory (its critics' critic_merged.jsonl files).
    pub out: PathBuf,
}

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
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Per-type probabilities, e.g. OF=1,IESR=0.5,MTT=1,IEL=0.5 (unnamed types keep theirs).
    #[arg(long, default_value = "OF=1,IESR=0.5,MTT=1,IEL=0.5")]
    pub rates: String,
    /// At most this many IEL candidates per step (one per 2x2 grid cell).
    #[arg(long, default_value_t = 2)]
    pub iel_per_step: usize,
    /// At most this many samples per transform (positives included).
    #[arg(long)]
    pub max_per_type: Option<usize>,
    /// Hamming radius (of 64 pHash bits) within which two screens are "highly similar" (IESR).
    #[arg(long, default_value_t = 8)]
    pub iesr_radius: u32,
    /// Share of episode groups held out for validation.
    #[arg(long, default_value_t = 0.05)]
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
    /// Filter policies, comma-separated: steps, all, share=X, cut, each optionally +success.
    #[arg(long, default_value = "steps")]
    pub policy: String,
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

#[derive(Debug, Args)]
pub(crate) struct RewardArgs {
    #[command(subcommand)]
    pub command: RewardCommand,
}

#[derive(Debug, Subcommand)]
pub(crate) enum RewardCommand {
    /// Serve the reward over HTTP: `POST /score` with {"items": [{"response", "label"}]}, health at
    /// `GET /`. Loopback unless --bind says otherwise.
    Serve(Box<RewardServeArgs>),
    /// Load-test a reward server (one started in this process unless --url names one): requests
    /// of --batch answers with bounded concurrency; throughput and latency percentiles, against
    /// scoring the same batches directly in this process.
    Bench(RewardBenchArgs),
}

#[derive(Debug, Args)]
pub(crate) struct RewardBenchArgs {
    /// A running server (default: one started here on a free loopback port).
    #[arg(long)]
    pub url: Option<String>,
    /// Requests to send.
    #[arg(long, default_value_t = 10_000)]
    pub requests: usize,
    /// Answers per request.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Requests in flight at once.
    #[arg(long, default_value_t = 16)]
    pub concurrency: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct RewardServeArgs {
    /// Port (report --serve uses 8765).
    #[arg(long, default_value_t = 8766)]
    pub port: u16,
    /// Address to bind (0.0.0.0 for Ray workers on other nodes).
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: std::net::IpAddr,
    /// More host names to answer to (a rebinding guard checks the Host header).
    #[arg(long = "allow-host")]
    pub allow_hosts: Vec<String>,
    /// α, the weight of accuracy.
    #[arg(long, default_value_t = 0.9)]
    pub alpha: f64,
    /// β, the weight of format.
    #[arg(long, default_value_t = 0.05)]
    pub beta: f64,
    /// γ, the weight of consistency.
    #[arg(long, default_value_t = 0.05)]
    pub gamma: f64,
    /// The model that decides rationales whose lexicon counts tie, by its Yes/No log-probabilities
    /// (the paper used Qwen3-8B: e.g. `qwen2.5-vl:http://gpu:8000/v1(model=Qwen/Qwen3-8B)`, any
    /// OpenAI-compatible endpoint with logprobs), or `qwen3-local:DIR` (a Qwen3 checkpoint run in
    /// candle on this machine). Without one, ties earn no consistency reward.
    #[arg(long, value_name = "SPEC")]
    pub judge: Option<String>,
    /// Most items in one request (more: 413).
    #[arg(long, default_value_t = 4096)]
    pub max_batch: usize,
    /// Requests scored at once; more wait.
    #[arg(long, default_value_t = 64)]
    pub concurrency: usize,
    #[command(flatten)]
    pub models: ModelArgs,
}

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
    /// LoRA SFT of a local Qwen2.5-VL critic in candle. With no flags: the tiny fixture model on
    /// data synthesized from a simulator run, scored on a held-out simulator bench.
    Sft(Box<TrainSftArgs>),
    /// CP-GRPO of a local Qwen2.5-VL critic in candle, from a merged SFT checkpoint. With no
    /// flags: continues `train sft`'s default run.
    Grpo(Box<TrainGrpoArgs>),
    /// Fold a PEFT LoRA adapter into its base: a full checkpoint `local:PATH` and transformers load.
    Merge(TrainMergeArgs),
}

/// LoRA settings shared by `train sft` and `train grpo`.
#[derive(Debug, Args)]
pub(crate) struct LoraArgs {
    /// LoRA rank.
    #[arg(long, default_value_t = 8)]
    pub lora_r: usize,
    /// LoRA alpha (scale alpha / r).
    #[arg(long, default_value_t = 16.0)]
    pub lora_alpha: f64,
    /// Decoder projections that get adapters (the vision tower stays frozen).
    #[arg(long, default_value = "q_proj,k_proj,v_proj,o_proj,gate_proj,up_proj,down_proj")]
    pub lora_targets: String,
}

#[derive(Debug, Args)]
pub(crate) struct TrainSftArgs {
    /// Base checkpoint directory (default: the tiny fixture model, written to train/base-tiny).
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
    /// LoRA dropout.
    #[arg(long, default_value_t = 0.0)]
    pub lora_dropout: f64,
    /// Peak learning rate (linear warm-up, cosine decay).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Passes over the data.
    #[arg(long, default_value_t = 1.0)]
    pub epochs: f64,
    /// Stop after this many optimizer steps (0: the epochs decide).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Sequences per forward pass.
    #[arg(long, default_value_t = 1)]
    pub micro_batch: usize,
    /// Forward passes per optimizer step.
    #[arg(long, default_value_t = 4)]
    pub grad_accum: usize,
    /// Share of steps warming up.
    #[arg(long, default_value_t = 0.1)]
    pub warmup_ratio: f64,
    /// Gradient-norm clip.
    #[arg(long, default_value_t = 1.0)]
    pub max_grad_norm: f64,
    /// AdamW weight decay.
    #[arg(long, default_value_t = 0.0)]
    pub weight_decay: f64,
    /// Checkpoint every N steps.
    #[arg(long, default_value_t = 50)]
    pub save_every: u64,
    /// Validate every N steps (0: at the start and the end only).
    #[arg(long, default_value_t = 0)]
    pub eval_every: u64,
    /// Validation samples (0: all).
    #[arg(long)]
    pub eval_samples: Option<usize>,
    /// Longest critique generated when measuring accuracy.
    #[arg(long)]
    pub eval_max_new_tokens: Option<usize>,
    /// LLaMA-Factory's cutoff_len.
    #[arg(long, default_value_t = 8192)]
    pub cutoff_len: usize,
    /// Use at most N training samples (0: all).
    #[arg(long)]
    pub max_samples: Option<usize>,
    /// Image bounds (default: OS-Oracle's 3136 / 2007040; the tiny default model uses 50176).
    #[arg(long)]
    pub min_pixels: Option<u64>,
    /// Image bounds.
    #[arg(long)]
    pub max_pixels: Option<u64>,
    /// Frozen weights' dtype: f32 or bf16 (adapters are f32).
    #[arg(long, default_value = "f32")]
    pub dtype: String,
    /// cpu or cuda (needs a `--features cuda` build).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Seed of data order, adapter initialisation and dropout.
    #[arg(long, default_value_t = 0)]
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
    /// Optimizer steps, one rollout each (default 20; 8 for the tiny default model).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Prompts per rollout (default 2; 1 for the tiny default model).
    #[arg(long)]
    pub prompts_per_step: Option<usize>,
    /// Responses per prompt (the paper's group size: 16).
    #[arg(long, default_value_t = 16)]
    pub group_size: usize,
    /// Rollout temperature.
    #[arg(long, default_value_t = 1.0)]
    pub temperature: f64,
    /// Rollout nucleus mass.
    #[arg(long, default_value_t = 1.0)]
    pub top_p: f64,
    /// Longest response.
    #[arg(long)]
    pub max_new_tokens: Option<usize>,
    /// Ratio clip, low side.
    #[arg(long, default_value_t = 0.2)]
    pub clip_low: f64,
    /// Ratio clip, high side.
    #[arg(long, default_value_t = 0.3)]
    pub clip_high: f64,
    /// Dual clip for negative advantages.
    #[arg(long, default_value_t = 3.0)]
    pub clip_dual: f64,
    /// KL coefficient (the paper: 3e-5).
    #[arg(long, default_value_t = 3e-5)]
    pub kl_coef: f64,
    /// KL estimator: low_var_kl, kl, abs, mse.
    #[arg(long, default_value = "low_var_kl")]
    pub kl_estimator: String,
    /// Sequences per forward/backward pass.
    #[arg(long, default_value_t = 4)]
    pub micro_batch: usize,
    /// Gradient-norm clip.
    #[arg(long, default_value_t = 1.0)]
    pub max_grad_norm: f64,
    /// Reward weight on accuracy.
    #[arg(long, default_value_t = 0.9)]
    pub alpha: f64,
    /// Reward weight on format.
    #[arg(long, default_value_t = 0.05)]
    pub beta: f64,
    /// Reward weight on consistency.
    #[arg(long, default_value_t = 0.05)]
    pub gamma: f64,
    /// Breaks consistency ties: an OpenAI-compatible model spec or `qwen3-local:DIR`.
    #[arg(long, value_name = "SPEC")]
    pub judge: Option<String>,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Checkpoint every N steps.
    #[arg(long, default_value_t = 10)]
    pub save_every: u64,
    /// Image bounds (default: the SFT run's, from the checkpoint's precritic.json).
    #[arg(long)]
    pub min_pixels: Option<u64>,
    /// Image bounds.
    #[arg(long)]
    pub max_pixels: Option<u64>,
    /// Frozen weights' dtype: f32 or bf16.
    #[arg(long, default_value = "f32")]
    pub dtype: String,
    /// cpu or cuda.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Seed of prompt order, initialisation and sampling.
    #[arg(long, default_value_t = 0)]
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
