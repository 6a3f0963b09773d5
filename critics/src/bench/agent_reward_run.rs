//! AgentRewardBench trajectories judged by precritic's outcome critics, into judgments in the
//! release layout, so that [`super::agent_reward`] (and their own `score_judgments.py`) score
//! them beside the released judges.
//!
//! Read as released (the HF dataset `McGill-NLP/agent-reward-bench`):
//! `ROOT/trajectories/cleaned/<benchmark>/<agent>/<experiment>/<task_id>.json` (`goal`,
//! `summary_info.cum_reward`, `steps[]` with `action` and `screenshot_path`) and
//! `ROOT/screenshots/<benchmark>/<agent>/<task_id>/screenshot_step_N.png` (step N's screen, used
//! when a step's `screenshot_path` does not resolve under `ROOT`). Each trajectory is judged from
//! its goal, its actions verbatim (BrowserGym calls) and the last K screens.
//!
//! Written: `OUT/<benchmark>/<agent>/<judge>/<task_id>.json` with what their scorer reads —
//! `trajectory_info.summary_info.cum_reward` and the judge's answer as
//! `response.choices[0].message.content` — where the content is the critic's answer inside
//! `<reasoning>` followed by `<success>Successful</success>` or `<success>Unsuccessful</success>`
//! from the parsed verdict (no `<success>` tag when the answer is unreadable: their scorer reads a
//! missing tag as 0). The side-effect, optimality and looping questions are not asked, so their
//! tags are absent and those categories score as a judge that never answers them. The answer
//! verbatim, the verdict and the usage are kept under `precritic`. Resumable: a judgment file is
//! written atomically once its call succeeded, and a re-run skips trajectories that have one.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use harness::outcome::{OutcomeActions, OutcomeContext, OutcomeCritic};
use harness::{Platform, TaskInfo};
use serde::Serialize;
use serde_json::{json, Value};
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use super::run::RunObserver;
use super::BenchError;

/// Whether `root` looks like the AgentRewardBench release.
pub fn is_release(root: &Path) -> bool {
    root.join("trajectories/cleaned").is_dir()
}

/// One trajectory file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrajectoryFile {
    /// `<benchmark>` directory.
    pub benchmark: String,
    /// `<agent>` directory (annotations.csv's `model_name`).
    pub agent: String,
    /// The file's stem (annotations.csv's `task_id`).
    pub task_id: String,
    /// The file.
    pub path: PathBuf,
}

fn name(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Every trajectory under `root/trajectories/cleaned`, in path order.
pub fn find(root: &Path) -> Result<Vec<TrajectoryFile>, BenchError> {
    let mut out = Vec::new();
    for bench in super::sorted_subdirs(&root.join("trajectories/cleaned"))? {
        for agent in super::sorted_subdirs(&bench)? {
            for exp in super::sorted_subdirs(&agent)? {
                let entries = std::fs::read_dir(&exp).map_err(|e| BenchError::io(&exp, e))?;
                let mut files: Vec<PathBuf> = entries.filter_map(Result::ok).map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
                files.sort();
                for path in files {
                    let task_id = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                    out.push(TrajectoryFile { benchmark: name(&bench), agent: name(&agent), task_id, path });
                }
            }
        }
    }
    Ok(out)
}

/// A trajectory as a judge sees it.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// `goal`.
    pub goal: String,
    /// `summary_info.cum_reward`.
    pub cum_reward: f64,
    /// Each step's `action` (a step without one — the final observation — is left out).
    pub actions: Vec<String>,
    /// Each step's screen, resolved.
    pub screens: Vec<PathBuf>,
    /// The file's JSON, less `steps` (the judgment's `trajectory_info`).
    pub info: Value,
}

/// Read a trajectory; errors name the file and field.
pub fn read(root: &Path, t: &TrajectoryFile) -> Result<Trajectory, BenchError> {
    let path = &t.path;
    let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, e))?;
    let bad = |field: &str, message: String| BenchError::Row { path: path.clone(), line: 1, field: Some(field.into()), message };
    let mut v: Value =
        serde_json::from_str(&text).map_err(|e| BenchError::Row { path: path.clone(), line: e.line(), field: None, message: format!("not JSON: {e}") })?;
    let goal = v.get("goal").and_then(Value::as_str).ok_or_else(|| bad("goal", "missing, or not text".into()))?.to_string();
    let cum_reward =
        v.pointer("/summary_info/cum_reward").and_then(Value::as_f64).ok_or_else(|| bad("summary_info.cum_reward", "missing, or not a number".into()))?;
    let steps = match v.as_object_mut().and_then(|o| o.remove("steps")) {
        Some(Value::Array(s)) => s,
        _ => return Err(bad("steps", "missing, or not a list".into())),
    };
    let (mut actions, mut screens) = (Vec::new(), Vec::new());
    for (i, step) in steps.iter().enumerate() {
        if let Some(a) = step.get("action").and_then(Value::as_str).filter(|a| !a.trim().is_empty()) {
            actions.push(a.to_string());
        }
        let given = step.get("screenshot_path").and_then(Value::as_str).map(|p| root.join(p)).filter(|p| p.is_file());
        let screen =
            given.unwrap_or_else(|| root.join("screenshots").join(&t.benchmark).join(&t.agent).join(&t.task_id).join(format!("screenshot_step_{i}.png")));
        if screen.is_file() {
            screens.push(screen);
        }
    }
    if screens.is_empty() {
        return Err(bad("steps[].screenshot_path", format!("no screen found for any step (looked under {})", root.join("screenshots").display())));
    }
    Ok(Trajectory { goal, cum_reward, actions, screens, info: v })
}

/// Where `judge`'s judgment of `t` goes under `out` (the layout the scorer reads).
pub fn judgment_path(out: &Path, judge: &str, t: &TrajectoryFile) -> PathBuf {
    out.join(&t.benchmark).join(&t.agent).join(judge).join(format!("{}.json", t.task_id))
}

/// What a judging pass did, per judge.
#[derive(Debug, Clone, Serialize)]
pub struct JudgeSummary {
    /// The outcome critic.
    pub critic: String,
    /// Its directory name in the layout (what the scorer calls the judge).
    pub judge: String,
    /// Judgments written now.
    pub judged: usize,
    /// Judgments written by earlier passes.
    pub already_done: usize,
    /// Calls that failed (nothing written; a re-run retries them).
    pub failed: usize,
}

/// Judge every trajectory with every outcome critic into `out`.
pub async fn judge(
    root: &Path,
    trajectories: &[TrajectoryFile],
    critics: &[Arc<dyn OutcomeCritic>],
    out: &Path,
    jobs: usize,
    observer: Arc<dyn RunObserver>,
) -> Result<Vec<JudgeSummary>, BenchError> {
    // Every trajectory is read before any call.
    let mut read_all = Vec::with_capacity(trajectories.len());
    for t in trajectories {
        read_all.push(read(root, t)?);
    }
    let read_all = Arc::new(read_all);
    let files = Arc::new(trajectories.to_vec());
    let limit = Arc::new(Semaphore::new(jobs.max(1)));
    let mut tasks: JoinSet<Result<(usize, bool), BenchError>> = JoinSet::new();
    let mut summaries = Vec::new();
    let (mut planned, mut done_before) = (0, 0);
    for (ci, critic) in critics.iter().enumerate() {
        let spec = critic.info().spec;
        let judge = harness::spec::slug(&spec);
        let mut done = 0;
        for i in 0..files.len() {
            if judgment_path(out, &judge, &files[i]).is_file() {
                done += 1;
                continue;
            }
            let (read_all, files, limit, critic, out, judge) =
                (read_all.clone(), files.clone(), limit.clone(), critic.clone(), out.to_path_buf(), judge.clone());
            tasks.spawn(async move {
                let Ok(_permit) = limit.acquire_owned().await else { return Ok((ci, false)) };
                let ok = judge_one(&read_all[i], &files[i], critic.as_ref(), &out, &judge).await?;
                Ok((ci, ok))
            });
        }
        planned += files.len();
        done_before += done;
        summaries.push(JudgeSummary { critic: spec, judge, judged: 0, already_done: done, failed: 0 });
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

/// Judge one trajectory and write its judgment; `Ok(false)` when the call failed.
async fn judge_one(t: &Trajectory, file: &TrajectoryFile, critic: &dyn OutcomeCritic, out: &Path, judge: &str) -> Result<bool, BenchError> {
    let k = critic.max_screenshots().max(1);
    let mut screens = Vec::new();
    for p in &t.screens[t.screens.len().saturating_sub(k)..] {
        screens.push(super::screenshot_file(p)?);
    }
    let task =
        TaskInfo { id: file.task_id.clone(), platform: Platform::Web, app: file.benchmark.clone(), title: t.goal.clone(), max_steps: None, instruction: None };
    let seed = harness::rng::derive_seed(&["agent-reward-bench", judge, &file.benchmark, &file.agent, &file.task_id]);
    let ctx = OutcomeContext {
        task: &task,
        instruction: &t.goal,
        platform: Platform::Web,
        actions: OutcomeActions::Recorded(&t.actions),
        screenshots: &screens,
        seed,
    };
    let answer = match critic.judge_outcome(&ctx).await {
        Ok(a) => a,
        Err(e) => {
            tracing::warn!(task = %file.task_id, "the outcome critic's call failed: {e}");
            return Ok(false);
        }
    };
    let success = match answer.completed {
        Some(true) => "\n<success>Successful</success>",
        Some(false) => "\n<success>Unsuccessful</success>",
        None => "",
    };
    let content = format!("<reasoning>{}</reasoning>{success}", answer.text);
    let judgment = json!({
        "benchmark": file.benchmark,
        "goal": t.goal,
        "agent": file.agent,
        "judge": judge,
        "valid": true,
        "trajectory_info": t.info,
        "response": {"choices": [{"message": {"role": "assistant", "content": content}}]},
        "precritic": {"critic": critic.info().spec, "answer": answer.text, "completed": answer.completed, "usage": answer.usage, "screens_shown": screens.len()},
    });
    let path = judgment_path(out, judge, file);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| BenchError::io(dir, e))?;
    }
    let text = serde_json::to_vec_pretty(&judgment).map_err(|e| BenchError::Input { path: path.clone(), message: e.to_string() })?;
    harness::rundir::write_file_atomic(&path, &text, true)?;
    Ok(true)
}
