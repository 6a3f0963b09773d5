//! GUI-Odyssey (`OpenGVLab/GUI-Odyssey`, `hflqf88888/GUIOdyssey`): `annotations/<episode>.json`
//! (one object per episode), flat `screenshots/<episode>_<n>.png`, and `splits/<kind>_split.json`
//! listing annotation files as `train` / `test`.
//!
//! Conventions converted here:
//! - Coordinates are **0–1000** of the screenshot (`info: [[x, y], [x, y]]`; the point is `info[0]`,
//!   as the release's `format_converter.py` reads it).
//! - `CLICK` with `"KEY_HOME"`, `"KEY_BACK"` or `"KEY_APPSELECT"` is the Home, Back or recent-apps
//!   (Menu) button; `SCROLL` `[[x1, y1], [x2, y2]]` is the finger's path, a swipe; `TEXT` types
//!   `info`; `COMPLETE` / `INCOMPLETE` terminate with success / failure.
//! - Only the clicked element's box (`sam2_bbox`) is recorded, not an element list, so IEL needs
//!   `--elements`.
//! - The split comes from `split=random|app|device|task` (default `random`), the release's split
//!   files; OS-Critic Bench drew its phone rows from GUI-Odyssey's test split, which the
//!   contamination guard then leaves out.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use harness::{Action, MobileAction, Point, Size, SystemButton, TerminateStatus};
use serde_json::Value;

use super::{bad, number, ReadTrajectory, Reader};
use crate::synth::trajectory::{image_file_size, ImageRef, Provenance, TrajStep};
use crate::synth::SynthError;

/// Open a GUI-Odyssey data folder (holding `annotations/`, `screenshots/`, `splits/`).
pub fn open(root: &Path, split_kind: Option<&str>) -> Result<Reader, SynthError> {
    let annotations = root.join("annotations");
    if !annotations.is_dir() {
        return Err(SynthError::Usage(format!("gui-odyssey:{}: no annotations/ folder (give the release's data/ folder)", root.display())));
    }
    let kind = split_kind.unwrap_or("random");
    let split_file = root.join("splits").join(format!("{kind}_split.json"));
    let mut split_of: BTreeMap<String, String> = BTreeMap::new();
    if split_file.is_file() {
        let v = super::read_json_file(&split_file, "document")?;
        for side in ["train", "test"] {
            for name in v.get(side).and_then(Value::as_array).into_iter().flatten().filter_map(Value::as_str) {
                let file = Path::new(name).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                split_of.insert(file, side.to_string());
            }
        }
    } else if split_kind.is_some() {
        return Err(SynthError::Usage(format!("gui-odyssey:{}: split={kind} but {} does not exist", root.display(), split_file.display())));
    }
    let files = super::walk_sorted(&annotations, &|p| p.extension().is_some_and(|e| e == "json"))?;
    let screenshots = root.join("screenshots");
    Ok(Box::new(files.into_iter().map(move |f| {
        let name = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        read_episode(&f, &screenshots, split_of.get(&name).cloned())
    })))
}

fn point(info: &Value, size: Size, path: &Path, record: &str, index: usize) -> Result<Point, SynthError> {
    let field = format!("info[{index}]");
    let Some([x, y]) = info.get(index).and_then(Value::as_array).map(Vec::as_slice) else {
        return Err(bad(path, record, field, format!("expected [x, y] in 0–1000, got {info}")));
    };
    let (x, y) = (number(x, path, record, &field)?, number(y, path, record, &field)?);
    if !(0.0..=1000.0).contains(&x) || !(0.0..=1000.0).contains(&y) {
        return Err(bad(path, record, field, format!("({x}, {y}) is outside 0–1000")));
    }
    Ok(Point::new(x / 1000.0 * f64::from(size.width), y / 1000.0 * f64::from(size.height)))
}

fn action(step: &Value, size: Size, path: &Path, record: &str) -> Result<Result<Action, String>, SynthError> {
    let kind = step.get("action").and_then(Value::as_str).ok_or_else(|| bad(path, record, "action", "missing, or not a string"))?;
    let info = step.get("info").unwrap_or(&Value::Null);
    let m = match (kind, info) {
        ("CLICK", Value::String(key)) => MobileAction::SystemButton {
            button: match key.as_str() {
                "KEY_HOME" => SystemButton::Home,
                "KEY_BACK" => SystemButton::Back,
                "KEY_APPSELECT" => SystemButton::Menu,
                other => return Err(bad(path, record, "info", format!("{other:?} is not KEY_HOME, KEY_BACK or KEY_APPSELECT"))),
            },
        },
        ("CLICK", _) => MobileAction::Click { coordinate: point(info, size, path, record, 0)? },
        ("LONG_PRESS", _) => MobileAction::LongPress { coordinate: point(info, size, path, record, 0)?, time: None },
        ("SCROLL", _) => MobileAction::Swipe { coordinate: point(info, size, path, record, 0)?, coordinate2: point(info, size, path, record, 1)? },
        ("TEXT", Value::String(text)) => MobileAction::Type { text: text.clone() },
        ("TEXT", _) => return Err(bad(path, record, "info", "a TEXT action without its text")),
        ("COMPLETE", _) => MobileAction::Terminate { status: TerminateStatus::Success },
        ("INCOMPLETE", _) => MobileAction::Terminate { status: TerminateStatus::Failure },
        (other, _) => return Ok(Err(format!("action {other:?} is not one GUI-Odyssey uses"))),
    };
    Ok(Ok(Action::Mobile(m)))
}

fn read_episode(file: &Path, screenshots: &Path, split: Option<String>) -> Result<ReadTrajectory, SynthError> {
    let v = super::read_json_file(file, "episode")?;
    let episode = super::id_text(v.get("episode_id")).ok_or_else(|| bad(file, "episode", "episode_id", "missing"))?;
    let instruction =
        v.pointer("/task_info/instruction").and_then(Value::as_str).ok_or_else(|| bad(file, "episode", "task_info.instruction", "missing, or not a string"))?;
    let raw_steps = v.get("steps").and_then(Value::as_array).ok_or_else(|| bad(file, "episode", "steps", "missing, or not a list"))?;
    let mut steps = Vec::with_capacity(raw_steps.len());
    let mut truncated = None;
    for (i, st) in raw_steps.iter().enumerate() {
        let record = format!("steps[{i}]");
        let shot = st.get("screenshot").and_then(Value::as_str).ok_or_else(|| bad(file, &record, "screenshot", "missing, or not a string"))?;
        let image: PathBuf = screenshots.join(shot);
        let size = image_file_size(&image).map_err(|e| bad(file, &record, "screenshot", format!("{}: {e}", image.display())))?;
        let action = match action(st, size, file, &record)? {
            Ok(a) => a,
            Err(why) => {
                truncated = Some(why);
                break;
            }
        };
        steps.push(TrajStep {
            image: ImageRef::File { path: image },
            size,
            elements: None,
            detected: None,
            action,
            step_instruction: st.get("low_level_instruction").and_then(Value::as_str).map(str::to_string),
            thought: None,
            acceptable: None,
        });
    }
    let provenance = Provenance { dataset: "gui-odyssey".into(), episode: episode.clone(), split, path: file.to_path_buf(), group: episode };
    Ok(super::phone_demonstration(provenance, instruction, steps, truncated))
}
