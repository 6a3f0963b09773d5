//! AMEX (`Yuxiang007/AMEX`): `instruction_anno/<episode>.json` (one object per episode: its
//! `instruction` and `steps`), `element_anno/<screenshot stem>.json` (per screenshot:
//! `clickable_elements` / `scrollable_elements` with `bbox`, `functionality`, `xml_desc`), and
//! `screenshot/`.
//!
//! Conventions converted here:
//! - `touch_coord` / `lift_coord` / `bbox` are absolute pixels of the device (`device_dim [w, h]`);
//!   where the stored screenshot has another size, they are scaled to it.
//! - `TAP` taps at `touch_coord`; `SWIPE` is the finger's path from `touch_coord` to `lift_coord`;
//!   `TYPE` types `type_text`; `PRESS_BACK` / `PRESS_HOME` / `PRESS_ENTER` are the system buttons;
//!   `TASK_COMPLETE` / `TASK_IMPOSSIBLE` terminate with success / failure.
//! - Elements are the screenshot's `clickable_elements` (role `button`, text the first `xml_desc`
//!   entry, else the functionality) and `scrollable_elements` (role `scroll_view`); a screenshot
//!   without an element file has no element list.
//! - AMEX has no official train/test split.

use std::path::{Path, PathBuf};

use harness::{Action, MobileAction, Point, Rect, Size, SystemButton, TerminateStatus, UiElement};
use serde_json::Value;

use super::{bad, number, ReadTrajectory, Reader};
use crate::synth::trajectory::{image_file_size, ImageRef, Provenance, TrajStep};
use crate::synth::SynthError;

/// Open an AMEX folder (holding `instruction_anno/`, `element_anno/`, `screenshot/`).
pub fn open(root: &Path) -> Result<Reader, SynthError> {
    let episodes = root.join("instruction_anno");
    if !episodes.is_dir() {
        return Err(SynthError::Usage(format!("amex:{}: no instruction_anno/ folder (give the folder the release unzips to)", root.display())));
    }
    let files = super::walk_sorted(&episodes, &|p| p.extension().is_some_and(|e| e == "json"))?;
    let root = root.to_path_buf();
    Ok(Box::new(files.into_iter().map(move |f| read_episode(&f, &root))))
}

/// Device pixels → screenshot pixels.
#[derive(Debug, Clone, Copy)]
struct Scale {
    x: f64,
    y: f64,
    size: Size,
}

impl Scale {
    fn point(&self, v: &Value, path: &Path, record: &str, field: &str) -> Result<Point, SynthError> {
        let Some([x, y]) = v.as_array().map(Vec::as_slice) else {
            return Err(bad(path, record, field, format!("expected [x, y] in device pixels, got {v}")));
        };
        let (x, y) = (number(x, path, record, field)? * self.x, number(y, path, record, field)? * self.y);
        if x < 0.0 || y < 0.0 || x > f64::from(self.size.width) || y > f64::from(self.size.height) {
            return Err(bad(path, record, field, format!("({x}, {y}) lies outside the {}x{} screenshot", self.size.width, self.size.height)));
        }
        Ok(Point::new(x, y))
    }

    fn rect(&self, v: &Value, path: &Path, record: &str, field: &str) -> Result<Rect, SynthError> {
        let nums: Option<Vec<f64>> = v.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect());
        let Some([x1, y1, x2, y2]) = nums.as_deref() else {
            return Err(bad(path, record, field, format!("expected [x1, y1, x2, y2] in device pixels, got {v}")));
        };
        // Rounded outward, so a tap on the box's edge stays inside it.
        Ok(Rect {
            left: (x1 * self.x).floor() as i32,
            top: (y1 * self.y).floor() as i32,
            right: (x2 * self.x).ceil() as i32,
            bottom: (y2 * self.y).ceil() as i32,
        })
    }
}

fn action(step: &Value, scale: Scale, path: &Path, record: &str) -> Result<Result<Action, String>, SynthError> {
    let kind = step.get("action").and_then(Value::as_str).ok_or_else(|| bad(path, record, "action", "missing, or not a string"))?;
    let touch = || scale.point(step.get("touch_coord").unwrap_or(&Value::Null), path, record, "touch_coord");
    let m = match kind {
        "TAP" => MobileAction::Click { coordinate: touch()? },
        "SWIPE" => {
            MobileAction::Swipe { coordinate: touch()?, coordinate2: scale.point(step.get("lift_coord").unwrap_or(&Value::Null), path, record, "lift_coord")? }
        }
        "TYPE" => MobileAction::Type {
            text: step.get("type_text").and_then(Value::as_str).ok_or_else(|| bad(path, record, "type_text", "a TYPE step without its text"))?.to_string(),
        },
        "PRESS_BACK" => MobileAction::SystemButton { button: SystemButton::Back },
        "PRESS_HOME" => MobileAction::SystemButton { button: SystemButton::Home },
        "PRESS_ENTER" => MobileAction::SystemButton { button: SystemButton::Enter },
        "TASK_COMPLETE" => MobileAction::Terminate { status: TerminateStatus::Success },
        "TASK_IMPOSSIBLE" => MobileAction::Terminate { status: TerminateStatus::Failure },
        other => return Ok(Err(format!("action {other:?} is not one AMEX uses"))),
    };
    Ok(Ok(Action::Mobile(m)))
}

/// The element list of the screenshot `image_path`, if its element file exists.
fn elements(root: &Path, image_path: &str, scale: Scale) -> Result<Option<Vec<UiElement>>, SynthError> {
    let stem = Path::new(image_path).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let file = root.join("element_anno").join(format!("{stem}.json"));
    if !file.is_file() {
        return Ok(None);
    }
    let v = super::read_json_file(&file, "document")?;
    let mut out = Vec::new();
    for (list, role) in [("clickable_elements", "button"), ("scrollable_elements", "scroll_view")] {
        let Some(items) = v.get(list) else { continue };
        let items = items.as_array().ok_or_else(|| bad(&file, "document", list, "expected a list"))?;
        for (i, e) in items.iter().enumerate() {
            let record = format!("{list}[{i}]");
            let bounds = scale.rect(e.get("bbox").unwrap_or(&Value::Null), &file, &record, "bbox")?;
            let desc = e.get("xml_desc").and_then(Value::as_array).and_then(|d| d.iter().filter_map(Value::as_str).find(|s| !s.trim().is_empty()));
            let text = desc.or_else(|| e.get("functionality").and_then(Value::as_str)).unwrap_or_default();
            let mut el = UiElement::detected(format!("{list}/{i}"), role, text.trim(), bounds, role == "button");
            el.scrollable = role == "scroll_view";
            out.push(el);
        }
    }
    Ok(Some(out))
}

fn read_episode(file: &Path, root: &Path) -> Result<ReadTrajectory, SynthError> {
    let v = super::read_json_file(file, "episode")?;
    let episode = super::id_text(v.get("episode_id")).unwrap_or_else(|| file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default());
    let instruction = v.get("instruction").and_then(Value::as_str).ok_or_else(|| bad(file, "episode", "instruction", "missing, or not a string"))?;
    let raw_steps = v.get("steps").and_then(Value::as_array).ok_or_else(|| bad(file, "episode", "steps", "missing, or not a list"))?;
    let mut steps = Vec::with_capacity(raw_steps.len());
    let mut truncated = None;
    for (i, st) in raw_steps.iter().enumerate() {
        let record = format!("steps[{i}]");
        let shot = st.get("image_path").and_then(Value::as_str).ok_or_else(|| bad(file, &record, "image_path", "missing, or not a string"))?;
        let image: PathBuf = root.join("screenshot").join(shot);
        let size = image_file_size(&image).map_err(|e| bad(file, &record, "image_path", format!("{}: {e}", image.display())))?;
        let device = match st.get("device_dim").and_then(Value::as_array).map(Vec::as_slice) {
            Some([w, h]) => (number(w, file, &record, "device_dim")?, number(h, file, &record, "device_dim")?),
            _ => return Err(bad(file, &record, "device_dim", "missing, or not [width, height]")),
        };
        if device.0 <= 0.0 || device.1 <= 0.0 {
            return Err(bad(file, &record, "device_dim", format!("{device:?} is not a screen size")));
        }
        let scale = Scale { x: f64::from(size.width) / device.0, y: f64::from(size.height) / device.1, size };
        let action = match action(st, scale, file, &record)? {
            Ok(a) => a,
            Err(why) => {
                truncated = Some(why);
                break;
            }
        };
        steps.push(TrajStep {
            image: ImageRef::File { path: image },
            size,
            elements: elements(root, shot, scale)?,
            detected: None,
            action,
            step_instruction: None,
            thought: None,
            acceptable: None,
        });
    }
    let provenance = Provenance { dataset: "amex".into(), episode: episode.clone(), split: None, path: file.to_path_buf(), group: episode };
    Ok(super::phone_demonstration(provenance, instruction, steps, truncated))
}
