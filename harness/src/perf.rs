//! Measuring the loop and the runner (`precritic perf`): the bare pre-critic loop with no
//! journal, then the runner with its journal without and with durability, each as steps per
//! second and as the cost per step relative to the bare loop measured in the same process.
//! Whoever calls it supplies the components (the simulator, the scripted agent and `none` in
//! the binary), so this measures the harness's own overhead and nothing of theirs twice.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use async_trait::async_trait;
use serde::Serialize;

use crate::component::{ComponentError, TaskInfo};
use crate::error::Error;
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

async fn journaled(s: &Subjects<'_>, sync: bool, dir: &Path, invocation: Invocation) -> Result<u64, Error> {
    let plan = RunPlan {
        environment: s.provider.clone(),
        tasks: s.tasks.to_vec(),
        seeds: s.seeds.to_vec(),
        agents: vec![s.agent.clone()],
        critics: vec![s.critic.clone()],
        loop_config: LoopConfig::default(),
        jobs: 1,
        retry_errored: true,
        render_screenshots: false,
        sync_journal: sync,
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
    execute(&plan, rd.clone(), manifest, invocation, Arc::new(Quiet)).await?;
    let report = crate::report::load(&rd, &RunDir::open(dir)?.1)?;
    Ok(report.groups.iter().map(|g| g.steps).sum())
}

/// The bare loop, then the runner without and with durability, in scratch directories under
/// `scratch`; `invocation` is recorded in their manifests.
pub async fn measure(s: &Subjects<'_>, scratch: &Path, invocation: &Invocation) -> Result<Vec<Measurement>, Error> {
    let t = Instant::now();
    let steps = bare_loop(s).await?;
    let base = t.elapsed().as_secs_f64();
    let base_per_step = base / steps.max(1) as f64;
    let name = format!("loop ({} + {} + {}, no journal)", s.provider.info().spec, s.agent.info().spec, s.critic.info().spec);
    let mut out = vec![Measurement { name, steps, seconds: base, steps_per_second: steps as f64 / base, cost_ratio: 1.0 }];
    for (name, sync) in [("runner + journal, durability off", false), ("runner + journal, fsync before every action (the default)", true)] {
        let dir = scratch.join(if sync { "fsync" } else { "nosync" });
        let t = Instant::now();
        let steps = journaled(s, sync, &dir, invocation.clone()).await?;
        let secs = t.elapsed().as_secs_f64();
        out.push(Measurement {
            name: name.into(),
            steps,
            seconds: secs,
            steps_per_second: steps as f64 / secs,
            cost_ratio: (secs / steps.max(1) as f64) / base_per_step,
        });
    }
    Ok(out)
}
