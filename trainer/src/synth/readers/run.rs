//! A precritic run directory: the executed steps of every finished episode (the last finished try
//! of each cell), from any environment.
//!
//! An agent's steps are not gold: a step is a positive only where the environment's step label
//! says acceptable, or — unlabelled — where the episode succeeded (score 1). The rest can still
//! be a trajectory's history, but transforms derive negatives only from positives. Coordinates are already pixels of each screenshot. Cells of
//! one task and seed (one per critic) start from the same screens: they share a split group, and
//! identical samples are de-duplicated downstream. Simulator runs also carry what validation needs
//! to restore a step's state (task and seed; the actions are the history).

use std::path::Path;

use harness::recorded::finished_episodes;
use harness::rundir::RunDir;

use super::{ReadTrajectory, Reader};
use crate::synth::trajectory::{ImageLoader, ImageRef, Provenance, SimReplay, TrajStep, Trajectory};
use crate::synth::SynthError;

/// Open a run directory.
pub fn open(path: &Path, loader: &ImageLoader) -> Result<Reader, SynthError> {
    let (dir, manifest) = RunDir::open(path)?;
    let (events, _) = harness::journal::read(&dir.journal_path())?;
    let episodes = finished_episodes(&manifest, &events);
    let run_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
    let simulator = manifest.settings.environment.split([':', '@']).next() == Some("sim");
    let dir = loader.run_dir(path)?;
    let root = path.to_path_buf();
    Ok(Box::new(episodes.into_iter().map(move |ep| {
        let mut steps = Vec::with_capacity(ep.steps.len());
        for st in &ep.steps {
            let (Some(decision), Some(executed)) = (&st.decision, st.executed_attempt()) else { break };
            let Some(action) = decision.action.clone() else { break };
            let elements = match &st.elements {
                Some(id) => Some(dir.load_elements(id)?),
                None => None,
            };
            steps.push(TrajStep {
                image: ImageRef::Run { dir: root.clone(), screenshot: st.screenshot.clone() },
                size: harness::Size::new(st.screenshot.width, st.screenshot.height),
                elements,
                action,
                step_instruction: None,
                thought: executed.proposal.thought.clone(),
                acceptable: executed.label.as_ref().map(|l| l.acceptable),
                detected: None,
            });
        }
        // The final screen follows the last step only when no step was cut.
        let whole = steps.len() == ep.steps.len();
        let cell = &ep.cell;
        Ok(ReadTrajectory {
            trajectory: Trajectory {
                provenance: Provenance {
                    dataset: "run".into(),
                    episode: format!("{run_name}/{}#{}#{}#{}", cell.task, cell.seed, cell.agent, cell.critic),
                    split: None,
                    path: root.clone(),
                    group: format!("{run_name}/{}#{}", cell.task, cell.seed),
                },
                instruction: ep.instruction.clone(),
                platform: ep.task.platform,
                prior_history: vec![],
                final_image: ep.final_screenshot.clone().filter(|_| whole).map(|s| ImageRef::Run { dir: root.clone(), screenshot: s }),
                steps,
                outcome: ep.score.map(|s| s >= 1.0),
                has_completion_signal: true,
                demonstration: false,
                replay: simulator.then(|| SimReplay { task: cell.task.clone(), seed: cell.seed }),
            },
            truncated: None,
        })
    })))
}
