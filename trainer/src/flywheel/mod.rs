//! The data flywheel (OS-Oracle §5, "Data Quality Control"): judge every executed step of agent
//! runs with a critic, keep what a filter policy accepts, and write the agent's training data —
//! SFT conversations and (rejected, chosen) preference pairs — with a report of what was kept and,
//! where step labels exist, how clean it is.
//!
//! This module reads finished run directories and judgements; it must not roll anything out (the
//! runner does), call critics (`precritic replay` does, and writes `replays/<critic>.jsonl`), or
//! build an agent's prompt (the agents do: a [`agent_data::PromptFormat`] passed in from the binary
//! wraps their builders, so the training prompt is the online one).
//!
//! Judges: [`Judge::Recorded`] reads the verdicts the online critic recorded; [`Judge::Replayed`]
//! reads a replay's verdicts for the same attempts. Only executed attempts become SFT samples;
//! attempts that did not execute appear only as the rejected side of a pair.

pub mod agent_data;
pub mod policy;
pub mod report;
pub mod tasks;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use harness::journal::CellKey;
use harness::observation::ScreenshotRef;
use harness::record::{Decision, StepLabel, Verdict};
use harness::recorded::finished_episodes;
use harness::replay::{AttemptKey, ReplayRecord};
use harness::rundir::RunDir;
use harness::{Action, Platform};

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
pub enum FlywheelError {
    /// A run directory, journal or replay file error.
    #[error(transparent)]
    Harness(#[from] harness::Error),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Inputs that cannot be used.
    #[error("{0}")]
    Usage(String),
    /// A step the prompt format cannot express (its action, or one in its history, has no
    /// equivalent in the agent's action language): the sample is left out and counted.
    #[error("{0}")]
    Unrepresentable(String),
    /// An image that could not be rendered or stored.
    #[error("{what}: {message}")]
    Image {
        /// Which image.
        what: String,
        /// Why.
        message: String,
    },
}

impl FlywheelError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        FlywheelError::Io { path: path.to_path_buf(), source }
    }
}

/// Whose verdicts decide.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Judge {
    /// The critic the run had online.
    Recorded,
    /// A critic that re-judged the run's proposals (`precritic replay`).
    Replayed {
        /// Its spec.
        critic: String,
    },
}

impl Judge {
    /// `recorded`, or the critic's spec.
    pub fn name(&self) -> String {
        match self {
            Judge::Recorded => "recorded".into(),
            Judge::Replayed { critic } => critic.clone(),
        }
    }

    /// A folder name for the judge's outputs.
    pub fn slug(&self) -> String {
        harness::spec::slug(&self.name())
    }
}

/// One proposal of a step and the judge's verdict on it.
#[derive(Debug, Clone)]
pub struct JudgedAttempt {
    /// 1-based attempt number.
    pub attempt: usize,
    /// The agent's raw output.
    pub raw: String,
    /// The parsed action.
    pub action: Action,
    /// The agent's thought, where it gave one.
    pub thought: Option<String>,
    /// The judge's verdict (`None`: the judge has none for it — a failed call).
    pub verdict: Option<Verdict>,
    /// The judge's critique.
    pub critique: Option<String>,
    /// The environment's step label, where it has one.
    pub label: Option<StepLabel>,
}

impl JudgedAttempt {
    /// The judge said Yes. Unreadable verdicts, abstentions and missing ones are not a Yes.
    pub fn accepted(&self) -> bool {
        self.verdict == Some(Verdict::Yes)
    }

    /// The judge said No.
    pub fn rejected(&self) -> bool {
        self.verdict == Some(Verdict::No)
    }
}

/// One executed step.
#[derive(Debug, Clone)]
pub struct JudgedStep {
    /// 1-based step number.
    pub step: usize,
    /// The screen it was decided on.
    pub screenshot: ScreenshotRef,
    /// The attempt that executed.
    pub executed: JudgedAttempt,
    /// The step's other parseable attempts (rejected online, or regenerated after one).
    pub others: Vec<JudgedAttempt>,
}

/// One finished episode, judged.
#[derive(Debug, Clone)]
pub struct JudgedEpisode {
    /// The run directory.
    pub run: PathBuf,
    /// The run directory's name.
    pub run_name: String,
    /// The cell.
    pub cell: CellKey,
    /// Its try.
    pub try_no: u32,
    /// The instruction.
    pub instruction: String,
    /// The platform.
    pub platform: Platform,
    /// The environment's score; `None` for unscored episodes.
    pub score: Option<f64>,
    /// The outcome critic's judgement (`--outcome-critic`): completed, not, or none (no outcome
    /// critic, an unreadable answer, or no judgement of this episode).
    pub judged_completed: Option<bool>,
    /// The executed steps, in order (a step that executed nothing ends the list).
    pub steps: Vec<JudgedStep>,
}

impl JudgedEpisode {
    /// Succeeded, failed, or unscored (`None`).
    pub fn succeeded(&self) -> Option<bool> {
        self.score.map(|s| s >= 1.0)
    }

    /// `run/task#seed#agent#critic`, for provenance.
    pub fn id(&self) -> String {
        format!("{}/{}#{}#{}#{}", self.run_name, self.cell.task, self.cell.seed, self.cell.agent, self.cell.critic)
    }
}

/// The judge's verdicts for a run: the recorded ones, or a replay file's.
fn replay_verdicts(dir: &RunDir, critic: &str) -> Result<HashMap<AttemptKey, ReplayRecord>, FlywheelError> {
    let path = dir.root().join("replays").join(format!("{}.jsonl", harness::spec::slug(critic)));
    if !path.is_file() {
        return Err(FlywheelError::Usage(format!(
            "{}: no judgements by {critic:?} ({} does not exist): judge the run first (`precritic replay {} --critic {critic}`, or `flywheel filter --critic`)",
            dir.root().display(),
            path.display(),
            dir.root().display()
        )));
    }
    let text = std::fs::read_to_string(&path).map_err(|e| FlywheelError::io(&path, e))?;
    let mut records = Vec::new();
    // A last line without its newline is a write in progress (or torn): not a judgement yet.
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    for (i, line) in complete.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let r: ReplayRecord =
            serde_json::from_str(line).map_err(|e| harness::Error::Line { path: path.clone(), line: i + 1, message: format!("not a replay record ({e})") })?;
        records.push(r);
    }
    // A later line for the same attempt (a failed call retried) replaces the earlier one.
    Ok(records.into_iter().map(|r| (r.key.clone(), r)).collect())
}

/// The outcome critic `critic`'s judgements of the run in `dir` (`RUN_DIR/outcomes/<critic>.jsonl`).
fn outcome_judgements(dir: &RunDir, critic: &str) -> Result<Vec<harness::outcome::OutcomeRecord>, FlywheelError> {
    let path = harness::outcome::outcomes_path(dir.root(), critic);
    if !path.is_file() {
        return Err(FlywheelError::Usage(format!(
            "{}: no outcome judgements by {critic:?} ({} does not exist): judge the run first (`flywheel filter --outcome-critic {critic}`)",
            dir.root().display(),
            path.display()
        )));
    }
    Ok(harness::outcome::read_records(&path)?)
}

/// Every finished episode of the run at `path`, judged by `judge` (and, with `outcome_critic`,
/// its episodes' outcomes as that outcome critic judged them).
pub fn judged_episodes(path: &Path, judge: &Judge, outcome_critic: Option<&str>) -> Result<Vec<JudgedEpisode>, FlywheelError> {
    let (dir, manifest) = RunDir::open(path)?;
    let outcome_records = match outcome_critic {
        Some(c) => outcome_judgements(&dir, c)?,
        None => Vec::new(),
    };
    let outcomes = harness::outcome::latest(&outcome_records);
    let (events, _) = harness::journal::read(&dir.journal_path())?;
    let episodes = finished_episodes(&manifest, &events);
    let replayed = match judge {
        Judge::Recorded => None,
        Judge::Replayed { critic } => Some(replay_verdicts(&dir, critic)?),
    };
    let run_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
    let mut out = Vec::with_capacity(episodes.len());
    for ep in episodes {
        let mut steps = Vec::with_capacity(ep.steps.len());
        for st in &ep.steps {
            let Some(executed_no) = st.decision.as_ref().and_then(|d| d.executed) else { break };
            let mut executed = None;
            let mut others = Vec::new();
            for a in &st.attempts {
                let Some(action) = a.proposal.action.clone() else { continue };
                if a.decision == Decision::Errored && a.attempt != executed_no {
                    continue;
                }
                let (verdict, critique) = match &replayed {
                    None => (a.critique.as_ref().map(|c| c.verdict), a.critique.as_ref().map(|c| c.text.clone())),
                    Some(records) => {
                        let key = AttemptKey { cell: ep.cell.clone(), try_no: ep.try_no, step: st.step, attempt: a.attempt };
                        match records.get(&key) {
                            Some(r) => (r.verdict, Some(r.critique.clone())),
                            None => (None, None),
                        }
                    }
                };
                let judged = JudgedAttempt {
                    attempt: a.attempt,
                    raw: a.proposal.raw.clone(),
                    action,
                    thought: a.proposal.thought.clone(),
                    verdict,
                    critique,
                    label: a.label.clone(),
                };
                if a.attempt == executed_no {
                    executed = Some(judged);
                } else {
                    others.push(judged);
                }
            }
            let Some(executed) = executed else { break };
            steps.push(JudgedStep { step: st.step, screenshot: st.screenshot.clone(), executed, others });
        }
        out.push(JudgedEpisode {
            run: path.to_path_buf(),
            run_name: run_name.clone(),
            cell: ep.cell.clone(),
            try_no: ep.try_no,
            instruction: ep.instruction.clone(),
            platform: ep.task.platform,
            score: ep.score,
            judged_completed: outcomes.get(&harness::outcome::EpisodeKey { cell: ep.cell.clone(), try_no: ep.try_no }).and_then(|r| r.completed()),
            steps,
        });
    }
    if out.iter().all(|e| e.steps.is_empty()) {
        return Err(FlywheelError::Usage(format!("{}: the run has no executed steps (no finished episode took an action)", path.display())));
    }
    Ok(out)
}
/// Filter the episodes of `runs` as each judge saw them (recorded verdicts, or a replay file
/// already written) with every policy into `opts.out`: per (judge, policy) the agent's
/// conversations and preference pairs, then `dataset_info.json` for LLaMA-Factory, `report.json`
/// and `report.md`. Every run is read before anything is written.
pub fn filter_into(
    opts: &agent_data::ExportOptions<'_>,
    runs: &[PathBuf],
    judges: &[Judge],
    policies: &[policy::Policy],
    outcome_critic: Option<&str>,
) -> Result<report::Report, FlywheelError> {
    if outcome_critic.is_none() && policies.iter().any(|p| p.outcome == policy::OutcomeRequirement::JudgedSuccess) {
        return Err(FlywheelError::Usage("a +judged-success policy needs an outcome critic (--outcome-critic SPEC) to judge the episodes".into()));
    }
    let mut judged = Vec::new();
    for judge in judges {
        let mut episodes = Vec::new();
        for run in runs {
            episodes.extend(judged_episodes(run, judge, outcome_critic)?);
        }
        judged.push((judge, episodes));
    }
    let mut outcomes = Vec::new();
    if let Some(critic) = outcome_critic {
        for run in runs {
            let (dir, _) = RunDir::open(run)?;
            let records = outcome_judgements(&dir, critic)?;
            outcomes.push(report::RunOutcomes {
                run: run.display().to_string(),
                summary: harness::outcome::summarise(critic, &records, harness::outcome::outcomes_path(dir.root(), critic)),
            });
        }
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| FlywheelError::io(&opts.out, e))?;
    let mut filters = Vec::new();
    for (judge, episodes) in &judged {
        filters.extend(agent_data::export(opts, judge, policies, episodes)?);
    }
    let report = report::Report {
        precritic_version: env!("CARGO_PKG_VERSION").to_string(),
        runs: runs.iter().map(|r| r.display().to_string()).collect(),
        format: opts.format.name().to_string(),
        repeat: opts.repeat,
        filters,
        outcomes,
    };
    let write = |name: &str, text: String| harness::rundir::write_file_atomic(&opts.out.join(name), text.as_bytes(), false);
    let pretty = |v: &serde_json::Value| serde_json::to_string_pretty(v).map_err(|e| FlywheelError::Usage(e.to_string()));
    write("dataset_info.json", format!("{}\n", pretty(&agent_data::dataset_info(judges, policies))?))?;
    let report_json = serde_json::to_value(&report).map_err(|e| FlywheelError::Usage(e.to_string()))?;
    write("report.json", format!("{}\n", pretty(&report_json)?))?;
    write("report.md", report::render(&report))?;
    Ok(report)
}
