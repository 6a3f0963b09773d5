//! The runner: a grid of cells (task x seed x agent x critic), run with bounded concurrency into a
//! run directory, resumable.
//!
//! Resume rule: a cell is *done* when one of its tries has a `finished` `cell_end` in the journal.
//! Re-running the same command schedules every cell that is not done — cells never started, cells
//! whose try was cut off by a crash, and (unless `retry_errored` is off) cells whose last try
//! errored. Each cell is a pure function of its key and seed, so a resumed run reports exactly what
//! an uninterrupted run would; cut-off tries stay in the journal and count towards money spent.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use async_trait::async_trait;
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use crate::component::{ComponentError, ErrorClass, TaskInfo};
use crate::error::Error;
use crate::journal::{CellKey, CellStatus, Durability, Event, Journal, RoleUsage, RunStop};
use crate::limits::{bounded, cuts_in_flight, Monitor, RunLimits, TimedEnvironment};
use crate::observation::{Observation, Screenshot};
use crate::precritic::{run_episode, EpisodeError, EpisodeObserver, EpisodeSetup, FailedRole, LoopConfig, StepDecision};
use crate::record::Attempt;
use crate::rundir::{Invocation, Manifest, RunDir};
use crate::traits::{Agent, Critic, Environment, EnvironmentProvider};

/// Everything a run needs, validated.
#[derive(Clone)]
pub struct RunPlan {
    /// Makes environments.
    pub environment: Arc<dyn EnvironmentProvider>,
    /// Tasks, in order.
    pub tasks: Vec<TaskInfo>,
    /// Seeds, in order.
    pub seeds: Vec<u64>,
    /// Agents, in order.
    pub agents: Vec<Arc<dyn Agent>>,
    /// Critics, in order.
    pub critics: Vec<Arc<dyn Critic>>,
    /// Loop settings.
    pub loop_config: LoopConfig,
    /// Cells run at once.
    pub jobs: usize,
    /// Re-run cells whose last try errored.
    pub retry_errored: bool,
    /// Render every screenshot to PNG during the run (otherwise scenes are stored and rendered on
    /// demand).
    pub render_screenshots: bool,
    /// How the journal reaches the disk (group commit unless benchmarking the cost of syncing).
    pub durability: Durability,
    /// Run only this shard's cells (`run --shard I/N`).
    pub shard: Option<crate::shard::Shard>,
    /// The limits the run polices itself with.
    pub limits: RunLimits,
}

impl std::fmt::Debug for RunPlan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunPlan")
            .field("tasks", &self.tasks.len())
            .field("seeds", &self.seeds)
            .field("agents", &self.agents.iter().map(|a| a.info().spec).collect::<Vec<_>>())
            .field("critics", &self.critics.iter().map(|c| c.info().spec).collect::<Vec<_>>())
            .field("jobs", &self.jobs)
            .finish_non_exhaustive()
    }
}

impl RunPlan {
    /// Every cell of the grid (of this shard, when it is one), task-major (so critics of one task
    /// and seed run close together).
    pub fn cells(&self) -> Vec<CellKey> {
        let mut out = Vec::with_capacity(self.tasks.len() * self.seeds.len() * self.agents.len() * self.critics.len());
        for t in &self.tasks {
            for s in &self.seeds {
                for a in &self.agents {
                    for c in &self.critics {
                        let cell = CellKey { task: t.id.clone(), seed: *s, agent: a.info().spec, critic: c.info().spec };
                        if self.shard.is_none_or(|sh| sh.contains(&cell)) {
                            out.push(cell);
                        }
                    }
                }
            }
        }
        out
    }

    /// Check the plan can run at all.
    pub fn validate(&self) -> Result<(), Error> {
        if self.tasks.is_empty() {
            return Err(Error::Plan("no tasks selected".into()));
        }
        if self.seeds.is_empty() {
            return Err(Error::Plan("no seeds selected".into()));
        }
        if self.agents.is_empty() {
            return Err(Error::Plan("no agent selected".into()));
        }
        if self.critics.is_empty() {
            return Err(Error::Plan("no critic selected".into()));
        }
        if self.loop_config.max_attempts == 0 {
            return Err(Error::Plan("--max-attempts must be at least 1".into()));
        }
        self.limits.validate()?;
        let mut seen = BTreeSet::new();
        for c in &self.critics {
            if !seen.insert(c.info().spec) {
                return Err(Error::Plan(format!("critic {} is listed twice", c.info().spec)));
            }
        }
        let mut seen = BTreeSet::new();
        for a in &self.agents {
            if !seen.insert(a.info().spec) {
                return Err(Error::Plan(format!("agent {} is listed twice", a.info().spec)));
            }
        }
        Ok(())
    }
}

/// How a cell's try ended, for observers.
#[derive(Debug, Clone, PartialEq)]
pub struct CellOutcome {
    /// Finished or errored.
    pub status: CellStatus,
    /// The score, when finished.
    pub score: Option<f64>,
    /// Executed steps.
    pub steps: usize,
    /// The error, when errored.
    pub error: Option<String>,
}

/// Watches a run (progress bars, live logs). Callbacks must be cheap.
pub trait RunObserver: Send + Sync {
    /// The schedule is known.
    fn scheduled(&self, _to_run: usize, _already_done: usize) {}
    /// A cell's try finished or errored.
    fn cell_done(&self, _cell: &CellKey, _outcome: &CellOutcome) {}
    /// A step's decision is on disk (its action executes next).
    fn step_done(&self, _cell: &CellKey) {}
}

/// An observer that does nothing.
#[derive(Debug, Default)]
pub struct Quiet;

impl RunObserver for Quiet {}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    /// Cells in the plan.
    pub planned: usize,
    /// Cells already done before this invocation.
    pub skipped: usize,
    /// Cells this invocation finished.
    pub finished: usize,
    /// Cells this invocation tried and that errored.
    pub errored: usize,
    /// Cells whose try a stop cut off (a re-run resumes them).
    pub cut: usize,
    /// Cells left unscheduled because the run stopped.
    pub unscheduled: usize,
    /// Why the run stopped itself, when it did.
    pub stopped: Option<RunStop>,
    /// `fdatasync` calls the journal made.
    pub journal_syncs: u64,
    /// Where a torn journal line was saved, if the journal needed recovery.
    pub recovered_torn_line: Option<PathBuf>,
}

struct JournalObserver<'a> {
    journal: &'a Journal,
    run_observer: &'a dyn RunObserver,
    dir: &'a RunDir,
    monitor: &'a Monitor,
    cell: CellKey,
    try_no: u32,
    render: bool,
    /// The step under way, for an episode cut off by its time limit.
    step: usize,
}

fn journal_err(e: Error) -> ComponentError {
    ComponentError::fatal(format!("journal: {e}"))
}

#[async_trait]
impl EpisodeObserver for JournalObserver<'_> {
    fn stored_copy(&self, screenshot: &Screenshot) -> Option<Screenshot> {
        self.dir.stored_copy(screenshot)
    }

    async fn observation(&mut self, step: usize, observation: &Observation) -> Result<(), ComponentError> {
        self.step = step;
        self.dir.store_screenshot(&observation.screenshot, self.render).map_err(journal_err)?;
        let elements = match &observation.elements {
            Some(els) => Some(self.dir.store_elements(els).map_err(journal_err)?),
            None => None,
        };
        self.journal
            .append_async(&Event::Observation { cell: self.cell.clone(), try_no: self.try_no, step, screenshot: observation.screenshot.reference(), elements })
            .await
            .map_err(journal_err)
    }

    async fn attempt(&mut self, step: usize, attempt: &Attempt) -> Result<(), ComponentError> {
        self.step = step;
        self.journal
            .append_async(&Event::Attempt { cell: self.cell.clone(), try_no: self.try_no, step, attempt: Box::new(attempt.clone()) })
            .await
            .map_err(journal_err)?;
        let spent = RoleUsage::of_attempt(attempt);
        if let Some(stop) = self.monitor.add_spend(spent.agent.cost_usd + spent.critic.cost_usd) {
            record_stop(self.journal, self.monitor, stop).map_err(journal_err)?;
        }
        Ok(())
    }

    async fn decision(&mut self, decision: &StepDecision) -> Result<(), ComponentError> {
        self.journal.append_async(&Event::Decision { cell: self.cell.clone(), try_no: self.try_no, decision: decision.clone() }).await.map_err(journal_err)?;
        self.run_observer.step_done(&self.cell);
        Ok(())
    }
}

/// The state of every cell in a journal: the highest try number and whether any try finished.
#[derive(Debug, Default, Clone)]
pub struct CellStates {
    last_try: BTreeMap<CellKey, u32>,
    finished: BTreeSet<CellKey>,
    last_status: BTreeMap<CellKey, CellStatus>,
}

impl CellStates {
    /// Scan journal events.
    pub fn from_events(events: &[Event]) -> Self {
        let mut s = CellStates::default();
        for ev in events {
            let Some((cell, try_no)) = ev.cell_try() else { continue };
            let e = s.last_try.entry(cell.clone()).or_insert(0);
            *e = (*e).max(try_no);
            if let Event::CellEnd { cell, status, .. } = ev {
                s.last_status.insert(cell.clone(), *status);
                if *status == CellStatus::Finished {
                    s.finished.insert(cell.clone());
                }
            }
        }
        s
    }

    /// True when a try of `cell` finished.
    pub fn is_finished(&self, cell: &CellKey) -> bool {
        self.finished.contains(cell)
    }

    /// The status of the last ended try.
    pub fn last_status(&self, cell: &CellKey) -> Option<CellStatus> {
        self.last_status.get(cell).copied()
    }

    /// The next try number for `cell`.
    pub fn next_try(&self, cell: &CellKey) -> u32 {
        self.last_try.get(cell).copied().unwrap_or(0) + 1
    }
}

/// Run `plan` into `dir`, skipping done cells, and record `invocation` in the manifest.
pub async fn execute(
    plan: &RunPlan,
    dir: Arc<RunDir>,
    mut manifest: Manifest,
    mut invocation: Invocation,
    observer: Arc<dyn RunObserver>,
) -> Result<RunOutcome, Error> {
    plan.validate()?;
    dir.set_sync(plan.durability != Durability::Off);
    let (journal, contents) = Journal::open_with(&dir.journal_path(), plan.durability)?;
    let states = CellStates::from_events(&contents.events);
    // Money spent is spent: earlier invocations' calls and outcome judgements count against the cap.
    let spent_before = crate::journal::spent_by_tries(&contents.events) + crate::outcome::spent_usd(dir.root())?;
    drop(contents.events);

    let cells = plan.cells();
    let todo: Vec<(CellKey, u32)> = cells
        .iter()
        .filter(|c| !states.is_finished(c))
        .filter(|c| plan.retry_errored || states.last_status(c) != Some(CellStatus::Errored))
        .map(|c| (c.clone(), states.next_try(c)))
        .collect();
    let skipped = cells.len() - todo.len();

    let infos = |xs: &[Arc<dyn Agent>]| xs.iter().map(|a| a.info()).collect::<Vec<_>>();
    let critic_infos: Vec<_> = plan.critics.iter().map(|c| c.info()).collect();
    manifest.merge_plan(&plan.tasks, &plan.seeds, &infos(&plan.agents), &critic_infos);
    invocation.cells_planned = cells.len();
    invocation.cells_skipped = skipped;
    manifest.invocations.push(invocation);
    dir.write_manifest(&manifest)?;

    observer.scheduled(todo.len(), skipped);
    let limit = Arc::new(Semaphore::new(plan.jobs.max(1)));
    let mut set: JoinSet<Result<CellEnd, Error>> = JoinSet::new();
    let (mut finished, mut errored, mut cut, mut not_started) = (0, 0, 0, 0);
    let mut count = |end: CellEnd| match end {
        CellEnd::Ended(CellOutcome { status: CellStatus::Finished, .. }) => finished += 1,
        CellEnd::Ended(CellOutcome { status: CellStatus::Errored, .. }) => errored += 1,
        CellEnd::Cut => cut += 1,
        CellEnd::NotStarted => not_started += 1,
    };

    let deps = Arc::new(CellDeps {
        journal,
        dir,
        tasks: plan.tasks.iter().map(|t| (t.id.clone(), t.clone())).collect(),
        agents: plan.agents.iter().map(|a| (a.info().spec, a.clone())).collect(),
        critics: plan.critics.iter().map(|c| (c.info().spec, c.clone())).collect(),
        provider: plan.environment.clone(),
        // The run directory's own seed scheme: a resumed older run keeps drawing as it did.
        config: LoopConfig { seed_scheme: manifest.settings.loop_config.seed_scheme, ..plan.loop_config.clone() },
        render: plan.render_screenshots,
        monitor: Monitor::new(plan.limits.clone(), spent_before),
        observer: observer.clone(),
    });
    // A resumed run may already be at its spending cap.
    if let Some(stop) = deps.monitor.check_spend() {
        record_stop(&deps.journal, &deps.monitor, stop)?;
    }
    let mut scheduled = 0;
    for (cell, try_no) in todo.iter().cloned() {
        if deps.monitor.stopped().is_some() {
            break;
        }
        let permit = tokio::select! {
            biased;
            () = deps.monitor.wait_stop() => break,
            permit = limit.clone().acquire_owned() => permit.map_err(|_| Error::Plan("scheduler closed".into()))?,
        };
        if deps.monitor.stopped().is_some() {
            break;
        }
        scheduled += 1;
        let (deps, observer) = (deps.clone(), observer.clone());
        let running = RunningCell::new(&deps);
        set.spawn(async move {
            let _permit = permit;
            let _running = running;
            let end = run_cell(&cell, try_no, &deps).await?;
            if let CellEnd::Ended(outcome) = &end {
                observer.cell_done(&cell, outcome);
                if let Some(stop) = deps.monitor.episode_ended(outcome.status == CellStatus::Errored) {
                    record_stop(&deps.journal, &deps.monitor, stop)?;
                }
            }
            Ok(end)
        });
        // Surface a fatal error (the journal cannot be written) before scheduling more work.
        while let Some(done) = set.try_join_next() {
            count(done.map_err(|e| Error::Plan(format!("a cell task panicked: {e}")))??);
        }
    }
    while let Some(done) = set.join_next().await {
        count(done.map_err(|e| Error::Plan(format!("a cell task panicked: {e}")))??);
    }
    Ok(RunOutcome {
        planned: cells.len(),
        skipped,
        finished,
        errored,
        cut,
        unscheduled: todo.len() - scheduled + not_started,
        stopped: deps.monitor.stopped(),
        journal_syncs: deps.journal.syncs(),
        recovered_torn_line: contents.recovered_torn_line,
    })
}

/// A cell task counted as running from before it is spawned, so a stop's count of tries in
/// flight includes tries that have not started yet.
struct RunningCell(Arc<CellDeps>);

impl RunningCell {
    fn new(deps: &Arc<CellDeps>) -> Self {
        deps.monitor.enter();
        RunningCell(deps.clone())
    }
}

impl Drop for RunningCell {
    fn drop(&mut self) {
        self.0.monitor.leave();
    }
}

fn record_stop(journal: &Journal, monitor: &Monitor, stop: RunStop) -> Result<(), Error> {
    // No try starts between the stop and its line (see `run_try`).
    let _gate = monitor.start_gate();
    let cut_in_flight = cuts_in_flight(&stop);
    let in_flight = monitor.in_flight();
    tracing::warn!(
        "stopping the run: {stop}; {}",
        if cut_in_flight { format!("cutting off the {in_flight} running episode(s)") } else { format!("letting the {in_flight} running episode(s) finish") }
    );
    journal.append(&Event::RunStopped { time: chrono::Utc::now().to_rfc3339(), stop, in_flight, cut_in_flight, outcome_critic: None })
}

/// What every cell of a run shares.
struct CellDeps {
    journal: Journal,
    dir: Arc<RunDir>,
    tasks: BTreeMap<String, TaskInfo>,
    agents: BTreeMap<String, Arc<dyn Agent>>,
    critics: BTreeMap<String, Arc<dyn Critic>>,
    provider: Arc<dyn EnvironmentProvider>,
    config: LoopConfig,
    render: bool,
    monitor: Monitor,
    observer: Arc<dyn RunObserver>,
}

/// How a cell task ended.
enum CellEnd {
    /// Its try ended (after any automatic re-run), finished or errored.
    Ended(CellOutcome),
    /// A stop cut its try off.
    Cut,
    /// The run stopped before its try began.
    NotStarted,
}

/// Run a cell's try, and its automatic re-runs when the environment failed under it.
async fn run_cell(cell: &CellKey, try_no: u32, deps: &CellDeps) -> Result<CellEnd, Error> {
    let mut try_no = try_no;
    let mut retried_after = None;
    let mut retries_left = deps.provider.episode_retries();
    loop {
        let (outcome, lost_environment) = match run_try(cell, try_no, retried_after.take(), deps).await? {
            TryEnd::Ended(outcome, lost) => (outcome, lost),
            TryEnd::Cut => return Ok(CellEnd::Cut),
            TryEnd::NotStarted => return Ok(CellEnd::NotStarted),
        };
        match lost_environment {
            // The environment died under the episode: run it again, once, on another instance.
            Some(error) if retries_left > 0 && deps.monitor.stopped().is_none_or(|s| !cuts_in_flight(&s)) => {
                retries_left -= 1;
                tracing::warn!(cell = %cell, "the environment failed ({error}); retrying the episode on another instance");
                retried_after = Some(error);
                try_no += 1;
            }
            _ => return Ok(CellEnd::Ended(outcome)),
        }
    }
}

/// How an episode's future ended.
enum Ended {
    /// It returned.
    Returned(Result<crate::precritic::EpisodeSummary, EpisodeError>),
    /// Its wall-clock limit ran out.
    TimedOut,
    /// A stop cut it off.
    Cut,
}

/// How one try ended.
enum TryEnd {
    /// With a `cell_end`; the error too when the environment failed transiently.
    Ended(CellOutcome, Option<String>),
    /// A stop cut it off: no `cell_end`, so a re-run resumes it.
    Cut,
    /// The run had stopped: it never began.
    NotStarted,
}

/// One try of a cell.
async fn run_try(cell: &CellKey, try_no: u32, retried_after: Option<String>, deps: &CellDeps) -> Result<TryEnd, Error> {
    let CellDeps { journal, dir, tasks, agents, critics, provider, config, render, monitor, observer: run_observer } = deps;
    let (render, config, limits) = (*render, config, monitor.limits());
    let started = Instant::now();
    {
        // Checked and journaled under the gate a stop is journaled under, so that no try
        // scheduled before a stop begins after its line. An automatic re-run after a lost
        // environment belongs to a running episode and goes on (unless the stop cuts).
        let _gate = monitor.start_gate();
        if monitor.stopped().is_some_and(|s| retried_after.is_none() || cuts_in_flight(&s)) {
            return Ok(TryEnd::NotStarted);
        }
        journal.append(&Event::CellStart { cell: cell.clone(), try_no, time: chrono::Utc::now().to_rfc3339(), retried_after })?;
    }
    let (Some(task), Some(agent), Some(critic)) = (tasks.get(&cell.task), agents.get(&cell.agent), critics.get(&cell.critic)) else {
        return Err(Error::Plan(format!("internal: cell {cell} names a component outside the plan")));
    };
    let mut observer = JournalObserver { journal, run_observer: run_observer.as_ref(), dir, monitor, cell: cell.clone(), try_no, render, step: 0 };
    let acquired = tokio::select! {
        biased;
        () = monitor.wait_cut() => return Ok(TryEnd::Cut),
        env = provider.acquire() => env,
    };
    let result = match acquired {
        Err(error) => Err(EpisodeError { role: FailedRole::Environment, step: 0, error }),
        Ok(mut env) => {
            let mut timed = TimedEnvironment::new(env.as_mut(), limits.env_call);
            let setup = EpisodeSetup { task, seed: cell.seed, config };
            let ended = {
                let episode = bounded(limits.episode, run_episode(&mut timed, agent.as_ref(), critic.as_ref(), setup, &mut observer));
                tokio::select! {
                    biased;
                    () = monitor.wait_cut() => Ended::Cut,
                    r = episode => r.map_or(Ended::TimedOut, Ended::Returned),
                }
            };
            let step = observer.step;
            let result = match ended {
                Ended::Returned(r) => Some(r),
                Ended::Cut => None,
                Ended::TimedOut => {
                    let secs = limits.episode.map(|d| d.as_secs_f64()).unwrap_or_default();
                    Some(Err(match timed.interrupted_call() {
                        // Its time ran out waiting on the environment: that instance is suspect.
                        Some(call) => {
                            let why = format!(
                                "the episode ran past --episode-timeout {secs} s waiting on the environment's `{call}` call; the instance was abandoned"
                            );
                            timed.abandon(&why);
                            EpisodeError { role: FailedRole::Environment, step, error: ComponentError::transient(why) }
                        }
                        None => EpisodeError {
                            role: FailedRole::Runner,
                            step,
                            error: ComponentError::fatal(format!("the episode ran past --episode-timeout {secs} s")),
                        },
                    }))
                }
            };
            if result.is_none() && timed.interrupted_call().is_some() {
                timed.abandon("a stop cut the episode off during an environment call");
            }
            timed.close().await;
            match result {
                Some(r) => r,
                None => return Ok(TryEnd::Cut),
            }
        }
    };
    let lost_environment = match &result {
        Err(e) if e.role == FailedRole::Environment && e.error.class != ErrorClass::Fatal => Some(e.error.message.clone()),
        _ => None,
    };
    let elapsed_ms = started.elapsed().as_secs_f64() * 1000.0;
    let (event, outcome) = match result {
        Ok(summary) => (
            Event::CellEnd {
                cell: cell.clone(),
                try_no,
                status: CellStatus::Finished,
                instruction: summary.instruction,
                score: summary.score,
                steps: summary.steps,
                stop_reason: Some(summary.stop_reason),
                error: None,
                usage: RoleUsage { agent: summary.agent_usage, critic: summary.critic_usage },
                final_screenshot: Some(summary.final_screenshot),
                elapsed_ms,
            },
            CellOutcome { status: CellStatus::Finished, score: summary.score, steps: summary.steps, error: None },
        ),
        Err(err) => {
            if err.role == FailedRole::Journal {
                // The journal itself failed: nothing more can be recorded, stop the run.
                return Err(Error::Plan(format!("cannot write the journal for {cell}: {}", err.error.message)));
            }
            tracing::warn!(cell = %cell, error = %err, "episode errored");
            let message = err.to_string();
            (
                Event::CellEnd {
                    cell: cell.clone(),
                    try_no,
                    status: CellStatus::Errored,
                    instruction: String::new(),
                    score: None,
                    steps: err.step.saturating_sub(1),
                    stop_reason: None,
                    error: Some(err),
                    usage: RoleUsage::default(),
                    final_screenshot: None,
                    elapsed_ms,
                },
                CellOutcome { status: CellStatus::Errored, score: None, steps: 0, error: Some(message) },
            )
        }
    };
    journal.append_async(&event).await?;
    Ok(TryEnd::Ended(outcome, lost_environment))
}
