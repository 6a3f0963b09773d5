//! Reports: a pure function of a run directory's manifest and journal.
//!
//! This module aggregates (the types and [`build`]); [`render`] turns a report into Markdown,
//! CSV and the terminal table; the viewer draws from the same [`Report`].
//!
//! Per (agent, critic) group: success rate with a 95 % Wilson interval; the paired difference to the
//! baseline critic (`none` when the run has it) on identical (task, seed) cells, with Newcombe's
//! interval and an exact McNemar p-value; attempts per step; rejection rate; the critic's online
//! confusion against the environment's step labels (a rejection is a positive; a labelled-bad
//! proposal is a true positive); usage and cost per role, for the reported tries and for every try
//! ever made (money spent on cut-off tries is still spent).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

pub mod render;

pub use render::{render_csv, render_markdown, render_stop, summary_table, write};

use crate::journal::{CellKey, CellStatus, Event, RoleUsage};
use crate::record::{Decision, ErrorType, StepOutcome, StopReason, Verdict};
use crate::rundir::Manifest;
use crate::stats::{ratio, wilson, Confusion, Interval, PairedCounts, Z95};

/// Writes an environment's own files into a finished run directory (OSWorld's result layout,
/// AndroidWorld's summary) once its report is written; returns lines to print. `envs::run_extras`
/// finds an environment's hook by its name.
pub type RunExtras = fn(&crate::rundir::RunDir, &crate::rundir::Manifest, &Report) -> Result<Vec<String>, crate::Error>;
/// A score at or above this counts as a success.
pub const SUCCESS_THRESHOLD: f64 = 1.0 - 1e-9;

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// About the run.
    pub run: RunSummary,
    /// One entry per (agent, critic).
    pub groups: Vec<GroupReport>,
    /// Successes per task and group.
    pub tasks: Vec<TaskRow>,
    /// One entry per cell.
    pub cells: Vec<CellReport>,
    /// What outcome critics judged of the run's finished episodes (`run --outcome-critic`):
    /// judged outcomes of unscored episodes, and each judge against the environment's scores.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub outcomes: Vec<crate::outcome::OutcomeSummary>,
}

/// About the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The environment spec.
    pub environment: String,
    /// When the directory was created.
    pub created: String,
    /// precritic version of the last invocation.
    pub precritic_version: String,
    /// Git revision of the last invocation.
    pub git_revision: String,
    /// How many commands wrote into the directory.
    pub invocations: usize,
    /// Cells in the journal.
    pub cells: usize,
    /// Cells with a finished (scored) try.
    pub finished: usize,
    /// Cells whose finished try was on an instruction-only task (no score).
    #[serde(default)]
    pub unscored: usize,
    /// Cells whose reported try errored.
    pub errored: usize,
    /// Cells started but never ended (a run still going, or cut off and not resumed).
    pub incomplete: usize,
    /// Tries, including cut-off and errored ones.
    pub tries: usize,
    /// Cells whose reported try is an automatic re-run after the environment failed (a VM or
    /// emulator that stopped answering); their `retried_after` says why.
    #[serde(default)]
    pub retried: usize,
    /// Usage of every try ever made.
    pub spent: RoleUsage,
    /// Every time the run stopped itself at a limit (`--max-error-rate`, `--max-cost`), oldest
    /// first.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stops: Vec<StopRecord>,
    /// Failed tries of model calls over every try, by kind (`rate_limited`, `server_error`, …):
    /// what the run went through, including calls that succeeded in the end.
    #[serde(default)]
    pub faults: BTreeMap<String, u64>,
}

/// A stop at a limit, as the journal recorded it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StopRecord {
    /// When (RFC 3339).
    pub time: String,
    /// The stop in words.
    pub reason: String,
    /// The limit and its figures.
    pub stop: crate::journal::RunStop,
    /// Tries running when it came.
    pub in_flight: usize,
    /// Whether they were cut off (and resume on the next invocation) or left to finish.
    pub cut_in_flight: bool,
    /// The outcome critic whose judging pass the stop came in (then `in_flight` counts its
    /// running judgements); `None` for a stop among the episodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outcome_critic: Option<String>,
}

/// The paired comparison of a group with its baseline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedComparison {
    /// Baseline critic spec.
    pub baseline: String,
    /// Pairs: (task, seed) cells finished under both.
    pub pairs: u64,
    /// Success-rate difference, this group minus the baseline.
    pub difference: f64,
    /// Newcombe 95 % interval of the difference.
    pub ci95: Interval,
    /// Pairs this group solved and the baseline did not.
    pub helped: u64,
    /// Pairs the baseline solved and this group did not.
    pub hurt: u64,
    /// Exact McNemar p-value.
    pub mcnemar_p: f64,
}

/// Per-error-type recall of the critic.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Caught {
    /// Labelled-bad proposals of this type that were judged.
    pub proposals: u64,
    /// Of those, rejected.
    pub rejected: u64,
}

/// The critic's online confusion against step labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OnlineConfusion {
    /// Rejection = positive; labelled unacceptable = truly positive.
    pub confusion: Confusion,
    /// Of rejections, the share that were labelled bad.
    pub precision: f64,
    /// Of labelled-bad proposals, the share rejected.
    pub recall: f64,
    /// F1 of the two.
    pub f1: f64,
    /// Recall per error type.
    pub by_error: BTreeMap<ErrorType, Caught>,
}

impl OnlineConfusion {
    /// From the counts.
    pub fn new(confusion: Confusion, by_error: BTreeMap<ErrorType, Caught>) -> Self {
        OnlineConfusion { confusion, precision: confusion.precision(), recall: confusion.recall(), f1: confusion.f1(), by_error }
    }

    /// Count labelled judgements: (rejected, labelled bad, its error type).
    pub fn from_labels(labels: impl IntoIterator<Item = (bool, bool, Option<ErrorType>)>) -> Option<Self> {
        let mut confusion = Confusion::default();
        let mut by_error: BTreeMap<ErrorType, Caught> = BTreeMap::new();
        let mut any = false;
        for (flagged, bad, err) in labels {
            any = true;
            confusion.add(flagged, bad);
            if let (true, Some(e)) = (bad, err) {
                let entry = by_error.entry(e).or_default();
                entry.proposals += 1;
                entry.rejected += u64::from(flagged);
            }
        }
        any.then(|| OnlineConfusion::new(confusion, by_error))
    }
}

/// One (agent, critic) group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupReport {
    /// Agent spec.
    pub agent: String,
    /// Critic spec.
    pub critic: String,
    /// The critic reads privileged labels (an upper bound, not a deployable critic).
    pub critic_privileged: bool,
    /// Finished episodes.
    pub episodes: u64,
    /// Errored cells.
    pub errored: u64,
    /// Incomplete cells.
    pub incomplete: u64,
    /// Episodes of instruction-only tasks (no score: not in `episodes` or the success rate; their
    /// steps count in the critic statistics).
    #[serde(default)]
    pub unscored: u64,
    /// Successful episodes.
    pub successes: u64,
    /// Successes / episodes.
    pub success_rate: f64,
    /// Wilson 95 % interval of the success rate.
    pub ci95: Interval,
    /// Mean score (differs from the success rate where scores are fractional).
    pub mean_score: f64,
    /// Comparison with the baseline critic on identical cells.
    pub vs_baseline: Option<PairedComparison>,
    /// Executed steps, all episodes.
    pub steps: u64,
    /// Decided steps (executed or stopped).
    pub decided_steps: u64,
    /// Attempts, all episodes.
    pub attempts: u64,
    /// Attempts / decided steps.
    pub attempts_per_step: f64,
    /// Attempts the critic judged (a Yes, a No, or an unreadable verdict).
    pub judged: u64,
    /// Attempts where the critic abstained (it had nothing to judge by); counted apart from
    /// `judged` and left out of the confusion against labels.
    #[serde(default)]
    pub abstained: u64,
    /// Attempts whose critic call failed for good and that went on under `--on-critic-error
    /// accept|reject`; counted apart from `judged`.
    #[serde(default)]
    pub critic_failures: u64,
    /// Judged attempts rejected.
    pub rejected: u64,
    /// Rejected / judged.
    pub rejection_rate: f64,
    /// Verdicts the parser could not read.
    pub unparseable_verdicts: u64,
    /// Proposals the agent's parser could not read.
    pub unparseable_proposals: u64,
    /// Steps where every attempt was rejected.
    pub all_rejected_steps: u64,
    /// Online confusion, where the environment labels steps.
    pub online: Option<OnlineConfusion>,
    /// Usage of the reported tries.
    pub usage: RoleUsage,
    /// Usage of every try of this group's cells.
    pub spent: RoleUsage,
    /// Mean critic latency per call, in milliseconds.
    pub critic_ms_per_call: f64,
    /// Cost per executed step, by role.
    pub cost_per_step: RoleCost,
    /// Cost per attempt, by role.
    pub cost_per_attempt: RoleCost,
}

/// A cost split by role.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RoleCost {
    /// Agent cost in USD.
    pub agent: f64,
    /// Critic cost in USD.
    pub critic: f64,
}

/// Successes of one task per group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRow {
    /// Task id.
    pub task: String,
    /// Agent spec.
    pub agent: String,
    /// Per critic: (successes, finished).
    pub by_critic: Vec<(String, u64, u64)>,
}

/// How a cell's reported try stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellState {
    /// The episode ran and was evaluated.
    Finished,
    /// The episode failed; the error is recorded.
    Errored,
    /// Started but never ended (a run still going, or cut off and not resumed).
    Incomplete,
    /// The episode ran on an instruction-only task, which nothing evaluates: neither a success
    /// nor a failure, and left out of success rates.
    Unscored,
}

impl CellState {
    /// The snake_case name (`finished`, `errored`, `incomplete`).
    pub fn as_str(self) -> &'static str {
        match self {
            CellState::Finished => "finished",
            CellState::Errored => "errored",
            CellState::Incomplete => "incomplete",
            CellState::Unscored => "unscored",
        }
    }
}

impl From<CellStatus> for CellState {
    fn from(s: CellStatus) -> Self {
        match s {
            CellStatus::Finished => CellState::Finished,
            CellStatus::Errored => CellState::Errored,
        }
    }
}

/// The reported try of one cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellReport {
    /// Task id.
    pub task: String,
    /// Seed.
    pub seed: u64,
    /// Agent spec.
    pub agent: String,
    /// Critic spec.
    pub critic: String,
    /// Which try is reported.
    #[serde(rename = "try")]
    pub try_no: u32,
    /// Finished, errored or incomplete.
    pub status: CellState,
    /// Instruction of this variation.
    pub instruction: String,
    /// Score.
    pub score: Option<f64>,
    /// Score at or above [`SUCCESS_THRESHOLD`].
    pub success: bool,
    /// Executed steps.
    pub steps: usize,
    /// Attempts.
    pub attempts: u64,
    /// Rejected attempts.
    pub rejected: u64,
    /// Why it stopped.
    pub stop_reason: Option<StopReason>,
    /// The error, for errored cells.
    pub error: Option<String>,
    /// Set when this try re-ran the episode after its environment failed: that failure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retried_after: Option<String>,
}

#[derive(Default)]
struct TryAgg {
    retried_after: Option<String>,
    attempts: u64,
    judged: u64,
    abstained: u64,
    critic_failures: u64,
    faults: BTreeMap<String, u64>,
    rejected: u64,
    unparseable_verdicts: u64,
    unparseable_proposals: u64,
    decided: u64,
    all_rejected: u64,
    labels: Vec<(bool, bool, Option<ErrorType>)>,
    usage: RoleUsage,
    end: Option<EndInfo>,
}

struct EndInfo {
    status: CellStatus,
    score: Option<f64>,
    steps: usize,
    stop_reason: Option<StopReason>,
    error: Option<String>,
    instruction: String,
    usage: RoleUsage,
}

/// Build the report from a manifest and the journal's events.
pub fn build(manifest: &Manifest, events: &[Event]) -> Report {
    let mut tries: BTreeMap<(CellKey, u32), TryAgg> = BTreeMap::new();
    let mut stops = Vec::new();
    for ev in events {
        let Some((cell, try_no)) = ev.cell_try() else {
            if let Event::RunStopped { time, stop, in_flight, cut_in_flight, outcome_critic } = ev {
                stops.push(StopRecord {
                    time: time.clone(),
                    reason: stop.to_string(),
                    stop: stop.clone(),
                    in_flight: *in_flight,
                    cut_in_flight: *cut_in_flight,
                    outcome_critic: outcome_critic.clone(),
                });
            }
            continue;
        };
        let agg = tries.entry((cell.clone(), try_no)).or_default();
        match ev {
            Event::Attempt { attempt, .. } => {
                agg.attempts += 1;
                agg.usage += RoleUsage::of_attempt(attempt);
                for f in attempt.faults() {
                    *agg.faults.entry(f.kind.name().to_string()).or_default() += 1;
                }
                let abstained = attempt.critique.as_ref().is_some_and(|c| c.verdict == Verdict::Abstained);
                match attempt.decision {
                    Decision::Unparseable => agg.unparseable_proposals += 1,
                    Decision::Errored => {}
                    _ if attempt.critique.is_none() && attempt.error.is_some() => agg.critic_failures += 1,
                    _ if abstained => agg.abstained += 1,
                    d => {
                        agg.judged += 1;
                        if d == Decision::Rejected {
                            agg.rejected += 1;
                        }
                        if attempt.critique.as_ref().is_some_and(|c| c.verdict == Verdict::Unparseable) {
                            agg.unparseable_verdicts += 1;
                        }
                        if let Some(l) = &attempt.label {
                            agg.labels.push((d == Decision::Rejected, !l.acceptable, l.error));
                        }
                    }
                }
            }
            Event::Decision { decision, .. } => {
                agg.decided += 1;
                if matches!(decision.outcome, StepOutcome::AllRejectedExecuted | StepOutcome::AllRejectedStopped) {
                    agg.all_rejected += 1;
                }
            }
            Event::CellEnd { status, score, steps, stop_reason, error, instruction, usage, .. } => {
                agg.end = Some(EndInfo {
                    status: *status,
                    score: *score,
                    steps: *steps,
                    stop_reason: *stop_reason,
                    error: error.as_ref().map(|e| e.to_string()),
                    instruction: instruction.clone(),
                    usage: *usage,
                });
            }
            Event::CellStart { retried_after, .. } => agg.retried_after = retried_after.clone(),
            Event::Observation { .. } | Event::RunStopped { .. } => {}
        }
    }

    // The reported try: the last finished one, else the last ended one, else the last one.
    let mut by_cell: BTreeMap<CellKey, Vec<u32>> = BTreeMap::new();
    for (cell, t) in tries.keys() {
        by_cell.entry(cell.clone()).or_default().push(*t);
    }
    let mut spent_total = RoleUsage::default();
    let mut faults_total: BTreeMap<String, u64> = BTreeMap::new();
    let mut spent_by_group: BTreeMap<(String, String), RoleUsage> = BTreeMap::new();
    for ((cell, _), agg) in &tries {
        spent_total += agg.usage;
        for (k, n) in &agg.faults {
            *faults_total.entry(k.clone()).or_default() += n;
        }
        *spent_by_group.entry((cell.agent.clone(), cell.critic.clone())).or_default() += agg.usage;
    }
    let mut chosen: BTreeMap<CellKey, u32> = BTreeMap::new();
    for (cell, ts) in &by_cell {
        let pick = |pred: &dyn Fn(&TryAgg) -> bool| ts.iter().rev().copied().find(|t| tries.get(&(cell.clone(), *t)).is_some_and(pred));
        let t = pick(&|a| a.end.as_ref().is_some_and(|e| e.status == CellStatus::Finished))
            .or_else(|| pick(&|a| a.end.is_some()))
            .or_else(|| ts.last().copied())
            .unwrap_or(1);
        chosen.insert(cell.clone(), t);
    }

    let mut cells: Vec<CellReport> = Vec::new();
    for (cell, t) in &chosen {
        let Some(agg) = tries.get(&(cell.clone(), *t)) else { continue };
        let (status, score, steps, stop_reason, error, instruction) = match &agg.end {
            Some(e) if e.status == CellStatus::Finished && e.score.is_none() => {
                (CellState::Unscored, None, e.steps, e.stop_reason, None, e.instruction.clone())
            }
            Some(e) => (CellState::from(e.status), e.score, e.steps, e.stop_reason, e.error.clone(), e.instruction.clone()),
            None => (CellState::Incomplete, None, 0, None, None, String::new()),
        };
        cells.push(CellReport {
            task: cell.task.clone(),
            seed: cell.seed,
            agent: cell.agent.clone(),
            critic: cell.critic.clone(),
            try_no: *t,
            status,
            instruction,
            score,
            success: score.is_some_and(|s| s >= SUCCESS_THRESHOLD),
            steps,
            attempts: agg.attempts,
            rejected: agg.rejected,
            stop_reason,
            error,
            retried_after: agg.retried_after.clone(),
        });
    }

    // Group order: the manifest's agent and critic order.
    let mut group_keys: Vec<(String, String)> = Vec::new();
    for a in &manifest.agents {
        for c in &manifest.critics {
            if chosen.keys().any(|k| k.agent == a.spec && k.critic == c.spec) {
                group_keys.push((a.spec.clone(), c.spec.clone()));
            }
        }
    }
    for k in chosen.keys() {
        let g = (k.agent.clone(), k.critic.clone());
        if !group_keys.contains(&g) {
            group_keys.push(g);
        }
    }

    let finished_success = |agent: &str, critic: &str| -> BTreeMap<(String, u64), bool> {
        cells
            .iter()
            .filter(|c| c.agent == agent && c.critic == critic && c.status == CellState::Finished)
            .map(|c| ((c.task.clone(), c.seed), c.success))
            .collect()
    };

    let mut groups = Vec::new();
    for (agent, critic) in &group_keys {
        let mine: Vec<&CellReport> = cells.iter().filter(|c| &c.agent == agent && &c.critic == critic).collect();
        let finished: Vec<&&CellReport> = mine.iter().filter(|c| c.status == CellState::Finished).collect();
        let episodes = finished.len() as u64;
        let successes = finished.iter().filter(|c| c.success).count() as u64;
        let mean_score = ratio(finished.iter().filter_map(|c| c.score).sum::<f64>(), episodes as f64);
        let mut g = GroupReport {
            agent: agent.clone(),
            critic: critic.clone(),
            critic_privileged: manifest.critic(critic).is_some_and(|c| c.is_privileged()),
            episodes,
            errored: mine.iter().filter(|c| c.status == CellState::Errored).count() as u64,
            incomplete: mine.iter().filter(|c| c.status == CellState::Incomplete).count() as u64,
            unscored: mine.iter().filter(|c| c.status == CellState::Unscored).count() as u64,
            successes,
            success_rate: ratio(successes as f64, episodes as f64),
            ci95: wilson(successes, episodes, Z95),
            mean_score,
            vs_baseline: None,
            steps: 0,
            decided_steps: 0,
            attempts: 0,
            attempts_per_step: 0.0,
            judged: 0,
            abstained: 0,
            critic_failures: 0,
            rejected: 0,
            rejection_rate: 0.0,
            unparseable_verdicts: 0,
            unparseable_proposals: 0,
            all_rejected_steps: 0,
            online: None,
            usage: RoleUsage::default(),
            spent: spent_by_group.get(&(agent.clone(), critic.clone())).copied().unwrap_or_default(),
            critic_ms_per_call: 0.0,
            cost_per_step: RoleCost::default(),
            cost_per_attempt: RoleCost::default(),
        };
        let mut confusion = Confusion::default();
        let mut by_error: BTreeMap<ErrorType, Caught> = BTreeMap::new();
        let mut any_label = false;
        // Step statistics cover every episode that ran to its end, scored or not.
        let ran: Vec<&&CellReport> = mine.iter().filter(|c| matches!(c.status, CellState::Finished | CellState::Unscored)).collect();
        for c in &ran {
            let key = CellKey { task: c.task.clone(), seed: c.seed, agent: agent.clone(), critic: critic.clone() };
            let Some(agg) = tries.get(&(key, c.try_no)) else { continue };
            g.steps += c.steps as u64;
            g.decided_steps += agg.decided;
            g.attempts += agg.attempts;
            g.judged += agg.judged;
            g.abstained += agg.abstained;
            g.critic_failures += agg.critic_failures;
            g.rejected += agg.rejected;
            g.unparseable_verdicts += agg.unparseable_verdicts;
            g.unparseable_proposals += agg.unparseable_proposals;
            g.all_rejected_steps += agg.all_rejected;
            if let Some(e) = &agg.end {
                g.usage += e.usage;
            }
            for (flagged, bad, err) in &agg.labels {
                any_label = true;
                confusion.add(*flagged, *bad);
                if let (true, Some(e)) = (*bad, err) {
                    let entry = by_error.entry(*e).or_default();
                    entry.proposals += 1;
                    if *flagged {
                        entry.rejected += 1;
                    }
                }
            }
        }
        g.attempts_per_step = ratio(g.attempts as f64, g.decided_steps as f64);
        g.rejection_rate = ratio(g.rejected as f64, g.judged as f64);
        g.critic_ms_per_call = ratio(g.usage.critic.latency_ms, g.usage.critic.calls as f64);
        g.cost_per_step = RoleCost { agent: ratio(g.usage.agent.cost_usd, g.steps as f64), critic: ratio(g.usage.critic.cost_usd, g.steps as f64) };
        g.cost_per_attempt = RoleCost { agent: ratio(g.usage.agent.cost_usd, g.attempts as f64), critic: ratio(g.usage.critic.cost_usd, g.attempts as f64) };
        if any_label {
            g.online = Some(OnlineConfusion::new(confusion, by_error));
        }
        groups.push(g);
    }

    // Paired comparison with the baseline critic of each agent.
    for i in 0..groups.len() {
        let agent = groups[i].agent.clone();
        let critics_of_agent: Vec<&str> = groups.iter().filter(|g| g.agent == agent).map(|g| g.critic.as_str()).collect();
        let baseline =
            if critics_of_agent.contains(&"none") { "none".to_string() } else { critics_of_agent.first().map(|s| s.to_string()).unwrap_or_default() };
        if groups[i].critic == baseline {
            continue;
        }
        let base = finished_success(&agent, &baseline);
        let mine = finished_success(&agent, &groups[i].critic);
        let mut t = PairedCounts::default();
        for (k, &s) in &mine {
            if let Some(&b) = base.get(k) {
                match (s, b) {
                    (true, true) => t.both += 1,
                    (true, false) => t.only_first += 1,
                    (false, true) => t.only_second += 1,
                    (false, false) => t.neither += 1,
                }
            }
        }
        groups[i].vs_baseline = Some(PairedComparison {
            baseline,
            pairs: t.n(),
            difference: t.difference(),
            ci95: t.newcombe_interval(Z95),
            helped: t.only_first,
            hurt: t.only_second,
            mcnemar_p: t.mcnemar_p(),
        });
    }

    let mut task_rows = Vec::new();
    for t in &manifest.tasks {
        for a in &manifest.agents {
            let by_critic: Vec<(String, u64, u64)> = manifest
                .critics
                .iter()
                .map(|c| {
                    let fin: Vec<&CellReport> =
                        cells.iter().filter(|x| x.task == t.id && x.agent == a.spec && x.critic == c.spec && x.status == CellState::Finished).collect();
                    (c.spec.clone(), fin.iter().filter(|x| x.success).count() as u64, fin.len() as u64)
                })
                .collect();
            if by_critic.iter().any(|(_, _, n)| *n > 0) {
                task_rows.push(TaskRow { task: t.id.clone(), agent: a.spec.clone(), by_critic });
            }
        }
    }

    let last = manifest.invocations.last();
    let run = RunSummary {
        environment: manifest.settings.environment.clone(),
        created: manifest.created.clone(),
        precritic_version: last.map(|i| i.precritic_version.clone()).unwrap_or_default(),
        git_revision: last.map(|i| i.git_revision.clone()).unwrap_or_default(),
        invocations: manifest.invocations.len(),
        cells: cells.len(),
        finished: cells.iter().filter(|c| c.status == CellState::Finished).count(),
        unscored: cells.iter().filter(|c| c.status == CellState::Unscored).count(),
        errored: cells.iter().filter(|c| c.status == CellState::Errored).count(),
        incomplete: cells.iter().filter(|c| c.status == CellState::Incomplete).count(),
        tries: tries.len(),
        retried: cells.iter().filter(|c| c.retried_after.is_some()).count(),
        spent: spent_total,
        stops,
        faults: faults_total,
    };
    Report { run, groups, tasks: task_rows, cells, outcomes: Vec::new() }
}

/// Read a run directory's journal (tolerating a torn last line, which is left in place) and build
/// its report.
pub fn load(dir: &crate::rundir::RunDir, manifest: &Manifest) -> Result<Report, crate::Error> {
    let path = dir.journal_path();
    let events = if path.exists() {
        let (events, torn) = crate::journal::read(&path)?;
        if torn {
            tracing::warn!(journal = %path.display(), "the journal's last line is torn (a run was killed mid-write); it is ignored here and recovered by the next `run`");
        }
        events
    } else {
        vec![]
    };
    let mut report = build(manifest, &events);
    report.outcomes = crate::outcome::summaries(dir.root())?;
    Ok(report)
}
