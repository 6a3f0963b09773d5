//! What every component shares: its description, its privileges, its errors; and tasks.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::observation::Platform;

/// Access to ground truth beyond the observation. Nothing has any unless it says so, and reports
/// mark every privileged component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Privilege {
    /// Sees only what a deployed model would see.
    #[default]
    None,
    /// An agent that reads the environment's expert policy (the scripted agent).
    ExpertPolicy,
    /// A critic that reads the environment's step labels (the `oracle` critic).
    StepLabels,
}

/// A component's self-description, stored in the run manifest so a run can be rebuilt.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComponentInfo {
    /// The canonical spec string that builds it again (`rules`, `random:0.3`, `scripted(of=0.1)`).
    pub spec: String,
    /// One line for humans: what it is, key settings.
    pub description: String,
    /// Its privilege.
    #[serde(default)]
    pub privilege: Privilege,
}

impl ComponentInfo {
    /// A description without privileges.
    pub fn new(spec: impl Into<String>, description: impl Into<String>) -> Self {
        ComponentInfo { spec: spec.into(), description: description.into(), privilege: Privilege::None }
    }

    /// The same description with `privilege`.
    pub fn with_privilege(mut self, privilege: Privilege) -> Self {
        self.privilege = privilege;
        self
    }

    /// True when it reads any ground truth.
    pub fn is_privileged(&self) -> bool {
        self.privilege != Privilege::None
    }
}

/// How an error should be treated by whoever retries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorClass {
    /// Rate limited: retry later, at lower concurrency.
    RateLimit,
    /// Transient (5xx, network, a dead VM): retry.
    Transient,
    /// Retrying will not help (bad request, missing key, bug).
    Fatal,
}

impl fmt::Display for ErrorClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ErrorClass::RateLimit => "rate limited",
            ErrorClass::Transient => "transient error",
            ErrorClass::Fatal => "error",
        })
    }
}

/// What went wrong on one try of a call, as the client saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// HTTP 429.
    RateLimited,
    /// HTTP 5xx.
    ServerError,
    /// The connection could not be made, or broke (reset, closed early).
    Connection,
    /// No answer, or no complete body, within the timeout.
    Timeout,
    /// A JSON answer that does not parse (cut short, garbled).
    MalformedJson,
    /// A success status with a body that is not JSON (a gateway's HTML page).
    NotJson,
    /// Any other failure.
    Other,
}

impl FaultKind {
    /// The snake_case name used in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::RateLimited => "rate_limited",
            FaultKind::ServerError => "server_error",
            FaultKind::Connection => "connection",
            FaultKind::Timeout => "timeout",
            FaultKind::MalformedJson => "malformed_json",
            FaultKind::NotJson => "not_json",
            FaultKind::Other => "other",
        }
    }
}

/// One failed try of a call. Calls that were retried keep every failed try, so the journal shows
/// what a run went through even when the call succeeded in the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CallFault {
    /// What kind of failure.
    pub kind: FaultKind,
    /// How the client treated it.
    pub class: ErrorClass,
    /// What happened, without secrets.
    pub message: String,
}

/// An error from an environment, an agent or a critic. It prints as its message, after the class
/// for the retried kinds (`transient error: …`); a fatal one prints the message alone, since
/// whoever reports it says "error" already.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize, Deserialize)]
#[error("{}", self.display())]
pub struct ComponentError {
    /// How to treat it.
    pub class: ErrorClass,
    /// What happened, without secrets.
    pub message: String,
    /// For a call that was tried more than once: every failed try, oldest first (the last is the
    /// one `message` describes).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<CallFault>,
}

impl ComponentError {
    /// An error of `class`.
    pub fn new(class: ErrorClass, message: impl Into<String>) -> Self {
        ComponentError { class, message: message.into(), faults: Vec::new() }
    }

    /// A fatal error.
    pub fn fatal(message: impl Into<String>) -> Self {
        ComponentError::new(ErrorClass::Fatal, message)
    }

    /// A transient error.
    pub fn transient(message: impl Into<String>) -> Self {
        ComponentError::new(ErrorClass::Transient, message)
    }

    fn display(&self) -> String {
        match self.class {
            ErrorClass::Fatal => self.message.clone(),
            c => format!("{c}: {}", self.message),
        }
    }

    /// The same error with the failed tries that led to it.
    pub fn with_faults(mut self, faults: Vec<CallFault>) -> Self {
        self.faults = faults;
        self
    }
}

/// A task an environment offers: stable id and static facts. The instruction itself may vary by
/// seed and comes with the first observation.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TaskInfo {
    /// Stable id (`contacts.add`, `chrome/bb5e4c0d-...`).
    pub id: String,
    /// Platform.
    pub platform: Platform,
    /// App or domain the task belongs to.
    pub app: String,
    /// A template of the instruction, for listings.
    pub title: String,
    /// The environment's default step budget for this task, if it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<usize>,
    /// For a task that is an instruction alone (`run --tasks-file`, e.g. one `flywheel tasks`
    /// wrote): the instruction. Nothing checks such a task, so its episodes are *unscored* —
    /// neither successes nor failures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction: Option<String>,
}

impl TaskInfo {
    /// Whether the environment evaluates the task (false for instruction-only tasks).
    pub fn is_scored(&self) -> bool {
        self.instruction.is_none()
    }
}
