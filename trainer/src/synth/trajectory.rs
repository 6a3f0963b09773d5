//! The one trajectory type every reader produces.
//!
//! Whatever a dataset's own convention — 0–1 floats, 0–1000 integers, `[y, x]` order, `[top,
//! left, height, width]` boxes — a reader converts it once, and a [`Trajectory`] holds actions and
//! element bounds in absolute pixels of the step's own screenshot.

use std::path::{Path, PathBuf};

use harness::rundir::{RunDir, SceneRenderers};
use harness::{Action, Platform, Screenshot, ScreenshotRef, Size, UiElement};
use serde::{Deserialize, Serialize};

use super::SynthError;

/// Where a screenshot lives, so it can be loaded again (the IESR index keeps these, not pixels).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ImageRef {
    /// An image file of a dataset.
    File {
        /// Its path.
        path: PathBuf,
    },
    /// An image a source embeds in its records, extracted to a file named by its content
    /// ([`Extractor`]); its id is that name, so it does not depend on where the output lives.
    Extracted {
        /// The extracted file.
        path: PathBuf,
    },
    /// A screenshot stored in a precritic run directory.
    Run {
        /// The run directory.
        dir: PathBuf,
        /// The screenshot.
        screenshot: ScreenshotRef,
    },
}

impl ImageRef {
    /// The file the image is in, when it is one (not a run's screenshot).
    pub fn file(&self) -> Option<&Path> {
        match self {
            ImageRef::File { path } | ImageRef::Extracted { path } => Some(path),
            ImageRef::Run { .. } => None,
        }
    }

    /// A stable name for the image (its content id where the run stored one, else its path).
    pub fn id(&self) -> String {
        match self {
            ImageRef::File { path } => path.display().to_string(),
            ImageRef::Extracted { path } => format!("extracted:{}", path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default()),
            ImageRef::Run { screenshot, .. } => screenshot.id.clone(),
        }
    }
}

/// Loads [`ImageRef`]s: files from disk, run screenshots through their run directory (scene
/// screenshots are rendered by the environment's renderer).
#[derive(Debug)]
pub struct ImageLoader {
    renderers: SceneRenderers,
    runs: std::sync::Mutex<std::collections::BTreeMap<PathBuf, std::sync::Arc<RunDir>>>,
    extraction_dir: Option<PathBuf>,
}

impl ImageLoader {
    /// A loader rendering scene screenshots with `renderers`.
    pub fn new(renderers: SceneRenderers) -> Self {
        Self { renderers, runs: std::sync::Mutex::new(Default::default()), extraction_dir: None }
    }

    /// The same loader, with `dir` as the place where images embedded in records are written.
    pub fn with_extraction_dir(mut self, dir: impl Into<PathBuf>) -> Self {
        self.extraction_dir = Some(dir.into());
        self
    }

    /// Where readers of sources that embed their images (AndroidControl's PNG bytes,
    /// Multimodal-Mind2Web's page crops) write them, so every later pass — and IESR, which loads
    /// other trajectories' screens — reads them as files.
    pub fn extractor(&self, source: &str) -> Result<Extractor, SynthError> {
        let dir = self
            .extraction_dir
            .as_ref()
            .ok_or_else(|| SynthError::Usage(format!("{source}: this source embeds its images, and the loader was given no directory to extract them to")))?;
        Ok(Extractor { dir: dir.join(harness::spec::slug(source).to_lowercase()) })
    }

    /// The run directory at `dir`, opened once.
    pub fn run_dir(&self, dir: &Path) -> Result<std::sync::Arc<RunDir>, SynthError> {
        let mut runs = self.runs.lock().map_err(|_| SynthError::Usage("image loader lock poisoned".into()))?;
        if let Some(d) = runs.get(dir) {
            return Ok(d.clone());
        }
        let (d, _) = RunDir::open(dir)?;
        let d = std::sync::Arc::new(d);
        runs.insert(dir.to_path_buf(), d.clone());
        Ok(d)
    }

    /// The screenshot `r` names.
    pub fn load(&self, r: &ImageRef) -> Result<Screenshot, SynthError> {
        match r {
            ImageRef::File { path } | ImageRef::Extracted { path } => {
                let bytes = std::fs::read(path).map_err(|e| SynthError::io(path, e))?;
                let size = png_size(path, &bytes)?;
                Ok(Screenshot::from_png(bytes, size))
            }
            ImageRef::Run { dir, screenshot } => Ok(self.run_dir(dir)?.load_screenshot(screenshot, self.renderers)?),
        }
    }
}

/// Writes embedded images once, named by their content, so extracting again (the synthesis pass
/// reads every source a second time, a resumed run a third) finds them already there.
#[derive(Debug, Clone)]
pub struct Extractor {
    dir: PathBuf,
}

impl Extractor {
    /// The file holding `bytes` (PNG or JPEG), written if it is not there yet.
    pub fn put(&self, bytes: &[u8]) -> Result<ImageRef, SynthError> {
        let ext = image_extension(bytes);
        let sha = harness::observation::hex_sha256(bytes);
        let path = self.dir.join(&sha[..2]).join(format!("{}.{ext}", &sha[..32]));
        if !path.is_file() {
            harness::rundir::write_file_atomic(&path, bytes, false)?;
        }
        Ok(ImageRef::Extracted { path })
    }
}

/// The file extension for encoded image `bytes`: `jpg` for JPEG, else `png`.
pub fn image_extension(bytes: &[u8]) -> &'static str {
    if bytes.starts_with(b"\xff\xd8") {
        "jpg"
    } else {
        "png"
    }
}

/// The size an image file says it has (PNG or JPEG), from its header.
pub fn png_size(path: &Path, bytes: &[u8]) -> Result<Size, SynthError> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format().map_err(|e| SynthError::Record {
        path: path.to_path_buf(),
        record: "image".into(),
        field: "header".into(),
        message: e.to_string(),
    })?;
    let (w, h) = reader.into_dimensions().map_err(|e| SynthError::Record {
        path: path.to_path_buf(),
        record: "image".into(),
        field: "header".into(),
        message: e.to_string(),
    })?;
    Ok(Size::new(w, h))
}

/// The size of the image file at `path`, reading only its header.
pub fn image_file_size(path: &Path) -> Result<Size, SynthError> {
    let (w, h) = image::image_dimensions(path).map_err(|e| match e {
        image::ImageError::IoError(io) => SynthError::io(path, io),
        other => SynthError::Record { path: path.to_path_buf(), record: "image".into(), field: "header".into(), message: other.to_string() },
    })?;
    Ok(Size::new(w, h))
}

/// Where a trajectory came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// The reader (`run`, `aitz`, `agentnet`, `scalecua`).
    pub dataset: String,
    /// The episode's id within the dataset (unique per dataset).
    pub episode: String,
    /// The dataset's official split, where it has one (`train`, `test`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<String>,
    /// The file or directory it was read from.
    pub path: PathBuf,
    /// The unit the train/validation split keeps together: the episode, or the task variation
    /// several episodes share (a run's cells of one task and seed start from the same screens).
    pub group: String,
}

impl Provenance {
    /// `dataset:episode`, unique across every source.
    pub fn key(&self) -> String {
        format!("{}:{}", self.dataset, self.episode)
    }
}

/// How to put the simulator back into a step's state: reset `task` with `seed`, then execute the
/// actions before the step. Only runs of the simulator carry it; only validation reads it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SimReplay {
    /// The simulator task id.
    pub task: String,
    /// The variation seed.
    pub seed: u64,
}

/// One step: the screen the action was taken on, and the action.
#[derive(Debug, Clone)]
pub struct TrajStep {
    /// The screenshot.
    pub image: ImageRef,
    /// Its size in pixels (every coordinate of this step is in this space).
    pub size: Size,
    /// The UI-element list, where the dataset has one (bounds in pixels of `size`).
    pub elements: Option<Vec<UiElement>>,
    /// Elements a detector found (`--elements omniparser:URL`), already confirmed against
    /// `elements` where those exist; IEL draws its wrong elements from these when present.
    pub detected: Option<Vec<UiElement>>,
    /// The action, in pixels of `size`.
    pub action: Action,
    /// The dataset's step-level instruction, if it has one.
    pub step_instruction: Option<String>,
    /// The demonstrator's or agent's thought, if recorded.
    pub thought: Option<String>,
    /// Whether the step is known to be right: a step label, a dataset's own correctness flag.
    /// `None` when the source says nothing about this step.
    pub acceptable: Option<bool>,
}

/// One trajectory of any source.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Where it came from.
    pub provenance: Provenance,
    /// The task instruction.
    pub instruction: String,
    /// Phone, desktop or web.
    pub platform: Platform,
    /// Earlier steps a source only gives as text (ScaleCUA's "Previous operations"): they precede
    /// `steps` in the action history the critic sees.
    pub prior_history: Vec<String>,
    /// The steps, in order.
    pub steps: Vec<TrajStep>,
    /// The screen after the last step, where the source has it.
    pub final_image: Option<ImageRef>,
    /// Whether the task was accomplished, where known (a run's score, a dataset's flag).
    pub outcome: Option<bool>,
    /// Whether the source's action space has a completion signal at all (AndroidControl has no
    /// terminate): MTT transforms never invent one.
    pub has_completion_signal: bool,
    /// Steps are demonstrations (a human's or a dataset's accepted path) rather than an agent's
    /// attempts, so an unlabelled step still counts as a positive.
    pub demonstration: bool,
    /// For simulator runs: how to restore states.
    pub replay: Option<SimReplay>,
}

impl Trajectory {
    /// `dataset:episode`.
    pub fn key(&self) -> String {
        self.provenance.key()
    }

    /// The screen after step `i` (the next step's screen, or the final one).
    pub fn image_after(&self, i: usize) -> Option<&ImageRef> {
        match self.steps.get(i + 1) {
            Some(s) => Some(&s.image),
            None => self.final_image.as_ref(),
        }
    }

    /// Whether step `i` is a positive: labelled right, or unlabelled but a demonstration or part of
    /// a trajectory that succeeded. An agent's unlabelled step in a failed or unscored episode is not.
    pub fn is_positive(&self, i: usize) -> bool {
        match self.steps.get(i).and_then(|s| s.acceptable) {
            Some(ok) => ok,
            None => self.demonstration || self.outcome == Some(true),
        }
    }

    /// How many leading steps are positives (the part of the history known to be on a right path).
    pub fn clean_prefix(&self) -> usize {
        (0..self.steps.len()).take_while(|&i| self.is_positive(i)).count()
    }

    /// Whether the trajectory is known to be complete and successful: it succeeded, every step is
    /// a positive and it ends with `terminate(success)` or is scored a success.
    pub fn completed(&self) -> bool {
        self.outcome == Some(true) && self.clean_prefix() == self.steps.len() && !self.steps.is_empty()
    }
}
