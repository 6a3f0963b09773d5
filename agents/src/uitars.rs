//! `ui-tars-1.5`: UI-TARS-1.5-7B (ByteDance, Qwen2.5-VL based) as OSWorld's
//! `mm_agents/uitars15_v1.py` runs it, served behind an OpenAI-compatible endpoint.
//!
//! Prompt: OSWorld's `UITARS_USR_PROMPT_THOUGHT` with `UITARS_NORMAL_ACTION_SPACE` on desktops and
//! the web, and UI-TARS's `MOBILE_USE` prompt (`codes/ui_tars/prompt.py`) on phones; `{language}`
//! is English unless `language=` says otherwise (OSWorld's runner uses Chinese). Messages: the
//! system prompt, the prompt text, then every earlier response as an assistant turn (with
//! `add_box_token`), preceded by its screenshot for the last `history - 1` turns, then the current
//! screenshot — PNG at native size. Sampling as OSWorld: temperature 0, top_p 0.9,
//! frequency_penalty 1, max_tokens 1000.
//!
//! Parsing follows `parse_action_to_structure_output` with `model_type="qwen25vl"`: the thought is
//! the text after `Thought:` up to `Action:`; the action text follows the last `Action:`; calls are
//! Python-style with keyword string arguments; `(x,y)` boxes (also `<point>x y</point>` and
//! `<|box_start|>…<|box_end|>`) are absolute pixels on the smart-resized screenshot (min 100·28²,
//! max 16384·28²) and are mapped back to screen pixels — on 1920x1080,
//! `click(start_box='(966,546)')` lands on (960, 540). When a response holds several actions
//! (separated by a blank line), the first is executed. Unknown calls are parse errors, never panics.
//!
//! We follow OSWorld's logic, not the `ui-tars` 0.5.1 package's code generation (its scale factor
//! and scroll handling are broken, see `shared/reference/environments-and-agents.md`).

use async_trait::async_trait;
use harness::geometry::{smart_resize, Point, ResizeParams, Size};
use harness::model::backends::{resolve, Backends, Family, ENDPOINT_PARAMS};
use harness::model::{ChatMessage, ChatRequest, Endpoint, Generation, ImagePolicy, ModelClient, Role};
use harness::{
    pyliteral, Action, Agent, AgentContext, ComponentError, ComponentInfo, ComputerAction, MobileAction, Platform, Proposal, Spec, SpecError, SystemButton,
    TerminateStatus,
};
use serde_json::Value;

use crate::common::{image_part, regeneration_text, Segment, Turn};

const COMPUTER_PROMPT: &str = "You are a GUI agent. You are given a task and your action history, with screenshots. You need to perform the next action to complete the task. \n\n## Output Format\n```\nThought: ...\nAction: ...\n```\n\n## Action Space\n{action_space}\n\n## Note\n- Use {language} in `Thought` part.\n- Write a small plan and finally summarize your next action (with its target element) in one sentence in `Thought` part.\n\n## User Instruction\n{instruction}\n";

const COMPUTER_ACTION_SPACE: &str = "\nclick(start_box='<|box_start|>(x1,y1)<|box_end|>')\nleft_double(start_box='<|box_start|>(x1,y1)<|box_end|>')\nright_single(start_box='<|box_start|>(x1,y1)<|box_end|>')\ndrag(start_box='<|box_start|>(x1,y1)<|box_end|>', end_box='<|box_start|>(x3,y3)<|box_end|>')\nhotkey(key='')\ntype(content='') #If you want to submit your input, use \"\\n\" at the end of `content`.\nscroll(start_box='<|box_start|>(x1,y1)<|box_end|>', direction='down or up or right or left')\nwait() #Sleep for 5s and take a screenshot to check for any changes.\nfinished(content='xxx') # Use escape characters \\', \\\", and \\n in content part to ensure we can parse the content in normal python string format.\n";

const MOBILE_PROMPT: &str = "You are a GUI agent. You are given a task and your action history, with screenshots. You need to perform the next action to complete the task. \n## Output Format\n```\nThought: ...\nAction: ...\n```\n## Action Space\n\nclick(point='<point>x1 y1</point>')\nlong_press(point='<point>x1 y1</point>')\ntype(content='') #If you want to submit your input, use \"\\n\" at the end of `content`.\nscroll(point='<point>x1 y1</point>', direction='down or up or right or left')\nopen_app(app_name='')\ndrag(start_point='<point>x1 y1</point>', end_point='<point>x2 y2</point>')\npress_home()\npress_back()\nfinished(content='xxx') # Use escape characters \\', \\\", and \\n in content part to ensure we can parse the content in normal python string format.\n\n\n## Note\n- Use {language} in `Thought` part.\n- Write a small plan and finally summarize your next action (with its target element) in one sentence in `Thought` part.\n\n## User Instruction\n{instruction}\n";

/// The prompt text for a platform.
pub fn prompt(platform: Platform, instruction: &str, language: &str) -> String {
    match platform {
        Platform::Mobile => MOBILE_PROMPT.replace("{language}", language).replace("{instruction}", instruction),
        Platform::Desktop | Platform::Web => {
            COMPUTER_PROMPT.replace("{action_space}", COMPUTER_ACTION_SPACE).replace("{language}", language).replace("{instruction}", instruction)
        }
    }
}

/// A parsed call: `name(key='value', ...)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Call {
    /// Function name.
    pub name: String,
    /// Keyword arguments with string values (other values are dropped, as upstream keeps `None`).
    pub args: Vec<(String, String)>,
}

impl Call {
    fn arg(&self, k: &str) -> Option<&str> {
        self.args.iter().find(|(n, _)| n == k).map(|(_, v)| v.as_str())
    }
}

/// A parsed response.
#[derive(Debug, Clone, PartialEq)]
pub struct Parsed {
    /// The `Thought:` text.
    pub thought: Option<String>,
    /// The calls after the last `Action:`.
    pub calls: Vec<Call>,
}

fn ident(s: &str) -> Option<(&str, &str)> {
    let end = s.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(s.len());
    (end > 0).then(|| (&s[..end], &s[end..]))
}

/// Parse `name(k='v', ...)` with Python string literals.
pub fn parse_call(s: &str) -> Result<Call, String> {
    let s = s.trim();
    let (name, rest) = ident(s).ok_or_else(|| format!("expected a call, got {s:?}"))?;
    let mut rest = rest.trim_start().strip_prefix('(').ok_or_else(|| format!("expected `(` after {name}"))?;
    let mut args = Vec::new();
    loop {
        rest = rest.trim_start();
        if let Some(after) = rest.strip_prefix(')') {
            if !after.trim().is_empty() && !after.trim_start().starts_with('#') {
                return Err(format!("unexpected text after the call: {:?}", after.trim()));
            }
            return Ok(Call { name: name.to_string(), args });
        }
        let (key, after) = ident(rest).ok_or_else(|| format!("expected an argument name in {s:?}"))?;
        let after = after.trim_start().strip_prefix('=').ok_or_else(|| format!("expected `=` after {key} (positional arguments are not supported)"))?;
        let (value, used) = pyliteral::parse_prefix(after).map_err(|e| format!("argument {key}: {e}"))?;
        if let Value::String(v) = value {
            args.push((key.to_string(), v));
        }
        rest = after[used..].trim_start();
        rest = rest.strip_prefix(',').unwrap_or(rest);
    }
}

/// Upstream's quote repair for `type(content='...')`: re-escape unescaped single quotes inside.
fn repair_type(action: &str) -> String {
    let Some(start) = action.find("type(content='") else { return action.to_string() };
    let body_start = start + "type(content='".len();
    let Some(end) = action.rfind("')") else { return action.to_string() };
    if end < body_start {
        return action.to_string();
    }
    let inner = &action[body_start..end];
    let mut escaped = String::new();
    let mut prev = '\0';
    for c in inner.chars() {
        if c == '\'' && prev != '\\' {
            escaped.push('\\');
        }
        escaped.push(c);
        prev = c;
    }
    format!("type(content='{escaped}')")
}

/// Parse a UI-TARS response.
pub fn parse_response(text: &str) -> Result<Parsed, String> {
    let text = text.trim();
    if !text.contains("Action:") {
        return Err("no `Action:` in the response".into());
    }
    let thought = text.find("Thought:").map(|i| {
        let after = &text[i + "Thought:".len()..];
        let end = after.find("Action:").unwrap_or(after.len());
        after[..end].trim().to_string()
    });
    let action_text = text.rsplit("Action:").next().unwrap_or("");
    let mut calls = Vec::new();
    for raw in action_text.split("\n\n").filter(|a| !a.trim().is_empty()) {
        let fixed = if raw.contains("type(content") { repair_type(raw.trim()) } else { raw.to_string() };
        let line = fixed.replace('\n', "\\n");
        calls.push(parse_call(line.trim_start())?);
    }
    if calls.is_empty() {
        return Err("no action after `Action:`".into());
    }
    Ok(Parsed { thought, calls })
}

/// Points of a box argument: `(x,y)`, `(x1,y1,x2,y2)`, `<point>x y</point>`, with or without
/// `<|box_start|>` tokens; the centre of a box.
fn box_point(v: &str) -> Result<Point, String> {
    let cleaned = v.replace("<|box_start|>", "").replace("<|box_end|>", "").replace("<point>", "").replace("</point>", "").replace(['(', ')', '[', ']'], "");
    // A model's coordinate beyond a million pixels is garbage; refusing it here also keeps the
    // scaled screen coordinate far inside what an action may hold.
    let number = |t: &str| match t.parse::<f64>() {
        Ok(x) if x.is_finite() && x.abs() <= 1e6 => Ok(x),
        Ok(_) => Err(format!("{v:?} holds a number that is not finite or beyond any screen")),
        Err(_) => Err(format!("{v:?} is not a point")),
    };
    let nums: Vec<f64> = cleaned.split(|c: char| c == ',' || c.is_whitespace()).filter(|t| !t.is_empty()).map(number).collect::<Result<_, _>>()?;
    match nums.as_slice() {
        [x, y] => Ok(Point::new(*x, *y)),
        [x1, y1, x2, y2] => Ok(Point::new((x1 + x2) / 2.0, (y1 + y2) / 2.0)),
        _ => Err(format!("{v:?} is not a point or a box")),
    }
}

/// The UI-TARS-1.5 resize bounds (`uitars15_v1.MIN_PIXELS`, `MAX_PIXELS`).
pub const RESIZE: ResizeParams = ResizeParams::UI_TARS;

/// Map a call to the unified action. `sent` is the size of the screenshot the model saw;
/// `screen` the real screen.
pub fn to_action(call: &Call, platform: Platform, sent: Size, screen: Size) -> Result<Action, String> {
    let smart = smart_resize(sent, RESIZE).map_err(|e| e.to_string())?;
    let to_screen = |v: &str| -> Result<Point, String> {
        let p = box_point(v)?;
        // Normalise on the smart-resized image, then scale to the real screen, rounded to 3
        // decimals as `parsing_response_to_pyautogui_code` does.
        let nx = p.x / f64::from(smart.width);
        let ny = p.y / f64::from(smart.height);
        let r3 = |x: f64| (x * 1000.0).round() / 1000.0;
        Ok(Point::new(r3(nx * f64::from(screen.width)), r3(ny * f64::from(screen.height))))
    };
    let start = || -> Result<Point, String> {
        let v =
            call.arg("start_box").or_else(|| call.arg("point")).or_else(|| call.arg("start_point")).ok_or_else(|| format!("{} needs a point", call.name))?;
        to_screen(v)
    };
    let end = || -> Result<Point, String> {
        let v = call.arg("end_box").or_else(|| call.arg("end_point")).ok_or_else(|| format!("{} needs an end point", call.name))?;
        to_screen(v)
    };
    let content = || call.arg("content").unwrap_or("").to_string();
    let mobile = platform == Platform::Mobile;
    let a = match (call.name.as_str(), mobile) {
        ("click" | "left_single", false) => Action::Computer(ComputerAction::LeftClick { coordinate: Some(start()?) }),
        ("left_double", false) => Action::Computer(ComputerAction::DoubleClick { coordinate: Some(start()?) }),
        ("right_single", false) => Action::Computer(ComputerAction::RightClick { coordinate: Some(start()?) }),
        ("hover", false) => Action::Computer(ComputerAction::MouseMove { coordinate: start()? }),
        ("drag" | "select", false) => Action::Computer(ComputerAction::LeftClickDrag { start: Some(start()?), coordinate: end()? }),
        ("hotkey", false) => {
            let keys: Vec<String> = call
                .arg("key")
                .or_else(|| call.arg("hotkey"))
                .unwrap_or("")
                // Models also write `ctrl+s`; OSWorld would pass that to pyautogui as one key.
                .split(|c: char| c.is_whitespace() || c == '+')
                .filter(|k| !k.is_empty())
                .map(|k| match k {
                    "arrowleft" => "left".to_string(),
                    "arrowright" => "right".to_string(),
                    "arrowup" => "up".to_string(),
                    "arrowdown" => "down".to_string(),
                    other => other.to_string(),
                })
                .collect();
            if keys.is_empty() {
                return Err("hotkey without keys".into());
            }
            Action::Computer(ComputerAction::Key { keys })
        }
        ("press", false) => Action::Computer(ComputerAction::Key { keys: vec![call.arg("key").or_else(|| call.arg("press")).unwrap_or("").to_string()] }),
        ("type", false) => Action::Computer(ComputerAction::Type { text: content() }),
        ("scroll", false) => {
            let dir = call.arg("direction").unwrap_or("").to_lowercase();
            let pixels = if dir.contains("up") {
                5.0
            } else if dir.contains("down") {
                -5.0
            } else {
                return Err(format!("scroll direction {dir:?} has no computer_use equivalent (OSWorld ignores it)"));
            };
            let coordinate = call.arg("start_box").or_else(|| call.arg("point")).map(to_screen).transpose()?;
            Action::Computer(ComputerAction::Scroll { pixels, coordinate })
        }
        ("wait", false) => Action::Computer(ComputerAction::Wait { time: Some(5.0) }),
        ("finished", false) => Action::Computer(ComputerAction::Terminate { status: TerminateStatus::Success }),
        // OSWorld waits on call_user up to a tolerance, then fails the task: precritic ends it.
        ("call_user", false) => Action::Computer(ComputerAction::Terminate { status: TerminateStatus::Failure }),
        ("click" | "left_single", true) => Action::Mobile(MobileAction::Click { coordinate: start()? }),
        ("long_press", true) => Action::Mobile(MobileAction::LongPress { coordinate: start()?, time: None }),
        ("type", true) => Action::Mobile(MobileAction::Type { text: content() }),
        ("scroll", true) => {
            // "Show more information on the `direction` side": the finger moves the other way.
            let p = start()?;
            let (dx, dy) = match call.arg("direction").unwrap_or("").to_lowercase().as_str() {
                d if d.contains("down") => (0.0, -0.3 * f64::from(screen.height)),
                d if d.contains("up") => (0.0, 0.3 * f64::from(screen.height)),
                d if d.contains("right") => (-0.3 * f64::from(screen.width), 0.0),
                d if d.contains("left") => (0.3 * f64::from(screen.width), 0.0),
                d => return Err(format!("scroll direction {d:?} is not up, down, left or right")),
            };
            let end = Point::new((p.x + dx).clamp(0.0, f64::from(screen.width) - 1.0).round(), (p.y + dy).clamp(0.0, f64::from(screen.height) - 1.0).round());
            Action::Mobile(MobileAction::Swipe { coordinate: p, coordinate2: end })
        }
        ("drag", true) => Action::Mobile(MobileAction::Swipe { coordinate: start()?, coordinate2: end()? }),
        ("open_app", true) => Action::Mobile(MobileAction::Open { text: call.arg("app_name").unwrap_or("").to_string() }),
        ("press_home", true) => Action::Mobile(MobileAction::SystemButton { button: SystemButton::Home }),
        ("press_back", true) => Action::Mobile(MobileAction::SystemButton { button: SystemButton::Back }),
        ("hotkey" | "press", true) => Action::Mobile(MobileAction::Key { text: call.arg("key").unwrap_or("").to_string() }),
        ("wait", true) => Action::Mobile(MobileAction::Wait { time: Some(5.0) }),
        ("finished", true) => Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Success }),
        ("call_user", true) => Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Failure }),
        (name, _) => return Err(format!("`{name}` is not a UI-TARS action on {platform}")),
    };
    Ok(a)
}

/// Parse a response into the first action (and the thought).
pub fn parse_action(text: &str, platform: Platform, sent: Size, screen: Size) -> Result<(Action, Option<String>), String> {
    let parsed = parse_response(text)?;
    let first = parsed.calls.first().ok_or("no action")?;
    Ok((to_action(first, platform, sent, screen)?, parsed.thought))
}

/// `add_box_token`: wrap `start_box='(x,y)'` in box tokens when replaying a response.
pub fn add_box_token(s: &str) -> String {
    if !(s.contains("Action: ") && s.contains("start_box=")) {
        return s.to_string();
    }
    let mut out = s.to_string();
    for key in ["start_box", "end_box"] {
        let mut search = 0;
        while let Some(i) = out[search..].find(&format!("{key}='(")) {
            let at = search + i + key.len() + 2;
            let Some(close) = out[at..].find(")'") else { break };
            let inner = &out[at..at + close + 1];
            let replaced = format!("<|box_start|>{inner}<|box_end|>");
            out.replace_range(at..at + close + 1, &replaced);
            search = at + replaced.len();
        }
    }
    out
}

/// Whether earlier response `i` of `n` is preceded by its screenshot, with a window of `window`
/// screenshots (the current one included).
pub fn history_has_image(i: usize, n: usize, window: usize) -> bool {
    i + window > n
}

/// UI-TARS-1.5's messages for a step: the system prompt, the prompt text, every earlier response
/// (with `add_box_token`) preceded by its screenshot where [`history_has_image`] says so, then the
/// current screenshot (and, on a regeneration, precritic's feedback text).
pub fn conversation<I>(
    platform: Platform,
    instruction: &str,
    language: &str,
    history: Vec<(&str, Option<I>)>,
    current: I,
    regeneration: Option<String>,
) -> Vec<Turn<I>> {
    let mut turns = vec![Turn::text(Role::System, "You are a helpful assistant."), Turn::text(Role::User, prompt(platform, instruction, language))];
    for (raw, image) in history {
        if let Some(image) = image {
            turns.push(Turn { role: Role::User, content: vec![Segment::Image(image)] });
        }
        turns.push(Turn::text(Role::Assistant, add_box_token(raw)));
    }
    let mut last = vec![Segment::Image(current)];
    last.extend(regeneration.map(Segment::Text));
    turns.push(Turn { role: Role::User, content: last });
    turns
}

/// The response UI-TARS-1.5 would give for `action` on a `screen`-sized screenshot (sent at its
/// own size): `Thought: …` then `Action: …`, coordinates on the smart-resized image — what
/// [`parse_action`] reads back to the same action (within rounding). For training UI-TARS on
/// trajectories another agent rolled out. Actions UI-TARS cannot express are an error.
pub fn render_response(action: &Action, thought: Option<&str>, platform: Platform, screen: Size) -> Result<String, String> {
    let smart = smart_resize(screen, RESIZE).map_err(|e| e.to_string())?;
    let model = |p: Point| -> (i64, i64) {
        let x = p.x / f64::from(screen.width) * f64::from(smart.width);
        let y = p.y / f64::from(screen.height) * f64::from(smart.height);
        (x.round() as i64, y.round() as i64)
    };
    let start_box = |p: Point| {
        let (x, y) = model(p);
        format!("start_box='({x},{y})'")
    };
    let point = |key: &str, p: Point| {
        let (x, y) = model(p);
        format!("{key}='<point>{x} {y}</point>'")
    };
    let quoted = |s: &str| pyliteral::to_python_repr(&Value::String(s.to_string()));
    let none = || format!("the {} action `{}` has no UI-TARS equivalent", platform, action.kind());
    let call = match action {
        Action::Computer(c) => match c {
            ComputerAction::LeftClick { coordinate: Some(p) } => format!("click({})", start_box(*p)),
            ComputerAction::DoubleClick { coordinate: Some(p) } => format!("left_double({})", start_box(*p)),
            ComputerAction::RightClick { coordinate: Some(p) } => format!("right_single({})", start_box(*p)),
            ComputerAction::MouseMove { coordinate } => format!("hover({})", start_box(*coordinate)),
            ComputerAction::LeftClickDrag { start: Some(a), coordinate } => {
                let (x, y) = model(*coordinate);
                format!("drag({}, end_box='({x},{y})')", start_box(*a))
            }
            ComputerAction::Key { keys } => format!("hotkey(key={})", quoted(&keys.join(" "))),
            ComputerAction::Type { text } => format!("type(content={})", quoted(text)),
            ComputerAction::Scroll { pixels, coordinate } => {
                let direction = if *pixels > 0.0 { "up" } else { "down" };
                match coordinate {
                    Some(p) => format!("scroll({}, direction='{direction}')", start_box(*p)),
                    None => format!("scroll(direction='{direction}')"),
                }
            }
            ComputerAction::Wait { .. } => "wait()".to_string(),
            ComputerAction::Terminate { status: TerminateStatus::Success } => "finished(content='')".to_string(),
            ComputerAction::Terminate { status: TerminateStatus::Failure } => "call_user()".to_string(),
            _ => return Err(none()),
        },
        Action::Mobile(m) => match m {
            MobileAction::Click { coordinate } => format!("click({})", point("point", *coordinate)),
            MobileAction::LongPress { coordinate, .. } => format!("long_press({})", point("point", *coordinate)),
            MobileAction::Swipe { coordinate, coordinate2 } => format!("drag({}, {})", point("start_point", *coordinate), point("end_point", *coordinate2)),
            MobileAction::Type { text } => format!("type(content={})", quoted(text)),
            MobileAction::Open { text } => format!("open_app(app_name={})", quoted(text)),
            MobileAction::SystemButton { button: SystemButton::Home } => "press_home()".to_string(),
            MobileAction::SystemButton { button: SystemButton::Back } => "press_back()".to_string(),
            MobileAction::SystemButton { button: SystemButton::Enter } => "hotkey(key='enter')".to_string(),
            MobileAction::Key { text } => format!("hotkey(key={})", quoted(text)),
            MobileAction::Wait { .. } => "wait()".to_string(),
            MobileAction::Terminate { status: TerminateStatus::Success } => "finished(content='')".to_string(),
            MobileAction::Terminate { status: TerminateStatus::Failure } => "call_user()".to_string(),
            MobileAction::SystemButton { button: SystemButton::Menu } => return Err(none()),
        },
    };
    Ok(format!("Thought: {}\nAction: {call}", thought.unwrap_or("").trim()))
}

/// The UI-TARS-1.5 agent.
#[derive(Debug, Clone)]
pub struct UiTarsAgent {
    spec: String,
    endpoint: Endpoint,
    generation: Generation,
    regen_temperature: Option<f64>,
    language: String,
    history: usize,
    client: ModelClient,
}

const PARAMS: &[&str] = &["language", "history", "regen_temperature"];

impl UiTarsAgent {
    /// Build from `ui-tars-1.5:URL` (`model=` defaults to UI-TARS-1.5-7B).
    pub fn from_spec(spec: &Spec, backends: &Backends) -> Result<Self, SpecError> {
        let allowed: Vec<&str> = ENDPOINT_PARAMS.iter().chain(PARAMS).copied().collect();
        spec.expect_params(&allowed)?;
        let generation = Generation { temperature: Some(0.0), top_p: Some(0.9), max_tokens: Some(1000), frequency_penalty: Some(1.0), ..Generation::default() };
        let (endpoint, generation) = resolve(spec, Family::Local, Some("UI-TARS-1.5-7B"), &backends.config, ImagePolicy::NATIVE_PNG, generation)?;
        let history = match spec.param("history") {
            None => 5,
            Some(h) => h.parse::<usize>().map_err(|_| SpecError { input: spec.to_string(), message: format!("`history`: {h:?} is not a count") })?.max(1),
        };
        let regen_temperature = spec.number("regen_temperature", 0.0..=10.0)?;
        Ok(UiTarsAgent {
            spec: spec.to_string(),
            endpoint,
            generation,
            regen_temperature,
            language: spec.param("language").unwrap_or("English").to_string(),
            history,
            client: backends.client.clone(),
        })
    }
}

#[async_trait]
impl Agent for UiTarsAgent {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new(
            self.spec.clone(),
            format!(
                "UI-TARS-1.5 ({}) at {}: OSWorld uitars15_v1 prompt, {} screenshots of history, thoughts in {}",
                self.endpoint.model, self.endpoint.base_url, self.history, self.language
            ),
        )
    }

    fn history_screenshots(&self) -> usize {
        self.history
    }

    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        let obs = ctx.observation;
        let n = ctx.history.len();
        let mut history = Vec::with_capacity(n);
        for (i, h) in ctx.history.iter().enumerate() {
            let image = if history_has_image(i, n, self.history) { Some(image_part(&h.screenshot, self.endpoint.images)?) } else { None };
            history.push((h.raw.as_str(), image));
        }
        let current = image_part(&obs.screenshot, self.endpoint.images)?;
        let sent = current.size;
        let turns = conversation(obs.platform, &obs.instruction, &self.language, history, current, regeneration_text(ctx.feedback));
        let messages: Vec<ChatMessage> = turns.into_iter().map(Turn::into_message).collect();
        let mut generation = self.generation.clone();
        if ctx.attempt > 1 {
            if let Some(t) = self.regen_temperature {
                generation.temperature = Some(t);
            }
        }
        let attempt_key = format!("agent|{}|{}", self.spec, ctx.seed);
        let response = self.client.chat(&self.endpoint, ChatRequest { messages, generation }, &attempt_key).await?;
        let mut proposal = match parse_action(&response.text, obs.platform, sent, obs.size()) {
            Ok((action, thought)) => Proposal { thought, ..Proposal::parsed(response.text.clone(), action) },
            Err(e) => Proposal::unparseable(response.text.clone(), e),
        };
        proposal.usage = response.usage;
        proposal.faults = response.faults;
        Ok(proposal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(text: &str, platform: Platform, screen: (u32, u32), want: &str) {
        let s = Size::new(screen.0, screen.1);
        let (a, _) = parse_action(text, platform, s, s).unwrap_or_else(|e| panic!("{text}: {e}"));
        assert_eq!(a.to_json_string(), want, "{text}");
    }

    #[test]
    fn rendered_responses_parse_back_to_their_actions() {
        let phone = Size::new(1080, 2400);
        let desk = Size::new(1920, 1080);
        let p = |x: f64, y: f64| Point::new(x, y);
        let cases: Vec<(Action, Platform, Size)> = vec![
            (Action::Mobile(MobileAction::Click { coordinate: p(540.0, 1200.0) }), Platform::Mobile, phone),
            (Action::Mobile(MobileAction::LongPress { coordinate: p(100.0, 300.0), time: None }), Platform::Mobile, phone),
            (Action::Mobile(MobileAction::Swipe { coordinate: p(540.0, 1800.0), coordinate2: p(540.0, 600.0) }), Platform::Mobile, phone),
            (Action::Mobile(MobileAction::Type { text: "it's \"done\"\n".into() }), Platform::Mobile, phone),
            (Action::Mobile(MobileAction::Open { text: "Clock".into() }), Platform::Mobile, phone),
            (Action::Mobile(MobileAction::SystemButton { button: SystemButton::Back }), Platform::Mobile, phone),
            (Action::Mobile(MobileAction::SystemButton { button: SystemButton::Home }), Platform::Mobile, phone),
            (Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Success }), Platform::Mobile, phone),
            (Action::Computer(ComputerAction::LeftClick { coordinate: Some(p(960.0, 540.0)) }), Platform::Desktop, desk),
            (Action::Computer(ComputerAction::DoubleClick { coordinate: Some(p(10.0, 20.0)) }), Platform::Desktop, desk),
            (Action::Computer(ComputerAction::RightClick { coordinate: Some(p(1900.0, 1000.0)) }), Platform::Desktop, desk),
            (Action::Computer(ComputerAction::LeftClickDrag { start: Some(p(0.0, 0.0)), coordinate: p(960.0, 540.0) }), Platform::Desktop, desk),
            (Action::Computer(ComputerAction::Key { keys: vec!["ctrl".into(), "s".into()] }), Platform::Desktop, desk),
            (Action::Computer(ComputerAction::Type { text: "a\nb".into() }), Platform::Web, desk),
            (Action::Computer(ComputerAction::Scroll { pixels: -5.0, coordinate: Some(p(960.0, 540.0)) }), Platform::Desktop, desk),
            (Action::Computer(ComputerAction::Terminate { status: TerminateStatus::Success }), Platform::Desktop, desk),
        ];
        for (action, platform, screen) in cases {
            let text = render_response(&action, Some("a plan"), platform, screen).unwrap_or_else(|e| panic!("{action:?}: {e}"));
            let (back, thought) = parse_action(&text, platform, screen, screen).unwrap_or_else(|e| panic!("{text}: {e}"));
            assert_eq!(thought.as_deref(), Some("a plan"));
            // Coordinates go through the smart-resized grid and back: within a pixel.
            let close = match (action.point(), back.point()) {
                (Some(a), Some(b)) => (a.x - b.x).abs() <= 1.0 && (a.y - b.y).abs() <= 1.0,
                (None, None) => back == action,
                _ => false,
            };
            assert!(close && back.kind() == action.kind(), "{text}\n{action:?}\n{back:?}");
        }
        let cursor_drag = Action::Computer(ComputerAction::LeftClickDrag { start: None, coordinate: p(1.0, 1.0) });
        assert!(render_response(&cursor_drag, None, Platform::Desktop, desk).is_err(), "UI-TARS drags need a start");
    }

    #[test]
    fn the_osworld_worked_example() {
        // 1920x1080 -> smart_resize (1932x1092); (966, 546) is the centre -> (960, 540).
        check(
            "Thought: Click the button.\nAction: click(start_box='(966,546)')",
            Platform::Desktop,
            (1920, 1080),
            r#"{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [960, 540]}}"#,
        );
    }

    #[test]
    fn real_output_shapes() {
        let d = (1920, 1080);
        check(
            "Thought: x\nAction: left_double(start_box='<|box_start|>(966,546)<|box_end|>')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "double_click", "coordinate": [960, 540]}}"#,
        );
        check(
            "Action: right_single(start_box='(100,200,120,220)')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "right_click", "coordinate": [109.317, 207.692]}}"#,
        );
        check(
            "Thought: save\nAction: hotkey(key='ctrl s')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "key", "keys": ["ctrl", "s"]}}"#,
        );
        check(
            "Thought: t\nAction: type(content='it's done\\n')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "type", "text": "it's done\n"}}"#,
        );
        check(
            "Action: scroll(start_box='(966,546)', direction='down')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "scroll", "coordinate": [960, 540], "pixels": -5}}"#,
        );
        check(
            "Action: drag(start_box='(0,0)', end_box='(966,546)')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "left_click_drag", "start_coordinate": [0, 0], "coordinate": [960, 540]}}"#,
        );
        check(
            "Thought: done\nAction: finished(content='The file is renamed.')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "terminate", "status": "success"}}"#,
        );
        check("Action: wait()", Platform::Web, (1280, 800), r#"{"name": "computer_use", "arguments": {"action": "wait", "time": 5}}"#);
        // Phone, <point> form: 1080x2400 -> smart_resize (1092x2408).
        let p = (1080, 2400);
        check(
            "Thought: open it\nAction: click(point='<point>546 1204</point>')",
            Platform::Mobile,
            p,
            r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [540, 1200]}}"#,
        );
        check(
            "Action: long_press(point='<point>546 1204</point>')",
            Platform::Mobile,
            p,
            r#"{"name": "mobile_use", "arguments": {"action": "long_press", "coordinate": [540, 1200]}}"#,
        );
        check("Action: open_app(app_name='Contacts')", Platform::Mobile, p, r#"{"name": "mobile_use", "arguments": {"action": "open", "text": "Contacts"}}"#);
        check("Action: press_back()", Platform::Mobile, p, r#"{"name": "mobile_use", "arguments": {"action": "system_button", "button": "Back"}}"#);
        check(
            "Action: scroll(point='<point>546 1204</point>', direction='down')",
            Platform::Mobile,
            p,
            r#"{"name": "mobile_use", "arguments": {"action": "swipe", "coordinate": [540, 1200], "coordinate2": [540, 480]}}"#,
        );
        // Shapes seen in published UI-TARS outputs: bare actions, Chinese thoughts, `ctrl+s`.
        check(
            "Action: click(start_box='(1479,503)')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [1469.814, 497.473]}}"#,
        );
        check(
            "Thought: 我看到登录页，需要先点邮箱输入框。\nAction: click(start_box='(512,340)')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [508.82, 336.264]}}"#,
        );
        check("Action: hotkey(key='ctrl+s')", Platform::Desktop, d, r#"{"name": "computer_use", "arguments": {"action": "key", "keys": ["ctrl", "s"]}}"#);
        check(
            "Thought: The task is complete.\nAction: finished()",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "terminate", "status": "success"}}"#,
        );
        // Several actions: the first executes.
        check(
            "Thought: a\nAction: click(start_box='(966,546)')\n\nhotkey(key='enter')",
            Platform::Desktop,
            d,
            r#"{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [960, 540]}}"#,
        );
    }

    #[test]
    fn malformed_outputs_are_errors_not_panics() {
        let s = Size::new(1920, 1080);
        for bad in [
            "",
            "Thought: no action here",
            "Action: click(start_box='(a,b)')",
            "Action: fly(to='moon')",
            "Action: click(start_box=",
            "Action: click('(1,2)')",
            "Action: scroll(start_box='(1,1)', direction='left')",
            "Action: )(",
            "Action: click(start_box='(1,2,3)')",
        ] {
            assert!(parse_action(bad, Platform::Desktop, s, s).is_err(), "{bad:?} should not parse");
        }
        assert!(parse_action("Action: press_home()", Platform::Desktop, s, s).is_err(), "phone-only actions on a desktop");
    }

    #[test]
    fn history_replay_adds_box_tokens() {
        assert_eq!(add_box_token("Thought: x\nAction: click(start_box='(1,2)')"), "Thought: x\nAction: click(start_box='<|box_start|>(1,2)<|box_end|>')");
        assert_eq!(add_box_token("Action: finished()"), "Action: finished()");
    }

    #[test]
    fn prompts_match_the_upstream_texts() {
        // Golden texts evaluated from OSWorld's uitars15_v1.py and UI-TARS's prompt.py
        // (scripts/golden_uitars.py).
        let golden: serde_json::Value = serde_json::from_str(include_str!("../tests/golden/uitars_prompts.json")).unwrap();
        assert_eq!(prompt(Platform::Desktop, "Rename the file", "English"), golden["desktop"].as_str().unwrap());
        assert_eq!(prompt(Platform::Mobile, "Open Clock", "English"), golden["mobile"].as_str().unwrap());
    }

    #[test]
    fn prompts_fill_their_placeholders() {
        let p = prompt(Platform::Desktop, "Rename the file", "English");
        assert!(p.contains("## User Instruction\nRename the file\n") && p.contains("- Use English in `Thought` part."));
        assert!(p.contains("click(start_box='<|box_start|>(x1,y1)<|box_end|>')"));
        let m = prompt(Platform::Mobile, "Open Clock", "English");
        assert!(m.contains("open_app(app_name='')") && m.contains("press_back()"));
    }
}
