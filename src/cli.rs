//! The command line's root: the subcommand tree and the flag groups several commands share
//! (model endpoints, real environments, bad-row handling). Each command's own flags sit beside it
//! in `commands/`; `commands` turns them into validated configs before any work starts.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

// Each command's own flags live beside the command; the tree is assembled here.
use crate::commands::bench::{BenchArgs, ReplayArgs};
use crate::commands::completions::{CompletionsArgs, ManArgs};
use crate::commands::env::EnvArgs;
use crate::commands::flywheel::FlywheelArgs;
use crate::commands::inspect::{CacheArgs, InspectArgs};
use crate::commands::merge::MergeArgs;
use crate::commands::perf::PerfArgs;
use crate::commands::reward::RewardArgs;
use crate::commands::run::RunArgs;
use crate::commands::synth::SynthArgs;
use crate::commands::train::TrainArgs;
use crate::commands::{RenderArgs, ReportArgs, TasksArgs};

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
    /// Join the shard directories of one run (`run --shard I/N`) into one run directory, whose
    /// report is the unsharded run's.
    Merge(MergeArgs),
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
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell), e.g.
    /// `precritic completions bash > ~/.local/share/bash-completion/completions/precritic`.
    Completions(CompletionsArgs),
    /// Print the man page, or write one per subcommand with `--out DIR`.
    Man(ManArgs),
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

/// What to do with a malformed row.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum OnBadRow {
    /// Stop with an error naming the file, line and field.
    Error,
    /// Skip it, count it and report the reasons.
    Skip,
}
