//! The vocabulary of one episode that the loop, the runner, the journal and the run directory all
//! speak: the loop's settings, what it decided at a step, how an episode ended or failed. It sits
//! below the loop (`precritic.rs`) so that the journal and the run directory read these types
//! without depending on the loop itself.

use serde::{Deserialize, Serialize};

use crate::action::Action;
use crate::component::{ComponentError, TaskInfo};
use crate::observation::ScreenshotRef;
use crate::record::{StepOutcome, StopReason, Usage};
use crate::rng::SeedScheme;

/// What to execute when every attempt of a step was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AllRejectedPolicy {
    /// Execute the last parseable proposal (the paper's "then the action executes").
    #[default]
    ExecuteLast,
    /// Execute the first parseable proposal (the agent's unprompted choice).
    ExecuteFirst,
    /// Execute nothing and end the episode.
    Stop,
}

/// What an unreadable verdict means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum UnparseableVerdictPolicy {
    /// Treat it as Yes: a critic that breaks format never blocks the agent.
    #[default]
    Accept,
    /// Treat it as No.
    Reject,
}

/// What a critic call that failed for good (after its retries) means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CriticErrorPolicy {
    /// The episode errors; a re-run of the command retries it.
    #[default]
    Error,
    /// Record the failure on the attempt and execute the proposal, as without a critic.
    Accept,
    /// Record the failure on the attempt and regenerate, as after a No.
    Reject,
}

/// Settings of the loop that every cell of a run shares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopConfig {
    /// Step budget; `None` takes the task's own budget, else 15 (OSWorld's default).
    pub max_steps: Option<usize>,
    /// Proposals per step, at least 1 (the paper uses 3).
    pub max_attempts: usize,
    /// What to do when all attempts are rejected.
    pub all_rejected: AllRejectedPolicy,
    /// What an unreadable verdict means.
    pub unparseable_verdict: UnparseableVerdictPolicy,
    /// Pause after each executed action (OSWorld's `sleep_after_execution`), in milliseconds.
    pub sleep_after_action_ms: u64,
    /// What a failed critic call means.
    #[serde(default)]
    pub on_critic_error: CriticErrorPolicy,
    /// How attempts are seeded. Run directories made before the field keep their old scheme.
    #[serde(default = "SeedScheme::legacy")]
    pub seed_scheme: SeedScheme,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            max_steps: None,
            max_attempts: 3,
            all_rejected: AllRejectedPolicy::ExecuteLast,
            unparseable_verdict: UnparseableVerdictPolicy::Accept,
            sleep_after_action_ms: 0,
            on_critic_error: CriticErrorPolicy::Error,
            seed_scheme: SeedScheme::default(),
        }
    }
}

/// The step budget when neither the run nor the task sets one.
pub const DEFAULT_MAX_STEPS: usize = 15;

impl LoopConfig {
    /// The step budget for `task`.
    pub fn step_budget(&self, task: &TaskInfo) -> usize {
        self.max_steps.or(task.max_steps).unwrap_or(DEFAULT_MAX_STEPS).max(1)
    }
}

/// What the loop decided at a step, reported before the action executes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepDecision {
    /// 1-based step number.
    pub step: usize,
    /// The screenshot the step was decided on.
    pub screenshot: ScreenshotRef,
    /// Which attempt executes (1-based), if any.
    pub executed: Option<usize>,
    /// The action that executes, if any.
    pub action: Option<Action>,
    /// Why.
    pub outcome: StepOutcome,
}

/// Which component an episode error came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailedRole {
    /// The environment.
    Environment,
    /// The agent.
    Agent,
    /// The critic.
    Critic,
    /// The observer (the journal).
    Journal,
    /// The runner's own limits: the episode ran past `--episode-timeout`.
    Runner,
}

/// An episode that could not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize, Deserialize)]
#[error("{role:?} failed at step {step}: {error}")]
pub struct EpisodeError {
    /// Which component.
    pub role: FailedRole,
    /// At which step (0 = during reset).
    pub step: usize,
    /// The error.
    pub error: ComponentError,
}

/// How a finished episode went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// The instruction the environment gave.
    pub instruction: String,
    /// The environment's score in `[0, 1]`; `None` for an instruction-only (unscored) task.
    pub score: Option<f64>,
    /// Executed steps.
    pub steps: usize,
    /// Why it ended.
    pub stop_reason: StopReason,
    /// Agent usage.
    pub agent_usage: Usage,
    /// Critic usage.
    pub critic_usage: Usage,
    /// The last screenshot.
    pub final_screenshot: ScreenshotRef,
}
