//! AndroidControl (`google-research/android_control`): GZIP TFRecord shards
//! (`android_control-000NN-of-00020`), one `tf.train.Example` per episode, and `splits.json`.
//!
//! Features read: `episode_id` (int64), `goal` (bytes), `screenshots` (PNG bytes, one per
//! observation), `screenshot_widths` / `screenshot_heights`, `accessibility_trees` (serialized
//! `android_env.proto.a11y.AndroidAccessibilityForest`, one per observation), `actions` (JSON
//! strings, one fewer than the screenshots: action i leads from screenshot i to i+1) and
//! `step_instructions` (one per action).
//!
//! Conventions converted here:
//! - Coordinates are absolute pixels of the step's screenshot (`x`, `y`); element bounds come from
//!   the accessibility forest's `bounds_in_screen`, also pixels, clipped to the screenshot.
//! - `scroll` names the direction the content is scrolled *towards* (AndroidWorld's JSONAction
//!   convention, the same team's): `down` reveals what lies below, so the finger swipes up. The
//!   swipe runs through the screen's centre over 30 % of the screen's height (or width).
//!   AndroidControl's README does not define it; consumers differ.
//! - `input_text` types; `navigate_home` / `navigate_back` are the Home / Back buttons; `open_app`
//!   opens by name; `wait` waits. `type` (tap at `x, y`, type, press Enter in one step) has no
//!   single `mobile_use` action, so a trajectory is cut there.
//! - There is no terminate: an episode just ends, so the trajectory has no completion signal
//!   (MTT transforms that need one never apply) and its last screenshot is the final screen.
//! - Elements: every window's visible nodes that react to input (clickable, long-clickable,
//!   editable, checkable, scrollable, or offering the click / long-click actions 16 / 32).
//! - Splits from `splits.json` (beside the shards, or `splits=FILE`): its lists of episode ids
//!   (`train`, `validation`, `test`). OS-Critic Bench drew its phone rows from the test split,
//!   which the contamination guard leaves out.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use harness::{Action, MobileAction, Platform, Point, Rect, Size, SystemButton, UiElement};
use prost::Message;
use serde_json::Value;

use super::tfrecord::{Record, Records};
use super::{bad, number, ReadTrajectory, Reader};
use crate::synth::trajectory::{png_size, Extractor, Provenance, TrajStep, Trajectory};
use crate::synth::SynthError;

/// `android_env.AndroidAccessibilityForest` (`android_env/proto/a11y/*.proto`), the fields read.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AccessibilityForest {
    /// `windows = 1`.
    #[prost(message, repeated, tag = "1")]
    pub windows: Vec<AccessibilityWindow>,
}

/// `AndroidAccessibilityWindowInfo`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AccessibilityWindow {
    /// `window_type = 6` (1 application, 2 input method, 3 system, ...).
    #[prost(int32, tag = "6")]
    pub window_type: i32,
    /// `is_active = 8`.
    #[prost(bool, tag = "8")]
    pub is_active: bool,
    /// `tree = 11`.
    #[prost(message, optional, tag = "11")]
    pub tree: Option<AccessibilityTree>,
}

/// `AndroidAccessibilityTree`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AccessibilityTree {
    /// `nodes = 1`.
    #[prost(message, repeated, tag = "1")]
    pub nodes: Vec<AccessibilityNode>,
}

/// `ProtoRect`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct ProtoRect {
    /// `left = 1`.
    #[prost(int32, tag = "1")]
    pub left: i32,
    /// `top = 2`.
    #[prost(int32, tag = "2")]
    pub top: i32,
    /// `right = 3`.
    #[prost(int32, tag = "3")]
    pub right: i32,
    /// `bottom = 4`.
    #[prost(int32, tag = "4")]
    pub bottom: i32,
}

/// `AndroidAccessibilityAction`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AccessibilityAction {
    /// `id = 1` (Android's standard action ids: 16 click, 32 long click, ...).
    #[prost(int32, tag = "1")]
    pub id: i32,
}

/// `AndroidAccessibilityNodeInfo`, the fields read.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AccessibilityNode {
    /// `unique_id = 1`.
    #[prost(int32, tag = "1")]
    pub unique_id: i32,
    /// `bounds_in_screen = 2`.
    #[prost(message, optional, tag = "2")]
    pub bounds_in_screen: Option<ProtoRect>,
    /// `class_name = 3`.
    #[prost(string, tag = "3")]
    pub class_name: String,
    /// `content_description = 4`.
    #[prost(string, tag = "4")]
    pub content_description: String,
    /// `hint_text = 5`.
    #[prost(string, tag = "5")]
    pub hint_text: String,
    /// `text = 7`.
    #[prost(string, tag = "7")]
    pub text: String,
    /// `view_id_resource_name = 10`.
    #[prost(string, tag = "10")]
    pub view_id_resource_name: String,
    /// `is_checkable = 12`.
    #[prost(bool, tag = "12")]
    pub is_checkable: bool,
    /// `is_checked = 13`.
    #[prost(bool, tag = "13")]
    pub is_checked: bool,
    /// `is_clickable = 14`.
    #[prost(bool, tag = "14")]
    pub is_clickable: bool,
    /// `is_editable = 15`.
    #[prost(bool, tag = "15")]
    pub is_editable: bool,
    /// `is_enabled = 16`.
    #[prost(bool, tag = "16")]
    pub is_enabled: bool,
    /// `is_focused = 18`.
    #[prost(bool, tag = "18")]
    pub is_focused: bool,
    /// `is_long_clickable = 19`.
    #[prost(bool, tag = "19")]
    pub is_long_clickable: bool,
    /// `is_scrollable = 21`.
    #[prost(bool, tag = "21")]
    pub is_scrollable: bool,
    /// `is_visible_to_user = 23`.
    #[prost(bool, tag = "23")]
    pub is_visible_to_user: bool,
    /// `actions = 24`.
    #[prost(message, repeated, tag = "24")]
    pub actions: Vec<AccessibilityAction>,
}

const ACTION_CLICK: i32 = 16;
const ACTION_LONG_CLICK: i32 = 32;

/// Open a folder of shards (files named `android_control*`, `splits.json` beside them), or one
/// shard.
pub fn open(path: &Path, splits: Option<&Path>, extractor: Extractor) -> Result<Reader, SynthError> {
    let (shards, dir) = if path.is_dir() {
        let shards =
            super::walk_sorted(path, &|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("android_control") && !n.ends_with(".json")))?;
        if shards.is_empty() {
            return Err(SynthError::Usage(format!("android-control:{}: no android_control-*-of-* shards in it", path.display())));
        }
        (shards, path.to_path_buf())
    } else if path.is_file() {
        (vec![path.to_path_buf()], path.parent().map(Path::to_path_buf).unwrap_or_default())
    } else {
        return Err(SynthError::Usage(format!("android-control:{}: no such file or folder", path.display())));
    };
    let split_of = match splits {
        Some(f) => read_splits(f)?,
        None if dir.join("splits.json").is_file() => read_splits(&dir.join("splits.json"))?,
        None => HashMap::new(),
    };
    let records = shards.into_iter().flat_map(|shard| -> Box<dyn Iterator<Item = Result<Record, SynthError>> + Send> {
        match Records::open(&shard) {
            Ok(r) => Box::new(r),
            Err(e) => Box::new(std::iter::once(Err(e))),
        }
    });
    Ok(Box::new(records.map(move |r| read_episode(r?, &split_of, &extractor))))
}

/// `splits.json`: `{"train": [ids], "validation": [ids], "test": [ids]}`.
fn read_splits(path: &Path) -> Result<HashMap<i64, String>, SynthError> {
    let v = super::read_json_file(path, "document")?;
    let obj = v.as_object().ok_or_else(|| bad(path, "document", "(document)", "expected an object of split name → episode ids"))?;
    let mut out = HashMap::new();
    for (split, ids) in obj {
        let ids = ids.as_array().ok_or_else(|| bad(path, "document", split, "expected a list of episode ids"))?;
        for (i, id) in ids.iter().enumerate() {
            let id = id.as_i64().ok_or_else(|| bad(path, "document", format!("{split}[{i}]"), format!("expected an integer episode id, got {id}")))?;
            out.insert(id, split.clone());
        }
    }
    Ok(out)
}

fn role_of(class_name: &str, node: &AccessibilityNode) -> String {
    let simple = class_name.rsplit('.').next().unwrap_or(class_name);
    match simple {
        _ if node.is_editable || simple.ends_with("EditText") => "text_field".into(),
        "Switch" | "SwitchCompat" | "SwitchMaterial" => "switch".into(),
        "CheckBox" | "MaterialCheckBox" => "checkbox".into(),
        "RadioButton" => "radio_button".into(),
        s if s.ends_with("Button") => "button".into(),
        "" => "view".into(),
        s => s.to_ascii_lowercase(),
    }
}

/// The input-taking nodes of `forest`, bounds clipped to `size`.
fn elements(forest: &AccessibilityForest, size: Size) -> Vec<UiElement> {
    let screen = Rect::from_xywh(0, 0, i32::try_from(size.width).unwrap_or(i32::MAX), i32::try_from(size.height).unwrap_or(i32::MAX));
    let mut out = Vec::new();
    for (w, window) in forest.windows.iter().enumerate() {
        for node in window.tree.iter().flat_map(|t| &t.nodes) {
            let Some(b) = node.bounds_in_screen else { continue };
            let interactive = node.is_clickable
                || node.is_long_clickable
                || node.is_editable
                || node.is_checkable
                || node.is_scrollable
                || node.actions.iter().any(|a| a.id == ACTION_CLICK || a.id == ACTION_LONG_CLICK);
            let bounds = Rect { left: b.left, top: b.top, right: b.right, bottom: b.bottom }.intersect(&screen);
            if !node.is_visible_to_user || !interactive || bounds.right <= bounds.left || bounds.bottom <= bounds.top {
                continue;
            }
            let text = [&node.text, &node.content_description, &node.hint_text, &node.view_id_resource_name]
                .into_iter()
                .find(|s| !s.is_empty())
                .cloned()
                .unwrap_or_default();
            let mut e = UiElement::detected(format!("w{w}/n{}", node.unique_id), role_of(&node.class_name, node), text, bounds, node.is_clickable);
            e.editable = node.is_editable;
            e.focused = node.is_focused;
            e.enabled = node.is_enabled;
            e.checked = node.is_checkable.then_some(node.is_checked);
            e.scrollable = node.is_scrollable;
            out.push(e);
        }
    }
    out
}

fn point(a: &Value, size: Size, path: &Path, record: &str, field: &str) -> Result<Point, SynthError> {
    let x = number(a.get("x").unwrap_or(&Value::Null), path, record, &format!("{field}.x"))?;
    let y = number(a.get("y").unwrap_or(&Value::Null), path, record, &format!("{field}.y"))?;
    if x < 0.0 || y < 0.0 || x > f64::from(size.width) || y > f64::from(size.height) {
        return Err(bad(path, record, field, format!("({x}, {y}) lies outside the {}x{} screenshot", size.width, size.height)));
    }
    Ok(Point::new(x, y))
}

/// The unified action for one action JSON, or why it has none.
fn action(a: &Value, size: Size, path: &Path, record: &str, field: &str) -> Result<Result<Action, String>, SynthError> {
    let kind = a.get("action_type").and_then(Value::as_str).ok_or_else(|| bad(path, record, format!("{field}.action_type"), "missing, or not a string"))?;
    let text = |key: &str| -> Result<String, SynthError> {
        a.get(key).and_then(Value::as_str).map(str::to_string).ok_or_else(|| bad(path, record, format!("{field}.{key}"), "missing, or not a string"))
    };
    let m = match kind {
        "click" => MobileAction::Click { coordinate: point(a, size, path, record, field)? },
        "long_press" => MobileAction::LongPress { coordinate: point(a, size, path, record, field)?, time: None },
        "scroll" => {
            let (w, h) = (f64::from(size.width), f64::from(size.height));
            let centre = Point::new((w / 2.0).round(), (h / 2.0).round());
            let (dx, dy) = match text("direction")?.as_str() {
                "down" => (0.0, -0.3 * h),
                "up" => (0.0, 0.3 * h),
                "right" => (-0.3 * w, 0.0),
                "left" => (0.3 * w, 0.0),
                other => return Err(bad(path, record, format!("{field}.direction"), format!("{other:?} is not up, down, left or right"))),
            };
            MobileAction::Swipe { coordinate: centre, coordinate2: Point::new((centre.x + dx).round(), (centre.y + dy).round()) }
        }
        "input_text" => MobileAction::Type { text: text("text")? },
        "open_app" => MobileAction::Open { text: text("app_name")? },
        "navigate_home" => MobileAction::SystemButton { button: SystemButton::Home },
        "navigate_back" => MobileAction::SystemButton { button: SystemButton::Back },
        "wait" => MobileAction::Wait { time: None },
        "type" => return Ok(Err("`type` (tap, type and Enter in one step) has no single mobile_use action".into())),
        other => return Ok(Err(format!("action type {other:?} is not one AndroidControl defines"))),
    };
    Ok(Ok(Action::Mobile(m)))
}

fn read_episode(r: Record, split_of: &HashMap<i64, String>, extractor: &Extractor) -> Result<ReadTrajectory, SynthError> {
    let path = r.path.clone();
    let episode_id = *r.ints("episode_id")?.first().ok_or_else(|| bad(&path, &r.name, "episode_id", "empty"))?;
    let record = format!("{} (episode {episode_id})", r.name);
    let goal = r.strings("goal")?.into_iter().next().ok_or_else(|| bad(&path, &record, "goal", "empty"))?;
    let screenshots = r.bytes("screenshots")?;
    let widths = r.ints("screenshot_widths")?;
    let heights = r.ints("screenshot_heights")?;
    let trees = r.bytes("accessibility_trees")?;
    let actions = r.strings("actions")?;
    let instructions = r.strings("step_instructions")?;
    let n = screenshots.len();
    if actions.len() + 1 != n {
        return Err(bad(&path, &record, "actions", format!("{} actions for {n} screenshots (there must be one fewer)", actions.len())));
    }
    for (field, len) in [("screenshot_widths", widths.len()), ("screenshot_heights", heights.len()), ("accessibility_trees", trees.len())] {
        if len != n {
            return Err(bad(&path, &record, field, format!("{len} values for {n} screenshots")));
        }
    }
    if instructions.len() != actions.len() {
        return Err(bad(&path, &record, "step_instructions", format!("{} for {} actions", instructions.len(), actions.len())));
    }
    let mut images = Vec::with_capacity(n);
    for (i, png) in screenshots.iter().enumerate() {
        let field = format!("screenshots[{i}]");
        let size = png_size(&path, png).map_err(|e| bad(&path, &record, &field, e.to_string()))?;
        let stated = (widths[i], heights[i]);
        if (i64::from(size.width), i64::from(size.height)) != stated {
            return Err(bad(
                &path,
                &record,
                &field,
                format!("the image is {}x{}, screenshot_widths/heights say {}x{}", size.width, size.height, stated.0, stated.1),
            ));
        }
        images.push((extractor.put(png)?, size));
    }
    let mut steps = Vec::with_capacity(actions.len());
    let mut truncated = None;
    for (i, json) in actions.iter().enumerate() {
        let field = format!("actions[{i}]");
        let a: Value = serde_json::from_str(json).map_err(|e| bad(&path, &record, &field, format!("not JSON: {e}")))?;
        let (image, size) = images[i].clone();
        let action = match action(&a, size, &path, &record, &field)? {
            Ok(a) => a,
            Err(why) => {
                truncated = Some(why);
                break;
            }
        };
        let forest = AccessibilityForest::decode(trees[i].as_slice())
            .map_err(|e| bad(&path, &record, format!("accessibility_trees[{i}]"), format!("not an AndroidAccessibilityForest: {e}")))?;
        steps.push(TrajStep {
            image,
            size,
            elements: Some(elements(&forest, size)),
            detected: None,
            action,
            step_instruction: Some(instructions[i].clone()),
            thought: None,
            acceptable: None,
        });
    }
    // The screen after the last kept step: the next screenshot.
    let final_image = images.get(steps.len()).map(|(image, _)| image.clone());
    let episode = episode_id.to_string();
    Ok(ReadTrajectory {
        trajectory: Trajectory {
            provenance: Provenance {
                dataset: "android-control".into(),
                episode: episode.clone(),
                split: split_of.get(&episode_id).cloned(),
                path: PathBuf::from(&path),
                group: episode,
            },
            instruction: goal,
            platform: Platform::Mobile,
            prior_history: vec![],
            steps,
            final_image,
            outcome: None,
            has_completion_signal: false,
            demonstration: true,
            replay: None,
        },
        truncated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scroll_down_swipes_the_finger_up_through_the_centre() {
        let size = Size::new(1080, 2400);
        let a = serde_json::json!({"action_type": "scroll", "direction": "down"});
        let got = action(&a, size, Path::new("s"), "r", "actions[0]").unwrap_or_else(|e| panic!("{e}")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(got, Action::Mobile(MobileAction::Swipe { coordinate: Point::new(540.0, 1200.0), coordinate2: Point::new(540.0, 480.0) }));
    }

    #[test]
    fn a_tap_off_the_screen_is_an_error_naming_the_field() {
        let a = serde_json::json!({"action_type": "click", "x": 2000, "y": 5});
        let err = action(&a, Size::new(1080, 2400), Path::new("shard"), "record 3", "actions[1]").map(|_| ()).unwrap_err().to_string();
        assert!(err.contains("shard") && err.contains("record 3") && err.contains("actions[1]"), "{err}");
    }
}
