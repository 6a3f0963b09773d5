//! Measuring the loop and the runner (`precritic perf`): the bare pre-critic loop with no
//! journal, then the runner with its journal without and with durability, one episode at a time
//! and many at once (a sync per durable point against group commit), each as steps per second,
//! as the cost per step relative to the bare loop measured in the same process, and as journal
//! syncs per step.
//! Whoever calls it supplies the components (the simulator, the scripted agent and `none` in
//! the binary), so this measures the harness's own overhead and nothing of theirs twice.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use async_trait::async_trait;
use serde::Serialize;

use crate::component::{ComponentError, TaskInfo};
use crate::error::Error;
use crate::journal::Durability;
use crate::precritic::{EpisodeObserver, EpisodeSetup, LoopConfig, StepDecision};
use crate::record::Attempt;
use crate::rundir::{Invocation, Manifest, RunDir, RunSettings, MANIFEST_FORMAT, MANIFEST_VERSION};
use crate::runner::{execute, Quiet, RunPlan};
use crate::traits::{Agent, Critic, Environment, EnvironmentProvider};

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

/// One measurement.
#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    /// What was measured.
    pub name: String,
    /// Executed steps.
    pub steps: u64,
    /// Wall time.
    pub seconds: f64,
    /// Steps per second.
    pub steps_per_second: f64,
    /// Time per step relative to the bare loop (1.0 = as fast).
    pub cost_ratio: f64,
    /// Journal `fdatasync` calls per step, for the journaled runs that sync.
    pub syncs_per_step: Option<f64>,
}

/// What to measure with.
#[allow(missing_debug_implementations)]
pub struct Subjects<'a> {
    /// Makes a fresh environment for the bare loop.
    pub new_environment: &'a dyn Fn() -> Box<dyn Environment>,
    /// The same environments as a provider, for the runner.
    pub provider: Arc<dyn EnvironmentProvider>,
    /// The agent.
    pub agent: Arc<dyn Agent>,
    /// The critic.
    pub critic: Arc<dyn Critic>,
    /// Tasks.
    pub tasks: &'a [TaskInfo],
    /// Seeds.
    pub seeds: &'a [u64],
}

async fn bare_loop(s: &Subjects<'_>) -> Result<u64, Error> {
    let config = LoopConfig::default();
    let mut steps = 0;
    for t in s.tasks {
        for seed in s.seeds {
            let mut env = (s.new_environment)();
            let setup = EpisodeSetup { task: t, seed: *seed, config: &config };
            let summary = crate::run_episode(env.as_mut(), s.agent.as_ref(), s.critic.as_ref(), setup, &mut Discard)
                .await
                .map_err(|e| Error::Plan(format!("the bare loop failed: {e}")))?;
            steps += summary.steps as u64;
        }
    }
    Ok(steps)
}

/// What a journaled run measured.
struct Journaled {
    steps: u64,
    syncs: u64,
}

async fn journaled(s: &Subjects<'_>, durability: Durability, jobs: usize, dir: &Path, invocation: Invocation) -> Result<Journaled, Error> {
    let plan = RunPlan {
        environment: s.provider.clone(),
        tasks: s.tasks.to_vec(),
        seeds: s.seeds.to_vec(),
        agents: vec![s.agent.clone()],
        critics: vec![s.critic.clone()],
        loop_config: LoopConfig::default(),
        jobs,
        retry_errored: true,
        render_screenshots: false,
        durability,
        limits: crate::limits::RunLimits::default(),
        shard: None,
    };
    let fresh = Manifest {
        format: MANIFEST_FORMAT.into(),
        format_version: MANIFEST_VERSION,
        created: chrono::Utc::now().to_rfc3339(),
        settings: RunSettings { environment: s.provider.info().spec, loop_config: LoopConfig::default(), shard: None },
        environment: s.provider.info(),
        tasks: vec![],
        seeds: vec![],
        agents: vec![],
        critics: vec![],
        invocations: vec![],
    };
    let (rd, manifest) = RunDir::open_or_create(dir, &fresh)?;
    let rd = Arc::new(rd);
    let outcome = execute(&plan, rd.clone(), manifest, invocation, Arc::new(Quiet)).await?;
    let report = crate::report::load(&rd, &RunDir::open(dir)?.1)?;
    Ok(Journaled { steps: report.groups.iter().map(|g| g.steps).sum(), syncs: outcome.journal_syncs })
}

/// The bare loop, then the runner without and with durability, one episode at a time, then
/// `concurrent` episodes at once with a sync per durable point against group commit — in scratch
/// directories under `scratch`; `invocation` is recorded in their manifests.
pub async fn measure(s: &Subjects<'_>, scratch: &Path, invocation: &Invocation, concurrent: usize) -> Result<Vec<Measurement>, Error> {
    let t = Instant::now();
    let steps = bare_loop(s).await?;
    let base = t.elapsed().as_secs_f64();
    let base_per_step = base / steps.max(1) as f64;
    let name = format!("loop ({} + {} + {}, no journal)", s.provider.info().spec, s.agent.info().spec, s.critic.info().spec);
    let mut out = vec![Measurement { name, steps, seconds: base, steps_per_second: steps as f64 / base, cost_ratio: 1.0, syncs_per_step: None }];
    let runs = [
        ("runner + journal, durability off".to_string(), Durability::Off, 1, "nosync"),
        ("runner + journal, fdatasync per durable point".to_string(), Durability::EachEvent, 1, "fsync"),
        ("runner + journal, group commit (the default)".to_string(), Durability::GroupCommit, 1, "group"),
        (format!("{concurrent} concurrent, fdatasync per durable point"), Durability::EachEvent, concurrent.max(1), "fsync-concurrent"),
        (format!("{concurrent} concurrent, group commit (the default)"), Durability::GroupCommit, concurrent.max(1), "group-concurrent"),
    ];
    for (name, durability, jobs, folder) in runs {
        let t = Instant::now();
        let run = journaled(s, durability, jobs, &scratch.join(folder), invocation.clone()).await?;
        let secs = t.elapsed().as_secs_f64();
        out.push(Measurement {
            name,
            steps: run.steps,
            seconds: secs,
            steps_per_second: run.steps as f64 / secs,
            cost_ratio: (secs / run.steps.max(1) as f64) / base_per_step,
            syncs_per_step: (durability != Durability::Off).then(|| run.syncs as f64 / run.steps.max(1) as f64),
        });
    }
    Ok(out)
}
