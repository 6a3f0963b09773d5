//! The runner's contract: errored episodes are recorded and do not stop the run; re-runs retry
//! errored cells and skip finished ones; the manifest records every invocation.

#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use async_trait::async_trait;
use harness::journal::{CellStatus, Event};
use harness::rundir::{Invocation, Manifest, RunDir, RunSettings, MANIFEST_FORMAT, MANIFEST_VERSION};
use harness::runner::{execute, Quiet, RunPlan};
use harness::{
    Action, Agent, AgentContext, ComponentError, ComponentInfo, Critic, CriticContext, Critique, Environment, EnvironmentProvider, LoopConfig, MobileAction,
    Observation, Platform, Proposal, Screenshot, Size, TaskInfo, TerminateStatus, Transition, Verdict,
};

/// Tasks named `broken*` fail on their first step while `failures` is positive.
struct Flaky {
    failures: Arc<AtomicUsize>,
    task: String,
}

#[async_trait]
impl Environment for Flaky {
    async fn reset(&mut self, task: &TaskInfo, _seed: u64) -> Result<Observation, ComponentError> {
        self.task = task.id.clone();
        Ok(Observation {
            platform: Platform::Mobile,
            instruction: "finish".into(),
            screenshot: Screenshot::from_png(b"s".to_vec(), Size::new(1, 1)),
            elements: None,
        })
    }
    async fn step(&mut self, _action: &Action) -> Result<Transition, ComponentError> {
        if self.task.starts_with("broken") && self.failures.load(Ordering::SeqCst) > 0 {
            self.failures.fetch_sub(1, Ordering::SeqCst);
            return Err(ComponentError::transient("the VM stopped answering"));
        }
        Ok(Transition { observation: self.reset(&TaskInfo { id: self.task.clone(), ..task("x") }, 0).await?, done: false })
    }
    async fn evaluate(&mut self) -> Result<f64, ComponentError> {
        Ok(1.0)
    }
}

/// The flaky environment, offering tasks `ok` and the one named.
struct Provider(Arc<AtomicUsize>, &'static str);

#[async_trait]
impl EnvironmentProvider for Provider {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("flaky", "test environment")
    }
    fn tasks(&self) -> Vec<TaskInfo> {
        vec![task("ok"), task(self.1)]
    }
    async fn acquire(&self) -> Result<Box<dyn Environment>, ComponentError> {
        Ok(Box::new(Flaky { failures: self.0.clone(), task: String::new() }))
    }
}

fn task(id: &str) -> TaskInfo {
    TaskInfo { id: id.into(), platform: Platform::Mobile, app: "t".into(), title: id.into(), max_steps: Some(3), instruction: None }
}

struct Finisher;

#[async_trait]
impl Agent for Finisher {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("finisher", "terminates at once")
    }
    async fn propose(&self, _ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        let a = Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Success });
        Ok(Proposal::parsed(a.to_json_string(), a))
    }
}

struct Yes;

#[async_trait]
impl Critic for Yes {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("yes", "accepts")
    }
    async fn judge(&self, _c: &CriticContext<'_>, _p: &Proposal) -> Result<Critique, ComponentError> {
        Ok(Critique::new("", Verdict::Yes))
    }
}

fn plan(failures: Arc<AtomicUsize>) -> RunPlan {
    let provider = Arc::new(Provider(failures, "broken"));
    RunPlan {
        tasks: provider.tasks(),
        environment: provider,
        seeds: vec![0, 1],
        agents: vec![Arc::new(Finisher)],
        critics: vec![Arc::new(Yes)],
        loop_config: LoopConfig::default(),
        jobs: 2,
        retry_errored: true,
        render_screenshots: false,
        durability: harness::journal::Durability::Off,
        limits: harness::limits::RunLimits::default(),
        shard: None,
    }
}

fn manifest() -> Manifest {
    Manifest {
        format: MANIFEST_FORMAT.into(),
        format_version: MANIFEST_VERSION,
        created: "2026-01-01T00:00:00Z".into(),
        settings: RunSettings { environment: "flaky".into(), loop_config: LoopConfig::default(), shard: None },
        environment: ComponentInfo::new("flaky", "test"),
        tasks: vec![],
        seeds: vec![],
        agents: vec![],
        critics: vec![],
        invocations: vec![],
    }
}

fn invocation() -> Invocation {
    Invocation {
        time: "now".into(),
        command: vec!["test".into()],
        precritic_version: "0".into(),
        git_revision: "test".into(),
        cells_planned: 0,
        cells_skipped: 0,
    }
}

#[tokio::test]
async fn errored_episodes_are_recorded_and_retried_on_the_next_run() {
    let tmp = tempfile::tempdir().unwrap();
    let failures = Arc::new(AtomicUsize::new(2));
    let (dir, m) = RunDir::open_or_create(&tmp.path().join("r"), &manifest()).unwrap();
    let dir = Arc::new(dir);
    let out = execute(&plan(failures.clone()), dir.clone(), m, invocation(), Arc::new(Quiet)).await.unwrap();
    assert_eq!((out.planned, out.finished, out.errored), (4, 2, 2), "two broken cells errored, the run went on");

    let (_, m) = RunDir::open(dir.root()).unwrap();
    let report = harness::report::load(&dir, &m).unwrap();
    assert_eq!(report.run.errored, 2);
    let errored: Vec<_> = report.cells.iter().filter(|c| c.status == harness::report::CellState::Errored).collect();
    assert_eq!(errored.len(), 2);
    assert!(errored.iter().all(|c| c.error.as_deref().is_some_and(|e| e.contains("the VM stopped answering"))), "{errored:?}");

    // The environment recovered: a re-run retries only the errored cells.
    let out = execute(&plan(failures), dir.clone(), m, invocation(), Arc::new(Quiet)).await.unwrap();
    assert_eq!((out.skipped, out.finished, out.errored), (2, 2, 0));
    let (events, _) = harness::journal::read(&dir.journal_path()).unwrap();
    let ends: Vec<(String, u32, CellStatus)> = events
        .iter()
        .filter_map(|e| match e {
            Event::CellEnd { cell, try_no, status, .. } => Some((cell.task.clone(), *try_no, *status)),
            _ => None,
        })
        .collect();
    assert_eq!(ends.iter().filter(|(t, n, s)| t == "broken" && *n == 2 && *s == CellStatus::Finished).count(), 2, "{ends:?}");
    let (_, m) = RunDir::open(dir.root()).unwrap();
    assert_eq!(m.invocations.len(), 2);
    assert_eq!(m.invocations[1].cells_skipped, 2);
    let report = harness::report::load(&dir, &m).unwrap();
    assert_eq!(report.run.errored, 0);
    assert_eq!(report.run.tries, 6, "the errored tries stay in the journal");
}

/// Proposes at once, except on tasks named `slow*`, where it never answers.
struct StallsOnSlowTasks;

#[async_trait]
impl Agent for StallsOnSlowTasks {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("stalls", "never answers on slow tasks")
    }
    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        if ctx.task.id.starts_with("slow") {
            std::future::pending::<()>().await;
        }
        Finisher.propose(ctx).await
    }
}

#[tokio::test]
async fn an_episode_past_its_time_limit_errors_and_the_run_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, m) = RunDir::open_or_create(&tmp.path().join("r"), &manifest()).unwrap();
    let dir = Arc::new(dir);
    let provider = Arc::new(Provider(Arc::new(AtomicUsize::new(0)), "slow"));
    let plan = RunPlan {
        tasks: provider.tasks(),
        environment: provider,
        agents: vec![Arc::new(StallsOnSlowTasks)],
        limits: harness::limits::RunLimits { episode: Some(std::time::Duration::from_millis(200)), ..Default::default() },
        ..plan(Arc::new(AtomicUsize::new(0)))
    };
    let out = tokio::time::timeout(std::time::Duration::from_secs(30), execute(&plan, dir.clone(), m, invocation(), Arc::new(Quiet))).await.unwrap().unwrap();
    assert_eq!((out.planned, out.finished, out.errored), (4, 2, 2));
    let (_, m) = RunDir::open(dir.root()).unwrap();
    let report = harness::report::load(&dir, &m).unwrap();
    let errored: Vec<_> = report.cells.iter().filter(|c| c.status == harness::report::CellState::Errored).collect();
    assert!(errored.iter().all(|c| c.task == "slow"), "{errored:?}");
    assert!(
        errored.iter().all(|c| c.error.as_deref().is_some_and(|e| e.starts_with("Runner failed at step 1") && e.contains("--episode-timeout 0.2 s"))),
        "{errored:?}"
    );
}
