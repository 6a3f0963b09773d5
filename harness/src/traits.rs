//! The three contracts: [`Environment`], [`Agent`], [`Critic`].
//!
//! All three are object-safe (`async-trait`, boxed futures) so one run can mix backends behind
//! `Box<dyn ...>`. The split of responsibilities is the point:
//! - the **environment** owns the world and its evaluation (`evaluate`), and nothing else;
//! - the **agent** proposes; it never owns the environment and keeps no history of its own — the
//!   runner hands it the history and this step's feedback every time;
//! - the **critic** judges one proposal from what a deployed model would see. Privileged inputs
//!   (expert hints, step labels) reach a component only if its [`ComponentInfo::privilege`] asks.

use async_trait::async_trait;

use crate::action::Action;
use crate::component::{ComponentError, ComponentInfo, TaskInfo};
use crate::observation::{Observation, Screenshot, ScreenshotRef};
use crate::record::{Critique, ExpertHint, Proposal, StepLabel};

/// The result of executing an action.
#[derive(Debug, Clone)]
pub struct Transition {
    /// What the screen shows afterwards.
    pub observation: Observation,
    /// The environment considers the episode over (besides `terminate`, which always ends it).
    pub done: bool,
}

/// One world instance: one episode at a time.
///
/// Contract: the runner calls `reset` once per episode, then `step` at most `max_steps` times, then
/// `evaluate` once, whatever happened before (after `terminate`, after the budget, after the
/// all-rejected policy stopped the episode). `label` and `expert_hint` describe the current state
/// and may be called any number of times between steps; they must not change the world.
#[async_trait]
pub trait Environment: Send {
    /// Start `task` with the variation chosen by `seed` and return the first observation.
    async fn reset(&mut self, task: &TaskInfo, seed: u64) -> Result<Observation, ComponentError>;

    /// Execute `action`. `terminate` must be accepted (and may be a no-op); the runner ends the
    /// episode after it.
    async fn step(&mut self, action: &Action) -> Result<Transition, ComponentError>;

    /// Score the episode in `[0, 1]` with the environment's own evaluator.
    async fn evaluate(&mut self) -> Result<f64, ComponentError>;

    /// The expert policy's advice for the current state, where the environment has one.
    fn expert_hint(&self) -> Option<ExpertHint> {
        None
    }

    /// Ground truth about `action` in the current state, where the environment has it.
    fn label(&self, _action: &Action) -> Option<StepLabel> {
        None
    }

    /// The runner gave up on a call that did not answer in time (`--env-call-timeout`): this
    /// instance must not get another episode. Pooled servers leave the pool; `close` still
    /// follows.
    fn abandon(&mut self, _why: &str) {}

    /// Release the instance (return a VM to its pool). Called once after `evaluate`.
    async fn close(&mut self) {}
}

/// Makes environments and lists the tasks they offer.
#[async_trait]
pub trait EnvironmentProvider: Send + Sync {
    /// What it is, for the manifest.
    fn info(&self) -> ComponentInfo;

    /// Every task it offers, in a stable order.
    fn tasks(&self) -> Vec<TaskInfo>;

    /// A fresh (or pooled) environment for one episode.
    async fn acquire(&self) -> Result<Box<dyn Environment>, ComponentError>;

    /// How many times the runner re-runs an episode whose environment failed transiently (a VM
    /// that stopped answering), as a new try on another instance. Pools of servers say 1.
    fn episode_retries(&self) -> u32 {
        0
    }
}

/// An executed step as agents and critics see it afterwards.
#[derive(Debug, Clone)]
pub struct HistoryEntry {
    /// 1-based step number.
    pub step: usize,
    /// The executed action.
    pub action: Action,
    /// The agent's raw output for it (some agents replay their own responses).
    pub raw: String,
    /// The agent's stated reasoning, if any.
    pub thought: Option<String>,
    /// The screenshot the action was chosen on.
    pub screenshot: Screenshot,
    /// The screenshot after it executed.
    pub after: ScreenshotRef,
}

impl HistoryEntry {
    /// True when executing the action left the screen exactly as it was.
    pub fn changed_nothing(&self) -> bool {
        self.screenshot.id() == self.after.id
    }
}

/// A rejected (or unparseable) attempt of the current step, fed back to the agent.
#[derive(Debug, Clone)]
pub struct Feedback {
    /// What the agent proposed.
    pub proposal: Proposal,
    /// The critic's critique; `None` when the proposal could not be parsed.
    pub critique: Option<Critique>,
}

/// Everything an agent may use to propose.
#[derive(Debug)]
pub struct AgentContext<'a> {
    /// The task.
    pub task: &'a TaskInfo,
    /// The current observation (with the instruction).
    pub observation: &'a Observation,
    /// Executed steps so far, oldest first. Rejected proposals never appear here.
    pub history: &'a [HistoryEntry],
    /// This step's earlier attempts, oldest first; empty on the first attempt.
    pub feedback: &'a [Feedback],
    /// 1-based step number.
    pub step: usize,
    /// 1-based attempt number within the step.
    pub attempt: usize,
    /// Deterministic per (cell, step, attempt): the only randomness an agent should use.
    pub seed: u64,
    /// The expert's advice, for agents with [`crate::Privilege::ExpertPolicy`] only.
    pub expert: Option<&'a ExpertHint>,
}

/// Proposes the next action.
///
/// Contract: called at most `max_attempts` times per step. On attempt `k > 1`, `feedback` holds
/// the `k - 1` earlier proposals of this step with their critiques. An unparseable output is not
/// an error: return [`Proposal::unparseable`]; `Err` is for calls that failed (and ends the
/// episode as errored).
#[async_trait]
pub trait Agent: Send + Sync {
    /// What it is, for the manifest.
    fn info(&self) -> ComponentInfo;

    /// Propose the next action.
    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError>;

    /// How many of the most recent history entries' screenshots it reads (UI-TARS: its
    /// `history` window). Older ones are released from memory, so a long episode's memory stays
    /// bounded; the default keeps them all.
    fn history_screenshots(&self) -> usize {
        usize::MAX
    }
}

/// Actions as a dataset stores them (strings in the critic's coordinate space), for drivers that
/// judge recorded steps rather than live ones (OS-Critic Bench).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedActions {
    /// Executed actions before this step, verbatim.
    pub history: Vec<String>,
    /// The action to judge, verbatim.
    pub current: String,
}

/// Everything a critic may use to judge.
#[derive(Debug)]
pub struct CriticContext<'a> {
    /// The task.
    pub task: &'a TaskInfo,
    /// The current observation (with the instruction).
    pub observation: &'a Observation,
    /// Executed steps so far, oldest first.
    pub history: &'a [HistoryEntry],
    /// 1-based step number.
    pub step: usize,
    /// 1-based attempt number within the step.
    pub attempt: usize,
    /// Deterministic per (cell, step, attempt).
    pub seed: u64,
    /// The environment's label for the proposed action, for critics with
    /// [`crate::Privilege::StepLabels`] only.
    pub label: Option<&'a StepLabel>,
    /// Verbatim action strings, when judging a recorded step; model critics then quote these
    /// instead of serialising `history` and the proposal's action.
    pub recorded: Option<&'a RecordedActions>,
}

/// Judges a proposed action before it executes.
///
/// Contract: the loop calls it once per parseable proposal (`proposal.action` is `Some`); offline
/// drivers may pass proposals without an action together with [`CriticContext::recorded`]. Must
/// not change anything a later call depends on (critics are shared across concurrent episodes). A
/// critique whose verdict cannot be read is `Ok` with [`crate::Verdict::Unparseable`]; `Err` is for
/// calls that failed.
#[async_trait]
pub trait Critic: Send + Sync {
    /// What it is, for the manifest.
    fn info(&self) -> ComponentInfo;

    /// Judge `proposal` (its action, when it has one).
    async fn judge(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Critique, ComponentError>;

    /// The messages a model critic would send for `proposal` in `ctx` (for inspection and for
    /// benchmark outputs); `None` for critics that send none.
    fn prompt(&self, _ctx: &CriticContext<'_>, _proposal: &Proposal) -> Option<Result<Vec<crate::model::ChatMessage>, ComponentError>> {
        None
    }

    /// How many of the most recent history entries' screenshots it reads; the default, 0, is the
    /// paper's critics, which judge the current screen with the history as text.
    fn history_screenshots(&self) -> usize {
        0
    }
}
