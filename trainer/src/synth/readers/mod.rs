//! Readers: one per source kind, each turning its release format into [`Trajectory`]s.
//!
//! `--from KIND:PATH[,key=value...]` names a source. Every reader streams — it holds one episode
//! (one file, or one JSON line) at a time — and yields records in a fixed order (sorted paths,
//! file order), so runs are deterministic. A record that cannot be read is an `Err` naming file,
//! record and field; the reader then goes on with the next record, and the caller decides
//! (`--on-bad-row`). Steps whose action has no unified equivalent end the trajectory there (the
//! prefix is kept and the cut is counted), because a gap in the history would make every later
//! context wrong.

pub mod agentnet;
pub mod aitz;
pub mod amex;
pub mod android_control;
pub mod gui_odyssey;
pub mod mind2web;
pub mod run;
pub mod scalecua;
pub mod tfrecord;

use std::path::{Path, PathBuf};

use super::trajectory::Trajectory;
use super::SynthError;

/// The kinds `--from` accepts.
pub const KINDS: [(&str, &str); 8] = [
    ("run", "a precritic run directory (any environment); executed steps, positives only where labelled acceptable or the episode succeeded"),
    ("aitz", "Android-in-the-Zoo: a directory of <SUBSET>-<id>/<SUBSET>-<id>.json episodes with their PNGs"),
    ("agentnet", "AgentNet (OpenCUA): a JSONL of trajectories (or one .json record); images=DIR for the screenshots"),
    ("android-control", "AndroidControl: a folder of its GZIP TFRecord shards (android_control-*), splits.json beside them or splits=FILE"),
    ("amex", "AMEX: the folder holding instruction_anno/, element_anno/ and screenshot/"),
    ("mind2web", "Multimodal-Mind2Web: a Parquet shard or a folder of them; viewport=HEIGHT of the crop around each target (default 720)"),
    ("gui-odyssey", "GUI-Odyssey: the data/ folder (annotations/, screenshots/, splits/); split=random|app|device|task"),
    ("scalecua", "ScaleCUA-Data: an annotation JSONL of single-step rows; root=DIR for images, platform=mobile|desktop|web"),
];

/// One `--from` source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceSpec {
    /// The reader.
    pub kind: String,
    /// The file or directory.
    pub path: PathBuf,
    /// `key=value` options after the path.
    pub params: Vec<(String, String)>,
}

impl SourceSpec {
    /// Parse `KIND:PATH[,key=value...]`.
    pub fn parse(s: &str) -> Result<SourceSpec, SynthError> {
        let (kind, rest) = s.split_once(':').ok_or_else(|| SynthError::Usage(format!("--from {s:?}: expected KIND:PATH (kinds: {})", kind_names())))?;
        if !KINDS.iter().any(|(k, _)| *k == kind) {
            return Err(SynthError::Usage(format!("--from {s:?}: unknown kind {kind:?} (kinds: {})", kind_names())));
        }
        let mut parts = rest.split(',');
        let path = parts.next().unwrap_or_default();
        if path.is_empty() {
            return Err(SynthError::Usage(format!("--from {s:?}: the path is empty")));
        }
        let mut params = Vec::new();
        for p in parts {
            let (k, v) = p.split_once('=').ok_or_else(|| SynthError::Usage(format!("--from {s:?}: option {p:?} is not key=value")))?;
            params.push((k.trim().to_string(), v.trim().to_string()));
        }
        Ok(SourceSpec { kind: kind.to_string(), path: PathBuf::from(path), params })
    }

    /// The option `key`, if given.
    pub fn param(&self, key: &str) -> Option<&str> {
        self.params.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    fn expect_params(&self, allowed: &[&str]) -> Result<(), SynthError> {
        for (k, _) in &self.params {
            if !allowed.contains(&k.as_str()) {
                return Err(SynthError::Usage(format!("--from {}:{}: unknown option {k:?} (allowed: {})", self.kind, self.path.display(), allowed.join(", "))));
            }
        }
        Ok(())
    }
}

impl std::fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.kind, self.path.display())?;
        for (k, v) in &self.params {
            write!(f, ",{k}={v}")?;
        }
        Ok(())
    }
}

fn kind_names() -> String {
    KINDS.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", ")
}

/// What a reader yields: a trajectory, with a note when it was cut short at an action the
/// unified action space cannot express.
#[derive(Debug)]
pub struct ReadTrajectory {
    /// The trajectory (possibly a prefix).
    pub trajectory: Trajectory,
    /// Why it was cut, if it was (`tripleClick has no computer_use equivalent`).
    pub truncated: Option<String>,
}

/// A stream of trajectories.
pub type Reader = Box<dyn Iterator<Item = Result<ReadTrajectory, SynthError>> + Send>;

/// Open the reader `spec` names.
pub fn open(spec: &SourceSpec, loader: &super::trajectory::ImageLoader) -> Result<Reader, SynthError> {
    match spec.kind.as_str() {
        "run" => {
            spec.expect_params(&[])?;
            run::open(&spec.path, loader)
        }
        "aitz" => {
            spec.expect_params(&[])?;
            aitz::open(&spec.path)
        }
        "agentnet" => {
            spec.expect_params(&["images"])?;
            agentnet::open(&spec.path, spec.param("images").map(Path::new))
        }
        "android-control" => {
            spec.expect_params(&["splits"])?;
            android_control::open(&spec.path, spec.param("splits").map(Path::new), loader.extractor(&spec.kind)?)
        }
        "amex" => {
            spec.expect_params(&[])?;
            amex::open(&spec.path)
        }
        "mind2web" => {
            spec.expect_params(&["viewport"])?;
            mind2web::open(&spec.path, spec.param("viewport"), loader.extractor(&spec.kind)?)
        }
        "gui-odyssey" => {
            spec.expect_params(&["split"])?;
            gui_odyssey::open(&spec.path, spec.param("split"))
        }
        "scalecua" => {
            spec.expect_params(&["root", "platform", "split"])?;
            scalecua::open(&spec.path, spec.param("root").map(Path::new), spec.param("platform"), spec.param("split"))
        }
        other => Err(SynthError::Usage(format!("unknown source kind {other:?}"))),
    }
}

/// `SynthError::Record` for `path`, `record`, `field`.
pub(crate) fn bad(path: &Path, record: impl Into<String>, field: impl Into<String>, message: impl Into<String>) -> SynthError {
    SynthError::Record { path: path.to_path_buf(), record: record.into(), field: field.into(), message: message.into() }
}

/// Files under `dir` (recursively) for which `keep` holds, sorted by path.
pub(crate) fn walk_sorted(dir: &Path, keep: &dyn Fn(&Path) -> bool) -> Result<Vec<PathBuf>, SynthError> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).map_err(|e| SynthError::io(&d, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| SynthError::io(&d, e))?;
            let path = entry.path();
            let kind = entry.file_type().map_err(|e| SynthError::io(&path, e))?;
            if kind.is_dir() {
                stack.push(path);
            } else if kind.is_file() && keep(&path) {
                out.push(path);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The JSON document in `path` (`record` names it in errors: `episode`, `document`).
pub(crate) fn read_json_file(path: &Path, record: &str) -> Result<serde_json::Value, SynthError> {
    let text = std::fs::read_to_string(path).map_err(|e| SynthError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| bad(path, record, "(document)", format!("not JSON: {e}")))
}

/// An id a dataset stores as a string or a number.
pub(crate) fn id_text(v: Option<&serde_json::Value>) -> Option<String> {
    match v? {
        serde_json::Value::String(s) => Some(s.clone()),
        serde_json::Value::Number(n) => Some(n.to_string()),
        _ => None,
    }
}

/// A phone dataset's recorded episode: a demonstration whose action space has a terminate, which
/// succeeded when its last kept step terminates with success (nothing is known otherwise).
pub(crate) fn phone_demonstration(
    provenance: super::trajectory::Provenance,
    instruction: &str,
    steps: Vec<super::trajectory::TrajStep>,
    truncated: Option<String>,
) -> ReadTrajectory {
    let completes = steps.last().is_some_and(|s| s.action.terminate_status() == Some(harness::TerminateStatus::Success));
    ReadTrajectory {
        trajectory: Trajectory {
            provenance,
            instruction: instruction.to_string(),
            platform: harness::Platform::Mobile,
            prior_history: vec![],
            steps,
            final_image: None,
            outcome: completes.then_some(true),
            has_completion_signal: true,
            demonstration: true,
            replay: None,
        },
        truncated,
    }
}

/// A JSON number as `f64`, or an error naming the field.
pub(crate) fn number(v: &serde_json::Value, path: &Path, record: &str, field: &str) -> Result<f64, SynthError> {
    v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| bad(path, record, field, format!("expected a number, got {v}")))
}

/// A 0–1 coordinate pair scaled to pixels of `size`, or an error when it lies outside [0, 1].
pub(crate) fn unit_point(x: f64, y: f64, size: harness::Size, path: &Path, record: &str, field: &str) -> Result<harness::Point, SynthError> {
    if !(0.0..=1.0).contains(&x) || !(0.0..=1.0).contains(&y) {
        return Err(bad(path, record, field, format!("({x}, {y}) is outside 0–1 (this source stores coordinates as fractions of the screenshot)")));
    }
    Ok(harness::Point::new(x * f64::from(size.width), y * f64::from(size.height)))
}
