//! The OS-Oracle unified critic prompts, byte for byte as OS-Oracle's evaluation code builds them
//! (`numbmelon/OS-Oracle`, `os-critic-bench/data_formatter.py`, `build_critic_messages`).
//!
//! One system message, "You are a helpful assistant.", then one user message: the current
//! screenshot first, then the text — header, action-space specification with the smart-resized
//! resolution, (phone only) the swipe-direction note, the instruction, the action history
//! ("Step i: ..." lines, actions only, or "None"), the current action and the closing request,
//! joined with blank lines. Web uses the desktop prompt. For Qwen3-VL (`PromptStyle::Qwen3Vl`)
//! coordinates become 0–1000 and the resolution line says 1000x1000 — on phone and desktop only,
//! because upstream's web builder drops the model type (we mirror that).
//!
//! The texts below are the strings upstream evaluates to; `tests/prompt_parity.rs` compares this
//! module's output with `build_critic_messages` run on the same inputs (golden files made by
//! `scripts/golden_prompts.py`).

use harness::geometry::{round_half_even, smart_resize, ResizeParams};
use harness::{pyliteral, Action, CoordinateSpace, Platform, Size};
use serde_json::Value;

/// The system message.
pub const SYSTEM: &str = "You are a helpful assistant.";

/// The closing line of the user text.
pub const CLOSING: &str = "Now please generate critiques and evaluate correctness.";

/// Where a local critic splits the prompt for prefilling, so that prompts alike up to there share
/// one prefill: before the task (everything earlier is the same for every judgement on one
/// screenshot and platform) and before the current action (the same for every attempt at one step).
pub const REUSE_MARKERS: &[&str] = &["Task Instruction:\n", "Current Action:\n"];

include!("prompts_text.rs");

/// How coordinates are expressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PromptStyle {
    /// Pixels of the smart-resized screenshot (OS-Oracle-7B, Qwen2.5-VL, API models).
    Standard,
    /// A 0–1000 grid (Qwen3-VL), except on the web.
    Qwen3Vl,
}

/// One judgement's inputs, as OS-Critic Bench stores them.
#[derive(Debug, Clone)]
pub struct CriticInput<'a> {
    /// Which prompt.
    pub platform: Platform,
    /// The task instruction.
    pub instruction: &'a str,
    /// Executed actions so far, as strings (tool-call JSON or Python-literal dicts).
    pub history_actions: &'a [String],
    /// The action to judge, as a string.
    pub current_action: &'a str,
    /// The screenshot's size, or `None` when it cannot be read (upstream's fallbacks apply).
    pub image_size: Option<Size>,
}

/// A built prompt: the system text, and the user text that follows the screenshot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CriticPrompt {
    /// The system message.
    pub system: String,
    /// The user text (the screenshot comes before it).
    pub user_text: String,
    /// The resolution the prompt states.
    pub resolution: Size,
}

/// The resolution upstream computes: `smart_resize` with its critic bounds, or its fallbacks when
/// the image cannot be read (924x2100 on the phone, 1176x784 otherwise).
pub fn resized_resolution(platform: Platform, image_size: Option<Size>) -> Size {
    let fallback = match platform {
        Platform::Mobile => Size::new(924, 2100),
        Platform::Desktop | Platform::Web => Size::new(1176, 784),
    };
    image_size.and_then(|s| smart_resize(s, ResizeParams::OS_ORACLE).ok()).unwrap_or(fallback)
}

/// The space the critic prompt quotes actions in for a screen of `screen` pixels: the
/// smart-resized pixels of [`resized_resolution`]. Whatever else is written for the critic to read
/// (a synthesized rationale's points) names points in it too.
pub fn critic_space(platform: Platform, screen: Size) -> CoordinateSpace {
    CoordinateSpace::Resized { size: resized_resolution(platform, Some(screen)) }
}

/// An action as the critic prompt quotes it for a screen of `screen` pixels: tool-call JSON in
/// the smart-resized pixel space the critic sees ([`critic_space`]). Online critics and
/// synthesized training data both quote actions through this, so their prompts agree byte for
/// byte.
pub fn quoted_action(action: &Action, platform: Platform, screen: Size) -> String {
    action.to_space(screen, critic_space(platform, screen)).to_json_string()
}

/// Python's `s.strip().strip(';"')`.
fn strip_noise(s: &str) -> &str {
    s.trim().trim_matches(|c| c == ';' || c == '"')
}

/// Upstream's `_parse_action_str`: JSON, else a Python literal; a dict either way.
pub fn parse_action_value(s: &str) -> Option<Value> {
    let mut s = strip_noise(s).to_string();
    if s.ends_with('"') && s.matches('{').count() == s.matches('}').count() {
        let s2 = s[..s.len() - 1].trim_end();
        if s2.ends_with('}') {
            s = s2.to_string();
        }
    }
    if let Ok(v @ Value::Object(_)) = serde_json::from_str::<Value>(&s) {
        return Some(v);
    }
    match pyliteral::parse(&s) {
        Ok(v @ Value::Object(_)) => Some(v),
        _ => None,
    }
}

/// Upstream's `_scale_coords_in_action`: `coordinate`/`coordinate2` to a 0–1000 grid.
fn scale_to_1000(mut v: Value, resized: Size) -> Value {
    if let Some(args) = v.get_mut("arguments").and_then(Value::as_object_mut) {
        for key in ["coordinate", "coordinate2"] {
            let Some(Value::Array(xy)) = args.get(key) else { continue };
            let (Some(x), Some(y)) = (xy.first().and_then(Value::as_f64), xy.get(1).and_then(Value::as_f64)) else { continue };
            if xy.len() != 2 {
                continue;
            }
            let nx = round_half_even(x / f64::from(resized.width) * 1000.0) as i64;
            let ny = round_half_even(y / f64::from(resized.height) * 1000.0) as i64;
            args.insert(key.to_string(), serde_json::json!([nx, ny]));
        }
    }
    v
}

/// Upstream's `normalize_actions_qwen3vl` for one action string (unparseable strings are kept).
fn to_qwen3(s: &str, resized: Size) -> String {
    match parse_action_value(s) {
        Some(v) => harness::action::python_json_dumps(&scale_to_1000(v, resized)),
        None => s.to_string(),
    }
}

fn history_block(history: &[String]) -> String {
    if history.is_empty() {
        return "None".into();
    }
    history.iter().enumerate().map(|(i, a)| format!("Step {}: {}", i + 1, strip_noise(a))).collect::<Vec<_>>().join("\n")
}

/// Build the prompt upstream's `build_critic_messages` would build.
pub fn build(input: &CriticInput<'_>, style: PromptStyle) -> CriticPrompt {
    let resized = resized_resolution(input.platform, input.image_size);
    // Web delegates to the desktop builder with `model_type=None` (upstream commit d41c138).
    let qwen3 = style == PromptStyle::Qwen3Vl && input.platform != Platform::Web;
    let (history, current, shown): (Vec<String>, String, Size) = if qwen3 {
        (input.history_actions.iter().map(|a| to_qwen3(a, resized)).collect(), to_qwen3(input.current_action.trim(), resized), Size::new(1000, 1000))
    } else {
        (input.history_actions.to_vec(), input.current_action.trim().to_string(), resized)
    };
    let mut parts: Vec<String> = vec![HEADER.to_string()];
    match input.platform {
        Platform::Mobile => {
            parts.push(format!("{ACTION_SPACE_INTRO}{}", harness::action::tool_spec(harness::ActionSpace::MobileUse, shown)));
            parts.push(SWIPE_NOTE.to_string());
        }
        Platform::Desktop | Platform::Web => {
            parts.push(format!("{ACTION_SPACE_INTRO}{}", harness::action::tool_spec(harness::ActionSpace::ComputerUse, shown)))
        }
    }
    parts.push(format!("Task Instruction:\n{}", input.instruction.trim()));
    parts.push(format!("Action History:\n{}", history_block(&history)));
    parts.push(format!("Current Action:\n{current}"));
    parts.push(CLOSING.to_string());
    CriticPrompt { system: SYSTEM.to_string(), user_text: parts.join("\n\n"), resolution: shown }
}
