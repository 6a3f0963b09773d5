//! `precritic perf`: simulator and runner throughput, as ratios against the bare loop measured in
//! the same process.

use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use async_trait::async_trait;
use harness::precritic::{EpisodeObserver, EpisodeSetup, StepDecision};
use harness::rundir::{Manifest, RunDir, RunSettings, MANIFEST_FORMAT, MANIFEST_VERSION};
use harness::runner::{execute, Quiet, RunPlan};
use harness::{Attempt, ComponentError, EnvironmentProvider, LoopConfig};
use serde::Serialize;

use super::run::invocation;
use super::{parse_seeds, select_tasks};
use crate::cli::PerfArgs;

struct Discard;

#[async_trait]
impl EpisodeObserver for Discard {
    async fn attempt(&mut self, _step: usize, _attempt: &Attempt) -> Result<(), ComponentError> {
        Ok(())
    }
    async fn decision(&mut self, _decision: &StepDecision) -> Result<(), ComponentError> {
        Ok(())
    }
}

#[derive(Debug, Serialize)]
struct Measurement {
    name: String,
    steps: u64,
    seconds: f64,
    steps_per_second: f64,
    /// Time per step relative to the bare loop (1.0 = as fast).
    cost_ratio: f64,
}

#[derive(Debug, Serialize)]
struct PerfReport {
    episodes: usize,
    measurements: Vec<Measurement>,
    render_ms_per_screenshot: Vec<(String, f64)>,
}

async fn bare_loop(tasks: &[harness::TaskInfo], seeds: &[u64]) -> Result<u64> {
    let agent = agents::scripted::ScriptedAgent::new(Default::default());
    let critic = critics::baseline::NoCritic;
    let config = LoopConfig::default();
    let mut steps = 0;
    for t in tasks {
        for s in seeds {
            let mut env = envs::sim::SimEnvironment::default();
            let setup = EpisodeSetup { task: t, seed: *s, config: &config };
            let summary = harness::run_episode(&mut env, &agent, &critic, setup, &mut Discard).await.map_err(|e| anyhow::anyhow!("{e}"))?;
            steps += summary.steps as u64;
        }
    }
    Ok(steps)
}

async fn journaled(tasks: &[harness::TaskInfo], seeds: &[u64], sync: bool, dir: &std::path::Path) -> Result<u64> {
    let provider = Arc::new(envs::sim::SimProvider);
    let plan = RunPlan {
        environment: provider.clone(),
        tasks: tasks.to_vec(),
        seeds: seeds.to_vec(),
        agents: vec![Arc::new(agents::scripted::ScriptedAgent::new(Default::default()))],
        critics: vec![Arc::new(critics::baseline::NoCritic)],
        loop_config: LoopConfig::default(),
        jobs: 1,
        retry_errored: true,
        render_screenshots: false,
        sync_journal: sync,
    };
    let fresh = Manifest {
        format: MANIFEST_FORMAT.into(),
        format_version: MANIFEST_VERSION,
        created: chrono::Utc::now().to_rfc3339(),
        settings: RunSettings { environment: "sim".into(), loop_config: LoopConfig::default() },
        environment: provider.info(),
        tasks: vec![],
        seeds: vec![],
        agents: vec![],
        critics: vec![],
        invocations: vec![],
    };
    let (rd, manifest) = RunDir::open_or_create(dir, &fresh)?;
    let rd = Arc::new(rd);
    execute(&plan, rd.clone(), manifest, invocation(), Arc::new(Quiet)).await?;
    let report = harness::report::load(&rd, &harness::rundir::RunDir::open(dir)?.1)?;
    Ok(report.groups.iter().map(|g| g.steps).sum())
}

pub(crate) fn perf(args: PerfArgs) -> Result<ExitCode> {
    let tasks = select_tasks(envs::sim::tasks(), &args.tasks, None)?;
    let seeds = parse_seeds(&args.seeds)?;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let scratch = tempfile::tempdir().context("creating a scratch directory")?;

    let mut measurements = vec![];
    let t = Instant::now();
    let steps = rt.block_on(bare_loop(&tasks, &seeds))?;
    let base = t.elapsed().as_secs_f64();
    let base_per_step = base / steps.max(1) as f64;
    measurements.push(Measurement {
        name: "loop (sim + scripted + none, no journal)".into(),
        steps,
        seconds: base,
        steps_per_second: steps as f64 / base,
        cost_ratio: 1.0,
    });
    for (name, sync) in [("runner + journal, durability off", false), ("runner + journal, fsync before every action (the default)", true)] {
        let dir = scratch.path().join(if sync { "fsync" } else { "nosync" });
        let t = Instant::now();
        let steps = rt.block_on(journaled(&tasks, &seeds, sync, &dir))?;
        let secs = t.elapsed().as_secs_f64();
        measurements.push(Measurement {
            name: name.into(),
            steps,
            seconds: secs,
            steps_per_second: steps as f64 / secs,
            cost_ratio: (secs / steps.max(1) as f64) / base_per_step,
        });
    }
    // Rendering, per platform: the first screen of each task.
    let mut render = vec![];
    for platform in harness::Platform::ALL {
        let of_platform: Vec<&harness::TaskInfo> = tasks.iter().filter(|t| t.platform == platform).collect();
        if of_platform.is_empty() {
            continue;
        }
        let shots: Vec<harness::Screenshot> = rt.block_on(async {
            let mut v = vec![];
            for t in &of_platform {
                let mut env = envs::sim::SimEnvironment::default();
                if let Ok(obs) = harness::Environment::reset(&mut env, t, 0).await {
                    v.push(obs.screenshot);
                }
            }
            v
        });
        let t = Instant::now();
        for s in &shots {
            s.png().map_err(anyhow::Error::msg)?;
        }
        render.push((platform.to_string(), t.elapsed().as_secs_f64() * 1000.0 / shots.len().max(1) as f64));
    }
    let report = PerfReport { episodes: tasks.len() * seeds.len(), measurements, render_ms_per_screenshot: render };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{} episodes ({} tasks x {} seeds), one thread\n", report.episodes, tasks.len(), seeds.len());
    println!("| measurement | steps | seconds | steps/s | cost per step vs loop |\n|---|---:|---:|---:|---:|");
    for m in &report.measurements {
        println!("| {} | {} | {:.3} | {:.0} | {:.2}x |", m.name, m.steps, m.seconds, m.steps_per_second, m.cost_ratio);
    }
    println!("\n| rendering a screenshot to PNG | ms |\n|---|---:|");
    for (p, ms) in &report.render_ms_per_screenshot {
        println!("| {p} | {ms:.1} |");
    }
    Ok(ExitCode::SUCCESS)
}
