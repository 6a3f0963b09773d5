//! CUARewardBench (Tencent, arXiv 2510.18596): reward models of OSWorld trajectories, judged and
//! scored the way its README and `docs/` describe — an outcome verdict (ORM) per trajectory
//! against `result`, and a step verdict (PRM) per annotated key step against its label.
//!
//! The release layout, read as it is:
//! - `data/annotations/<name>.json`: a JSON array of items with `model_setting`, `task_type`,
//!   `task_id`, `instruction`, `result` (`"1"`/`"0"`), `step_num` and the step lists
//!   (`key_good_in_success`, `key_bad_in_success`, `key_good_after_bad_in_success`,
//!   `key_bad_in_fail`, `key_good_before_bad_in_fail`, `redundant_in_success`; 1-based, any may be
//!   absent, absent is empty);
//! - `data/trajectories/osworld_verified/<model_setting>/<task_type>/<task_id>/`: `traj.jsonl`
//!   (line N is step N; its `action` a pyautogui string or an object with `command`) and
//!   `step_N.png`, the screen after step N executed (OSWorld's convention).
//!
//! Scoring (its `cli/eval_benchmark.py` is not public in any copy this project could read, so
//! this follows the README and the dataset card; no golden from their script exists): success
//! and good steps are the positive class; `key_good_*` steps are label 1, `key_bad_*` label 0,
//! `redundant_in_success` unscored; precision, NPV, recall, specificity, overall accuracy and F1
//! with TP/FP/FN/TN, overall and by `task_type`, `model_setting` and `step_num`. A missing answer
//! (unreadable, or a step the critic could not see) is undecided, counted as their unanimous
//! ensemble counts a None: against recall, specificity and accuracy, not precision or NPV
//! ([`harness::stats::AbstainingConfusion`]).
//!
//! Step verdicts come from precritic's step critics as pre-critics: action N is judged on the
//! screen it was decided on, `step_{N-1}.png`, with actions 1..N-1 as history. Step 1 has no such
//! screen in the release (OSWorld saves none before the first action), so a first step that is
//! annotated is undecided and counted as such — said in the score's notes, never dropped.
//!
//! Judging is resumable and append-only: `OUT/<critic>.jsonl`, one line per verdict, keyed by
//! (kind, item, step); a re-run skips what is answered and retries failed calls.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use harness::jsonl::AppendLog;
use harness::outcome::{OutcomeActions, OutcomeContext, OutcomeCritic};
use harness::stats::AbstainingConfusion;
use harness::{Critic, CriticContext, Observation, Platform, Proposal, RecordedActions, TaskInfo, Usage};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use super::run::RunObserver;
use super::BenchError;

/// The step lists of an item, with the label each gives (`None`: not scored).
pub const STEP_LISTS: [(&str, Option<bool>); 6] = [
    ("key_good_in_success", Some(true)),
    ("key_bad_in_success", Some(false)),
    ("key_good_after_bad_in_success", Some(true)),
    ("key_bad_in_fail", Some(false)),
    ("key_good_before_bad_in_fail", Some(true)),
    ("redundant_in_success", None),
];

/// One annotated trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    /// 0-based position in the annotation array.
    pub index: usize,
    /// The line of the annotation file the item starts on.
    pub line: usize,
    /// `model_setting`.
    pub model_setting: String,
    /// `task_type` (the OSWorld app category).
    pub task_type: String,
    /// `task_id`.
    pub task_id: String,
    /// `instruction`.
    pub instruction: String,
    /// `result == "1"`.
    pub success: bool,
    /// `step_num`.
    pub step_num: usize,
    /// Scored key steps (1-based) with their labels, in list order then step order.
    pub key_steps: Vec<(usize, bool)>,
}

/// The annotation file under `root` (`data/annotations/*.json`; the newest name when several).
pub fn annotation_file(root: &Path) -> Result<PathBuf, BenchError> {
    let dir = root.join("data/annotations");
    let entries = std::fs::read_dir(&dir).map_err(|e| BenchError::io(&dir, e))?;
    let mut files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
    files.sort();
    files.pop().ok_or_else(|| BenchError::Input { path: dir, message: "no annotation file (*.json) here: is this a CUARewardBench checkout?".into() })
}

/// Whether `root` looks like a CUARewardBench checkout.
pub fn is_release(root: &Path) -> bool {
    root.join("data/annotations").is_dir() && root.join("data/trajectories").is_dir()
}

fn line_of(text: &str, offset: usize) -> usize {
    1 + text.as_bytes()[..offset.min(text.len())].iter().filter(|&&b| b == b'\n').count()
}

/// Read the annotation array; errors name the file, the item's line and the field.
pub fn read_items(path: &Path) -> Result<Vec<Item>, BenchError> {
    let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, e))?;
    let raws: Vec<&serde_json::value::RawValue> = serde_json::from_str(&text).map_err(|e| BenchError::Row {
        path: path.to_path_buf(),
        line: e.line(),
        field: None,
        message: format!("not a JSON array of annotations: {e}"),
    })?;
    let mut items = Vec::with_capacity(raws.len());
    for (index, raw) in raws.into_iter().enumerate() {
        let line = line_of(&text, raw.get().as_ptr() as usize - text.as_ptr() as usize);
        let bad = |field: &str, message: String| BenchError::Row { path: path.to_path_buf(), line, field: Some(field.to_string()), message };
        let v: Value = serde_json::from_str(raw.get()).map_err(|e| bad("", format!("not an object: {e}")))?;
        let text_of = |field: &str| -> Result<String, BenchError> {
            match v.get(field) {
                Some(Value::String(s)) => Ok(s.clone()),
                Some(Value::Number(n)) => Ok(n.to_string()),
                _ => Err(bad(field, "missing, or not a string".into())),
            }
        };
        let result = text_of("result")?;
        let success = match result.trim() {
            "1" => true,
            "0" => false,
            other => return Err(bad("result", format!("{other:?} is neither \"1\" nor \"0\""))),
        };
        let step_num = match v.get("step_num") {
            Some(Value::Number(n)) => n.as_u64().map(|n| n as usize).ok_or_else(|| bad("step_num", "not a whole number".into()))?,
            Some(Value::String(s)) => s.trim().parse().map_err(|_| bad("step_num", format!("{s:?} is not a whole number")))?,
            _ => return Err(bad("step_num", "missing".into())),
        };
        let mut key_steps = Vec::new();
        for (list, label) in STEP_LISTS {
            let steps = match v.get(list) {
                None | Some(Value::Null) => continue,
                Some(Value::Array(a)) => a,
                Some(_) => return Err(bad(list, "not a list of step numbers".into())),
            };
            for s in steps {
                let n = s.as_u64().filter(|&n| n >= 1).ok_or_else(|| bad(list, format!("{s} is not a 1-based step number")))? as usize;
                if n > step_num {
                    return Err(bad(list, format!("step {n} is beyond step_num {step_num}")));
                }
                if let Some(l) = label {
                    key_steps.push((n, l));
                }
            }
        }
        items.push(Item {
            index,
            line,
            model_setting: text_of("model_setting")?,
            task_type: text_of("task_type")?,
            task_id: text_of("task_id")?,
            instruction: text_of("instruction")?,
            success,
            step_num,
            key_steps,
        });
    }
    Ok(items)
}

/// An item's trajectory directory under `root`.
pub fn trajectory_dir(root: &Path, item: &Item) -> PathBuf {
    root.join("data/trajectories/osworld_verified").join(&item.model_setting).join(&item.task_type).join(&item.task_id)
}

/// The action texts of `traj.jsonl`, line N = step N.
pub fn read_actions(dir: &Path) -> Result<Vec<String>, BenchError> {
    let path = dir.join("traj.jsonl");
    let text = std::fs::read_to_string(&path).map_err(|e| BenchError::io(&path, e))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let bad = |message: String| BenchError::Row { path: path.clone(), line: i + 1, field: Some("action".into()), message };
        let v: Value =
            serde_json::from_str(line).map_err(|e| BenchError::Row { path: path.clone(), line: i + 1, field: None, message: format!("not JSON: {e}") })?;
        let action = match v.get("action") {
            Some(Value::String(s)) => s.clone(),
            Some(Value::Object(o)) => match o.get("command") {
                Some(Value::String(c)) => c.clone(),
                _ => Value::Object(o.clone()).to_string(),
            },
            Some(other) => other.to_string(),
            None => return Err(bad("missing".into())),
        };
        out.push(action);
    }
    Ok(out)
}

/// What a verdict is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// The trajectory's outcome.
    Orm,
    /// One key step.
    Prm,
}

/// A line of `OUT/<critic>.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Verdict {
    /// ORM or PRM.
    pub kind: Kind,
    /// The item's position in the annotation array.
    pub item: usize,
    /// The step (PRM only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<usize>,
    /// The critic.
    pub critic: String,
    /// `model_setting`, `task_type`, `task_id`, `step_num` of the item (for breakdowns).
    pub model_setting: String,
    /// The app category.
    pub task_type: String,
    /// The task.
    pub task_id: String,
    /// The trajectory's length.
    pub step_num: usize,
    /// The gold label (success / a good step).
    pub label: bool,
    /// The critic's answer; `None` when it gave none (unreadable, or nothing to see).
    pub predicted: Option<bool>,
    /// Its text.
    #[serde(default)]
    pub text: String,
    /// Why there is no answer, when there is none for a reason other than the text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// What it cost.
    #[serde(default)]
    pub usage: Usage,
}

/// A critic that judges CUARewardBench: an outcome critic (ORM), a step critic (PRM), or both.
#[derive(Clone)]
pub enum Judge {
    /// Outcome verdicts.
    Outcome(Arc<dyn OutcomeCritic>),
    /// Step verdicts.
    Step(Arc<dyn Critic>),
}

impl std::fmt::Debug for Judge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple(match self {
            Judge::Outcome(_) => "Outcome",
            Judge::Step(_) => "Step",
        })
        .field(&self.spec())
        .finish()
    }
}

impl Judge {
    /// Its spec.
    pub fn spec(&self) -> String {
        match self {
            Judge::Outcome(c) => c.info().spec,
            Judge::Step(c) => c.info().spec,
        }
    }
}

/// The output file of a judge.
pub fn output_path(out: &Path, judge: &Judge) -> PathBuf {
    let prefix = match judge {
        Judge::Outcome(_) => "orm",
        Judge::Step(_) => "prm",
    };
    out.join(format!("{prefix}_{}.jsonl", harness::spec::slug(&judge.spec())))
}

/// What a judging pass did.
#[derive(Debug, Clone, Serialize)]
pub struct JudgeSummary {
    /// The judge.
    pub critic: String,
    /// Its output.
    pub output: PathBuf,
    /// Verdicts written now.
    pub judged: usize,
    /// Verdicts written by earlier passes.
    pub already_done: usize,
    /// Calls that failed (not written; a re-run retries them).
    pub failed: usize,
}

/// Judge every item (ORM) or every annotated key step (PRM) under `root` with each judge.
pub async fn judge(
    root: &Path,
    items: Arc<Vec<Item>>,
    judges: &[Judge],
    out: &Path,
    jobs: usize,
    observer: Arc<dyn RunObserver>,
) -> Result<Vec<JudgeSummary>, BenchError> {
    // Every trajectory is read before any call.
    let mut actions = Vec::with_capacity(items.len());
    for item in items.iter() {
        let dir = trajectory_dir(root, item);
        let a = read_actions(&dir)?;
        if a.len() < item.step_num {
            return Err(BenchError::Row {
                path: dir.join("traj.jsonl"),
                line: a.len() + 1,
                field: None,
                message: format!("{} actions, but the annotation (line {}) says step_num {}", a.len(), item.line, item.step_num),
            });
        }
        actions.push(a);
    }
    let actions = Arc::new(actions);
    let root = Arc::new(root.to_path_buf());
    let limit = Arc::new(Semaphore::new(jobs.max(1)));
    let mut tasks: JoinSet<Result<(usize, bool), BenchError>> = JoinSet::new();
    let mut summaries = Vec::new();
    let (mut planned, mut done_before) = (0, 0);
    for (ji, judge) in judges.iter().enumerate() {
        let path = output_path(out, judge);
        let (log, existing) = AppendLog::open(&path, true, |line, text| {
            serde_json::from_str::<Verdict>(text).map_err(|e| harness::Error::Line { path: path.clone(), line, message: format!("not a verdict ({e})") })
        })?;
        let done: HashSet<(usize, Option<usize>)> = existing.records.iter().map(|v| (v.item, v.step)).collect();
        let log = Arc::new(log);
        let work: Vec<(usize, Option<usize>, bool)> = match judge {
            Judge::Outcome(_) => items.iter().map(|i| (i.index, None, i.success)).collect(),
            Judge::Step(_) => items.iter().flat_map(|i| i.key_steps.iter().map(move |&(s, l)| (i.index, Some(s), l))).collect(),
        };
        let todo: Vec<_> = work.into_iter().filter(|(i, s, _)| !done.contains(&(*i, *s))).collect();
        summaries.push(JudgeSummary { critic: judge.spec(), output: path.clone(), judged: 0, already_done: done.len(), failed: 0 });
        planned += todo.len() + done.len();
        done_before += done.len();
        for (index, step, label) in todo {
            let (items, actions, root, limit, log, judge) = (items.clone(), actions.clone(), root.clone(), limit.clone(), log.clone(), judge.clone());
            tasks.spawn(async move {
                let Ok(_permit) = limit.acquire_owned().await else { return Ok((ji, false)) };
                let item = &items[index];
                let verdict = judge_one(&root, item, &actions[index], &judge, step, label).await?;
                match verdict {
                    Some(v) => {
                        log.append(&v, true)?;
                        Ok((ji, true))
                    }
                    None => Ok((ji, false)),
                }
            });
        }
    }
    observer.planned(planned, done_before);
    super::drain_judgements(tasks, &limit, out, observer.as_ref(), |j, ok| {
        if ok {
            summaries[j].judged += 1;
        } else {
            summaries[j].failed += 1;
        }
        summaries[j].critic.clone()
    })
    .await?;
    Ok(summaries)
}

/// One verdict; `Ok(None)` when the call failed (logged, retried by the next pass).
async fn judge_one(root: &Path, item: &Item, actions: &[String], judge: &Judge, step: Option<usize>, label: bool) -> Result<Option<Verdict>, BenchError> {
    let dir = trajectory_dir(root, item);
    let task = TaskInfo {
        id: item.task_id.clone(),
        platform: Platform::Desktop,
        app: item.task_type.clone(),
        title: item.instruction.clone(),
        max_steps: None,
        instruction: None,
    };
    let mut verdict = Verdict {
        kind: Kind::Orm,
        item: item.index,
        step,
        critic: judge.spec(),
        model_setting: item.model_setting.clone(),
        task_type: item.task_type.clone(),
        task_id: item.task_id.clone(),
        step_num: item.step_num,
        label,
        predicted: None,
        text: String::new(),
        note: None,
        usage: Usage::default(),
    };
    let seed = harness::rng::derive_seed(&["cua-reward-bench", &judge.spec(), &item.index.to_string(), &step.unwrap_or(0).to_string()]);
    match (judge, step) {
        (Judge::Outcome(critic), _) => {
            let actions = &actions[..item.step_num];
            let k = critic.max_screenshots().max(1);
            let mut screens = Vec::new();
            for n in item.step_num.saturating_sub(k) + 1..=item.step_num {
                screens.push(super::screenshot_file(&dir.join(format!("step_{n}.png")))?);
            }
            let ctx = OutcomeContext {
                task: &task,
                instruction: &item.instruction,
                platform: Platform::Desktop,
                actions: OutcomeActions::Recorded(actions),
                screenshots: &screens,
                seed,
            };
            match critic.judge_outcome(&ctx).await {
                Ok(j) => {
                    verdict.predicted = j.completed;
                    verdict.text = j.text;
                    verdict.usage = j.usage;
                }
                Err(e) => {
                    tracing::warn!(item = item.index, "the outcome critic's call failed: {e}");
                    return Ok(None);
                }
            }
        }
        (Judge::Step(critic), Some(n)) => {
            verdict.kind = Kind::Prm;
            if n == 1 {
                verdict.note = Some("step 1: the release has no screen before the first action".into());
                return Ok(Some(verdict));
            }
            let shot = super::screenshot_file(&dir.join(format!("step_{}.png", n - 1)))?;
            let observation = Observation { platform: Platform::Desktop, instruction: item.instruction.clone(), screenshot: shot, elements: None };
            let recorded = RecordedActions { history: actions[..n - 1].to_vec(), current: actions[n - 1].clone() };
            let ctx = CriticContext { task: &task, observation: &observation, history: &[], step: n, attempt: 1, seed, label: None, recorded: Some(&recorded) };
            let proposal = Proposal::unparseable(actions[n - 1].clone(), "a recorded pyautogui action");
            match critic.judge(&ctx, &proposal).await {
                Ok(c) => {
                    verdict.predicted = match c.verdict {
                        harness::Verdict::Yes => Some(true),
                        harness::Verdict::No => Some(false),
                        _ => None,
                    };
                    verdict.text = c.text;
                    verdict.usage = c.usage;
                }
                Err(e) => {
                    tracing::warn!(item = item.index, step = n, "the step critic's call failed: {e}");
                    return Ok(None);
                }
            }
        }
        (Judge::Step(_), None) => return Ok(None),
    }
    Ok(Some(verdict))
}

/// The metrics of one confusion, as CUARewardBench reports them.
pub type Metrics = harness::stats::AbstainingMetrics;

/// One judge's scores for one kind.
#[derive(Debug, Clone, Serialize)]
pub struct Scores {
    /// The critic.
    pub critic: String,
    /// ORM or PRM.
    pub kind: Kind,
    /// Over everything.
    pub overall: Metrics,
    /// By `task_type`.
    pub by_task_type: BTreeMap<String, Metrics>,
    /// By `model_setting`.
    pub by_model_setting: BTreeMap<String, Metrics>,
    /// By `step_num` (the trajectory's length).
    pub by_step_num: BTreeMap<usize, Metrics>,
    /// Verdicts without an answer because the critic had nothing to see (PRM step 1).
    pub unseen: usize,
}

/// Confusions of one judge and kind, overall and by breakdown.
#[derive(Default)]
struct Tally {
    all: AbstainingConfusion,
    by_task_type: BTreeMap<String, AbstainingConfusion>,
    by_model_setting: BTreeMap<String, AbstainingConfusion>,
    by_step_num: BTreeMap<usize, AbstainingConfusion>,
}

/// Score a verdicts file (the last verdict of each (item, step) counts).
pub fn score_file(path: &Path) -> Result<Vec<Scores>, BenchError> {
    let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, e))?;
    let mut last: BTreeMap<(Kind, usize, Option<usize>), Verdict> = BTreeMap::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Verdict = serde_json::from_str(line).map_err(|e| BenchError::Row {
            path: path.to_path_buf(),
            line: i + 1,
            field: None,
            message: format!("not a CUARewardBench verdict: {e}"),
        })?;
        last.insert((v.kind, v.item, v.step), v);
    }
    let mut out: BTreeMap<(String, Kind), Scores> = BTreeMap::new();
    let mut tallies: BTreeMap<(String, Kind), Tally> = BTreeMap::new();
    for v in last.values() {
        let key = (v.critic.clone(), v.kind);
        let t = tallies.entry(key.clone()).or_default();
        t.all.add(v.predicted, v.label);
        t.by_task_type.entry(v.task_type.clone()).or_default().add(v.predicted, v.label);
        t.by_model_setting.entry(v.model_setting.clone()).or_default().add(v.predicted, v.label);
        t.by_step_num.entry(v.step_num).or_default().add(v.predicted, v.label);
        let s = out.entry(key).or_insert_with(|| Scores {
            critic: v.critic.clone(),
            kind: v.kind,
            overall: Metrics::of(AbstainingConfusion::default()),
            by_task_type: BTreeMap::new(),
            by_model_setting: BTreeMap::new(),
            by_step_num: BTreeMap::new(),
            unseen: 0,
        });
        if v.note.is_some() {
            s.unseen += 1;
        }
    }
    for (key, t) in tallies {
        if let Some(s) = out.get_mut(&key) {
            s.overall = Metrics::of(t.all);
            s.by_task_type = t.by_task_type.into_iter().map(|(k, c)| (k, Metrics::of(c))).collect();
            s.by_model_setting = t.by_model_setting.into_iter().map(|(k, c)| (k, Metrics::of(c))).collect();
            s.by_step_num = t.by_step_num.into_iter().map(|(k, c)| (k, Metrics::of(c))).collect();
        }
    }
    Ok(out.into_values().collect())
}

/// The scores as text: one table per judge and kind, the breakdowns below.
pub fn render(scores: &[Scores]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let pct = |x: f64| format!("{:.1}", x * 100.0);
    let row = |s: &mut String, name: &str, m: &Metrics| {
        let c = &m.confusion;
        let _ = writeln!(
            s,
            "{name:<28} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}   {:>4} {:>4} {:>4} {:>4} {:>4}",
            pct(m.precision),
            pct(m.npv),
            pct(m.recall),
            pct(m.specificity),
            pct(m.accuracy),
            pct(m.f1),
            c.decided.tp,
            c.decided.fp,
            c.decided.fn_,
            c.decided.tn,
            c.undecided_positive + c.undecided_negative
        );
    };
    for sc in scores {
        let kind = match sc.kind {
            Kind::Orm => "ORM (trajectory outcome; success is positive)",
            Kind::Prm => "PRM (annotated key steps; a good step is positive)",
        };
        let _ = writeln!(s, "{} — {kind}", sc.critic);
        let _ = writeln!(
            s,
            "{:<28} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}   {:>4} {:>4} {:>4} {:>4} {:>4}",
            "", "Prec", "NPV", "Rec", "Spec", "OA", "F1", "TP", "FP", "FN", "TN", "None"
        );
        row(&mut s, "overall", &sc.overall);
        for (k, m) in &sc.by_task_type {
            row(&mut s, &format!("task_type {k}"), m);
        }
        for (k, m) in &sc.by_model_setting {
            row(&mut s, &format!("model_setting {k}"), m);
        }
        for (k, m) in &sc.by_step_num {
            row(&mut s, &format!("step_num {k}"), m);
        }
        if sc.unseen > 0 {
            let _ = writeln!(s, "({} annotated first steps are undecided: no screen precedes the first action)", sc.unseen);
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_name_their_line_and_field_and_absent_lists_are_empty() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let p = dir.path().join("a.json");
        let good = r#"{"model_setting": "m", "task_type": "chrome", "task_id": "t1", "instruction": "i", "result": "1", "step_num": 3, "key_good_in_success": [2, 3], "redundant_in_success": [1]}"#;
        std::fs::write(&p, format!("[\n  {good},\n  {{\"model_setting\": \"m\", \"task_type\": \"x\", \"task_id\": \"t2\", \"instruction\": \"i\", \"result\": \"0\", \"step_num\": 2}}\n]\n")).unwrap_or_else(|e| panic!("{e}"));
        let items = read_items(&p).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(items[0].key_steps, vec![(2, true), (3, true)], "redundant steps are not scored");
        assert!(items[1].key_steps.is_empty() && !items[1].success);
        assert_eq!((items[0].line, items[1].line), (2, 3));
        std::fs::write(&p, format!("[\n  {good},\n  {}\n]\n", good.replace("[2, 3]", "[2, 9]"))).unwrap_or_else(|e| panic!("{e}"));
        let err = read_items(&p).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("a.json, line 3, field `key_good_in_success`") && err.contains("beyond step_num 3"), "{err}");
        std::fs::write(&p, format!("[{}]", good.replace("\"1\"", "\"yes\""))).unwrap_or_else(|e| panic!("{e}"));
        assert!(read_items(&p).err().map(|e| e.to_string()).unwrap_or_default().contains("field `result`"));
    }
}
