//! AgentNet (`xlangai/AgentNet`, OpenCUA): JSON Lines, one task per line (`agentnet_ubuntu_5k.jsonl`,
//! `agentnet_win_mac_18k.jsonl`); a `.json` file is read as one record. Screenshots are bare file
//! names (`traj[i].image`) in the unpacked image folders.
//!
//! Conventions converted here:
//! - `traj[i].value.code` is pyautogui / `computer.*` Python with **0–1 fractions** of the
//!   screenshot (`pyautogui.click(x=0.018, y=0.508)`), sometimes several statements: `moveTo`
//!   then `dragTo` is one drag, `moveTo` then `scroll(n)` one scroll at that point. `scroll(n)`:
//!   n > 0 scrolls up, as `computer_use`'s `pixels` does.
//! - `tripleClick`, `hscroll` and the browser/mobile extras have no `computer_use` equivalent:
//!   the trajectory ends before them (counted).
//! - `traj[i+1].value.last_step_correct` / `last_step_redundant` judge step i: where present, step
//!   i is a positive only if it was correct and not redundant.
//! - `task_completed` is the outcome. AgentNet is a training release (AgentNetBench, its test set,
//!   has another format this reader does not take).
//! - Images resolve against `images=DIR`, else the file's folder, its `images/`, `ubuntu_images/`
//!   or `win_mac_images/`, whichever holds the file.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use harness::pyliteral::{parse_call, PyCall};
use harness::{Action, ComputerAction, Platform, Point, Size, TerminateStatus};
use serde_json::Value;

use super::{bad, number, unit_point, ReadTrajectory, Reader};
use crate::synth::trajectory::{image_file_size, ImageRef, Provenance, TrajStep, Trajectory};
use crate::synth::SynthError;

/// Open an AgentNet file.
pub fn open(path: &Path, images: Option<&Path>) -> Result<Reader, SynthError> {
    let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let image_dirs: Vec<PathBuf> = match images {
        Some(d) => vec![d.to_path_buf()],
        None => vec![base.clone(), base.join("images"), base.join("ubuntu_images"), base.join("win_mac_images")],
    };
    let file = path.to_path_buf();
    if path.extension().is_some_and(|e| e == "json") {
        let text = std::fs::read_to_string(path).map_err(|e| SynthError::io(path, e))?;
        let one = read_record(&file, "record 1", &text, &image_dirs);
        return Ok(Box::new(std::iter::once(one)));
    }
    let f = std::fs::File::open(path).map_err(|e| SynthError::io(path, e))?;
    let lines = std::io::BufReader::new(f).lines();
    Ok(Box::new(lines.enumerate().filter_map(move |(i, line)| match line {
        Err(e) => Some(Err(SynthError::io(&file, e))),
        Ok(l) if l.trim().is_empty() => None,
        Ok(l) => Some(read_record(&file, &format!("line {}", i + 1), &l, &image_dirs)),
    })))
}

fn find_image(dirs: &[PathBuf], name: &str) -> Option<PathBuf> {
    dirs.iter().map(|d| d.join(name)).find(|p| p.is_file())
}

fn read_record(file: &Path, record: &str, text: &str, image_dirs: &[PathBuf]) -> Result<ReadTrajectory, SynthError> {
    let v: Value = serde_json::from_str(text).map_err(|e| bad(file, record, "(line)", format!("not JSON: {e}")))?;
    let task_id = v.get("task_id").and_then(Value::as_str).ok_or_else(|| bad(file, record, "task_id", "missing, or not a string"))?;
    let instruction = v.get("instruction").and_then(Value::as_str).ok_or_else(|| bad(file, record, "instruction", "missing, or not a string"))?;
    let traj = v.get("traj").and_then(Value::as_array).ok_or_else(|| bad(file, record, "traj", "missing, or not a list"))?;
    let mut steps = Vec::with_capacity(traj.len());
    let mut truncated = None;
    for (i, st) in traj.iter().enumerate() {
        let field = |f: &str| format!("traj[{i}].{f}");
        let name = st.get("image").and_then(Value::as_str).ok_or_else(|| bad(file, record, field("image"), "missing, or not a string"))?;
        let image = find_image(image_dirs, name).ok_or_else(|| {
            let looked: Vec<String> = image_dirs.iter().map(|d| d.display().to_string()).collect();
            bad(file, record, field("image"), format!("{name} is in none of {} (give images=DIR)", looked.join(", ")))
        })?;
        let size = image_file_size(&image)?;
        let value = st.get("value").ok_or_else(|| bad(file, record, field("value"), "missing"))?;
        let code = value.get("code").and_then(Value::as_str).ok_or_else(|| bad(file, record, field("value.code"), "missing, or not a string"))?;
        let action = match code_action(code, size, file, record, &field("value.code"))? {
            Ok(a) => a,
            Err(why) => {
                truncated = Some(why);
                break;
            }
        };
        let text = |k: &str| value.get(k).and_then(Value::as_str).map(str::to_string);
        steps.push(TrajStep {
            image: ImageRef::File { path: image },
            size,
            elements: None,
            action,
            step_instruction: text("action"),
            thought: text("thought"),
            acceptable: None,
            detected: None,
        });
    }
    // The next step's reflection judges this one.
    for (i, step) in steps.iter_mut().enumerate() {
        let Some(next) = traj.get(i + 1).and_then(|s| s.get("value")) else { continue };
        let correct = next.get("last_step_correct").and_then(Value::as_bool);
        let redundant = next.get("last_step_redundant").and_then(Value::as_bool).unwrap_or(false);
        if let Some(c) = correct {
            step.acceptable = Some(c && !redundant);
        }
    }
    let outcome = v.get("task_completed").and_then(Value::as_bool);
    Ok(ReadTrajectory {
        trajectory: Trajectory {
            provenance: Provenance {
                dataset: "agentnet".into(),
                episode: task_id.to_string(),
                split: Some("train".into()),
                path: file.to_path_buf(),
                group: task_id.to_string(),
            },
            instruction: instruction.to_string(),
            platform: Platform::Desktop,
            prior_history: vec![],
            steps,
            final_image: None,
            outcome,
            has_completion_signal: true,
            demonstration: true,
            replay: None,
        },
        truncated,
    })
}

fn point_of(call: &PyCall, size: Size, file: &Path, record: &str, field: &str) -> Result<Option<Point>, SynthError> {
    // `scroll(clicks, x=, y=)` takes its amount first: only keywords name its point.
    let (x, y) = if matches!(call.short_name(), "scroll" | "hscroll") {
        (call.kwargs.iter().find(|(k, _)| k == "x").map(|(_, v)| v), call.kwargs.iter().find(|(k, _)| k == "y").map(|(_, v)| v))
    } else {
        (call.arg("x", 0), call.arg("y", 1))
    };
    match (x, y) {
        (Some(x), Some(y)) => Ok(Some(unit_point(number(x, file, record, field)?, number(y, file, record, field)?, size, file, record, field)?)),
        (None, None) => Ok(None),
        _ => Err(bad(file, record, field, format!("{} has only one of x and y", call.name))),
    }
}

fn keys_of(call: &PyCall) -> Vec<String> {
    let mut keys = Vec::new();
    let mut push = |v: &Value| match v {
        Value::String(s) => keys.push(s.to_lowercase()),
        Value::Array(a) => keys.extend(a.iter().filter_map(Value::as_str).map(str::to_lowercase)),
        _ => {}
    };
    if let Some(v) = call.kwargs.iter().find(|(k, _)| k == "keys").map(|(_, v)| v) {
        push(v);
    }
    for v in &call.args {
        push(v);
    }
    keys
}

/// The unified action of one step's code; `Ok(Err(why))` when it has no `computer_use` form.
pub(crate) fn code_action(code: &str, size: Size, file: &Path, record: &str, field: &str) -> Result<Result<Action, String>, SynthError> {
    let mut calls = Vec::new();
    for stmt in code.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')) {
        calls.push(parse_call(stmt).map_err(|e| bad(file, record, field, format!("{stmt:?}: {e}")))?);
    }
    let Some(last) = calls.last() else { return Err(bad(file, record, field, "has no statement")) };
    // A leading moveTo positions the pointer for what follows.
    let lead = match calls.as_slice() {
        [first, _, ..] if first.short_name() == "moveTo" => point_of(first, size, file, record, field)?,
        [_] => None,
        _ => return Ok(Err(format!("{} statements that are not moveTo + one action", calls.len()))),
    };
    let at = point_of(last, size, file, record, field)?;
    let clicks = last.arg("clicks", 2).and_then(Value::as_i64).unwrap_or(1);
    let button = last.arg("button", 3).and_then(Value::as_str).unwrap_or("left");
    let action = match last.short_name() {
        "click" => match (clicks, button) {
            (1, "left") => ComputerAction::LeftClick { coordinate: at },
            (2, "left") => ComputerAction::DoubleClick { coordinate: at },
            (1, "right") => ComputerAction::RightClick { coordinate: at },
            (1, "middle") => ComputerAction::MiddleClick { coordinate: at },
            _ => return Ok(Err(format!("click with clicks={clicks}, button={button}"))),
        },
        "rightClick" => ComputerAction::RightClick { coordinate: at },
        "middleClick" => ComputerAction::MiddleClick { coordinate: at },
        "doubleClick" => ComputerAction::DoubleClick { coordinate: at },
        "moveTo" if calls.len() == 1 => match at {
            Some(p) => ComputerAction::MouseMove { coordinate: p },
            None => return Err(bad(file, record, field, "moveTo without x and y")),
        },
        "dragTo" => match at {
            Some(p) => ComputerAction::LeftClickDrag { start: lead, coordinate: p },
            None => return Err(bad(file, record, field, "dragTo without x and y")),
        },
        "scroll" => {
            let n = last.arg("clicks", 0).ok_or_else(|| bad(file, record, field, "scroll without an amount"))?;
            ComputerAction::Scroll { pixels: number(n, file, record, field)?, coordinate: at.or(lead) }
        }
        "write" | "typewrite" => {
            let text = last.arg("message", 0).and_then(Value::as_str).ok_or_else(|| bad(file, record, field, "write without a message string"))?;
            ComputerAction::Type { text: text.to_string() }
        }
        "press" | "hotkey" => {
            let keys = keys_of(last);
            if keys.is_empty() {
                return Err(bad(file, record, field, format!("{} without keys", last.name)));
            }
            ComputerAction::Key { keys }
        }
        "wait" => ComputerAction::Wait { time: last.arg("seconds", 0).and_then(Value::as_f64) },
        "terminate" => {
            let status = last.arg("status", 0).and_then(Value::as_str).unwrap_or("success");
            ComputerAction::Terminate { status: if status == "success" { TerminateStatus::Success } else { TerminateStatus::Failure } }
        }
        other => return Ok(Err(format!("`{other}` has no computer_use equivalent"))),
    };
    Ok(Ok(Action::Computer(action)))
}
