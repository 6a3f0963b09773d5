//! Outcome critics: judges of a *finished* episode. Did the agent complete the task?
//!
//! A step critic ([`crate::Critic`]) judges one proposal before it runs; an outcome critic judges
//! the whole trajectory afterwards, from what a reward model would see — the instruction, the
//! executed actions and the last few screens (CUARewardBench's ORM input, OS-Themis' trajectory
//! judge). It scores what nothing else scores: instruction-only tasks (`run --tasks-file`) have no
//! checker, so their episodes end unscored, and an outcome critic gives them a *judged* outcome —
//! reported apart from the environment's scores, never mixed into success rates. Where the
//! environment did score an episode, the judge's answer is compared with it (success is the
//! positive class), which is how a user learns whether to trust the judge on the unscored ones.
//!
//! [`judge_run`] judges every finished episode of a run directory into
//! `RUN_DIR/outcomes/<critic>.jsonl` (append-only, resumable: a killed pass continues where it
//! stopped; a failed call is retried by the next pass) and writes
//! `RUN_DIR/outcomes/<critic>.summary.json`, which the run report shows. Judgements count against
//! the run's `--max-cost` with its episodes' calls: a pass stops starting judgements once the run
//! directory's spend reaches the cap, lets the running ones finish, and records the stop in the
//! journal; a re-run with a higher cap judges the rest.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use async_trait::async_trait;
use serde::{Deserialize, Serialize};
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use crate::action::Action;
use crate::component::{CallFault, ComponentError, ComponentInfo, TaskInfo};
use crate::error::Error;
use crate::journal::{Event, Journal, RunStop};
use crate::jsonl::AppendLog;
use crate::limits::{Monitor, RunLimits};
use crate::observation::{Platform, Screenshot};
use crate::pass::PassObserver;
use crate::record::Usage;
use crate::recorded::{finished_episodes, RecordedEpisode};
use crate::rundir::{Manifest, RunDir, SceneRenderers};
use crate::stats::{AbstainingConfusion, AbstainingMetrics, Interval};

/// The executed actions of the judged trajectory.
#[derive(Debug, Clone, Copy)]
pub enum OutcomeActions<'a> {
    /// Actions precritic executed; the critic quotes them in its own action language.
    Executed(&'a [Action]),
    /// Action texts as a benchmark stores them (pyautogui code, BrowserGym calls), quoted verbatim.
    Recorded(&'a [String]),
}

impl OutcomeActions<'_> {
    /// How many actions.
    pub fn len(&self) -> usize {
        match self {
            OutcomeActions::Executed(a) => a.len(),
            OutcomeActions::Recorded(a) => a.len(),
        }
    }

    /// No action at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Everything an outcome critic may use.
#[derive(Debug, Clone, Copy)]
pub struct OutcomeContext<'a> {
    /// The task.
    pub task: &'a TaskInfo,
    /// The instruction of this episode.
    pub instruction: &'a str,
    /// Its platform.
    pub platform: Platform,
    /// The executed actions, oldest first.
    pub actions: OutcomeActions<'a>,
    /// The last screens of the episode, oldest first; the last one is the final screen. At most
    /// [`OutcomeCritic::max_screenshots`] of them.
    pub screenshots: &'a [Screenshot],
    /// Deterministic per episode: the only randomness a critic should use (and its cache key).
    pub seed: u64,
}

/// An outcome critic's answer.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OutcomeJudgement {
    /// Completed (`Some(true)`), not completed, or no readable answer (`None`).
    pub completed: Option<bool>,
    /// The answer, verbatim.
    pub text: String,
    /// The text part of the prompt it was given (images left out), for inspection.
    #[serde(default)]
    pub prompt: String,
    /// What the judgement cost.
    #[serde(default)]
    pub usage: Usage,
    /// Failed tries of the calls before the one that answered.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<CallFault>,
}

/// Judges whether a finished episode completed its task.
///
/// Contract: must not change anything a later call depends on (judges are shared across
/// concurrent episodes). An answer that cannot be read is `Ok` with `completed: None`; `Err` is
/// for calls that failed.
#[async_trait]
pub trait OutcomeCritic: Send + Sync {
    /// What it is, for summaries.
    fn info(&self) -> ComponentInfo;

    /// How many of the last screens it looks at.
    fn max_screenshots(&self) -> usize;

    /// Judge the episode in `ctx`.
    async fn judge_outcome(&self, ctx: &OutcomeContext<'_>) -> Result<OutcomeJudgement, ComponentError>;
}

/// Which finished episode.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct EpisodeKey {
    /// The cell.
    pub cell: crate::journal::CellKey,
    /// Its try.
    #[serde(rename = "try")]
    pub try_no: u32,
}

/// A line of `outcomes/<critic>.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OutcomeRecord {
    /// The episode.
    #[serde(flatten)]
    pub key: EpisodeKey,
    /// The judging critic.
    pub critic: String,
    /// The environment's score, where it scored the episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    /// The judgement (absent when the call failed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub judgement: Option<OutcomeJudgement>,
    /// The ids of the screens it was shown, oldest first.
    #[serde(default)]
    pub screenshots: Vec<String>,
    /// The failed call, if it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<ComponentError>,
}

impl OutcomeRecord {
    /// The judge's answer: completed, not, or none (unreadable, or the call failed).
    pub fn completed(&self) -> Option<bool> {
        self.judgement.as_ref().and_then(|j| j.completed)
    }
}

/// Settings of a judging pass.
#[derive(Debug, Clone)]
pub struct OutcomeOptions {
    /// Judgements at once.
    pub jobs: usize,
    /// fsync each line.
    pub sync: bool,
    /// Stop starting judgements once the run directory's spend (its tries' calls and every
    /// outcome judgement) reaches this many US dollars (`run --max-cost`).
    pub max_cost_usd: Option<f64>,
}

/// What an outcome critic said of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutcomeSummary {
    /// The judging critic.
    pub critic: String,
    /// Episodes judged.
    pub judged: u64,
    /// Judgements whose call failed (retried by the next pass).
    pub failed: u64,
    /// Answers that could not be read.
    pub unreadable: u64,
    /// Unscored (instruction-only) episodes judged.
    pub unscored: u64,
    /// Of those, judged completed: the judged outcome the environment could not give.
    pub unscored_completed: u64,
    /// Wilson interval (95 %) of the judged success rate of unscored episodes (unreadable answers
    /// count as not completed).
    pub unscored_rate: Interval,
    /// Against the environment's own scores (success = score 1 is the positive class), on the
    /// episodes it scored; `None` when it scored none.
    pub against_scores: Option<AbstainingMetrics>,
    /// Tokens, calls and cost of every judgement.
    pub usage: Usage,
    /// The judgements file.
    pub output: PathBuf,
    /// Why the pass that wrote this summary stopped before judging every episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped: Option<RunStop>,
    /// Finished episodes that pass left unjudged (a re-run judges them).
    #[serde(default)]
    pub unjudged: u64,
}

/// `RUN_DIR/outcomes/<critic>.jsonl`.
pub fn outcomes_path(dir: &Path, critic: &str) -> PathBuf {
    dir.join("outcomes").join(format!("{}.jsonl", crate::spec::slug(critic)))
}

/// US dollars every outcome judgement recorded in `dir` cost, every critic's.
pub fn spent_usd(dir: &Path) -> Result<f64, Error> {
    let folder = dir.join("outcomes");
    let Ok(entries) = std::fs::read_dir(&folder) else { return Ok(0.0) };
    let mut total = 0.0;
    for path in entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "jsonl")) {
        total += read_records(&path)?.iter().filter_map(|r| r.judgement.as_ref()).map(|j| j.usage.cost_usd).sum::<f64>();
    }
    Ok(total)
}

/// Judge every finished episode of `dir` with `critic` that it has not judged yet, until the
/// run directory's spend reaches `opts.max_cost_usd`.
pub async fn judge_run(
    dir: Arc<RunDir>,
    manifest: &Manifest,
    critic: Arc<dyn OutcomeCritic>,
    renderers: SceneRenderers,
    opts: &OutcomeOptions,
    observer: Arc<dyn PassObserver>,
) -> Result<OutcomeSummary, Error> {
    let info = critic.info();
    let (events, _) = crate::journal::read(&dir.journal_path())?;
    let episodes = finished_episodes(manifest, &events);
    let out_path = outcomes_path(dir.root(), &info.spec);
    let (log, existing) = AppendLog::open(&out_path, opts.sync, |line, text| parse_record(&out_path, line, text))?;
    let done: HashSet<EpisodeKey> = existing.records.iter().filter(|r| r.error.is_none()).map(|r| r.key.clone()).collect();
    let work: Vec<usize> =
        (0..episodes.len()).filter(|&i| !done.contains(&EpisodeKey { cell: episodes[i].cell.clone(), try_no: episodes[i].try_no })).collect();
    observer.planned(work.len() + done.len(), done.len());

    let limits = RunLimits { max_cost_usd: opts.max_cost_usd, ..RunLimits::default() };
    let spent_before = if opts.max_cost_usd.is_some() { crate::journal::spent_by_tries(&events) + spent_usd(dir.root())? } else { 0.0 };
    drop(events);
    let monitor = Arc::new(Monitor::new(limits, spent_before));
    // When the cap was reached and how many judgements were running then (the stop's line is
    // written once they have finished).
    let stop_seen: Arc<Mutex<Option<(String, usize)>>> = Arc::new(Mutex::new(None));
    let note_stop = |stop_seen: &Mutex<Option<(String, usize)>>, in_flight: usize| {
        *stop_seen.lock().unwrap_or_else(|p| p.into_inner()) = Some((chrono::Utc::now().to_rfc3339(), in_flight));
    };
    if monitor.check_spend().is_some() {
        note_stop(&stop_seen, 0);
    }
    let unjudged = Arc::new(AtomicU64::new(0));

    let episodes = Arc::new(episodes);
    let log = Arc::new(log);
    let permits = Arc::new(Semaphore::new(opts.jobs.max(1)));
    let mut tasks: JoinSet<Result<(), Error>> = JoinSet::new();
    for i in work {
        let (episodes, log, dir, permits, critic, observer) = (episodes.clone(), log.clone(), dir.clone(), permits.clone(), critic.clone(), observer.clone());
        let (monitor, stop_seen, unjudged) = (monitor.clone(), stop_seen.clone(), unjudged.clone());
        tasks.spawn(async move {
            let Ok(_permit) = permits.acquire_owned().await else { return Ok(()) };
            if monitor.stopped().is_some() {
                unjudged.fetch_add(1, Ordering::SeqCst);
                return Ok(());
            }
            monitor.enter();
            let judged = judge_episode(&dir, &episodes[i], critic.as_ref(), renderers).await;
            monitor.leave();
            let record = judged?;
            log.append(&record, true)?;
            observer.judged();
            if monitor.add_spend(record.judgement.as_ref().map_or(0.0, |j| j.usage.cost_usd)).is_some() {
                note_stop(&stop_seen, monitor.in_flight());
            }
            Ok(())
        });
    }
    crate::pass::drain(tasks, &permits, "an outcome judgement").await?;
    drop(log);
    let stopped = monitor.stopped();
    let seen = stop_seen.lock().unwrap_or_else(|p| p.into_inner()).take();
    if let (Some(stop), Some((time, in_flight))) = (&stopped, seen) {
        tracing::warn!("stopping the outcome critic {}: {stop}; {in_flight} running judgement(s) were left to finish", info.spec);
        let (journal, _) = Journal::open(&dir.journal_path(), opts.sync)?;
        journal.append(&Event::RunStopped { time, stop: stop.clone(), in_flight, cut_in_flight: false, outcome_critic: Some(info.spec.clone()) })?;
    }
    let records = read_records(&out_path)?;
    let mut summary = summarise(&info.spec, &records, out_path.clone());
    summary.stopped = stopped;
    summary.unjudged = unjudged.load(Ordering::SeqCst);
    let text = serde_json::to_vec_pretty(&summary).map_err(|e| Error::Serialize(e.to_string()))?;
    dir.write_atomic(&out_path.with_extension("summary.json"), &text)?;
    Ok(summary)
}

/// The last `k` screens of `ep`: the screens its executed steps were decided on, then the final one.
fn last_screens(ep: &RecordedEpisode, k: usize) -> Vec<&crate::observation::ScreenshotRef> {
    let mut screens: Vec<&crate::observation::ScreenshotRef> =
        ep.steps.iter().filter(|s| s.decision.as_ref().is_some_and(|d| d.action.is_some())).map(|s| &s.screenshot).collect();
    if let Some(f) = &ep.final_screenshot {
        if screens.last().map(|s| &s.id) != Some(&f.id) {
            screens.push(f);
        }
    }
    let skip = screens.len().saturating_sub(k.max(1));
    screens.split_off(skip)
}

async fn judge_episode(dir: &RunDir, ep: &RecordedEpisode, critic: &dyn OutcomeCritic, renderers: SceneRenderers) -> Result<OutcomeRecord, Error> {
    let info = critic.info();
    let actions: Vec<Action> = ep.steps.iter().filter_map(|s| s.decision.as_ref().and_then(|d| d.action.clone())).collect();
    let refs = last_screens(ep, critic.max_screenshots());
    let mut screenshots = Vec::with_capacity(refs.len());
    for r in &refs {
        screenshots.push(dir.load_screenshot(r, renderers)?);
    }
    let seed = crate::rng::derive_seed(&["outcome", &info.spec, &ep.cell.to_string(), &ep.try_no.to_string()]);
    let ctx = OutcomeContext {
        task: &ep.task,
        instruction: &ep.instruction,
        platform: ep.task.platform,
        actions: OutcomeActions::Executed(&actions),
        screenshots: &screenshots,
        seed,
    };
    let mut record = OutcomeRecord {
        key: EpisodeKey { cell: ep.cell.clone(), try_no: ep.try_no },
        critic: info.spec.clone(),
        score: ep.score,
        judgement: None,
        screenshots: refs.iter().map(|r| r.id.clone()).collect(),
        error: None,
    };
    match critic.judge_outcome(&ctx).await {
        Ok(j) => record.judgement = Some(j),
        Err(e) => {
            tracing::warn!(cell = %ep.cell, "the outcome critic's call failed: {e}");
            record.error = Some(e);
        }
    }
    Ok(record)
}

fn parse_record(path: &Path, line: usize, text: &str) -> Result<OutcomeRecord, Error> {
    serde_json::from_str(text).map_err(|e| Error::Line { path: path.to_path_buf(), line, message: format!("not an outcome record ({e})") })
}

/// The records of an outcomes file, in file order (a torn last line — a write in progress — is
/// left out).
pub fn read_records(path: &Path) -> Result<Vec<OutcomeRecord>, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    let mut out = Vec::new();
    for (i, line) in complete.lines().enumerate() {
        if !line.trim().is_empty() {
            out.push(parse_record(path, i + 1, line)?);
        }
    }
    Ok(out)
}

/// The last answered judgement of each episode (a later line for the same episode — a failed call
/// retried — replaces an earlier one).
pub fn latest(records: &[OutcomeRecord]) -> std::collections::HashMap<&EpisodeKey, &OutcomeRecord> {
    let mut last = std::collections::HashMap::new();
    for r in records.iter().filter(|r| r.error.is_none()) {
        last.insert(&r.key, r);
    }
    last
}

/// Summarise an outcomes file.
pub fn summarise(critic: &str, records: &[OutcomeRecord], output: PathBuf) -> OutcomeSummary {
    let last = latest(records);
    let failed = records.iter().filter(|r| r.error.is_some() && !last.contains_key(&r.key)).map(|r| &r.key).collect::<HashSet<_>>().len() as u64;
    let mut confusion = AbstainingConfusion::default();
    let (mut unreadable, mut unscored, mut unscored_completed) = (0, 0, 0);
    let mut usage = Usage::default();
    for r in last.values() {
        let completed = r.completed();
        if completed.is_none() {
            unreadable += 1;
        }
        if let Some(j) = &r.judgement {
            usage += j.usage;
        }
        match r.score {
            Some(score) => confusion.add(completed, score >= 1.0),
            None => {
                unscored += 1;
                if completed == Some(true) {
                    unscored_completed += 1;
                }
            }
        }
    }
    OutcomeSummary {
        critic: critic.to_string(),
        judged: last.len() as u64,
        failed,
        unreadable,
        unscored,
        unscored_completed,
        unscored_rate: crate::stats::wilson(unscored_completed, unscored, crate::stats::Z95),
        against_scores: (confusion.total() > 0).then(|| AbstainingMetrics::of(confusion)),
        usage,
        output,
        stopped: None,
        unjudged: 0,
    }
}

/// Every outcome summary written into a run directory, by critic.
pub fn summaries(dir: &Path) -> Result<Vec<OutcomeSummary>, Error> {
    let folder = dir.join("outcomes");
    let Ok(entries) = std::fs::read_dir(&folder) else { return Ok(Vec::new()) };
    let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.to_string_lossy().ends_with(".summary.json")).collect();
    paths.sort();
    let mut out = Vec::new();
    for p in paths {
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
        out.push(serde_json::from_str(&text).map_err(|e| Error::Line { path: p.clone(), line: 1, message: format!("not an outcome summary ({e})") })?);
    }
    Ok(out)
}

/// The summary as lines for the terminal and `report.md`.
pub fn render_summary(s: &OutcomeSummary) -> String {
    use std::fmt::Write;
    let pct = |x: f64| format!("{:.1}%", x * 100.0);
    let iv = |i: &Interval| format!("[{:.1}, {:.1}]", i.lo * 100.0, i.hi * 100.0);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "outcome critic `{}`: {} episodes judged ({} failed, {} unreadable answers) · {} call(s), ${:.4}",
        s.critic, s.judged, s.failed, s.unreadable, s.usage.calls, s.usage.cost_usd
    );
    if let Some(stop) = &s.stopped {
        let _ = writeln!(out, "  stopped: {stop}; {} finished episode(s) not judged yet (a re-run with a higher --max-cost judges them)", s.unjudged);
    }
    if s.unscored > 0 {
        let _ = writeln!(
            out,
            "  unscored episodes (no checker): {}/{} judged completed, {} {} — a judged outcome, not a success rate",
            s.unscored_completed,
            s.unscored,
            pct(ratio(s.unscored_completed, s.unscored)),
            iv(&s.unscored_rate)
        );
    }
    if let Some(a) = &s.against_scores {
        let c = &a.confusion;
        let _ = writeln!(
            out,
            "  against the environment's scores ({} episodes; success is positive): TP={} FP={} TN={} FN={} undecided={}",
            c.total(),
            c.decided.tp,
            c.decided.fp,
            c.decided.tn,
            c.decided.fn_,
            c.undecided_positive + c.undecided_negative
        );
        let names = ["precision", "NPV", "recall", "specificity", "accuracy"];
        let values = [a.precision, a.npv, a.recall, a.specificity, a.accuracy];
        let parts: Vec<String> = names.iter().zip(values).zip(&a.intervals).map(|((n, v), i)| format!("{n} {} {}", pct(v), iv(i))).collect();
        let _ = writeln!(out, "  {}", parts.join(" · "));
    }
    out
}

fn ratio(a: u64, b: u64) -> f64 {
    crate::stats::ratio(a as f64, b as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::journal::CellKey;

    fn record(task: &str, score: Option<f64>, completed: Option<bool>, failed: bool) -> OutcomeRecord {
        OutcomeRecord {
            key: EpisodeKey { cell: CellKey { task: task.into(), seed: 0, agent: "a".into(), critic: "none".into() }, try_no: 1 },
            critic: "judge".into(),
            score,
            judgement: (!failed).then(|| OutcomeJudgement { completed, text: "t".into(), ..OutcomeJudgement::default() }),
            screenshots: vec![],
            error: failed.then(|| ComponentError::fatal("boom")),
        }
    }

    #[test]
    fn the_summary_keeps_judged_outcomes_apart_from_scored_ones() {
        let records = vec![
            record("a", Some(1.0), Some(true), false),
            record("b", Some(0.0), Some(true), false),
            record("c", Some(0.0), None, false),
            record("d", None, Some(true), false),
            record("e", None, Some(false), false),
            record("f", None, None, true),
            // A failed call retried later: the retry counts, the failure does not.
            record("g", Some(1.0), None, true),
            record("g", Some(1.0), Some(false), false),
        ];
        let s = summarise("judge", &records, PathBuf::from("x"));
        assert_eq!((s.judged, s.failed, s.unreadable, s.unscored, s.unscored_completed), (6, 1, 1, 2, 1));
        let a = s.against_scores.expect("scored episodes were judged");
        assert_eq!((a.confusion.decided.tp, a.confusion.decided.fp, a.confusion.decided.fn_, a.confusion.undecided_negative), (1, 1, 1, 1));
        assert!((a.precision - 0.5).abs() < 1e-12 && (a.specificity - 0.0).abs() < 1e-12);
        let text = render_summary(&s);
        assert!(text.contains("1/2 judged completed") && text.contains("undecided=1"), "{text}");
    }
}
