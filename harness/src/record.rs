//! What happens at a step: proposals, critiques, verdicts, attempts, labels, usage.
//!
//! Vocabulary from the paper (OS-Oracle, §3–§5): an agent makes a [`Proposal`]; the pre-critic
//! answers with a [`Critique`] whose [`Verdict`] is Yes or No; each proposal/critique pair is an
//! [`Attempt`]; up to three attempts make a step.

use std::fmt;
use std::ops::AddAssign;

use serde::{Deserialize, Serialize};

use crate::action::Action;
use crate::component::CallFault;

/// Tokens, calls, time and money spent by one component on one call or summed over many.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Usage {
    /// Model calls made (cache hits excluded).
    #[serde(default)]
    pub calls: u64,
    /// Calls answered from the response cache.
    #[serde(default)]
    pub cached_calls: u64,
    /// Prompt tokens.
    #[serde(default)]
    pub input_tokens: u64,
    /// Completion tokens.
    #[serde(default)]
    pub output_tokens: u64,
    /// Wall time spent in calls, in milliseconds.
    #[serde(default)]
    pub latency_ms: f64,
    /// Cost in US dollars from the price table.
    #[serde(default)]
    pub cost_usd: f64,
}

impl AddAssign for Usage {
    fn add_assign(&mut self, o: Usage) {
        self.calls += o.calls;
        self.cached_calls += o.cached_calls;
        self.input_tokens += o.input_tokens;
        self.output_tokens += o.output_tokens;
        self.latency_ms += o.latency_ms;
        self.cost_usd += o.cost_usd;
    }
}

impl Usage {
    /// Total tokens.
    pub fn tokens(&self) -> u64 {
        self.input_tokens + self.output_tokens
    }
}

/// An agent's proposed next action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    /// The agent's raw output, verbatim.
    pub raw: String,
    /// The parsed action, when the output could be parsed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<Action>,
    /// Why the output could not be parsed into an action.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parse_error: Option<String>,
    /// The agent's stated reasoning (`Thought:` for UI-TARS), when it gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thought: Option<String>,
    /// What producing it cost.
    #[serde(default)]
    pub usage: Usage,
    /// Failed tries of the model call before the one that produced it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<CallFault>,
}

impl Proposal {
    /// A proposal that parsed into `action`.
    pub fn parsed(raw: impl Into<String>, action: Action) -> Self {
        Proposal { raw: raw.into(), action: Some(action), parse_error: None, thought: None, usage: Usage::default(), faults: Vec::new() }
    }

    /// A proposal whose raw output could not be parsed.
    pub fn unparseable(raw: impl Into<String>, error: impl Into<String>) -> Self {
        Proposal { raw: raw.into(), action: None, parse_error: Some(error.into()), thought: None, usage: Usage::default(), faults: Vec::new() }
    }
}

/// The critic's judgement of a proposal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The action contributes to the completion of the task.
    Yes,
    /// It does not; the agent should regenerate.
    No,
    /// The critique carries no verdict the parser can read.
    Unparseable,
    /// The critic had nothing to judge by (a rule critic on a screen without a UI tree) and says
    /// so: neither a Yes nor a No. The proposal executes, as without a critic; composites skip the
    /// member and reports count abstentions apart. Never read from a model's text.
    Abstained,
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Verdict::Yes => "Yes",
            Verdict::No => "No",
            Verdict::Unparseable => "Unparseable",
            Verdict::Abstained => "Abstained",
        })
    }
}

/// A critic's written critique and its verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Critique {
    /// The critique text, verbatim.
    pub text: String,
    /// The verdict read from the text.
    pub verdict: Verdict,
    /// p(Yes) at the verdict, when the backend exposes token probabilities.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_yes: Option<f64>,
    /// What the judgement cost.
    #[serde(default)]
    pub usage: Usage,
    /// Failed tries of the model calls before the ones that produced it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<CallFault>,
    /// The critique as the model wrote it, when the verdict above was forced afterwards (a local
    /// critic's `force_verdict=true` reads p(Yes) after a critique that wrote no readable verdict):
    /// what the same critic without forcing would have answered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub as_generated: Option<AsGenerated>,
}

/// A critique as generated, before its verdict was forced (see [`Critique::as_generated`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AsGenerated {
    /// The text the model wrote; its verdict, read as `cal_acc.py` reads it, is not Yes or No.
    pub text: String,
    /// p(Yes) where that text asks the verification question, if it does.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_yes: Option<f64>,
}

/// The closing line the paper's unified prompt asks every critique to end with.
pub const VERIFICATION_QUESTION: &str = "Verification: Does this action contribute to the completion of the task? (Yes/No)";

impl Critique {
    /// A critique whose text ends in the paper's verification line for `verdict`.
    pub fn with_verification(body: impl Into<String>, yes: bool) -> Self {
        let body = body.into();
        let answer = if yes { "Yes" } else { "No" };
        let text = if body.is_empty() { format!("{VERIFICATION_QUESTION} {answer}") } else { format!("{body}\n{VERIFICATION_QUESTION} {answer}") };
        Critique::new(text, if yes { Verdict::Yes } else { Verdict::No })
    }

    /// A critique with `text` and `verdict`, nothing spent.
    pub fn new(text: impl Into<String>, verdict: Verdict) -> Self {
        Critique { text: text.into(), verdict, p_yes: None, usage: Usage::default(), faults: Vec::new(), as_generated: None }
    }

    /// A critique that abstains, saying why. It carries no verification line, so a reader that
    /// parses the text as `cal_acc.py` does counts it as giving no answer, never as a Yes.
    pub fn abstention(why: impl Into<String>) -> Self {
        Critique::new(why, Verdict::Abstained)
    }
}

/// The paper's four error types (OS-Oracle §3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum ErrorType {
    /// OF: the agent misses a subtle state change (typing before the field is active, repeating a
    /// click that toggles back, scrolling at a boundary).
    #[serde(rename = "OF")]
    OperationFailure,
    /// IESR: the agent is in an unexpected state (a dialog, a wrong screen) and does not recover.
    #[serde(rename = "IESR")]
    ErrorStateRecovery,
    /// MTT: terminating before the task is done, or acting after it is.
    #[serde(rename = "MTT")]
    MistimedTermination,
    /// IEL: the right kind of action on the wrong element, or outside the element's active area.
    #[serde(rename = "IEL")]
    ElementLocalization,
}

impl ErrorType {
    /// All four, in the paper's order.
    pub const ALL: [ErrorType; 4] =
        [ErrorType::OperationFailure, ErrorType::ErrorStateRecovery, ErrorType::MistimedTermination, ErrorType::ElementLocalization];

    /// The paper's abbreviation.
    pub fn code(self) -> &'static str {
        match self {
            ErrorType::OperationFailure => "OF",
            ErrorType::ErrorStateRecovery => "IESR",
            ErrorType::MistimedTermination => "MTT",
            ErrorType::ElementLocalization => "IEL",
        }
    }

    /// Parse an abbreviation (case-insensitive).
    pub fn from_code(s: &str) -> Option<Self> {
        ErrorType::ALL.into_iter().find(|e| e.code().eq_ignore_ascii_case(s))
    }
}

impl fmt::Display for ErrorType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

/// Privileged ground truth about a proposed action in the current state, from environments that
/// know it (the simulator). Only the `oracle` critic and the online critic metrics ever read it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepLabel {
    /// Whether the action is an acceptable next step.
    pub acceptable: bool,
    /// For unacceptable actions, which of the paper's error types it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<ErrorType>,
    /// A one-line explanation.
    #[serde(default)]
    pub reason: String,
}

/// What situation the expert policy sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HintContext {
    /// Ordinary progress towards the goal.
    Progress,
    /// The state is unexpected (a dialog, a wrong screen): the expert recovers.
    Recovery,
    /// The task is complete: the expert terminates.
    Completion,
}

/// Privileged advice from an environment's expert policy: the next correct action and what an
/// error-injecting agent needs to build plausible mistakes. Only agents that declare
/// [`crate::Privilege::ExpertPolicy`] receive it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExpertHint {
    /// The expert's next action.
    pub action: Action,
    /// The element that action targets, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
    /// Text the expert is about to enter into `target` (a field it is about to focus).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pending_text: Option<String>,
    /// The situation.
    pub context: HintContext,
}

/// How an attempt's proposal fared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decision {
    /// The critic accepted it (or its verdict was unreadable and the policy accepts those).
    Accepted,
    /// The critic rejected it.
    Rejected,
    /// The proposal had no parseable action, so nobody judged it.
    Unparseable,
    /// The agent's or the critic's call failed (after its retries) and the episode errors. Under
    /// `--on-critic-error accept|reject` a failed critic call is `Accepted` or `Rejected` instead,
    /// with the failure in [`Attempt::error`].
    Errored,
}

/// One proposal and its judgement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    /// 1-based attempt number within the step.
    pub attempt: usize,
    /// The agent's proposal.
    pub proposal: Proposal,
    /// The critic's critique (absent for unparseable proposals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub critique: Option<Critique>,
    /// What the loop made of it.
    pub decision: Decision,
    /// The environment's privileged label for the proposed action, where it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<StepLabel>,
    /// The failed call: for `Decision::Errored` attempts, and for attempts whose critic failed
    /// under a policy that goes on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<crate::component::ComponentError>,
}

impl Attempt {
    /// Every failed try of a model call this attempt went through: the agent's, the critic's, and
    /// those of a call that failed for good.
    pub fn faults(&self) -> impl Iterator<Item = &CallFault> {
        let critique = self.critique.iter().flat_map(|c| c.faults.iter());
        let error = self.error.iter().flat_map(|e| e.faults.iter());
        self.proposal.faults.iter().chain(critique).chain(error)
    }
}

/// Why a step executed what it executed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepOutcome {
    /// An accepted proposal executed.
    Accepted,
    /// Every attempt was rejected; the all-rejected policy executed one of them.
    AllRejectedExecuted,
    /// Every attempt was rejected and the policy stopped the episode.
    AllRejectedStopped,
    /// No attempt produced a parseable action; the episode stopped.
    NoParseableAction,
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The agent executed `terminate`.
    Terminated,
    /// The environment reported the episode over.
    EnvironmentDone,
    /// The step budget ran out.
    MaxSteps,
    /// The all-rejected policy `stop` ended it.
    AllRejected,
    /// The agent produced no parseable action in any attempt.
    NoParseableAction,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_types_use_the_paper_codes() {
        for e in ErrorType::ALL {
            assert_eq!(ErrorType::from_code(e.code()), Some(e));
            assert_eq!(serde_json::to_string(&e).unwrap(), format!("\"{}\"", e.code()));
        }
    }

    #[test]
    fn verification_line_matches_the_prompt() {
        let c = Critique::with_verification("The click hits the Save button.", true);
        assert!(c.text.ends_with("Verification: Does this action contribute to the completion of the task? (Yes/No) Yes"));
        assert_eq!(c.verdict, Verdict::Yes);
    }
}
