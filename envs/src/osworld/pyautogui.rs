//! The unified `computer_use` action as the pyautogui code OSWorld's VM server executes, and
//! OSWorld's special actions.
//!
//! The forms follow OSWorld's UI-TARS-1.5 agent (`uitars15_v1`, the paper's agent): clicks as
//! `pyautogui.click(x, y, button=...)` with coordinates rounded to 3 decimals and printed as Python
//! floats, drags as `moveTo` + `dragTo(..., duration=1.0)`, scrolls as `scroll(n, x=, y=)`. Typing
//! uses `pyautogui.typewrite`, the form OSWorld's `<` fix rewrites, and every command passes
//! through [`fix_less_than`] before it is sent, as `DesktopEnv.step` does.

use harness::pyliteral::to_python_repr;
use harness::{Action, ComputerAction, MobileAction, Point, TerminateStatus};
use serde_json::Value;

/// What to do with an action on OSWorld.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Run this code through `/execute` (already passed through [`fix_less_than`]).
    Code(String),
    /// `WAIT`: sleep, no VM call.
    Wait(f64),
    /// `DONE`: the agent says the task is complete.
    Done,
    /// `FAIL`: the agent says the task is infeasible.
    Fail,
}

impl Command {
    /// The string OSWorld records in `action_history` and `traj.jsonl`.
    pub fn history_entry(&self) -> String {
        match self {
            Command::Code(c) => c.clone(),
            Command::Wait(_) => "WAIT".into(),
            Command::Done => "DONE".into(),
            Command::Fail => "FAIL".into(),
        }
    }
}

/// Why an action cannot run on OSWorld.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct Unsupported(pub String);

fn num(v: f64) -> String {
    // UI-TARS rounds to 3 decimals; Python prints floats with at least one decimal.
    let r = (v * 1000.0).round() / 1000.0;
    to_python_repr(&serde_json::Number::from_f64(r).map(Value::Number).unwrap_or(Value::Null))
}

fn xy(p: Point) -> String {
    format!("{}, {}", num(p.x), num(p.y))
}

fn py_str(s: &str) -> String {
    to_python_repr(&Value::String(s.to_string()))
}

/// pyautogui's key names for the names models use.
fn key_name(k: &str) -> String {
    let lower = k.trim().to_lowercase();
    match lower.as_str() {
        "arrowleft" => "left".into(),
        "arrowright" => "right".into(),
        "arrowup" => "up".into(),
        "arrowdown" => "down".into(),
        "space" => " ".into(),
        "control" => "ctrl".into(),
        "return" => "enter".into(),
        "escape" => "esc".into(),
        "cmd" | "super" | "meta" => "win".into(),
        _ => lower,
    }
}

/// The OSWorld command for `action`; `wait_default` is the WAIT pause in seconds.
pub fn command(action: &Action, wait_default: f64) -> Result<Command, Unsupported> {
    let a = match action {
        Action::Computer(a) => a,
        Action::Mobile(MobileAction::Terminate { status }) => {
            return Ok(terminate(*status));
        }
        Action::Mobile(m) => return Err(Unsupported(format!("the mobile_use action `{}` has no desktop equivalent", action_kind(m)))),
    };
    let code = match a {
        ComputerAction::Key { keys } => match keys.as_slice() {
            [] => return Err(Unsupported("a key action with no keys".into())),
            [k] => format!("pyautogui.press({})", py_str(&key_name(k))),
            ks => format!("pyautogui.hotkey({})", ks.iter().map(|k| py_str(&key_name(k))).collect::<Vec<_>>().join(", ")),
        },
        ComputerAction::Type { text } => {
            // UI-TARS: a trailing newline means "submit": type the rest, then press enter.
            match text.strip_suffix('\n') {
                Some(rest) if !rest.is_empty() => format!("pyautogui.typewrite({})\npyautogui.press('enter')", py_str(rest)),
                Some(_) => "pyautogui.press('enter')".into(),
                None => format!("pyautogui.typewrite({})", py_str(text)),
            }
        }
        ComputerAction::MouseMove { coordinate } => format!("pyautogui.moveTo({})", xy(*coordinate)),
        ComputerAction::LeftClick { coordinate } => click("click", *coordinate, Some("left")),
        ComputerAction::RightClick { coordinate } => click("click", *coordinate, Some("right")),
        ComputerAction::MiddleClick { coordinate } => click("middleClick", *coordinate, None),
        ComputerAction::DoubleClick { coordinate } => click("doubleClick", *coordinate, Some("left")),
        ComputerAction::LeftClickDrag { start, coordinate } => match start {
            Some(s) => format!("pyautogui.moveTo({})\npyautogui.dragTo({}, duration=1.0)", xy(*s), xy(*coordinate)),
            None => format!("pyautogui.dragTo({}, duration=1.0)", xy(*coordinate)),
        },
        ComputerAction::Scroll { pixels, coordinate } => {
            let clicks = pixels.round() as i64;
            match coordinate {
                Some(p) => format!("pyautogui.scroll({clicks}, x={}, y={})", num(p.x), num(p.y)),
                None => format!("pyautogui.scroll({clicks})"),
            }
        }
        ComputerAction::Wait { time } => return Ok(Command::Wait(time.unwrap_or(wait_default).max(0.0))),
        ComputerAction::Terminate { status } => return Ok(terminate(*status)),
    };
    Ok(Command::Code(fix_less_than(&code)))
}

fn terminate(status: TerminateStatus) -> Command {
    // OSWorld scores an infeasible task 1 only when the last action is FAIL, so a terminate with
    // status failure must become FAIL (OSWorld's own Qwen agent turns every terminate into DONE).
    match status {
        TerminateStatus::Success => Command::Done,
        TerminateStatus::Failure => Command::Fail,
    }
}

fn action_kind(m: &MobileAction) -> &'static str {
    Action::Mobile(m.clone()).kind()
}

fn click(func: &str, at: Option<Point>, button: Option<&str>) -> String {
    let button = button.map(|b| format!("button='{b}'"));
    let args: Vec<String> = at.map(xy).into_iter().chain(button).collect();
    format!("pyautogui.{func}({})", args.join(", "))
}

/// The full `/execute` command OSWorld's `PythonController.execute_python_command` sends.
pub fn execute_body(code: &str) -> Value {
    serde_json::json!({
        "command": ["python", "-c", format!("import pyautogui; import time; pyautogui.FAILSAFE = False; {code}")],
        "shell": false,
    })
}

/// OSWorld's `_fix_pyautogui_less_than_bug` (desktop_env 1.0.2): `press('<')` becomes
/// `hotkey("shift", ",")`, and a `typewrite` whose text holds `<` is split around it. It is
/// reproduced as upstream wrote it, including its decoding of the quoted text with Python's
/// `unicode_escape` codec (which reads non-ASCII UTF-8 as Latin-1) when the text holds a `<`;
/// `tests/data/osworld_less_than_golden.json` holds upstream's outputs for the cases tested.
pub fn fix_less_than(command: &str) -> String {
    static PRESS: std::sync::OnceLock<regex::Regex> = std::sync::OnceLock::new();
    let press = PRESS.get_or_init(|| regex::Regex::new(r#"pyautogui\.press\(["'](?:<|\\u003c)["']\)"#).unwrap_or_else(|_| unreachable!()));
    let command = press.replace_all(command, r#"pyautogui.hotkey("shift", ",")"#).into_owned();
    // `pyautogui\.typewrite\((["\'])(.*?)\1\)` needs a back-reference, which `regex` lacks: scan.
    let mut out = String::with_capacity(command.len());
    let mut rest = command.as_str();
    const HEAD: &str = "pyautogui.typewrite(";
    while let Some(at) = rest.find(HEAD) {
        out.push_str(&rest[..at]);
        let after = &rest[at + HEAD.len()..];
        let quote = after.chars().next().filter(|c| *c == '"' || *c == '\'');
        // `.` in upstream's pattern does not cross a newline.
        let close = quote.and_then(|q| after[1..].find(&format!("{q})")).map(|i| (q, i))).filter(|(_, i)| !after[1..1 + i].contains('\n'));
        match close {
            Some((q, i)) => {
                let content = &after[1..1 + i];
                let whole = &rest[at..at + HEAD.len() + 1 + i + 2];
                out.push_str(&split_typewrite(whole, q, content));
                rest = &rest[at + HEAD.len() + 1 + i + 2..];
            }
            None => {
                out.push_str(HEAD);
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

fn split_typewrite(whole: &str, quote: char, content: &str) -> String {
    let decoded = unicode_escape(content).unwrap_or_else(|| content.to_string());
    if !decoded.contains('<') {
        return whole.to_string();
    }
    let mut parts = Vec::new();
    for (i, part) in decoded.split('<').enumerate() {
        if i > 0 {
            parts.push(r#"pyautogui.hotkey("shift", ",")"#.to_string());
        }
        if !part.is_empty() {
            parts.push(format!("pyautogui.typewrite({quote}{part}{quote})"));
        }
    }
    parts.join("; ")
}

/// Python's `s.encode('utf-8').decode('unicode_escape')`; `None` where Python raises.
fn unicode_escape(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = String::with_capacity(b.len());
    let mut i = 0;
    let hex = |from: usize, n: usize| -> Option<u32> {
        let digits = b.get(from..from + n)?;
        u32::from_str_radix(std::str::from_utf8(digits).ok()?, 16).ok().filter(|_| digits.iter().all(u8::is_ascii_hexdigit))
    };
    while i < b.len() {
        if b[i] != b'\\' {
            out.push(char::from(b[i]));
            i += 1;
            continue;
        }
        let &c = b.get(i + 1)?;
        i += 2;
        match c {
            b'\n' => {}
            b'\\' => out.push('\\'),
            b'\'' => out.push('\''),
            b'"' => out.push('"'),
            b'a' => out.push('\x07'),
            b'b' => out.push('\x08'),
            b'f' => out.push('\x0c'),
            b'n' => out.push('\n'),
            b'r' => out.push('\r'),
            b't' => out.push('\t'),
            b'v' => out.push('\x0b'),
            b'0'..=b'7' => {
                let mut v = u32::from(c - b'0');
                for _ in 0..2 {
                    match b.get(i) {
                        Some(d @ b'0'..=b'7') => {
                            v = v * 8 + u32::from(d - b'0');
                            i += 1;
                        }
                        _ => break,
                    }
                }
                out.push(char::from_u32(v)?);
            }
            b'x' => {
                out.push(char::from_u32(hex(i, 2)?)?);
                i += 2;
            }
            b'u' => {
                out.push(char::from_u32(hex(i, 4)?)?);
                i += 4;
            }
            b'U' => {
                out.push(char::from_u32(hex(i, 8)?)?);
                i += 8;
            }
            other => {
                out.push('\\');
                out.push(char::from(other));
            }
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn code(json: &str) -> String {
        match command(&Action::parse(json).unwrap(), 2.0).unwrap() {
            Command::Code(c) => c,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn every_computer_action_has_its_pyautogui_form() {
        let cases = [
            (r#"{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [960, 540]}}"#, "pyautogui.click(960.0, 540.0, button='left')"),
            (r#"{"name": "computer_use", "arguments": {"action": "left_click"}}"#, "pyautogui.click(button='left')"),
            (r#"{"name": "computer_use", "arguments": {"action": "right_click", "coordinate": [10.25, 20]}}"#, "pyautogui.click(10.25, 20.0, button='right')"),
            (r#"{"name": "computer_use", "arguments": {"action": "middle_click", "coordinate": [1, 2]}}"#, "pyautogui.middleClick(1.0, 2.0)"),
            (r#"{"name": "computer_use", "arguments": {"action": "double_click", "coordinate": [5, 6]}}"#, "pyautogui.doubleClick(5.0, 6.0, button='left')"),
            (r#"{"name": "computer_use", "arguments": {"action": "mouse_move", "coordinate": [0.3333333, 7]}}"#, "pyautogui.moveTo(0.333, 7.0)"),
            (
                r#"{"name": "computer_use", "arguments": {"action": "left_click_drag", "coordinate": [300, 400]}}"#,
                "pyautogui.dragTo(300.0, 400.0, duration=1.0)",
            ),
            (
                r#"{"name": "computer_use", "arguments": {"action": "left_click_drag", "start_coordinate": [1, 2], "coordinate": [300, 400]}}"#,
                "pyautogui.moveTo(1.0, 2.0)\npyautogui.dragTo(300.0, 400.0, duration=1.0)",
            ),
            (
                r#"{"name": "computer_use", "arguments": {"action": "scroll", "pixels": -5, "coordinate": [960, 540]}}"#,
                "pyautogui.scroll(-5, x=960.0, y=540.0)",
            ),
            (r#"{"name": "computer_use", "arguments": {"action": "scroll", "pixels": 3}}"#, "pyautogui.scroll(3)"),
            (r#"{"name": "computer_use", "arguments": {"action": "key", "keys": ["Enter"]}}"#, "pyautogui.press('enter')"),
            (r#"{"name": "computer_use", "arguments": {"action": "key", "keys": ["ctrl", "c"]}}"#, "pyautogui.hotkey('ctrl', 'c')"),
            (r#"{"name": "computer_use", "arguments": {"action": "key", "keys": ["ctrl", "arrowleft", "space"]}}"#, "pyautogui.hotkey('ctrl', 'left', ' ')"),
            (r#"{"name": "computer_use", "arguments": {"action": "type", "text": "it's"}}"#, "pyautogui.typewrite(\"it's\")"),
            (r#"{"name": "computer_use", "arguments": {"action": "type", "text": "hello\n"}}"#, "pyautogui.typewrite('hello')\npyautogui.press('enter')"),
        ];
        for (json, want) in cases {
            assert_eq!(code(json), want, "{json}");
        }
    }

    #[test]
    fn special_actions_follow_osworld() {
        let t = |j: &str| command(&Action::parse(j).unwrap(), 2.0).unwrap();
        assert_eq!(t(r#"{"name": "computer_use", "arguments": {"action": "wait"}}"#), Command::Wait(2.0));
        assert_eq!(t(r#"{"name": "computer_use", "arguments": {"action": "wait", "time": 5}}"#), Command::Wait(5.0));
        assert_eq!(t(r#"{"name": "computer_use", "arguments": {"action": "terminate", "status": "success"}}"#), Command::Done);
        assert_eq!(t(r#"{"name": "computer_use", "arguments": {"action": "terminate", "status": "failure"}}"#).history_entry(), "FAIL");
        let e = command(&Action::parse(r#"{"name": "mobile_use", "arguments": {"action": "system_button", "button": "Home"}}"#).unwrap(), 2.0).unwrap_err();
        assert!(e.0.contains("system_button"), "{e}");
    }

    #[test]
    fn less_than_fix_matches_upstream() {
        let golden: Vec<(String, String)> = serde_json::from_str(include_str!("../../tests/data/osworld_less_than_golden.json")).unwrap();
        assert!(golden.len() >= 8);
        for (input, want) in golden {
            assert_eq!(fix_less_than(&input), want, "{input:?}");
        }
        assert_eq!(
            code(r#"{"name": "computer_use", "arguments": {"action": "type", "text": "a<b"}}"#),
            r#"pyautogui.typewrite('a'); pyautogui.hotkey("shift", ","); pyautogui.typewrite('b')"#
        );
    }

    #[test]
    fn execute_body_is_the_controllers() {
        let b = execute_body("pyautogui.click(1.0, 2.0, button='left')");
        assert_eq!(b["command"][2], "import pyautogui; import time; pyautogui.FAILSAFE = False; pyautogui.click(1.0, 2.0, button='left')");
        assert_eq!(b["shift"], Value::Null);
        assert_eq!(b["shell"], false);
    }
}
