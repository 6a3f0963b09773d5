//! The pre-critic loop: propose, judge, regenerate on No, execute.
//!
//! OS-Oracle §6 (Dynamic Evaluation; Appendix "Pre-Critic in Online Benchmark"): "if the critic
//! judged an action incorrect, the CUAs were required to regenerate the action with a maximum of
//! three attempts" before execution proceeds. This module is that loop, with every choice the paper
//! leaves open made explicit and configurable:
//!
//! - **Regeneration feedback.** On No the agent is called again with every earlier attempt of this
//!   step (proposal and critique) in [`crate::AgentContext::feedback`]. Rejected proposals never
//!   enter the history.
//! - **All attempts rejected.** [`AllRejectedPolicy`]: execute the last proposal (the default:
//!   "execution proceeds"), the first, or stop the episode.
//! - **Unreadable verdicts.** [`UnparseableVerdictPolicy`]: accept (the default, so a critic that
//!   fails to follow the format never blocks the agent) or reject. Either way the attempt keeps
//!   [`crate::Verdict::Unparseable`], so reports count it.
//! - **Unparseable proposals.** They are recorded, not judged, and count as an attempt; the agent
//!   regenerates with the parse error as feedback. When a step has no parseable proposal at all,
//!   the episode stops ([`StopReason::NoParseableAction`]) and is evaluated as it stands.
//!
//! The loop knows nothing about files: it reports every attempt to an [`EpisodeObserver`] *before*
//! the step executes, and the runner's observer journals it (invariant 2 in ARCHITECTURE.md).

use std::time::Duration;

use crate::component::{ComponentError, TaskInfo};
pub use crate::episode::{
    AllRejectedPolicy, CriticErrorPolicy, EpisodeError, EpisodeSummary, FailedRole, LoopConfig, StepDecision, UnparseableVerdictPolicy, DEFAULT_MAX_STEPS,
};
use crate::observation::{Observation, Screenshot};
use crate::privilege;
use crate::record::{Attempt, Critique, Decision, Proposal, StepOutcome, StopReason, Usage, Verdict};
use crate::rng::AttemptCoordinates;
use crate::traits::{Agent, AgentContext, Critic, CriticContext, Environment, Feedback, HistoryEntry};
use async_trait::async_trait;

/// Receives the loop's events. The loop awaits each call before going on, so an observer that
/// persists events makes them durable before anything executes.
#[async_trait]
pub trait EpisodeObserver: Send {
    /// A new observation (the first, and one after each executed step).
    async fn observation(&mut self, _step: usize, _observation: &Observation) -> Result<(), ComponentError> {
        Ok(())
    }

    /// An attempt, judged (or found unparseable), before anything executes.
    async fn attempt(&mut self, step: usize, attempt: &Attempt) -> Result<(), ComponentError>;

    /// The step's decision, before the action executes.
    async fn decision(&mut self, decision: &StepDecision) -> Result<(), ComponentError>;

    /// `screenshot` reading its pixels back from where this observer stored them, byte for
    /// byte, if it did: the loop holds the history's screenshots that way between their uses.
    fn stored_copy(&self, _screenshot: &Screenshot) -> Option<Screenshot> {
        None
    }
}

/// Everything one episode needs besides the environment.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeSetup<'a> {
    /// The task.
    pub task: &'a TaskInfo,
    /// The cell's seed (task variation and all derived randomness).
    pub seed: u64,
    /// Loop settings.
    pub config: &'a LoopConfig,
}

/// Run one episode of `task` through the pre-critic loop.
pub async fn run_episode(
    env: &mut dyn Environment,
    agent: &dyn Agent,
    critic: &dyn Critic,
    setup: EpisodeSetup<'_>,
    observer: &mut dyn EpisodeObserver,
) -> Result<EpisodeSummary, EpisodeError> {
    let EpisodeSetup { task, seed, config } = setup;
    let fail = |role, step, error| EpisodeError { role, step, error };
    let (agent_info, critic_info) = (agent.info(), critic.info());
    let agent_reads_hints = privilege::reads_expert_hints(&agent_info);
    let max_attempts = config.max_attempts.max(1);
    let budget = config.step_budget(task);

    let mut obs = env.reset(task, seed).await.map_err(|e| fail(FailedRole::Environment, 0, e))?;
    let instruction = obs.instruction.clone();
    let mut history: Vec<HistoryEntry> = Vec::new();
    let mut agent_usage = Usage::default();
    let mut critic_usage = Usage::default();
    let mut stop_reason = StopReason::MaxSteps;
    let mut executed_steps = 0;

    for step in 1..=budget {
        observer.observation(step, &obs).await.map_err(|e| fail(FailedRole::Journal, step, e))?;
        let hint = if agent_reads_hints { env.expert_hint() } else { None };
        let mut attempts: Vec<Attempt> = Vec::with_capacity(max_attempts);
        let mut feedback: Vec<Feedback> = Vec::new();
        let mut accepted: Option<usize> = None;

        for attempt_no in 1..=max_attempts {
            // Agent and critic draw from different streams, both fixed by where the attempt sits:
            // the same cell replays identically, and critics of one (task, seed) see the same
            // proposals as long as the trajectories agree (common random numbers).
            let at = AttemptCoordinates { agent: &agent_info.spec, critic: &critic_info.spec, task: &task.id, seed, step, attempt: attempt_no };
            let (agent_seed, critic_seed) = (at.agent_seed(config.seed_scheme), at.critic_seed());
            let ctx = AgentContext {
                task,
                observation: &obs,
                history: &history,
                feedback: &feedback,
                step,
                attempt: attempt_no,
                seed: agent_seed,
                expert: hint.as_ref(),
            };
            let proposal = match agent.propose(&ctx).await {
                Ok(p) => p,
                Err(e) => {
                    // Record the failed call on the attempt, then end the episode as errored.
                    let failed = Attempt {
                        attempt: attempt_no,
                        proposal: Proposal::unparseable("", "the agent's call failed"),
                        critique: None,
                        decision: Decision::Errored,
                        label: None,
                        error: Some(e.clone()),
                    };
                    observer.attempt(step, &failed).await.map_err(|je| fail(FailedRole::Journal, step, je))?;
                    return Err(fail(FailedRole::Agent, step, e));
                }
            };
            agent_usage += proposal.usage;

            let record = match proposal.action.clone() {
                None => Attempt { attempt: attempt_no, proposal, critique: None, decision: Decision::Unparseable, label: None, error: None },
                Some(action) => {
                    let label = env.label(&action);
                    let cctx = CriticContext {
                        task,
                        observation: &obs,
                        history: &history,
                        step,
                        attempt: attempt_no,
                        seed: critic_seed,
                        label: privilege::step_label_for(&critic_info, label.as_ref()),
                        recorded: None,
                    };
                    match critic.judge(&cctx, &proposal).await {
                        Ok(critique) => {
                            critic_usage += critique.usage;
                            let decision = match (critique.verdict, config.unparseable_verdict) {
                                // An abstaining critic does not object: the proposal executes.
                                (Verdict::Yes | Verdict::Abstained, _) | (Verdict::Unparseable, UnparseableVerdictPolicy::Accept) => Decision::Accepted,
                                (Verdict::No, _) | (Verdict::Unparseable, UnparseableVerdictPolicy::Reject) => Decision::Rejected,
                            };
                            Attempt { attempt: attempt_no, proposal, critique: Some(critique), decision, label, error: None }
                        }
                        Err(e) => {
                            let decision = match config.on_critic_error {
                                CriticErrorPolicy::Error => Decision::Errored,
                                CriticErrorPolicy::Accept => Decision::Accepted,
                                CriticErrorPolicy::Reject => Decision::Rejected,
                            };
                            let failed = Attempt { attempt: attempt_no, proposal, critique: None, decision, label, error: Some(e.clone()) };
                            if decision == Decision::Errored {
                                observer.attempt(step, &failed).await.map_err(|je| fail(FailedRole::Journal, step, je))?;
                                return Err(fail(FailedRole::Critic, step, e));
                            }
                            tracing::warn!(step, attempt = attempt_no, "the critic failed ({e}); going on as {decision:?} (--on-critic-error)");
                            failed
                        }
                    }
                }
            };
            observer.attempt(step, &record).await.map_err(|e| fail(FailedRole::Journal, step, e))?;
            let is_accepted = record.decision == Decision::Accepted;
            if !is_accepted {
                // A proposal rejected because the critic failed (`--on-critic-error reject`) is
                // fed back with that reason, not as an unparseable one.
                let critique = match (&record.critique, &record.error) {
                    (None, Some(_)) if record.proposal.action.is_some() => {
                        Some(Critique::new("The critic could not judge this proposal (its call failed), so it was not accepted.", Verdict::No))
                    }
                    (c, _) => c.clone(),
                };
                feedback.push(Feedback { proposal: record.proposal.clone(), critique });
            }
            attempts.push(record);
            if is_accepted {
                accepted = Some(attempt_no);
                break;
            }
        }

        let parsed_rejected = || attempts.iter().filter(|a| a.proposal.action.is_some());
        let (executed, outcome) = match accepted {
            Some(n) => (Some(n), StepOutcome::Accepted),
            None => match config.all_rejected {
                _ if parsed_rejected().next().is_none() => (None, StepOutcome::NoParseableAction),
                AllRejectedPolicy::ExecuteLast => (parsed_rejected().next_back().map(|a| a.attempt), StepOutcome::AllRejectedExecuted),
                AllRejectedPolicy::ExecuteFirst => (parsed_rejected().next().map(|a| a.attempt), StepOutcome::AllRejectedExecuted),
                AllRejectedPolicy::Stop => (None, StepOutcome::AllRejectedStopped),
            },
        };
        let chosen = executed.and_then(|n| attempts.iter().find(|a| a.attempt == n));
        let action = chosen.and_then(|a| a.proposal.action.clone());
        let decision = StepDecision { step, screenshot: obs.screenshot.reference(), executed, action: action.clone(), outcome };
        observer.decision(&decision).await.map_err(|e| fail(FailedRole::Journal, step, e))?;

        let (Some(action), Some(chosen)) = (action, chosen) else {
            stop_reason = match outcome {
                StepOutcome::AllRejectedStopped => StopReason::AllRejected,
                _ => StopReason::NoParseableAction,
            };
            break;
        };
        let transition = env.step(&action).await.map_err(|e| fail(FailedRole::Environment, step, e))?;
        executed_steps = step;
        history.push(HistoryEntry {
            step,
            action: action.clone(),
            raw: chosen.proposal.raw.clone(),
            thought: chosen.proposal.thought.clone(),
            screenshot: obs.screenshot.clone(),
            after: transition.observation.screenshot.reference(),
        });
        // The entry that just left the window the agent and critic read gives its pixels back.
        let keep = agent.history_screenshots().max(critic.history_screenshots());
        if let Some(old) = history.len().checked_sub(keep.saturating_add(1)).and_then(|i| history.get_mut(i)) {
            old.screenshot = old.screenshot.released();
        }
        // The one just pushed is read back from the run directory from now on (its PNG is there
        // already): a window of full-size screenshots per episode is not held in memory.
        if let Some(entry) = history.last_mut().filter(|e| !e.screenshot.is_released()) {
            if let Some(stored) = observer.stored_copy(&entry.screenshot) {
                entry.screenshot = stored;
            }
        }
        // And the window's screenshots keep only the images asked for during this step (the one
        // just pushed keeps all it was prepared as; from the next step on, what history needs).
        for entry in history.iter().rev().take(keep) {
            entry.screenshot.drop_unused_prepared();
        }
        obs = transition.observation;
        if config.sleep_after_action_ms > 0 {
            tokio::time::sleep(Duration::from_millis(config.sleep_after_action_ms)).await;
        }
        if action.is_terminate() {
            stop_reason = StopReason::Terminated;
            break;
        }
        if transition.done {
            stop_reason = StopReason::EnvironmentDone;
            break;
        }
    }

    if !matches!(stop_reason, StopReason::AllRejected | StopReason::NoParseableAction) {
        observer.observation(executed_steps + 1, &obs).await.map_err(|e| fail(FailedRole::Journal, executed_steps + 1, e))?;
    }
    // An instruction-only task has no checker: its episode ends unscored, never evaluated.
    let score = if setup.task.is_scored() {
        let score = env.evaluate().await.map_err(|e| fail(FailedRole::Environment, executed_steps, e))?;
        if !(0.0..=1.0).contains(&score) || score.is_nan() {
            return Err(fail(FailedRole::Environment, executed_steps, ComponentError::fatal(format!("evaluate() returned {score}, outside [0, 1]"))));
        }
        Some(score)
    } else {
        None
    };
    Ok(EpisodeSummary { instruction, score, steps: executed_steps, stop_reason, agent_usage, critic_usage, final_screenshot: obs.screenshot.reference() })
}
