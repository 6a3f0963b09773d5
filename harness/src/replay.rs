//! `precritic replay`: re-judge every proposal a finished run recorded with another critic,
//! without the environment. How would this critic have voted on the same proposals?
//!
//! It is a counterfactual on the recorded proposals, not an online result: in a live run a
//! different critic changes which proposals the agent makes next. What it answers well is how
//! two critics disagree on identical inputs — and, on simulator runs, how each scores against the
//! step labels (the confusion of "rejected" against "labelled a mistake", as in run reports).
//!
//! Each judgement gets what the loop gave the original critic: the same observation (screenshot
//! and element list, loaded under the recorded ids), the same executed history, step and attempt
//! numbers, and the step label only for critics with [`Privilege::StepLabels`].
//!
//! Output, beside the original verdicts: `RUN_DIR/replays/<critic>.jsonl` (one line per judged
//! attempt, append-only and resumable: a killed replay continues where it stopped) and
//! `RUN_DIR/replays/<critic>.summary.json`.

use std::collections::HashSet;
use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use crate::component::ComponentError;
use crate::error::Error;
use crate::journal::CellKey;
use crate::jsonl::AppendLog;
use crate::privilege;
use crate::record::{Decision, ErrorType, StepLabel, Usage, Verdict};
use crate::recorded::{finished_episodes, RecordedEpisode};
use crate::report::OnlineConfusion;
use crate::rng::AttemptCoordinates;
use crate::rundir::{Manifest, RunDir, SceneRenderers};
use crate::traits::{Critic, CriticContext};

/// Which attempt of which recorded episode.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct AttemptKey {
    /// The original cell.
    pub cell: CellKey,
    /// Its try.
    #[serde(rename = "try")]
    pub try_no: u32,
    /// Step.
    pub step: usize,
    /// Attempt within the step.
    pub attempt: usize,
}

/// A line of `replays/<critic>.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReplayRecord {
    /// The attempt.
    #[serde(flatten)]
    pub key: AttemptKey,
    /// The replaying critic.
    pub critic: String,
    /// What the run decided on this attempt.
    pub original_decision: Decision,
    /// The original critic's verdict.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub original_verdict: Option<Verdict>,
    /// The replaying critic's verdict (absent when its call failed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verdict: Option<Verdict>,
    /// Its p(yes), where it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_yes: Option<f64>,
    /// Its critique.
    #[serde(default)]
    pub critique: String,
    /// Its usage.
    #[serde(default)]
    pub usage: Usage,
    /// The step label recorded for the proposal, where the environment has labels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<StepLabel>,
    /// The failed call, if it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<ComponentError>,
}

impl Versus {
    fn new(original: &str) -> Self {
        Versus {
            original: original.to_string(),
            attempts: 0,
            added_rejections: 0,
            removed_rejections: 0,
            agreements: 0,
            replay_against_labels: None,
            original_against_labels: None,
        }
    }
}

/// Settings of a replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Judgements at once.
    pub jobs: usize,
    /// fsync each line.
    pub sync: bool,
}

pub use crate::pass::PassObserver as ReplayObserver;

/// What the replay found.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReplaySummary {
    /// The replaying critic.
    pub critic: String,
    /// Attempts judged (all replays into this file).
    pub judged: u64,
    /// Calls that failed (retried by the next replay).
    pub failed: u64,
    /// Its verdicts that could not be read.
    pub unparseable: u64,
    /// Attempts where it abstained (left out of the confusion against labels).
    #[serde(default)]
    pub abstained: u64,
    /// Its confusion against the step labels over every judged attempt (rejected vs labelled a
    /// mistake), where there are labels.
    pub against_labels: Option<OnlineConfusion>,
    /// Against each of the run's critics, on the attempts of that critic's cells.
    pub versus: Vec<Versus>,
    /// The judgements file.
    pub output: PathBuf,
}

/// The replaying critic against one of the run's critics, on the same attempts.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Versus {
    /// The run's critic.
    pub original: String,
    /// Attempts of its cells that were judged.
    pub attempts: u64,
    /// Rejections the replaying critic made where the run's critic accepted.
    pub added_rejections: u64,
    /// Acceptances where the run's critic rejected.
    pub removed_rejections: u64,
    /// Same decision.
    pub agreements: u64,
    /// The replaying critic against the labels, on these attempts.
    pub replay_against_labels: Option<OnlineConfusion>,
    /// The run's critic against the labels, on these attempts.
    pub original_against_labels: Option<OnlineConfusion>,
}

/// Re-judge every parseable proposal of `dir`'s finished episodes with `critic`.
pub async fn replay(
    dir: Arc<RunDir>,
    manifest: &Manifest,
    critic: Arc<dyn Critic>,
    renderers: SceneRenderers,
    opts: &ReplayOptions,
    observer: Arc<dyn ReplayObserver>,
) -> Result<ReplaySummary, Error> {
    let info = critic.info();
    let (events, _) = crate::journal::read(&dir.journal_path())?;
    let episodes = finished_episodes(manifest, &events);
    let out_path = dir.root().join("replays").join(format!("{}.jsonl", crate::spec::slug(&info.spec)));
    let (log, existing) = AppendLog::open(&out_path, opts.sync, |line, text| {
        serde_json::from_str::<ReplayRecord>(text).map_err(|e| Error::Line { path: out_path.clone(), line, message: format!("not a replay record ({e})") })
    })?;
    let done: HashSet<AttemptKey> = existing.records.iter().filter(|r| r.error.is_none()).map(|r| r.key.clone()).collect();

    let mut work = Vec::new();
    for (ei, ep) in episodes.iter().enumerate() {
        for (si, st) in ep.steps.iter().enumerate() {
            for (ai, a) in st.attempts.iter().enumerate() {
                if a.proposal.action.is_none() || a.decision == Decision::Errored {
                    continue;
                }
                let key = AttemptKey { cell: ep.cell.clone(), try_no: ep.try_no, step: st.step, attempt: a.attempt };
                if !done.contains(&key) {
                    work.push((ei, si, ai, key));
                }
            }
        }
    }
    observer.planned(work.len() + done.len(), done.len());

    let episodes = Arc::new(episodes);
    let log = Arc::new(log);
    let permits = Arc::new(Semaphore::new(opts.jobs.max(1)));
    let mut tasks: JoinSet<Result<(), Error>> = JoinSet::new();
    for (ei, si, ai, key) in work {
        let (episodes, log, dir, permits, critic, observer) = (episodes.clone(), log.clone(), dir.clone(), permits.clone(), critic.clone(), observer.clone());
        tasks.spawn(async move {
            let Ok(_permit) = permits.acquire_owned().await else { return Ok(()) };
            let ep = &episodes[ei];
            let record = judge_attempt(&dir, ep, si, ai, key, critic.as_ref(), renderers).await?;
            log.append(&record, true)?;
            observer.judged();
            Ok(())
        });
    }
    crate::pass::drain(tasks, &permits, "a replay task").await?;
    drop(log);

    let (records, _) = read_records(&out_path)?;
    let summary = summarise(&info.spec, &records, manifest, out_path.clone());
    let summary_path = out_path.with_extension("summary.json");
    let text = serde_json::to_vec_pretty(&summary).map_err(|e| Error::Serialize(e.to_string()))?;
    dir.write_atomic(&summary_path, &text)?;
    Ok(summary)
}

async fn judge_attempt(
    dir: &RunDir,
    ep: &RecordedEpisode,
    si: usize,
    ai: usize,
    key: AttemptKey,
    critic: &dyn Critic,
    renderers: SceneRenderers,
) -> Result<ReplayRecord, Error> {
    let st = &ep.steps[si];
    let attempt = &st.attempts[ai];
    let info = critic.info();
    let observation = ep.observation(st, dir, renderers)?;
    let history = ep.history_before(st.step, dir, renderers)?;
    // The seed the loop would have drawn had this critic been in the cell.
    let at = AttemptCoordinates { agent: &ep.cell.agent, critic: &info.spec, task: &ep.task.id, seed: ep.cell.seed, step: st.step, attempt: attempt.attempt };
    let ctx = CriticContext {
        task: &ep.task,
        observation: &observation,
        history: &history,
        step: st.step,
        attempt: attempt.attempt,
        seed: at.critic_seed(),
        label: privilege::step_label_for(&info, attempt.label.as_ref()),
        recorded: None,
    };
    let outcome = critic.judge(&ctx, &attempt.proposal).await;
    let mut record = ReplayRecord {
        key,
        critic: info.spec.clone(),
        original_decision: attempt.decision,
        original_verdict: attempt.critique.as_ref().map(|c| c.verdict),
        verdict: None,
        p_yes: None,
        critique: String::new(),
        usage: Usage::default(),
        label: attempt.label.clone(),
        error: None,
    };
    match outcome {
        Ok(c) => {
            record.verdict = Some(c.verdict);
            record.p_yes = c.p_yes;
            record.critique = c.text;
            record.usage = c.usage;
        }
        Err(e) => {
            tracing::warn!(cell = %ep.cell, step = st.step, attempt = attempt.attempt, "the critic's call failed: {e}");
            record.error = Some(e);
        }
    }
    Ok(record)
}

fn read_records(path: &std::path::Path) -> Result<(Vec<ReplayRecord>, bool), Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        out.push(serde_json::from_str(line).map_err(|e| Error::Line {
            path: path.to_path_buf(),
            line: i + 1,
            message: format!("not a replay record ({e})"),
        })?);
    }
    Ok((out, false))
}

/// Summarise replay records (the last successful judgement of each attempt).
pub fn summarise(critic: &str, records: &[ReplayRecord], manifest: &Manifest, output: PathBuf) -> ReplaySummary {
    let mut last: std::collections::HashMap<&AttemptKey, &ReplayRecord> = std::collections::HashMap::new();
    let mut failed_keys = HashSet::new();
    for r in records {
        if r.error.is_some() {
            failed_keys.insert(&r.key);
        } else {
            last.insert(&r.key, r);
        }
    }
    let failed = failed_keys.iter().filter(|k| !last.contains_key(*k)).count() as u64;
    type Labels = Vec<(bool, bool, Option<ErrorType>)>;
    let mut all: Labels = Vec::new();
    let mut groups: Vec<(Versus, Labels, Labels)> = manifest.critics.iter().map(|c| (Versus::new(&c.spec), Vec::new(), Vec::new())).collect();
    let (mut unparseable, mut abstained) = (0, 0);
    for r in last.values() {
        let verdict = r.verdict.unwrap_or(Verdict::Unparseable);
        match verdict {
            Verdict::Unparseable => unparseable += 1,
            Verdict::Abstained => {
                abstained += 1;
                continue;
            }
            Verdict::Yes | Verdict::No => {}
        }
        let rejects = verdict == Verdict::No;
        let originally_rejected = r.original_decision == Decision::Rejected;
        let gi = match groups.iter().position(|g| g.0.original == r.key.cell.critic) {
            Some(i) => i,
            None => {
                groups.push((Versus::new(&r.key.cell.critic), Vec::new(), Vec::new()));
                groups.len() - 1
            }
        };
        let g = &mut groups[gi];
        g.0.attempts += 1;
        match (originally_rejected, rejects) {
            (false, true) => g.0.added_rejections += 1,
            (true, false) => g.0.removed_rejections += 1,
            _ => g.0.agreements += 1,
        }
        if let Some(l) = &r.label {
            all.push((rejects, !l.acceptable, l.error));
            g.1.push((rejects, !l.acceptable, l.error));
            g.2.push((originally_rejected, !l.acceptable, l.error));
        }
    }
    let versus = groups
        .into_iter()
        .filter(|g| g.0.attempts > 0)
        .map(|(mut v, mine, theirs)| {
            v.replay_against_labels = OnlineConfusion::from_labels(mine);
            v.original_against_labels = OnlineConfusion::from_labels(theirs);
            v
        })
        .collect();
    ReplaySummary {
        critic: critic.to_string(),
        judged: last.len() as u64,
        failed,
        unparseable,
        abstained,
        against_labels: OnlineConfusion::from_labels(all),
        versus,
        output,
    }
}

/// The summary as a table for the terminal.
pub fn render_summary(s: &ReplaySummary) -> String {
    use std::fmt::Write;
    let pct = |x: f64| format!("{:.1}%", x * 100.0);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "replayed `{}` on {} recorded proposals ({} failed, {} unreadable verdicts, {} abstentions)",
        s.critic, s.judged, s.failed, s.unparseable, s.abstained
    );
    let _ = writeln!(out, "(a counterfactual on the recorded proposals: a live run with this critic would have seen other proposals)");
    if let Some(c) = &s.against_labels {
        let _ = writeln!(
            out,
            "\nagainst the step labels (rejected vs labelled a mistake): TP={} FP={} TN={} FN={}  precision {}  recall {}  F1 {}",
            c.confusion.tp,
            c.confusion.fp,
            c.confusion.tn,
            c.confusion.fn_,
            pct(c.precision),
            pct(c.recall),
            pct(c.f1)
        );
        for (e, caught) in &c.by_error {
            let _ = writeln!(out, "  {:<5} caught {}/{}", e.code(), caught.rejected, caught.proposals);
        }
    }
    let _ = writeln!(
        out,
        "\n{:<28} {:>8} {:>10} {:>10} {:>10} {:>14} {:>14}",
        "versus the run's critic", "attempts", "+rejects", "-rejects", "agree", "its recall", "replay recall"
    );
    for v in &s.versus {
        let recall = |c: &Option<OnlineConfusion>| c.as_ref().map_or("-".to_string(), |c| pct(c.recall));
        let _ = writeln!(
            out,
            "{:<28} {:>8} {:>10} {:>10} {:>10} {:>14} {:>14}",
            v.original,
            v.attempts,
            v.added_rejections,
            v.removed_rejections,
            v.agreements,
            recall(&v.original_against_labels),
            recall(&v.replay_against_labels)
        );
    }
    let _ = writeln!(out, "\njudgements: {}", s.output.display());
    out
}
