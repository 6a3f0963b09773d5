//! `precritic perf`: simulator and runner throughput, as ratios against the bare loop measured in
//! the same process (`harness::perf`), and the simulator's rendering cost.

use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use serde::Serialize;

use super::run::invocation;
use super::{parse_seeds, select_tasks};
use clap::{Args, Subcommand};

/// `perf fleet`: one coordinator against loopback servers at fleet scale.
#[derive(Debug, Subcommand)]
pub(crate) enum FleetCommand {
    /// Hundreds of concurrent OSWorld episodes against loopback VM and model servers (in another
    /// process): steps/s against Little's law, the coordinator's CPU per step, memory, sockets.
    Fleet(super::fleet::FleetArgs),
    /// The loopback servers `perf fleet` starts (internal).
    #[command(hide = true)]
    FleetServe(super::fleet::ServeArgs),
}

// ---- flags ----

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub(crate) struct PerfArgs {
    #[command(subcommand)]
    pub fleet: Option<FleetCommand>,
    /// Tasks to play (as for `run`).
    #[arg(long, default_value = "all")]
    pub tasks: String,
    /// Seeds to play (as for `run`).
    #[arg(long, default_value = "2")]
    pub seeds: String,
    /// Episodes at once for the concurrent journal measurements (a sync per durable point against
    /// group commit).
    #[arg(long, default_value_t = 256)]
    pub concurrent: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct PerfReport {
    episodes: usize,
    measurements: Vec<harness::perf::Measurement>,
    render_ms_per_screenshot: Vec<(String, f64)>,
}

pub(crate) fn perf(args: PerfArgs) -> Result<ExitCode> {
    match args.fleet {
        Some(FleetCommand::Fleet(a)) => return super::fleet::fleet(a),
        Some(FleetCommand::FleetServe(a)) => return super::fleet::serve(a),
        None => {}
    }
    let tasks = select_tasks(envs::sim::tasks(), &args.tasks, None)?;
    let seeds = parse_seeds(&args.seeds)?;
    let rt = crate::runtime::get()?;
    let scratch = tempfile::tempdir().context("creating a scratch directory")?;
    let new_environment = || Box::new(envs::sim::SimEnvironment::default()) as Box<dyn harness::Environment>;
    let subjects = harness::perf::Subjects {
        new_environment: &new_environment,
        provider: Arc::new(envs::sim::SimProvider),
        agent: Arc::new(agents::scripted::ScriptedAgent::new(Default::default())),
        critic: Arc::new(critics::baseline::NoCritic),
        tasks: &tasks,
        seeds: &seeds,
    };
    let measurements = rt.block_on(harness::perf::measure(&subjects, scratch.path(), &invocation(), args.concurrent))?;
    let render = rt.block_on(envs::sim::render_cost(&tasks)).map_err(|e| anyhow::anyhow!("{}", e.message))?;
    let report = PerfReport {
        episodes: tasks.len() * seeds.len(),
        measurements,
        render_ms_per_screenshot: render.into_iter().map(|(p, ms)| (p.to_string(), ms)).collect(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{} episodes ({} tasks x {} seeds)\n", report.episodes, tasks.len(), seeds.len());
    println!("| measurement | steps | seconds | steps/s | cost per step vs loop | syncs per step |\n|---|---:|---:|---:|---:|---:|");
    for m in &report.measurements {
        let syncs = m.syncs_per_step.map_or_else(|| "-".to_string(), |x| format!("{x:.3}"));
        println!("| {} | {} | {:.3} | {:.0} | {:.2}x | {syncs} |", m.name, m.steps, m.seconds, m.steps_per_second, m.cost_ratio);
    }
    println!("\n| rendering a screenshot to PNG | ms |\n|---|---:|");
    for (p, ms) in &report.render_ms_per_screenshot {
        println!("| {p} | {ms:.1} |");
    }
    Ok(ExitCode::SUCCESS)
}
