//! The run journal: an append-only JSONL file of everything that happened, synced at every point
//! that precedes an action.
//!
//! One line per event ([`Event`]). Each cell's execution is a *try*: `cell_start`, then its
//! `observation`/`attempt`/`decision` events, then `cell_end`. A killed run leaves a try without
//! `cell_end`; the next run starts a new try of that cell and the report uses only the last
//! finished try of each cell, while usage totals count every try (money spent is spent).
//!
//! Crash safety: each line is written with a single `write`. Lines that record a decision —
//! `attempt`, `decision`, `cell_end` — are `fdatasync`ed before the loop goes on, which also makes
//! every earlier line of the file durable; `cell_start` and `observation` lines ride on the next
//! sync. Under group commit ([`Durability::GroupCommit`], the runner's default) the episodes
//! waiting at one moment share one `fdatasync`; the guarantee is the same. So an action never executes before its attempt is on disk, and at most the last line can
//! be torn. Opening a journal whose last line is torn moves that
//! line to `journal.jsonl.torn.<n>` beside it (never silently dropped; see [`crate::jsonl`]) and truncates the journal to its
//! last complete line. Any other bad line is an error naming the file and line.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::action::Action;
use crate::episode::{EpisodeError, StepDecision};
use crate::error::Error;
use crate::jsonl::AppendLog;
use crate::observation::ScreenshotRef;
use crate::record::{Attempt, StopReason, Usage};

/// Journal format version, written into every line.
pub const JOURNAL_VERSION: u32 = 1;

/// Identifies a cell of the grid.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CellKey {
    /// Task id.
    pub task: String,
    /// Seed.
    pub seed: u64,
    /// Agent spec.
    pub agent: String,
    /// Critic spec.
    pub critic: String,
}

impl std::fmt::Display for CellKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} seed={} agent={} critic={}", self.task, self.seed, self.agent, self.critic)
    }
}

/// How a try ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellStatus {
    /// The episode ran and was evaluated.
    Finished,
    /// The episode failed; the error is recorded.
    Errored,
}

/// Per-role usage of one try.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RoleUsage {
    /// The agent's usage.
    pub agent: Usage,
    /// The critic's usage.
    pub critic: Usage,
}

impl RoleUsage {
    /// What one attempt's model calls used: the agent's proposal and, where it judged, the
    /// critic's critique.
    pub fn of_attempt(attempt: &Attempt) -> RoleUsage {
        RoleUsage { agent: attempt.proposal.usage, critic: attempt.critique.as_ref().map(|c| c.usage).unwrap_or_default() }
    }
}

impl std::ops::AddAssign for RoleUsage {
    fn add_assign(&mut self, o: RoleUsage) {
        self.agent += o.agent;
        self.critic += o.critic;
    }
}

/// One line of the journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// A try of a cell begins.
    CellStart {
        /// The cell.
        cell: CellKey,
        /// 1-based try number.
        #[serde(rename = "try")]
        try_no: u32,
        /// Wall-clock time (RFC 3339).
        time: String,
        /// Set when the runner started this try by itself because the previous one lost its
        /// environment (a VM that stopped answering): that try's error.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        retried_after: Option<String>,
    },
    /// An observation: the screen at the start of `step` (or after the last one).
    Observation {
        /// The cell.
        cell: CellKey,
        /// Try number.
        #[serde(rename = "try")]
        try_no: u32,
        /// 1-based step the observation starts.
        step: usize,
        /// The screenshot.
        screenshot: ScreenshotRef,
        /// Content id of the stored UI-element list, if the environment exposes one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        elements: Option<String>,
    },
    /// A judged attempt, journaled before anything executes.
    Attempt {
        /// The cell.
        cell: CellKey,
        /// Try number.
        #[serde(rename = "try")]
        try_no: u32,
        /// 1-based step.
        step: usize,
        /// The attempt.
        #[serde(flatten)]
        attempt: Box<Attempt>,
    },
    /// What the step executes, journaled before it executes.
    Decision {
        /// The cell.
        cell: CellKey,
        /// Try number.
        #[serde(rename = "try")]
        try_no: u32,
        /// The decision.
        #[serde(flatten)]
        decision: StepDecision,
    },
    /// A try ends.
    CellEnd {
        /// The cell.
        cell: CellKey,
        /// Try number.
        #[serde(rename = "try")]
        try_no: u32,
        /// Finished or errored.
        status: CellStatus,
        /// The instruction of this variation.
        #[serde(default)]
        instruction: String,
        /// The environment's score (finished tries).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        score: Option<f64>,
        /// Executed steps.
        #[serde(default)]
        steps: usize,
        /// Why the episode ended (finished tries).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        stop_reason: Option<StopReason>,
        /// The error (errored tries).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<EpisodeError>,
        /// Usage of this try.
        #[serde(default)]
        usage: RoleUsage,
        /// The final screenshot.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        final_screenshot: Option<ScreenshotRef>,
        /// Wall time of the try in milliseconds.
        #[serde(default)]
        elapsed_ms: f64,
    },
    /// The run stopped itself at one of its limits (`--max-error-rate`, `--max-cost`): nothing
    /// more was scheduled, and tries cut off by the stop have no `cell_end` (a re-run resumes
    /// them like tries cut off by a crash).
    RunStopped {
        /// Wall-clock time (RFC 3339).
        time: String,
        /// Which limit, and the figures that reached it.
        #[serde(flatten)]
        stop: RunStop,
        /// Tries still running when the stop came.
        in_flight: usize,
        /// Whether those tries were cut off (a spending cap) or left to finish (an error rate).
        cut_in_flight: bool,
        /// Set when the stop came in an outcome critic's judging pass (`run --outcome-critic`),
        /// after the episodes: that critic, whose running judgements were left to finish and
        /// whose unjudged episodes a re-run judges.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        outcome_critic: Option<String>,
    },
}

/// Why a run stopped itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum RunStop {
    /// The share of this invocation's episodes that errored passed `--max-error-rate`.
    ErrorRate {
        /// Episodes of this invocation that errored (after any automatic re-run).
        errored: usize,
        /// Episodes of this invocation that ended, finished or errored.
        ended: usize,
        /// The limit.
        max_error_rate: f64,
        /// Ended episodes needed before the rate is judged.
        min_episodes: usize,
    },
    /// Everything the run directory spent reached `--max-cost`: its tries' agent and critic calls
    /// and its outcome critics' judgements.
    Cost {
        /// US dollars spent, by every try in the journal and every outcome judgement, when the
        /// stop came.
        spent_usd: f64,
        /// The limit.
        max_cost_usd: f64,
    },
}

impl std::fmt::Display for RunStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunStop::ErrorRate { errored, ended, max_error_rate, .. } => write!(
                f,
                "{errored} of {ended} episodes errored ({:.1} %), past --max-error-rate {:.1} %",
                100.0 * *errored as f64 / (*ended).max(1) as f64,
                100.0 * max_error_rate
            ),
            RunStop::Cost { spent_usd, max_cost_usd } => write!(f, "the run has spent ${spent_usd:.4}, reaching --max-cost ${max_cost_usd:.4}"),
        }
    }
}

/// US dollars the agent and critic calls of every try in `events` cost.
pub(crate) fn spent_by_tries(events: &[Event]) -> f64 {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Attempt { attempt, .. } => Some(RoleUsage::of_attempt(attempt)),
            _ => None,
        })
        .map(|u| u.agent.cost_usd + u.critic.cost_usd)
        .sum()
}

impl Event {
    /// The cell and try an event belongs to; `None` for events of the whole run.
    pub fn cell_try(&self) -> Option<(&CellKey, u32)> {
        match self {
            Event::CellStart { cell, try_no, .. }
            | Event::Observation { cell, try_no, .. }
            | Event::Attempt { cell, try_no, .. }
            | Event::Decision { cell, try_no, .. }
            | Event::CellEnd { cell, try_no, .. } => Some((cell, *try_no)),
            Event::RunStopped { .. } => None,
        }
    }

    /// Whether the journal must be on disk before the loop goes on: the events that precede an
    /// action's execution, the end of a try, and a stop.
    pub fn is_durable_point(&self) -> bool {
        matches!(self, Event::Attempt { .. } | Event::Decision { .. } | Event::CellEnd { .. } | Event::RunStopped { .. })
    }

    /// The executed action, for decisions that execute one.
    pub fn executed_action(&self) -> Option<&Action> {
        match self {
            Event::Decision { decision, .. } => decision.action.as_ref(),
            _ => None,
        }
    }
}

#[derive(Serialize, Deserialize)]
struct Line<T> {
    v: u32,
    #[serde(flatten)]
    event: T,
}

/// An open journal, for appending.
#[derive(Debug)]
pub struct Journal {
    log: AppendLog,
}

/// The outcome of reading a journal.
#[derive(Debug, Default)]
pub struct JournalContents {
    /// Every event, in file order.
    pub events: Vec<Event>,
    /// Where a torn last line was moved, if there was one.
    pub recovered_torn_line: Option<PathBuf>,
}

/// How the journal reaches the disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Durability {
    /// Never synced (benchmarks of the cost of syncing only: a crash can lose any line).
    Off,
    /// Each durable point syncs by itself (one `fdatasync` per attempt, decision and end).
    EachEvent,
    /// Durable points wait for a shared `fdatasync` (group commit): the same guarantee — nothing
    /// executes before its line is on disk — with one sync for all the episodes waiting at once.
    #[default]
    GroupCommit,
}

impl Journal {
    /// Open (creating if needed) the journal at `path` for appending, after recovering a torn last
    /// line. Returns the journal and everything already in it.
    pub fn open(path: &Path, sync: bool) -> Result<(Journal, JournalContents), Error> {
        Self::open_with(path, if sync { Durability::EachEvent } else { Durability::Off })
    }

    /// [`Journal::open`] with a choice of [`Durability`].
    pub fn open_with(path: &Path, durability: Durability) -> Result<(Journal, JournalContents), Error> {
        let (mut log, existing) = AppendLog::open(path, durability != Durability::Off, |n, s| parse_line(path, n, s))?;
        if durability == Durability::GroupCommit {
            log.enable_group_commit()?;
        }
        Ok((Journal { log }, JournalContents { events: existing.records, recovered_torn_line: existing.recovered_torn_line }))
    }

    /// `fdatasync` calls made so far.
    pub fn syncs(&self) -> u64 {
        self.log.syncs()
    }

    /// Append one event; a durable point is on disk when the future resolves (shared with other
    /// appends under group commit).
    pub async fn append_async(&self, event: &Event) -> Result<(), Error> {
        self.log.append_async(&Line { v: JOURNAL_VERSION, event }, event.is_durable_point()).await
    }

    /// The journal's path.
    pub fn path(&self) -> &Path {
        self.log.path()
    }

    /// Append one event; events that are durable points are on disk when this returns.
    pub fn append(&self, event: &Event) -> Result<(), Error> {
        self.log.append(&Line { v: JOURNAL_VERSION, event }, event.is_durable_point())
    }
}

/// Read every event of the journal at `path` without changing it (for reports of runs that are
/// still going or were cut off). A torn last line is left in place and reported as `true`.
pub fn read(path: &Path) -> Result<(Vec<Event>, bool), Error> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut events = Vec::new();
    let mut torn = false;
    let mut lines = bytes.split(|&b| b == b'\n').peekable();
    let mut line_no = 0;
    while let Some(line) = lines.next() {
        line_no += 1;
        let is_last = lines.peek().is_none();
        if is_last {
            // After the final newline `split` yields an empty tail; anything else is torn.
            torn = !line.iter().all(u8::is_ascii_whitespace);
            break;
        }
        let text = std::str::from_utf8(line).map_err(|_| Error::Journal { path: path.to_path_buf(), line: line_no, message: "not UTF-8".into() })?;
        if text.trim().is_empty() {
            continue;
        }
        events.push(parse_line(path, line_no, text)?);
    }
    Ok((events, torn))
}

fn parse_line(path: &Path, line_no: usize, line: &str) -> Result<Event, Error> {
    let value: serde_json::Value =
        serde_json::from_str(line).map_err(|e| Error::Journal { path: path.to_path_buf(), line: line_no, message: format!("not valid JSON ({e})") })?;
    match value.get("v").and_then(serde_json::Value::as_u64) {
        Some(v) if v == u64::from(JOURNAL_VERSION) => {}
        Some(v) => {
            return Err(Error::Journal {
                path: path.to_path_buf(),
                line: line_no,
                message: format!("journal format version {v}, this precritic reads version {JOURNAL_VERSION}"),
            })
        }
        None => return Err(Error::Journal { path: path.to_path_buf(), line: line_no, message: "missing field `v` (not a precritic journal line)".into() }),
    }
    let line: Line<Event> =
        serde_json::from_value(value).map_err(|e| Error::Journal { path: path.to_path_buf(), line: line_no, message: format!("not a journal event ({e})") })?;
    Ok(line.event)
}

#[cfg(test)]
mod tests {
    use std::fs::OpenOptions;
    use std::io::Write;

    use super::*;

    fn start(task: &str) -> Event {
        Event::CellStart {
            cell: CellKey { task: task.into(), seed: 0, agent: "scripted".into(), critic: "none".into() },
            try_no: 1,
            time: "2026-01-01T00:00:00Z".into(),
            retried_after: None,
        }
    }

    #[test]
    fn appends_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("journal.jsonl");
        let (j, c) = Journal::open(&p, true).unwrap();
        assert!(c.events.is_empty());
        j.append(&start("a")).unwrap();
        j.append(&start("b")).unwrap();
        drop(j);
        let (_, c) = Journal::open(&p, true).unwrap();
        assert_eq!(c.events, vec![start("a"), start("b")]);
        assert!(c.recovered_torn_line.is_none());
    }

    #[test]
    fn recovers_a_torn_last_line_without_losing_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("journal.jsonl");
        let (j, _) = Journal::open(&p, false).unwrap();
        j.append(&start("a")).unwrap();
        drop(j);
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(br#"{"v":1,"event":"cell_start","cell":{"ta"#).unwrap();
        drop(f);
        let (j, c) = Journal::open(&p, false).unwrap();
        assert_eq!(c.events, vec![start("a")]);
        let torn = c.recovered_torn_line.expect("torn line saved");
        assert_eq!(std::fs::read_to_string(&torn).unwrap(), r#"{"v":1,"event":"cell_start","cell":{"ta"#);
        j.append(&start("b")).unwrap();
        assert_eq!(read(&p).unwrap(), (vec![start("a"), start("b")], false));
    }

    #[test]
    fn a_corrupt_middle_line_is_an_error_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("journal.jsonl");
        let good = serde_json::to_string(&Line { v: 1, event: &start("a") }).unwrap();
        std::fs::write(&p, format!("{good}\nnot json\n{good}\n")).unwrap();
        let before = std::fs::read(&p).unwrap();
        match Journal::open(&p, false) {
            Err(Error::Journal { line, .. }) => assert_eq!(line, 2),
            other => panic!("{other:?}"),
        }
        assert_eq!(std::fs::read(&p).unwrap(), before, "nothing is changed on error");
    }

    #[test]
    fn foreign_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("journal.jsonl");
        std::fs::write(&p, "{\"hello\": 1}\n").unwrap();
        let e = Journal::open(&p, false).unwrap_err();
        assert!(e.to_string().contains("line 1") && e.to_string().contains("missing field `v`"), "{e}");
    }
}
