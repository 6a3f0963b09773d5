//! ScaleCUA-Data (`OpenGVLab/ScaleCUA-Data`): annotation JSONL files of **single-step** SFT rows,
//! `{"image", "conversations": [human, gpt], "width", "height"}`. A trajectory is spread over rows
//! whose history is text ("Previous operations: Step 1: \"...\""), so each row becomes a one-step
//! [`Trajectory`] whose `prior_history` is that text; rows of one screenshot folder share a split
//! group.
//!
//! Conventions converted here:
//! - The action is the call inside `<action>…</action>`; `<operation>` is the step instruction and
//!   `<think>` the thought. Coordinates are **0–1 fractions** (`click(x=0.3674, y=0.9192)`).
//! - Phone calls: `click`, `long_press`, `swipe(from_coord, to_coord | direction)`, `open_app`,
//!   `navigate_home`, `navigate_back`, `write`, `wait`, `terminate`. Desktop and web use the
//!   pyautogui vocabulary (read as AgentNet's is); on the web `swipe(direction='up')` means scroll
//!   down (the content moves up), as ScaleCUA's web trajectories use it.
//! - The platform comes from `platform=` or the file name (`android…`, `ios…` → mobile; `web`,
//!   `ws_web…` → web; otherwise desktop). Images resolve against `root=` (the release's
//!   `meta.json` root), else the file's folder.
//! - ScaleCUA reserves a web subset as test data without naming it in the rows: mark such a file
//!   with `split=test` so the contamination guard excludes it.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use harness::pyliteral::parse_call;
use harness::{Action, ComputerAction, MobileAction, Platform, Point, Size, SystemButton, TerminateStatus};
use serde_json::Value;

use super::{bad, number, unit_point, ReadTrajectory, Reader};
use crate::synth::trajectory::{ImageRef, Provenance, TrajStep, Trajectory};
use crate::synth::SynthError;

/// Open a ScaleCUA annotation file.
pub fn open(path: &Path, root: Option<&Path>, platform: Option<&str>, split: Option<&str>) -> Result<Reader, SynthError> {
    let name = path.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
    let platform = match platform {
        Some("mobile") => Platform::Mobile,
        Some("desktop") => Platform::Desktop,
        Some("web") => Platform::Web,
        Some(other) => return Err(SynthError::Usage(format!("scalecua:{}: platform={other} (mobile, desktop or web)", path.display()))),
        None if name.starts_with("android") || name.contains("_android_") || name.starts_with("ios") => Platform::Mobile,
        None if name.contains("web") => Platform::Web,
        None => Platform::Desktop,
    };
    let root = root.map(Path::to_path_buf).unwrap_or_else(|| path.parent().unwrap_or(Path::new(".")).to_path_buf());
    let split = split.map(str::to_string);
    let file = path.to_path_buf();
    let f = std::fs::File::open(path).map_err(|e| SynthError::io(path, e))?;
    let lines = std::io::BufReader::new(f).lines();
    Ok(Box::new(lines.enumerate().filter_map(move |(i, line)| match line {
        Err(e) => Some(Err(SynthError::io(&file, e))),
        Ok(l) if l.trim().is_empty() => None,
        Ok(l) => Some(read_row(&file, i + 1, &l, &root, platform, split.clone())),
    })))
}

/// The text between `<tag>` and `</tag>`, trimmed.
fn tagged<'a>(s: &'a str, tag: &str) -> Option<&'a str> {
    let open = format!("<{tag}>");
    let close = format!("</{tag}>");
    let start = s.find(&open)? + open.len();
    let end = s[start..].find(&close)? + start;
    Some(s[start..end].trim())
}

/// `Task: …` and the `Previous operations:` lines of the human turn.
fn task_and_history(human: &str) -> Option<(String, Vec<String>)> {
    let after = &human[human.find("Task:")? + "Task:".len()..];
    let (task, rest) = match after.find("Previous operations:") {
        Some(i) => (&after[..i], &after[i + "Previous operations:".len()..]),
        None => (after, ""),
    };
    let mut history = Vec::new();
    for line in rest.lines().map(str::trim).filter(|l| !l.is_empty() && *l != "None") {
        let text = match line.strip_prefix("Step ").and_then(|l| l.split_once(':')) {
            Some((n, t)) if n.trim().chars().all(|c| c.is_ascii_digit()) => t.trim(),
            _ => line,
        };
        history.push(text.trim_matches('"').to_string());
    }
    Some((task.trim().to_string(), history))
}

fn read_row(file: &Path, line: usize, text: &str, root: &Path, platform: Platform, split: Option<String>) -> Result<ReadTrajectory, SynthError> {
    let record = format!("line {line}");
    let v: Value = serde_json::from_str(text).map_err(|e| bad(file, &record, "(line)", format!("not JSON: {e}")))?;
    let image = match v.get("image") {
        Some(Value::String(s)) => s.clone(),
        Some(Value::Array(_)) => return Err(bad(file, &record, "image", "a list of images (a screen-transition row), not a navigation step")),
        _ => return Err(bad(file, &record, "image", "missing, or not a string")),
    };
    let dim = |k: &str| {
        v.get(k).and_then(Value::as_u64).filter(|&n| n > 0 && n <= 100_000).ok_or_else(|| bad(file, &record, k, "missing, or not a positive integer"))
    };
    let size = Size::new(dim("width")? as u32, dim("height")? as u32);
    let turns = v.get("conversations").and_then(Value::as_array).ok_or_else(|| bad(file, &record, "conversations", "missing, or not a list"))?;
    let turn = |who: &str| turns.iter().find(|t| t.get("from").and_then(Value::as_str) == Some(who)).and_then(|t| t.get("value")).and_then(Value::as_str);
    let human = turn("human").ok_or_else(|| bad(file, &record, "conversations", "no human turn"))?;
    let gpt = turn("gpt").ok_or_else(|| bad(file, &record, "conversations", "no gpt turn"))?;
    let (instruction, prior) = task_and_history(human).ok_or_else(|| bad(file, &record, "conversations[human].value", "no `Task:` line"))?;
    let call_text = tagged(gpt, "action").ok_or_else(|| bad(file, &record, "conversations[gpt].value", "no <action>…</action>"))?;
    let field = "conversations[gpt].value <action>";
    let (action, truncated) = match row_action(call_text, size, platform, file, &record, field)? {
        Ok(a) => (Some(a), None),
        Err(why) => (None, Some(why)),
    };
    let path: PathBuf = root.join(&image);
    if !path.is_file() {
        return Err(bad(file, &record, "image", format!("{} does not exist (give root=DIR, the release's meta.json root)", path.display())));
    }
    let group = Path::new(&image).parent().map(|p| p.display().to_string()).unwrap_or_default();
    let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let steps = action
        .map(|action| TrajStep {
            image: ImageRef::File { path },
            size,
            elements: None,
            action,
            step_instruction: tagged(gpt, "operation").map(str::to_string),
            thought: tagged(gpt, "think").map(str::to_string),
            acceptable: None,
            detected: None,
        })
        .into_iter()
        .collect();
    Ok(ReadTrajectory {
        trajectory: Trajectory {
            provenance: Provenance {
                dataset: "scalecua".into(),
                episode: format!("{stem}:{line}"),
                split,
                path: file.to_path_buf(),
                group: format!("{stem}:{group}"),
            },
            instruction,
            platform,
            prior_history: prior,
            steps,
            final_image: None,
            outcome: None,
            has_completion_signal: true,
            demonstration: true,
            replay: None,
        },
        truncated,
    })
}

fn coord(v: Option<&Value>, size: Size, file: &Path, record: &str, field: &str) -> Result<Option<Point>, SynthError> {
    match v.and_then(Value::as_array).map(Vec::as_slice) {
        Some([x, y]) => Ok(Some(unit_point(number(x, file, record, field)?, number(y, file, record, field)?, size, file, record, field)?)),
        Some(_) => Err(bad(file, record, field, "a coordinate that is not [x, y]")),
        None => Ok(None),
    }
}

fn row_action(text: &str, size: Size, platform: Platform, file: &Path, record: &str, field: &str) -> Result<Result<Action, String>, SynthError> {
    let call = parse_call(text).map_err(|e| bad(file, record, field, format!("{text:?}: {e}")))?;
    let xy = || -> Result<Point, SynthError> {
        match (call.arg("x", 0), call.arg("y", 1)) {
            (Some(x), Some(y)) => unit_point(number(x, file, record, field)?, number(y, file, record, field)?, size, file, record, field),
            _ => Err(bad(file, record, field, format!("{} without x and y", call.name))),
        }
    };
    let text_arg = |k: &str| call.arg(k, 0).and_then(Value::as_str).map(str::to_string);
    let status = || match call.arg("status", 0).and_then(Value::as_str) {
        Some("failure") | Some("fail") => TerminateStatus::Failure,
        _ => TerminateStatus::Success,
    };
    let direction = call.kwargs.iter().find(|(k, _)| k == "direction").and_then(|(_, v)| v.as_str()).map(str::to_string);
    if platform == Platform::Mobile {
        let m = match call.short_name() {
            "click" => MobileAction::Click { coordinate: xy()? },
            "long_press" => MobileAction::LongPress { coordinate: xy()?, time: call.arg("duration", 2).and_then(Value::as_f64) },
            "swipe" => {
                let from = coord(call.arg("from_coord", 0), size, file, record, field)?;
                let to = coord(call.arg("to_coord", 1), size, file, record, field)?;
                let (w, h) = (f64::from(size.width), f64::from(size.height));
                let centre = Point::new(w / 2.0, h / 2.0);
                let (start, end) = match (from, to, direction.as_deref()) {
                    (Some(a), Some(b), _) => (a, b),
                    (a, None, Some(d)) => {
                        let a = a.unwrap_or(centre);
                        let end = match d {
                            "up" => Point::new(a.x, (a.y - h * 0.3).max(0.0)),
                            "down" => Point::new(a.x, (a.y + h * 0.3).min(h)),
                            "left" => Point::new((a.x - w * 0.3).max(0.0), a.y),
                            "right" => Point::new((a.x + w * 0.3).min(w), a.y),
                            other => return Err(bad(file, record, field, format!("swipe direction {other:?}"))),
                        };
                        (a, end)
                    }
                    _ => return Err(bad(file, record, field, "swipe without to_coord or direction")),
                };
                MobileAction::Swipe { coordinate: start, coordinate2: end }
            }
            "open_app" => MobileAction::Open { text: text_arg("app_name").ok_or_else(|| bad(file, record, field, "open_app without app_name"))? },
            "navigate_home" => MobileAction::SystemButton { button: SystemButton::Home },
            "navigate_back" => MobileAction::SystemButton { button: SystemButton::Back },
            "write" => MobileAction::Type { text: text_arg("message").ok_or_else(|| bad(file, record, field, "write without message"))? },
            "wait" => MobileAction::Wait { time: call.arg("seconds", 0).and_then(Value::as_f64) },
            "terminate" => MobileAction::Terminate { status: status() },
            other => return Ok(Err(format!("`{other}` has no mobile_use equivalent"))),
        };
        return Ok(Ok(Action::Mobile(m)));
    }
    match (call.short_name(), direction.as_deref()) {
        // The web's swipe moves the content: `up` reveals what is below, a scroll down.
        ("swipe", Some(d @ ("up" | "down"))) => {
            let amount = call.kwargs.iter().find(|(k, _)| k == "amount").and_then(|(_, v)| v.as_f64()).unwrap_or(5.0).abs();
            let at = coord(call.arg("from_coord", 0), size, file, record, field)?;
            Ok(Ok(Action::Computer(ComputerAction::Scroll { pixels: if d == "up" { -amount } else { amount }, coordinate: at })))
        }
        ("terminate", _) => Ok(Ok(Action::Computer(ComputerAction::Terminate { status: status() }))),
        _ => super::agentnet::code_action(text, size, file, record, field),
    }
}
