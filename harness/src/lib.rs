//! The core of precritic: the domain types, the three contracts, the pre-critic loop, the runner,
//! the journal and run directory, statistics and reports.
//!
//! # What it owns
//! - **Domain types**, in the paper's vocabulary: [`Action`] (both `mobile_use` and `computer_use`,
//!   in OS-Critic Bench's tool-call form), [`Observation`], [`Proposal`], [`Critique`],
//!   [`Verdict`], [`Attempt`], [`StepLabel`] and [`ErrorType`] (OF, IESR, MTT, IEL).
//! - **The contracts**: [`Environment`] (owns the world and its evaluation), [`Agent`] (proposes;
//!   owns no history), [`Critic`] (judges one proposal). See `traits.rs`.
//! - **The pre-critic loop** ([`run_episode`]) and **the runner** ([`runner::execute`]): a grid of
//!   cells with bounded concurrency, an append-only journal synced before every action (group
//!   commit), resume without duplicates, and the limits a run polices itself with ([`limits`]).
//! - **Measurements of the harness itself**: [`perf`] (the loop and the journal's cost),
//!   [`fleet`] (what one coordinator drives against loopback servers, one of which,
//!   [`model::loopback`], is here) and [`cpu_stages`] (the CPU of each stage of a step, counted
//!   only while a benchmark asks).
//! - **How freed memory is kept** ([`memory`]): mimalloc's purge delay, which the binary sets for
//!   the commands whose big buffers come back on a slower rhythm than it.
//! - **Statistics** ([`stats`]) and **reports** ([`report`]), pure functions of a run directory.
//! - **Offline re-use of runs**: finished episodes read back ([`recorded`]) and re-judged by another
//!   critic ([`replay`]); append-only JSONL files with torn-line recovery ([`jsonl`]).
//! - **The viewer** ([`viewer`]): a static HTML site and plots written into every run directory.
//!
//! # What it must not do
//! - Depend on heavy crates (no candle, no clap; image codecs only to prepare screenshots for model
//!   calls, `plotters` only for the viewer's plots): environments, agents, critics and the CLI live
//!   in their own crates and depend on this one, never the reverse.
//! - Let ground truth leak: step labels reach only critics that declare
//!   [`Privilege::StepLabels`], expert hints only agents that declare [`Privilege::ExpertPolicy`],
//!   and both only through [`privilege`], the one gate every driver uses.
//! - Read secrets from the environment or write them anywhere.
//!
//! # Feature flags
//! - `turbojpeg`: JPEG encoding of screenshots for model calls through libjpeg-turbo itself (built
//!   from the `turbojpeg` crate's sources; needs cmake and nasm) instead of
//!   [`model::image::jpeg`], which writes the same bytes as Pillow's libjpeg-turbo; off by
//!   default, so the default build needs no C toolchain beyond cargo's.

pub mod action;
pub mod component;
pub mod cpu_stages;
pub mod episode;
pub mod error;
pub mod fleet;
pub mod geometry;
pub mod http;
pub mod journal;
pub mod jsonl;
pub mod limits;
pub mod memory;
pub mod merge;
pub mod model;
pub mod observation;
pub mod outcome;
pub mod pass;
pub mod perf;
pub mod precritic;
pub mod prepared_image;
pub mod privilege;
pub mod pyliteral;
pub mod record;
pub mod recorded;
pub mod replay;
pub mod report;
pub mod resample;
pub mod retry;
pub mod rng;
pub mod rundir;
pub mod runner;
pub mod shard;
pub mod spec;
pub mod stats;
pub mod traits;
pub mod viewer;

pub use action::{Action, ActionParseError, ActionSpace, ComputerAction, MobileAction, SystemButton, TerminateStatus};
pub use component::{CallFault, ComponentError, ComponentInfo, ErrorClass, FaultKind, Privilege, TaskInfo};
pub use episode::{AllRejectedPolicy, CriticErrorPolicy, LoopConfig, UnparseableVerdictPolicy};
pub use error::Error;
pub use geometry::{smart_resize, CoordinateSpace, Point, Rect, ResizeParams, Size};
pub use observation::{Observation, Platform, Screenshot, ScreenshotRef, ScrollState, UiElement};
pub use outcome::{OutcomeActions, OutcomeContext, OutcomeCritic, OutcomeJudgement};
pub use precritic::{run_episode, EpisodeObserver};
pub use record::{AsGenerated, Attempt, Critique, Decision, ErrorType, ExpertHint, HintContext, Proposal, StepLabel, StepOutcome, StopReason, Usage, Verdict};
pub use report::RunExtras;
pub use rng::{AttemptCoordinates, SeedScheme};
pub use spec::{Spec, SpecError};
pub use traits::{Agent, AgentContext, Critic, CriticContext, Environment, EnvironmentProvider, Feedback, HistoryEntry, RecordedActions, Transition};
