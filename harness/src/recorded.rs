//! Finished episodes read back from a run directory, for drivers that reuse recorded steps
//! without the environment: `precritic replay` (re-judge every proposal with another critic) and
//! `precritic bench make` (turn labelled proposals into a benchmark).
//!
//! Only the last finished try of each cell counts, as in reports. Screenshots and element lists
//! are loaded from the run directory under the ids the journal recorded, so a re-built
//! [`HistoryEntry`] says the same about "the screen did not change" as the live one did.

use std::collections::BTreeMap;

use crate::episode::StepDecision;
use crate::error::Error;
use crate::journal::{CellKey, CellStatus, Event};
use crate::observation::{Observation, ScreenshotRef};
use crate::record::Attempt;
use crate::rundir::{Manifest, RunDir, SceneRenderers};
use crate::traits::HistoryEntry;
use crate::TaskInfo;

/// One step of a recorded episode.
#[derive(Debug, Clone)]
pub struct RecordedStep {
    /// 1-based step.
    pub step: usize,
    /// The screen the step was decided on.
    pub screenshot: ScreenshotRef,
    /// The stored UI-element list's id, if the environment exposes one.
    pub elements: Option<String>,
    /// Every attempt, in order.
    pub attempts: Vec<Attempt>,
    /// What executed, if the step got that far.
    pub decision: Option<StepDecision>,
}

impl RecordedStep {
    /// The attempt that executed, if one did.
    pub fn executed_attempt(&self) -> Option<&Attempt> {
        let n = self.decision.as_ref()?.executed?;
        self.attempts.iter().find(|a| a.attempt == n)
    }
}

/// The last finished try of a cell.
#[derive(Debug, Clone)]
pub struct RecordedEpisode {
    /// The cell.
    pub cell: CellKey,
    /// Its try number.
    pub try_no: u32,
    /// The task, from the manifest.
    pub task: TaskInfo,
    /// The instruction of this variation.
    pub instruction: String,
    /// Steps in order.
    pub steps: Vec<RecordedStep>,
    /// The screen after the last step.
    pub final_screenshot: Option<ScreenshotRef>,
    /// The environment's score.
    pub score: Option<f64>,
    /// Why it ended.
    pub stop_reason: Option<crate::record::StopReason>,
}

/// The last finished try of every cell, ordered by (task, seed, agent, critic) — not journal
/// order, which depends on how concurrent cells interleaved. Cells whose task the manifest does
/// not list are left out.
pub fn finished_episodes(manifest: &Manifest, events: &[Event]) -> Vec<RecordedEpisode> {
    // (cell, try) -> steps, built as events arrive; a cell's finished tries replace each other.
    let mut building: BTreeMap<(String, u32), BTreeMap<usize, RecordedStep>> = BTreeMap::new();
    let mut finished: Vec<RecordedEpisode> = Vec::new();
    let mut index_of: BTreeMap<String, usize> = BTreeMap::new();
    let key = |c: &CellKey| c.to_string();
    for ev in events {
        let Some((cell, try_no)) = ev.cell_try() else { continue };
        let k = (key(cell), try_no);
        match ev {
            Event::CellStart { .. } => {
                building.insert(k, BTreeMap::new());
            }
            Event::Observation { step, screenshot, elements, .. } => {
                let steps = building.entry(k).or_default();
                steps.entry(*step).or_insert_with(|| RecordedStep {
                    step: *step,
                    screenshot: screenshot.clone(),
                    elements: elements.clone(),
                    attempts: Vec::new(),
                    decision: None,
                });
            }
            Event::Attempt { step, attempt, .. } => {
                if let Some(s) = building.entry(k).or_default().get_mut(step) {
                    s.attempts.push((**attempt).clone());
                }
            }
            Event::Decision { decision, .. } => {
                if let Some(s) = building.entry(k).or_default().get_mut(&decision.step) {
                    s.decision = Some(decision.clone());
                }
            }
            Event::CellEnd { cell, try_no, status, instruction, score, final_screenshot, stop_reason, .. } => {
                let steps = building.remove(&k).unwrap_or_default();
                if *status != CellStatus::Finished {
                    continue;
                }
                let Some(task) = manifest.task(&cell.task).cloned() else { continue };
                let mut steps: Vec<RecordedStep> = steps.into_values().collect();
                // The observation after the last executed step opens a "step" nobody took.
                let final_from_steps = steps.last().filter(|s| s.attempts.is_empty()).map(|s| s.screenshot.clone());
                steps.retain(|s| !s.attempts.is_empty());
                let episode = RecordedEpisode {
                    cell: cell.clone(),
                    try_no: *try_no,
                    task,
                    instruction: instruction.clone(),
                    steps,
                    final_screenshot: final_screenshot.clone().or(final_from_steps),
                    score: *score,
                    stop_reason: *stop_reason,
                };
                match index_of.get(&k.0) {
                    Some(&i) => finished[i] = episode,
                    None => {
                        index_of.insert(k.0.clone(), finished.len());
                        finished.push(episode);
                    }
                }
            }
            Event::RunStopped { .. } => {}
        }
    }
    finished.sort_by(|a, b| (&a.cell.task, a.cell.seed, &a.cell.agent, &a.cell.critic).cmp(&(&b.cell.task, b.cell.seed, &b.cell.agent, &b.cell.critic)));
    finished
}

impl RecordedEpisode {
    /// The screen after step `step` executed (the next step's screen, or the final one).
    pub fn screen_after(&self, step: usize) -> Option<&ScreenshotRef> {
        match self.steps.iter().position(|s| s.step == step) {
            Some(i) => self.steps.get(i + 1).map(|s| &s.screenshot).or(self.final_screenshot.as_ref()),
            None => None,
        }
    }

    /// The observation at step `step`, loaded from `dir`.
    pub fn observation(&self, step: &RecordedStep, dir: &RunDir, renderers: SceneRenderers) -> Result<Observation, Error> {
        let screenshot = dir.load_screenshot(&step.screenshot, renderers)?;
        let elements = match &step.elements {
            Some(id) => Some(dir.load_elements(id)?),
            None => None,
        };
        Ok(Observation { platform: self.task.platform, instruction: self.instruction.clone(), screenshot, elements })
    }

    /// The executed steps before `step`, as the loop handed them to agents and critics.
    pub fn history_before(&self, step: usize, dir: &RunDir, renderers: SceneRenderers) -> Result<Vec<HistoryEntry>, Error> {
        let mut out = Vec::new();
        for s in self.steps.iter().filter(|s| s.step < step) {
            let (Some(chosen), Some(decision)) = (s.executed_attempt(), s.decision.as_ref()) else { continue };
            let Some(action) = decision.action.clone() else { continue };
            let Some(after) = self.screen_after(s.step).cloned() else { continue };
            out.push(HistoryEntry {
                step: s.step,
                action,
                raw: chosen.proposal.raw.clone(),
                thought: chosen.proposal.thought.clone(),
                screenshot: dir.load_screenshot(&s.screenshot, renderers)?,
                after,
            });
        }
        Ok(out)
    }
}
