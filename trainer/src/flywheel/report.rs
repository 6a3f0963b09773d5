//! What a filter kept and, on runs with step labels (the simulator), how clean the result is:
//! precision (kept steps that were acceptable) and recall (acceptable steps that were kept), and
//! per error type how many mistaken steps survived.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::JudgedEpisode;

/// Kept out of a total.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Kept {
    /// Kept.
    pub kept: usize,
    /// Out of.
    pub total: usize,
}

impl Kept {
    fn add(&mut self, kept: bool) {
        self.total += 1;
        self.kept += usize::from(kept);
    }
}

/// A filter's output against the step labels.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LabelQuality {
    /// Executed steps with a label.
    pub labelled: usize,
    /// Acceptable steps kept, of all acceptable ones.
    pub good: Kept,
    /// Mistaken steps kept (survived), of all mistaken ones.
    pub bad: Kept,
    /// Kept steps that were acceptable, of all kept labelled steps.
    pub precision: Option<f64>,
    /// Acceptable steps that were kept, of all acceptable ones.
    pub recall: Option<f64>,
    /// Per error type (OF, IESR, MTT, IEL; `other` when unlabelled by type): mistaken steps that
    /// survived, of all of that type.
    pub bad_by_type: BTreeMap<String, Kept>,
}

/// One judge × policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FilterReport {
    /// The judge (`recorded` or a critic spec).
    pub judge: String,
    /// The policy.
    pub policy: String,
    /// Episodes with at least one step kept, of all.
    pub episodes: Kept,
    /// Steps kept, of all executed steps.
    pub steps: Kept,
    /// Per task: steps kept of all.
    pub per_task: BTreeMap<String, Kept>,
    /// Per critic the run had online: steps kept of all.
    pub per_run_critic: BTreeMap<String, Kept>,
    /// Against the step labels, where the run has them.
    pub labels: Option<LabelQuality>,
    /// SFT samples written (kept steps × `--repeat`).
    pub samples_written: usize,
    /// Kept steps left out because the prompt format cannot express them, by reason.
    #[serde(default)]
    pub unrepresentable: BTreeMap<String, usize>,
    /// Preference pairs written.
    pub pairs: usize,
    /// Pairs left out because the prompt format cannot express them.
    #[serde(default)]
    pub pairs_unrepresentable: usize,
    /// Where the files are, relative to the output directory.
    pub dir: String,
}

/// Count what `selected` (per episode, the kept step indices) keeps of `episodes`.
pub fn measure(judge: &str, policy: &str, episodes: &[JudgedEpisode], selected: &[Vec<usize>]) -> FilterReport {
    let mut r = FilterReport {
        judge: judge.to_string(),
        policy: policy.to_string(),
        episodes: Kept::default(),
        steps: Kept::default(),
        per_task: BTreeMap::new(),
        per_run_critic: BTreeMap::new(),
        labels: None,
        samples_written: 0,
        unrepresentable: BTreeMap::new(),
        pairs: 0,
        pairs_unrepresentable: 0,
        dir: String::new(),
    };
    let mut q = LabelQuality::default();
    for (ep, keep) in episodes.iter().zip(selected) {
        r.episodes.add(!keep.is_empty());
        for (i, s) in ep.steps.iter().enumerate() {
            let kept = keep.contains(&i);
            r.steps.add(kept);
            r.per_task.entry(ep.cell.task.clone()).or_default().add(kept);
            r.per_run_critic.entry(ep.cell.critic.clone()).or_default().add(kept);
            let Some(label) = &s.executed.label else { continue };
            q.labelled += 1;
            if label.acceptable {
                q.good.add(kept);
            } else {
                q.bad.add(kept);
                let t = label.error.map(|e| e.code().to_string()).unwrap_or_else(|| "other".into());
                q.bad_by_type.entry(t).or_default().add(kept);
            }
        }
    }
    if q.labelled > 0 {
        let kept = q.good.kept + q.bad.kept;
        q.precision = (kept > 0).then(|| q.good.kept as f64 / kept as f64);
        q.recall = (q.good.total > 0).then(|| q.good.kept as f64 / q.good.total as f64);
        r.labels = Some(q);
    }
    r
}

/// The whole flywheel output's report (`report.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// precritic's version that wrote it.
    pub precritic_version: String,
    /// The run directories filtered.
    pub runs: Vec<String>,
    /// The agent prompt format of the exports.
    pub format: String,
    /// Each kept sample is written this many times.
    pub repeat: usize,
    /// One per judge × policy.
    pub filters: Vec<FilterReport>,
    /// Per run, what the outcome critic judged (`--outcome-critic`): judged outcomes of unscored
    /// episodes and its confusion against the scores.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub outcomes: Vec<RunOutcomes>,
}

/// An outcome critic on one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunOutcomes {
    /// The run directory.
    pub run: String,
    /// What it judged.
    pub summary: harness::outcome::OutcomeSummary,
}

fn pct(x: Option<f64>) -> String {
    x.map(|v| format!("{:.1} %", 100.0 * v)).unwrap_or_else(|| "–".into())
}

/// `report.md`: the quality table, then kept per task.
pub fn render(r: &Report) -> String {
    let mut md = String::from("# Flywheel: critic-filtered agent training data\n\n");
    md.push_str(&format!("Runs: {}. Format: `{}`; each kept sample written {}x.\n\n", r.runs.join(", "), r.format, r.repeat));
    md.push_str("| judge | policy | episodes kept | steps kept | samples | pairs | precision | recall | bad steps surviving | OF | IESR | MTT | IEL |\n");
    md.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for f in &r.filters {
        let (precision, recall, bad, by) = match &f.labels {
            Some(q) => (pct(q.precision), pct(q.recall), format!("{}/{}", q.bad.kept, q.bad.total), Some(&q.bad_by_type)),
            None => ("–".into(), "–".into(), "–".into(), None),
        };
        let t = |code: &str| by.and_then(|m| m.get(code)).map(|k| format!("{}/{}", k.kept, k.total)).unwrap_or_else(|| "–".into());
        md.push_str(&format!(
            "| {} | {} | {}/{} | {}/{} | {} | {} | {precision} | {recall} | {bad} | {} | {} | {} | {} |\n",
            f.judge,
            f.policy,
            f.episodes.kept,
            f.episodes.total,
            f.steps.kept,
            f.steps.total,
            f.samples_written,
            f.pairs,
            t("OF"),
            t("IESR"),
            t("MTT"),
            t("IEL"),
        ));
    }
    for f in r.filters.iter().filter(|f| !f.unrepresentable.is_empty()) {
        for (why, n) in &f.unrepresentable {
            md.push_str(&format!("\n{} {}: {n} kept step(s) left out of the export: {why}.", f.judge, f.policy));
        }
        md.push('\n');
    }
    md.push_str("\nPrecision: kept steps whose label says acceptable. Recall: acceptable steps kept. Bad steps surviving: mistaken steps kept, of all mistaken ones (per error type on the right). `–`: the runs have no step labels.\n");
    md.push_str("\n## Steps kept per task\n\n| task |");
    for f in &r.filters {
        md.push_str(&format!(" {} {} |", f.judge, f.policy));
    }
    md.push_str("\n|---|");
    md.push_str(&"---:|".repeat(r.filters.len()));
    md.push('\n');
    let tasks: std::collections::BTreeSet<&String> = r.filters.iter().flat_map(|f| f.per_task.keys()).collect();
    for task in tasks {
        md.push_str(&format!("| {task} |"));
        for f in &r.filters {
            let k = f.per_task.get(task).copied().unwrap_or_default();
            md.push_str(&format!(" {}/{} |", k.kept, k.total));
        }
        md.push('\n');
    }
    if !r.outcomes.is_empty() {
        md.push_str("\n## Outcome critic\n\n`+judged-success` keeps episodes the outcome critic judged completed. Against the environment's scores (where it scored):\n\n");
        for o in &r.outcomes {
            md.push_str(&format!("{}:\n```\n{}```\n", o.run, harness::outcome::render_summary(&o.summary)));
        }
    }
    md
}
