//! Android-in-the-Zoo (`IMNearth/CoAT`): one directory per episode, `<SUBSET>-<id>/<SUBSET>-<id>.json`
//! (a JSON array of step objects) beside `<SUBSET>-<id>_<step>.png`.
//!
//! Conventions converted here:
//! - `result_touch_yx` / `result_lift_yx` are JSON strings of `[y, x]` **fractions** (y first);
//!   `[-1, -1]` for actions without a point.
//! - `DUAL_POINT` (4) is a tap when ‖touch − lift‖ ≤ 0.04 in those fractions (CoAT's
//!   `_SWIPE_DISTANCE_THRESHOLD`), at the lift point; otherwise a swipe along the finger's path.
//! - `ui_positions` is a JSON string of `[top, left, height, width]` boxes in **pixels** of the
//!   stored screenshot; they become [`UiElement`]s (`ui_text`, `ui_types` as text and role).
//! - 3 TYPE, 5 PRESS_BACK, 6 PRESS_HOME, 7 PRESS_ENTER, 10 STATUS_TASK_COMPLETE (terminate
//!   success), 11 STATUS_TASK_IMPOSSIBLE (terminate failure).
//! - The split is the release's `train` / `test` folder, when the path names one.
//! - Screen sizes come from each PNG's header, never assumed.

use std::path::{Path, PathBuf};

use harness::{Action, MobileAction, Point, Rect, Size, SystemButton, TerminateStatus, UiElement};
use serde_json::Value;

use super::{bad, number, ReadTrajectory, Reader};
use crate::synth::trajectory::{image_file_size, ImageRef, Provenance, TrajStep};
use crate::synth::SynthError;

/// CoAT's tap/swipe threshold, in screen fractions.
const SWIPE_DISTANCE_THRESHOLD: f64 = 0.04;

/// Open an AITZ tree (or one episode directory).
pub fn open(root: &Path) -> Result<Reader, SynthError> {
    if !root.is_dir() {
        return Err(SynthError::Usage(format!("aitz:{}: not a directory", root.display())));
    }
    let files = super::walk_sorted(root, &|p| {
        let (Some(stem), Some(parent)) = (p.file_stem(), p.parent().and_then(Path::file_name)) else { return false };
        p.extension().is_some_and(|e| e == "json") && stem == parent
    })?;
    if files.is_empty() {
        return Err(SynthError::Usage(format!("aitz:{}: no <SUBSET>-<id>/<SUBSET>-<id>.json episode files under it", root.display())));
    }
    let root = root.to_path_buf();
    Ok(Box::new(files.into_iter().map(move |f| read_episode(&root, &f))))
}

fn split_of(root: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(root).unwrap_or(file);
    let named = |n: &str| root.components().chain(rel.components()).any(|c| c.as_os_str() == n);
    if named("test") {
        Some("test".into())
    } else if named("train") {
        Some("train".into())
    } else {
        None
    }
}

/// A field holding a JSON document inside a string (`"[[54, 17, 8, 12]]"`).
fn embedded(step: &Value, field: &str, path: &Path, record: &str) -> Result<Value, SynthError> {
    let s = step.get(field).and_then(Value::as_str).ok_or_else(|| bad(path, record, field, "missing, or not a string"))?;
    serde_json::from_str(s).map_err(|e| bad(path, record, field, format!("not a JSON document inside the string: {e}")))
}

fn yx(step: &Value, field: &str, path: &Path, record: &str) -> Result<(f64, f64), SynthError> {
    let v = embedded(step, field, path, record)?;
    match v.as_array().map(Vec::as_slice) {
        Some([y, x]) => Ok((number(y, path, record, field)?, number(x, path, record, field)?)),
        _ => Err(bad(path, record, field, format!("expected [y, x], got {v}"))),
    }
}

fn elements(step: &Value, size: Size, path: &Path, record: &str) -> Result<Vec<UiElement>, SynthError> {
    let boxes = embedded(step, "ui_positions", path, record)?;
    let texts = embedded(step, "ui_text", path, record).unwrap_or(Value::Array(vec![]));
    let types = embedded(step, "ui_types", path, record).unwrap_or(Value::Array(vec![]));
    let boxes = boxes.as_array().ok_or_else(|| bad(path, record, "ui_positions", "expected a list of boxes"))?;
    let mut out = Vec::with_capacity(boxes.len());
    for (i, b) in boxes.iter().enumerate() {
        let field = format!("ui_positions[{i}]");
        let Some([top, left, h, w]) = b.as_array().map(Vec::as_slice) else {
            return Err(bad(path, record, field, format!("expected [top, left, height, width], got {b}")));
        };
        let [top, left, h, w] = [top, left, h, w].map(|v| number(v, path, record, &field));
        let bounds = Rect::from_xywh(left?.round() as i32, top?.round() as i32, w?.round() as i32, h?.round() as i32);
        let clipped = bounds.intersect(&Rect::from_xywh(0, 0, size.width as i32, size.height as i32));
        let kind = types.get(i).and_then(Value::as_str).unwrap_or("TEXT");
        let role = if kind == "TEXT" { "text".to_string() } else { kind.to_ascii_lowercase() };
        let text = texts.get(i).and_then(Value::as_str).unwrap_or_default();
        // Detections, not an accessibility tree: nothing says which ones react.
        out.push(UiElement::detected(format!("e{i}"), role, text, clipped, true));
    }
    Ok(out)
}

fn action(step: &Value, size: Size, path: &Path, record: &str) -> Result<Result<Action, String>, SynthError> {
    let kind = step.get("result_action_type").and_then(Value::as_i64).ok_or_else(|| bad(path, record, "result_action_type", "missing, or not an integer"))?;
    let px = |(y, x): (f64, f64)| Point::new(x * f64::from(size.width), y * f64::from(size.height));
    Ok(Ok(Action::Mobile(match kind {
        3 => MobileAction::Type { text: step.get("result_action_text").and_then(Value::as_str).unwrap_or_default().to_string() },
        4 => {
            let touch = yx(step, "result_touch_yx", path, record)?;
            let lift = yx(step, "result_lift_yx", path, record)?;
            for (field, (y, x)) in [("result_touch_yx", touch), ("result_lift_yx", lift)] {
                if !(0.0..=1.0).contains(&y) || !(0.0..=1.0).contains(&x) {
                    return Err(bad(path, record, field, format!("[{y}, {x}] is outside 0–1 for a DUAL_POINT action")));
                }
            }
            let distance = ((touch.0 - lift.0).powi(2) + (touch.1 - lift.1).powi(2)).sqrt();
            if distance <= SWIPE_DISTANCE_THRESHOLD {
                MobileAction::Click { coordinate: px(lift) }
            } else {
                MobileAction::Swipe { coordinate: px(touch), coordinate2: px(lift) }
            }
        }
        5 => MobileAction::SystemButton { button: SystemButton::Back },
        6 => MobileAction::SystemButton { button: SystemButton::Home },
        7 => MobileAction::SystemButton { button: SystemButton::Enter },
        10 => MobileAction::Terminate { status: TerminateStatus::Success },
        11 => MobileAction::Terminate { status: TerminateStatus::Failure },
        other => return Ok(Err(format!("result_action_type {other} is not an AITW action CoAT uses"))),
    })))
}

fn read_episode(root: &Path, file: &Path) -> Result<ReadTrajectory, SynthError> {
    let steps = super::read_json_file(file, "episode")?;
    let steps = steps.as_array().ok_or_else(|| bad(file, "episode", "(document)", "expected a JSON array of steps"))?;
    if steps.is_empty() {
        return Err(bad(file, "episode", "(document)", "has no steps"));
    }
    let dir = file.parent().unwrap_or(Path::new("."));
    let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let first = &steps[0];
    let instruction = first.get("instruction").and_then(Value::as_str).ok_or_else(|| bad(file, "step 0", "instruction", "missing, or not a string"))?;
    let mut out = Vec::with_capacity(steps.len());
    let mut truncated = None;
    for (i, step) in steps.iter().enumerate() {
        let record = format!("step {i}");
        let step_id = step.get("step_id").and_then(Value::as_u64).ok_or_else(|| bad(file, &record, "step_id", "missing, or not an integer"))?;
        if step_id != i as u64 {
            return Err(bad(file, &record, "step_id", format!("is {step_id}; steps must be in order from 0")));
        }
        let image: PathBuf = dir.join(format!("{stem}_{step_id}.png"));
        let size = image_file_size(&image).map_err(|e| bad(file, &record, "image_path", format!("its screenshot {}: {e}", image.display())))?;
        let action = match action(step, size, file, &record)? {
            Ok(a) => a,
            Err(why) => {
                truncated = Some(why);
                break;
            }
        };
        out.push(TrajStep {
            image: ImageRef::File { path: image },
            size,
            elements: Some(elements(step, size, file, &record)?),
            action,
            step_instruction: step.get("coat_action_desc").and_then(Value::as_str).map(str::to_string),
            thought: step.get("coat_action_think").and_then(Value::as_str).map(str::to_string),
            acceptable: None,
            detected: None,
        });
    }
    let provenance = Provenance { dataset: "aitz".into(), episode: stem.clone(), split: split_of(root, file), path: file.to_path_buf(), group: stem };
    Ok(super::phone_demonstration(provenance, instruction, out, truncated))
}
