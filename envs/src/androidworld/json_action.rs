//! The unified `mobile_use` action as AndroidWorld's `JSONAction` (`env/json_action.py`), the
//! body of `POST /execute_action`. Coordinates are device pixels, which are the screenshot's.
//!
//! | mobile_use | JSONAction |
//! |---|---|
//! | click, long_press | click, long_press (x, y) |
//! | type | input_text (AndroidWorld presses Enter after typing; a trailing `\n` is dropped) |
//! | swipe (two points) | swipe with the finger's main direction — JSONAction has no coordinate drags |
//! | system_button Back / Home / Enter | navigate_back / navigate_home / keyboard_enter |
//! | open | open_app |
//! | wait | wait |
//! | terminate success / failure | status complete / infeasible |
//! | key `enter`, `back`, `home` (or their KEYCODE_ names) | keyboard_enter, navigate_back, navigate_home |
//!
//! No equivalent: system_button Menu, other key events, and every `computer_use` action. There
//! is no `answer` either: the unified action space has no way to state an answer, so
//! AndroidWorld's information-retrieval tasks cannot be solved through it.

use harness::{Action, MobileAction, SystemButton, TerminateStatus};
use serde_json::{json, Value};

/// Why an action has no JSONAction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct NoEquivalent(pub String);

fn px(v: f64) -> i64 {
    v.round() as i64
}

/// The `JSONAction.action_type`s AndroidWorld's server executes (`android_world/env/json_action.py`).
pub const ACTION_TYPES: [&str; 13] = [
    "click",
    "double_tap",
    "scroll",
    "swipe",
    "input_text",
    "navigate_home",
    "navigate_back",
    "keyboard_enter",
    "open_app",
    "status",
    "wait",
    "long_press",
    "answer",
];

/// The JSONAction for `action`.
pub fn json_action(action: &Action) -> Result<Value, NoEquivalent> {
    let Action::Mobile(m) = action else {
        return Err(NoEquivalent(format!("the computer_use action `{}` has no AndroidWorld equivalent", action.kind())));
    };
    Ok(match m {
        MobileAction::Click { coordinate } => json!({"action_type": "click", "x": px(coordinate.x), "y": px(coordinate.y)}),
        MobileAction::LongPress { coordinate, .. } => json!({"action_type": "long_press", "x": px(coordinate.x), "y": px(coordinate.y)}),
        MobileAction::Type { text } => json!({"action_type": "input_text", "text": text.strip_suffix('\n').unwrap_or(text)}),
        MobileAction::Swipe { coordinate, coordinate2 } => {
            let (dx, dy) = (coordinate2.x - coordinate.x, coordinate2.y - coordinate.y);
            let direction = if dx.abs() > dy.abs() {
                if dx > 0.0 {
                    "right"
                } else {
                    "left"
                }
            } else if dy > 0.0 {
                "down"
            } else {
                "up"
            };
            json!({"action_type": "swipe", "direction": direction})
        }
        MobileAction::SystemButton { button } => match button {
            SystemButton::Back => json!({"action_type": "navigate_back"}),
            SystemButton::Home => json!({"action_type": "navigate_home"}),
            SystemButton::Enter => json!({"action_type": "keyboard_enter"}),
            SystemButton::Menu => return Err(NoEquivalent("system_button Menu has no AndroidWorld equivalent".into())),
        },
        MobileAction::Key { text } => match text.trim().to_ascii_lowercase().trim_start_matches("keycode_") {
            "enter" => json!({"action_type": "keyboard_enter"}),
            "back" => json!({"action_type": "navigate_back"}),
            "home" => json!({"action_type": "navigate_home"}),
            _ => return Err(NoEquivalent(format!("the key event `{text}` has no AndroidWorld equivalent (JSONAction has no key events)"))),
        },
        MobileAction::Open { text } => json!({"action_type": "open_app", "app_name": text}),
        MobileAction::Wait { .. } => json!({"action_type": "wait"}),
        MobileAction::Terminate { status } => json!({
            "action_type": "status",
            "goal_status": match status { TerminateStatus::Success => "complete", TerminateStatus::Failure => "infeasible" },
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(args: &str) -> Result<Value, NoEquivalent> {
        json_action(&Action::parse(&format!(r#"{{"name": "mobile_use", "arguments": {args}}}"#)).unwrap())
    }

    #[test]
    fn maps_every_mobile_action() {
        let cases = [
            (r#"{"action": "click", "coordinate": [540.4, 1200.6]}"#, json!({"action_type": "click", "x": 540, "y": 1201})),
            (r#"{"action": "long_press", "coordinate": [10, 20], "time": 2}"#, json!({"action_type": "long_press", "x": 10, "y": 20})),
            (r#"{"action": "type", "text": "hello\n"}"#, json!({"action_type": "input_text", "text": "hello"})),
            (r#"{"action": "swipe", "coordinate": [540, 1800], "coordinate2": [540, 600]}"#, json!({"action_type": "swipe", "direction": "up"})),
            (r#"{"action": "swipe", "coordinate": [100, 1000], "coordinate2": [900, 1100]}"#, json!({"action_type": "swipe", "direction": "right"})),
            (r#"{"action": "system_button", "button": "Back"}"#, json!({"action_type": "navigate_back"})),
            (r#"{"action": "system_button", "button": "Home"}"#, json!({"action_type": "navigate_home"})),
            (r#"{"action": "system_button", "button": "Enter"}"#, json!({"action_type": "keyboard_enter"})),
            (r#"{"action": "key", "text": "KEYCODE_BACK"}"#, json!({"action_type": "navigate_back"})),
            (r#"{"action": "open", "text": "Contacts"}"#, json!({"action_type": "open_app", "app_name": "Contacts"})),
            (r#"{"action": "wait", "time": 2}"#, json!({"action_type": "wait"})),
            (r#"{"action": "terminate", "status": "success"}"#, json!({"action_type": "status", "goal_status": "complete"})),
            (r#"{"action": "terminate", "status": "failure"}"#, json!({"action_type": "status", "goal_status": "infeasible"})),
        ];
        for (args, want) in cases {
            assert_eq!(map(args).unwrap(), want, "{args}");
        }
    }

    #[test]
    fn says_what_has_no_equivalent() {
        assert!(map(r#"{"action": "system_button", "button": "Menu"}"#).unwrap_err().0.contains("Menu"));
        assert!(map(r#"{"action": "key", "text": "volume_up"}"#).unwrap_err().0.contains("volume_up"));
        let desktop = Action::parse(r#"{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [1, 2]}}"#).unwrap();
        assert!(json_action(&desktop).unwrap_err().0.contains("left_click"));
    }
}
