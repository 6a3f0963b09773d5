//! The unified action: the `mobile_use` and `computer_use` action spaces of OS-Oracle's prompts.
//!
//! Both action spaces come from the Qwen2.5-VL function-call agents (`cookbooks/utils/
//! agent_function_call.py`: `MobileUse`, `ComputerUse`), and OS-Critic Bench stores actions in their
//! tool-call form: `{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [x, y]}}`.
//! [`Action`] serialises to and from exactly that form (serde, [`Action::to_json_string`]), and
//! [`Action::parse`] also reads the Python-literal dicts (`{'name': ...}`) and the `<tool_call>`
//! wrappers that upstream logs contain.
//!
//! Coordinates inside an `Action` are always pixels of the original screenshot. Prompts that need
//! the smart-resized or 0–1000 space convert with [`Action::to_space`] / [`Action::from_space`].

use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::{json, Map, Number, Value};

use crate::geometry::{round_half_even, CoordinateSpace, Point, Size};
use crate::pyliteral;

/// Which tool an action belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionSpace {
    /// `mobile_use`: touchscreen phone actions.
    MobileUse,
    /// `computer_use`: mouse and keyboard actions (desktop and web).
    ComputerUse,
}

impl ActionSpace {
    /// The tool name as the prompts spell it.
    pub fn tool_name(self) -> &'static str {
        match self {
            ActionSpace::MobileUse => "mobile_use",
            ActionSpace::ComputerUse => "computer_use",
        }
    }
}

/// `system_button` buttons of `mobile_use`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SystemButton {
    /// Return to the previous interface.
    Back,
    /// Return to the home screen.
    Home,
    /// Open the application background menu.
    Menu,
    /// Press enter.
    Enter,
}

impl SystemButton {
    /// The spelling the prompt's enum uses.
    pub fn as_str(self) -> &'static str {
        match self {
            SystemButton::Back => "Back",
            SystemButton::Home => "Home",
            SystemButton::Menu => "Menu",
            SystemButton::Enter => "Enter",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "back" => Some(SystemButton::Back),
            "home" => Some(SystemButton::Home),
            "menu" => Some(SystemButton::Menu),
            "enter" => Some(SystemButton::Enter),
            _ => None,
        }
    }
}

/// `terminate` status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerminateStatus {
    /// The agent reports the task done.
    Success,
    /// The agent reports the task impossible or failed.
    Failure,
}

impl TerminateStatus {
    /// The spelling the prompt's enum uses.
    pub fn as_str(self) -> &'static str {
        match self {
            TerminateStatus::Success => "success",
            TerminateStatus::Failure => "failure",
        }
    }
}

/// A `mobile_use` action.
#[derive(Debug, Clone, PartialEq)]
pub enum MobileAction {
    /// `key`: an adb keyevent (`volume_up`, `KEYCODE_ENTER`, ...).
    Key {
        /// Key event name.
        text: String,
    },
    /// `click` at a point.
    Click {
        /// Where to tap.
        coordinate: Point,
    },
    /// `long_press` at a point.
    LongPress {
        /// Where to press.
        coordinate: Point,
        /// Seconds to hold, if given.
        time: Option<f64>,
    },
    /// `swipe` from `coordinate` to `coordinate2` (the finger's path).
    Swipe {
        /// Start of the swipe.
        coordinate: Point,
        /// End of the swipe.
        coordinate2: Point,
    },
    /// `type` into the activated input box.
    Type {
        /// Text to input.
        text: String,
    },
    /// `system_button`: Back, Home, Menu or Enter.
    SystemButton {
        /// Which button.
        button: SystemButton,
    },
    /// `open` an app by name.
    Open {
        /// App name.
        text: String,
    },
    /// `wait` for a change.
    Wait {
        /// Seconds, if given.
        time: Option<f64>,
    },
    /// `terminate` the task with a status.
    Terminate {
        /// Reported status.
        status: TerminateStatus,
    },
}

/// A `computer_use` action.
#[derive(Debug, Clone, PartialEq)]
pub enum ComputerAction {
    /// `key`: press `keys` in order, release in reverse (a hotkey).
    Key {
        /// Key names (`ctrl`, `c`, `enter`, ...).
        keys: Vec<String>,
    },
    /// `type` a string on the keyboard.
    Type {
        /// Text to type.
        text: String,
    },
    /// `mouse_move` to a point.
    MouseMove {
        /// Target.
        coordinate: Point,
    },
    /// `left_click`, at a point or at the cursor.
    LeftClick {
        /// Where, or the current cursor position when absent.
        coordinate: Option<Point>,
    },
    /// `left_click_drag` from the cursor (or from `start`) to a point.
    LeftClickDrag {
        /// Where the drag starts, when not at the cursor. Not part of Qwen's `computer_use`; agents
        /// whose drags name both ends (UI-TARS) fill it, and it serialises as `start_coordinate`.
        start: Option<Point>,
        /// Where the drag ends.
        coordinate: Point,
    },
    /// `right_click`, at a point or at the cursor.
    RightClick {
        /// Where, or the cursor.
        coordinate: Option<Point>,
    },
    /// `middle_click`, at a point or at the cursor.
    MiddleClick {
        /// Where, or the cursor.
        coordinate: Option<Point>,
    },
    /// `double_click`, at a point or at the cursor.
    DoubleClick {
        /// Where, or the cursor.
        coordinate: Option<Point>,
    },
    /// `scroll` the wheel: positive `pixels` scroll up, negative down.
    Scroll {
        /// Amount (positive = up).
        pixels: f64,
        /// Where the pointer is while scrolling, or the cursor.
        coordinate: Option<Point>,
    },
    /// `wait`.
    Wait {
        /// Seconds, if given.
        time: Option<f64>,
    },
    /// `terminate` the task with a status.
    Terminate {
        /// Reported status.
        status: TerminateStatus,
    },
}

/// One action of either space. Serialises as the tool-call dict.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// A `mobile_use` action.
    Mobile(MobileAction),
    /// A `computer_use` action.
    Computer(ComputerAction),
}

/// Why an action string or value could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ActionParseError {
    /// Neither JSON nor a Python literal.
    #[error("action is neither JSON nor a Python-literal dict: {0}")]
    Syntax(String),
    /// Read, but not of the tool-call shape.
    #[error("action field `{field}`: {message}")]
    Field {
        /// The offending field (`name`, `arguments.action`, `arguments.coordinate`, ...).
        field: String,
        /// What is wrong with it.
        message: String,
    },
}

fn field_err(field: &str, message: impl Into<String>) -> ActionParseError {
    ActionParseError::Field { field: field.to_string(), message: message.into() }
}

impl Action {
    /// The tool this action belongs to.
    pub fn space(&self) -> ActionSpace {
        match self {
            Action::Mobile(_) => ActionSpace::MobileUse,
            Action::Computer(_) => ActionSpace::ComputerUse,
        }
    }

    /// The `action` argument (`click`, `left_click`, `swipe`, ...).
    pub fn kind(&self) -> &'static str {
        match self {
            Action::Mobile(m) => match m {
                MobileAction::Key { .. } => "key",
                MobileAction::Click { .. } => "click",
                MobileAction::LongPress { .. } => "long_press",
                MobileAction::Swipe { .. } => "swipe",
                MobileAction::Type { .. } => "type",
                MobileAction::SystemButton { .. } => "system_button",
                MobileAction::Open { .. } => "open",
                MobileAction::Wait { .. } => "wait",
                MobileAction::Terminate { .. } => "terminate",
            },
            Action::Computer(c) => match c {
                ComputerAction::Key { .. } => "key",
                ComputerAction::Type { .. } => "type",
                ComputerAction::MouseMove { .. } => "mouse_move",
                ComputerAction::LeftClick { .. } => "left_click",
                ComputerAction::LeftClickDrag { .. } => "left_click_drag",
                ComputerAction::RightClick { .. } => "right_click",
                ComputerAction::MiddleClick { .. } => "middle_click",
                ComputerAction::DoubleClick { .. } => "double_click",
                ComputerAction::Scroll { .. } => "scroll",
                ComputerAction::Wait { .. } => "wait",
                ComputerAction::Terminate { .. } => "terminate",
            },
        }
    }

    /// The status, when this is a `terminate`.
    pub fn terminate_status(&self) -> Option<TerminateStatus> {
        match self {
            Action::Mobile(MobileAction::Terminate { status }) | Action::Computer(ComputerAction::Terminate { status }) => Some(*status),
            _ => None,
        }
    }

    /// True for `terminate`.
    pub fn is_terminate(&self) -> bool {
        self.terminate_status().is_some()
    }

    /// The text this action types, when it is a `type`.
    pub fn typed_text(&self) -> Option<&str> {
        match self {
            Action::Mobile(MobileAction::Type { text }) | Action::Computer(ComputerAction::Type { text }) => Some(text),
            _ => None,
        }
    }

    /// True for actions that press at a point: clicks of any button, long presses.
    pub fn is_press(&self) -> bool {
        matches!(
            self,
            Action::Mobile(MobileAction::Click { .. } | MobileAction::LongPress { .. })
                | Action::Computer(
                    ComputerAction::LeftClick { .. }
                        | ComputerAction::RightClick { .. }
                        | ComputerAction::MiddleClick { .. }
                        | ComputerAction::DoubleClick { .. }
                )
        )
    }

    /// The point an action targets first (a click's point, a swipe's start, a drag's start when
    /// given, else its end).
    pub fn point(&self) -> Option<Point> {
        self.points().into_iter().next()
    }

    /// Every coordinate in the action, in argument order.
    pub fn points(&self) -> Vec<Point> {
        let mut out = Vec::new();
        self.map_points(|p| {
            out.push(p);
            p
        });
        out
    }

    /// The same action with every coordinate passed through `f`. Results stay within
    /// ±[`MAX_ACTION_NUMBER`] (a conversion of an absurd coordinate saturates), so every action the
    /// code makes can be written to the journal and read back.
    pub fn map_points(&self, mut f: impl FnMut(Point) -> Point) -> Action {
        let mut f = move |p: Point| {
            let q = f(p);
            Point::new(bounded(q.x), bounded(q.y))
        };
        let mut a = self.clone();
        match &mut a {
            Action::Mobile(m) => match m {
                MobileAction::Click { coordinate } | MobileAction::LongPress { coordinate, .. } => *coordinate = f(*coordinate),
                MobileAction::Swipe { coordinate, coordinate2 } => {
                    *coordinate = f(*coordinate);
                    *coordinate2 = f(*coordinate2);
                }
                _ => {}
            },
            Action::Computer(c) => match c {
                ComputerAction::MouseMove { coordinate } => *coordinate = f(*coordinate),
                ComputerAction::LeftClickDrag { start, coordinate } => {
                    if let Some(s) = start.as_mut() {
                        *s = f(*s);
                    }
                    *coordinate = f(*coordinate);
                }
                ComputerAction::LeftClick { coordinate }
                | ComputerAction::RightClick { coordinate }
                | ComputerAction::MiddleClick { coordinate }
                | ComputerAction::DoubleClick { coordinate }
                | ComputerAction::Scroll { coordinate, .. } => {
                    if let Some(p) = coordinate.as_mut() {
                        *p = f(*p);
                    }
                }
                _ => {}
            },
        }
        a
    }

    /// Express the action's coordinates in `space` for a `screen`-sized screenshot, rounded to
    /// integers half-to-even as Python's `round()` does (what a model sees in a prompt).
    pub fn to_space(&self, screen: Size, space: CoordinateSpace) -> Action {
        self.map_points(|p| {
            let q = space.from_screen(p, screen);
            Point::new(round_half_even(q.x), round_half_even(q.y))
        })
    }

    /// Read the action's coordinates as given in `space` and convert them to screen pixels.
    pub fn from_space(&self, screen: Size, space: CoordinateSpace) -> Action {
        self.map_points(|p| space.to_screen(p, screen))
    }

    /// The tool-call dict as a JSON value: `{"name": ..., "arguments": {"action": ..., ...}}`.
    pub fn to_value(&self) -> Value {
        let mut args = Map::new();
        args.insert("action".into(), Value::String(self.kind().into()));
        let mut put = |k: &str, v: Value| {
            args.insert(k.to_string(), v);
        };
        match self {
            Action::Mobile(m) => match m {
                MobileAction::Key { text } | MobileAction::Type { text } | MobileAction::Open { text } => put("text", json!(text)),
                MobileAction::Click { coordinate } => put("coordinate", point_value(*coordinate)),
                MobileAction::LongPress { coordinate, time } => {
                    put("coordinate", point_value(*coordinate));
                    if let Some(t) = time {
                        put("time", number_value(*t));
                    }
                }
                MobileAction::Swipe { coordinate, coordinate2 } => {
                    put("coordinate", point_value(*coordinate));
                    put("coordinate2", point_value(*coordinate2));
                }
                MobileAction::SystemButton { button } => put("button", json!(button.as_str())),
                MobileAction::Wait { time } => {
                    if let Some(t) = time {
                        put("time", number_value(*t));
                    }
                }
                MobileAction::Terminate { status } => put("status", json!(status.as_str())),
            },
            Action::Computer(c) => match c {
                ComputerAction::Key { keys } => put("keys", json!(keys)),
                ComputerAction::Type { text } => put("text", json!(text)),
                ComputerAction::MouseMove { coordinate } => put("coordinate", point_value(*coordinate)),
                ComputerAction::LeftClickDrag { start, coordinate } => {
                    if let Some(s) = start {
                        put("start_coordinate", point_value(*s));
                    }
                    put("coordinate", point_value(*coordinate))
                }
                ComputerAction::LeftClick { coordinate }
                | ComputerAction::RightClick { coordinate }
                | ComputerAction::MiddleClick { coordinate }
                | ComputerAction::DoubleClick { coordinate } => {
                    if let Some(p) = coordinate {
                        put("coordinate", point_value(*p));
                    }
                }
                ComputerAction::Scroll { pixels, coordinate } => {
                    if let Some(p) = coordinate {
                        put("coordinate", point_value(*p));
                    }
                    put("pixels", number_value(*pixels));
                }
                ComputerAction::Wait { time } => {
                    if let Some(t) = time {
                        put("time", number_value(*t));
                    }
                }
                ComputerAction::Terminate { status } => put("status", json!(status.as_str())),
            },
        }
        let mut top = Map::new();
        top.insert("name".into(), Value::String(self.space().tool_name().into()));
        top.insert("arguments".into(), Value::Object(args));
        Value::Object(top)
    }

    /// The tool-call dict as Python's `json.dumps(..., ensure_ascii=False)` prints it
    /// (`", "` and `": "` separators), the form the prompts quote.
    pub fn to_json_string(&self) -> String {
        python_json_dumps(&self.to_value())
    }

    /// The tool-call dict as Python's `repr()` prints it.
    pub fn to_python_repr(&self) -> String {
        pyliteral::to_python_repr(&self.to_value())
    }

    /// Read an action string as upstream tools do: JSON, or a Python-literal dict, optionally wrapped
    /// in `<tool_call>...</tool_call>`, with the dangling `"` or `;` some logs carry at either end.
    pub fn parse(input: &str) -> Result<Action, ActionParseError> {
        // The whole string first: a `<tool_call>` inside a typed text is text, not a wrapper.
        let value = match literal_value(input) {
            Ok(v) => v,
            Err(e) => match input.find("<tool_call>") {
                Some(start) => {
                    let inner = &input[start + "<tool_call>".len()..];
                    literal_value(inner.find("</tool_call>").map_or(inner, |end| &inner[..end]))?
                }
                None => return Err(e),
            },
        };
        Action::from_value(&value)
    }

    /// Read the tool-call dict from a JSON value.
    pub fn from_value(value: &Value) -> Result<Action, ActionParseError> {
        let obj = value.as_object().ok_or_else(|| field_err("", "expected a dict with `name` and `arguments`"))?;
        let name = obj.get("name").and_then(Value::as_str).ok_or_else(|| field_err("name", "missing or not a string"))?;
        let args = obj.get("arguments").and_then(Value::as_object).ok_or_else(|| field_err("arguments", "missing or not a dict"))?;
        let kind = args.get("action").and_then(Value::as_str).ok_or_else(|| field_err("arguments.action", "missing or not a string"))?;
        let a = Args(args);
        match name {
            "mobile_use" => Ok(Action::Mobile(match kind {
                "key" => MobileAction::Key { text: a.string("text")? },
                "click" => MobileAction::Click { coordinate: a.point("coordinate")? },
                "long_press" => MobileAction::LongPress { coordinate: a.point("coordinate")?, time: a.opt_number("time")? },
                "swipe" => MobileAction::Swipe { coordinate: a.point("coordinate")?, coordinate2: a.point("coordinate2")? },
                "type" => MobileAction::Type { text: a.string("text")? },
                "system_button" => {
                    let b = a.string("button")?;
                    MobileAction::SystemButton {
                        button: SystemButton::parse(&b).ok_or_else(|| field_err("arguments.button", format!("{b:?} is not one of Back, Home, Menu, Enter")))?,
                    }
                }
                "open" => MobileAction::Open { text: a.string("text")? },
                "wait" => MobileAction::Wait { time: a.opt_number("time")? },
                "terminate" => MobileAction::Terminate { status: a.status()? },
                other => return Err(field_err("arguments.action", format!("{other:?} is not a mobile_use action"))),
            })),
            "computer_use" => Ok(Action::Computer(match kind {
                "key" => ComputerAction::Key { keys: a.keys()? },
                "type" => ComputerAction::Type { text: a.string("text")? },
                "mouse_move" => ComputerAction::MouseMove { coordinate: a.point("coordinate")? },
                "left_click" => ComputerAction::LeftClick { coordinate: a.opt_point("coordinate")? },
                "left_click_drag" => ComputerAction::LeftClickDrag { start: a.opt_point("start_coordinate")?, coordinate: a.point("coordinate")? },
                "right_click" => ComputerAction::RightClick { coordinate: a.opt_point("coordinate")? },
                "middle_click" => ComputerAction::MiddleClick { coordinate: a.opt_point("coordinate")? },
                "double_click" => ComputerAction::DoubleClick { coordinate: a.opt_point("coordinate")? },
                "scroll" => ComputerAction::Scroll {
                    pixels: a.opt_number("pixels")?.ok_or_else(|| field_err("arguments.pixels", "missing"))?,
                    coordinate: a.opt_point("coordinate")?,
                },
                "wait" => ComputerAction::Wait { time: a.opt_number("time")? },
                "terminate" => ComputerAction::Terminate { status: a.status()? },
                other => return Err(field_err("arguments.action", format!("{other:?} is not a computer_use action"))),
            })),
            other => Err(field_err("name", format!("{other:?} is neither mobile_use nor computer_use"))),
        }
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_json_string())
    }
}

impl Serialize for Action {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.to_value().serialize(s)
    }
}

impl<'de> Deserialize<'de> for Action {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        match &v {
            Value::String(s) => Action::parse(s),
            _ => Action::from_value(&v),
        }
        .map_err(serde::de::Error::custom)
    }
}

/// The `mobile_use` function definition, as the Qwen2.5-VL mobile agent declares it and OS-Oracle's
/// critic prompt quotes it (this exact pretty-printing; `{W}x{H}` is the screen resolution).
const MOBILE_USE_SPEC: &str = r#"{
  "type": "function",
  "function": {
    "name_for_human": "mobile_use",
    "name": "mobile_use",
    "description": "Use a touchscreen to interact with a mobile device, and take screenshots.\n* This is an interface to a mobile device with touchscreen. You can perform actions like clicking, typing, swiping, etc.\n* Some applications may take time to start or process actions, so you may need to wait and take successive screenshots to see the results of your actions.\n* The screen's resolution is {W}x{H}.\n* Make sure to click any buttons, links, icons, etc with the cursor tip in the center of the element. Don't click boxes on their edges.", 
    "parameters": {
      "properties": {
        "action": {
          "description": "The action to perform. The available actions are:\n* `key`: Perform a key event on the mobile device.\n    - This supports adb's `keyevent` syntax.\n    - Examples: \"volume_up\", \"volume_down\", \"power\", \"camera\", \"clear\".\n* `click`: Click the point on the screen with coordinate (x, y).\n* `long_press`: Press the point on the screen with coordinate (x, y) for specified seconds.\n* `swipe`: Swipe from the starting point with coordinate (x, y) to the end point with coordinates2 (x2, y2).\n* `type`: Input the specified text into the activated input box.\n* `system_button`: Press the system button.\n* `open`: Open an app on the device.\n* `wait`: Wait specified seconds for the change to happen.\n* `terminate`: Terminate the current task and report its completion status.",
          "enum": ["key", "click", "long_press", "swipe", "type", "system_button", "open", "wait", "terminate"],
          "type": "string"
        },
        "coordinate": {
          "description": "(x, y): The x (pixels from the left edge) and y (pixels from the top edge) coordinates to move the mouse to. Required only by `action=click`, `action=long_press`, and `action=swipe`.",
          "type": "array"
        },
        "coordinate2": {
          "description": "(x, y): The x (pixels from the left edge) and y (pixels from the top edge) coordinates to move the mouse to. Required only by `action=swipe`.",
          "type": "array"
        },
        "text": {
          "description": "Required only by `action=key`, `action=type`, and `action=open`.",
          "type": "string"
        },
        "time": {
          "description": "The seconds to wait. Required only by `action=long_press` and `action=wait`.",
          "type": "number"
        },
        "button": {
          "description": "Back means returning to the previous interface, Home means returning to the desktop, Menu means opening the application background menu, and Enter means pressing the enter. Required only by `action=system_button`",
          "enum": ["Back", "Home", "Menu", "Enter"],
          "type": "string"
        },
        "status": {
          "description": "The status of the task. Required only by `action=terminate`.",
          "type": "string",
          "enum": ["success", "failure"]
        }
      },
      "required": ["action"],
      "type": "object"
    },
    "args_format": "Format the arguments as a JSON object."
  }
}
"#;

/// The `computer_use` function definition, likewise.
const COMPUTER_USE_SPEC: &str = r#"{
  "type": "function",
  "function": {
    "name_for_human": "computer_use",
    "name": "computer_use",
    "description": "Use a mouse and keyboard to interact with a computer, and take screenshots.\n* This is an interface to a desktop GUI. You do not have access to a terminal or applications menu. You must click on desktop icons to start applications.\n* Some applications may take time to start or process actions, so you may need to wait and take successive screenshots to see the results of your actions.\n* The screen's resolution is {W}x{H}.\n* Whenever you intend to move the cursor to click on an element like an icon, you should consult a screenshot to determine the coordinates of the element before moving the cursor.\n* If you tried clicking on a program or link but it failed to load, even after waiting, try adjusting your cursor position so that the tip of the cursor visually falls on the element that you want to click.\n* Make sure to click any buttons, links, icons, etc with the cursor tip in the center of the element. Don't click boxes on their edges.",
    "parameters": {
      "properties": {
        "action": {
          "description": "The action to perform. The available actions are:\n* `key`: Performs key down presses on the arguments passed in order, then performs key releases in reverse order.\n* `type`: Type a string of text on the keyboard.\n* `mouse_move`: Move the cursor to a specified (x, y) pixel coordinate on the screen.\n* `left_click`: Click the left mouse button at a specified (x, y) pixel coordinate on the screen.\n* `left_click_drag`: Click and drag the cursor to a specified (x, y) pixel coordinate on the screen.\n* `right_click`: Click the right mouse button at a specified (x, y) pixel coordinate on the screen.\n* `middle_click`: Click the middle mouse button at a specified (x, y) pixel coordinate on the screen.\n* `double_click`: Double-click the left mouse button at a specified (x, y) pixel coordinate on the screen.\n* `scroll`: Performs a scroll of the mouse scroll wheel. Positive values scroll up, negative values scroll down.\n* `wait`: Wait specified seconds for the change to happen.\n* `terminate`: Terminate the current task and report its completion status.",
          "enum": ["key", "type", "mouse_move", "left_click", "left_click_drag", "right_click", "middle_click", "double_click", "scroll", "wait", "terminate"],
          "type": "string"
        },
        "keys": {
          "description": "Required only by `action=key`.",
          "type": "array"
        },
        "text": {
          "description": "Required only by `action=type`.",
          "type": "string"
        },
        "coordinate": {
          "description": "(x, y): The x (pixels from the left edge) and y (pixels from the top edge) coordinates to interact with. Required for pointer actions like `left_click`, `mouse_move`, `left_click_drag`, etc.",
          "type": "array"
        },
        "pixels": {
          "description": "The amount of scrolling to perform. Positive values scroll up, negative values scroll down. Required only by `action=scroll`.",
          "type": "number"
        },
        "time": {
          "description": "The seconds to wait. Required only by `action=wait`.",
          "type": "number"
        },
        "status": {
          "description": "The status of the task. Required only by `action=terminate`.",
          "type": "string",
          "enum": ["success", "failure"]
        }
      },
      "required": ["action"],
      "type": "object"
    },
    "args_format": "Format the arguments as a JSON object."
  }
}
"#;

/// The function definition of `space` for a `resolution`-sized screen, as text.
pub fn tool_spec(space: ActionSpace, resolution: Size) -> String {
    let template = match space {
        ActionSpace::MobileUse => MOBILE_USE_SPEC,
        ActionSpace::ComputerUse => COMPUTER_USE_SPEC,
    };
    template.replace("{W}x{H}", &format!("{}x{}", resolution.width, resolution.height))
}

/// The function definition of `space` as JSON (for a tools block in a system prompt).
pub fn tool_definition(space: ActionSpace, resolution: Size) -> Value {
    // The templates are valid JSON (checked by a test), so this never yields Null in practice.
    serde_json::from_str(&tool_spec(space, resolution)).unwrap_or(Value::Null)
}

/// A JSON or Python-literal value, without the dangling `"` or `;` some logs carry at either end.
fn literal_value(s: &str) -> Result<Value, ActionParseError> {
    let s = s.trim().trim_matches(|c| c == ';' || c == '"').trim();
    match serde_json::from_str::<Value>(s) {
        Ok(v) => Ok(v),
        Err(json_err) => pyliteral::parse(s).map_err(|py_err| ActionParseError::Syntax(format!("json: {json_err}; python: {py_err}"))),
    }
}

struct Args<'a>(&'a Map<String, Value>);

impl Args<'_> {
    fn string(&self, k: &str) -> Result<String, ActionParseError> {
        match self.0.get(k) {
            Some(Value::String(s)) => Ok(s.clone()),
            Some(_) => Err(field_err(&format!("arguments.{k}"), "not a string")),
            None => Err(field_err(&format!("arguments.{k}"), "missing")),
        }
    }

    fn opt_number(&self, k: &str) -> Result<Option<f64>, ActionParseError> {
        match self.0.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => number_of(v).map(Some).map_err(|m| field_err(&format!("arguments.{k}"), m)),
        }
    }

    fn opt_point(&self, k: &str) -> Result<Option<Point>, ActionParseError> {
        match self.0.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => point_of(v).map(Some).map_err(|m| field_err(&format!("arguments.{k}"), m)),
        }
    }

    fn point(&self, k: &str) -> Result<Point, ActionParseError> {
        self.opt_point(k)?.ok_or_else(|| field_err(&format!("arguments.{k}"), "missing"))
    }

    fn keys(&self) -> Result<Vec<String>, ActionParseError> {
        match self.0.get("keys") {
            Some(Value::Array(items)) => {
                items.iter().map(|v| v.as_str().map(str::to_string).ok_or_else(|| field_err("arguments.keys", "items must be strings"))).collect()
            }
            // Some models put a single key or a "ctrl+c" combination in a string.
            Some(Value::String(s)) => Ok(s.split('+').map(|k| k.trim().to_string()).filter(|k| !k.is_empty()).collect()),
            Some(_) => Err(field_err("arguments.keys", "expected a list of key names")),
            None => Err(field_err("arguments.keys", "missing")),
        }
    }

    fn status(&self) -> Result<TerminateStatus, ActionParseError> {
        let s = self.string("status")?;
        match s.to_ascii_lowercase().as_str() {
            "success" => Ok(TerminateStatus::Success),
            "failure" | "fail" | "failed" => Ok(TerminateStatus::Failure),
            _ => Err(field_err("arguments.status", format!("{s:?} is neither success nor failure"))),
        }
    }
}

/// The largest magnitude an action's number may have: far beyond any screen, scroll or wait, and
/// well inside what JSON round-trips exactly.
pub const MAX_ACTION_NUMBER: f64 = 1e9;

/// A number argument (models also write them as strings). NaN and infinities — which JSON cannot
/// hold, so they would reach the journal as `null` — and absurd magnitudes are refused.
fn number_of(v: &Value) -> Result<f64, &'static str> {
    let x = match v {
        Value::Number(n) => n.as_f64().ok_or("not a number")?,
        Value::String(s) => s.trim().parse::<f64>().map_err(|_| "not a number")?,
        _ => return Err("not a number"),
    };
    if !x.is_finite() {
        return Err("not a finite number");
    }
    if x.abs() > MAX_ACTION_NUMBER {
        return Err("a number beyond any screen (|x| > 1e9)");
    }
    Ok(x)
}

/// `x` held within ±[`MAX_ACTION_NUMBER`]; a NaN (only a conversion through an empty screen can
/// make one) becomes 0 rather than a value JSON cannot hold.
fn bounded(x: f64) -> f64 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(-MAX_ACTION_NUMBER, MAX_ACTION_NUMBER)
    }
}

fn point_of(v: &Value) -> Result<Point, &'static str> {
    match v.as_array().map(Vec::as_slice) {
        Some([x, y]) => Ok(Point::new(number_of(x)?, number_of(y)?)),
        _ => Err("expected [x, y] numbers"),
    }
}

/// A number as JSON: an integer when it is integral (`[462, 1030]`, not `[462.0, 1030.0]`).
pub fn number_value(x: f64) -> Value {
    if x.fract() == 0.0 && x.abs() < 9.0e15 {
        Value::Number(Number::from(x as i64))
    } else {
        Number::from_f64(x).map(Value::Number).unwrap_or(Value::Null)
    }
}

fn point_value(p: Point) -> Value {
    Value::Array(vec![number_value(p.x), number_value(p.y)])
}

/// Serialise a JSON value as Python's `json.dumps(value, ensure_ascii=False)` does.
pub fn python_json_dumps(v: &Value) -> String {
    let mut out = Vec::new();
    let mut ser = serde_json::Serializer::with_formatter(&mut out, PythonFormatter);
    // Writing into a Vec cannot fail and every Value is serialisable.
    if v.serialize(&mut ser).is_err() {
        return String::new();
    }
    String::from_utf8(out).unwrap_or_default()
}

struct PythonFormatter;

impl serde_json::ser::Formatter for PythonFormatter {
    fn begin_array_value<W: ?Sized + std::io::Write>(&mut self, w: &mut W, first: bool) -> std::io::Result<()> {
        if first {
            Ok(())
        } else {
            w.write_all(b", ")
        }
    }

    fn begin_object_key<W: ?Sized + std::io::Write>(&mut self, w: &mut W, first: bool) -> std::io::Result<()> {
        if first {
            Ok(())
        } else {
            w.write_all(b", ")
        }
    }

    fn begin_object_value<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        w.write_all(b": ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_round_trip(s: &str) {
        let a = Action::parse(s).unwrap_or_else(|e| panic!("{s}: {e}"));
        assert_eq!(a.to_json_string(), s, "json form");
        assert_eq!(Action::parse(&a.to_python_repr()).unwrap(), a, "python form");
        let via_serde: Action = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        assert_eq!(via_serde, a, "serde");
    }

    #[test]
    fn every_mobile_action_round_trips() {
        for s in [
            r#"{"name": "mobile_use", "arguments": {"action": "key", "text": "volume_up"}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [462, 1030]}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "long_press", "coordinate": [10, 20], "time": 2}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "swipe", "coordinate": [540, 1800], "coordinate2": [540, 600]}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "type", "text": "Café \"ok\""}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "system_button", "button": "Back"}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "open", "text": "Contacts"}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "wait", "time": 1.5}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "terminate", "status": "success"}}"#,
        ] {
            check_round_trip(s);
        }
    }

    #[test]
    fn every_computer_action_round_trips() {
        for s in [
            r#"{"name": "computer_use", "arguments": {"action": "key", "keys": ["ctrl", "s"]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "type", "text": "hello"}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "mouse_move", "coordinate": [1, 2]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [298, 379]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "left_click"}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "left_click_drag", "coordinate": [5, 6]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "left_click_drag", "start_coordinate": [1, 2], "coordinate": [5, 6]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "right_click", "coordinate": [7, 8]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "middle_click", "coordinate": [7, 8]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "double_click", "coordinate": [9.5, 8]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "scroll", "coordinate": [100, 200], "pixels": -500}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "wait", "time": 2}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "terminate", "status": "failure"}}"#,
        ] {
            check_round_trip(s);
        }
    }

    #[test]
    fn reads_python_literals_and_log_noise() {
        let want = Action::Mobile(MobileAction::Click { coordinate: Point::new(462.0, 1030.0) });
        for s in [
            "{'name': 'mobile_use', 'arguments': {'action': 'click', 'coordinate': [462, 1030]}}",
            "\"{'name': 'mobile_use', 'arguments': {'action': 'click', 'coordinate': [462, 1030]}}\";",
            "<tool_call>\n{\"name\": \"mobile_use\", \"arguments\": {\"action\": \"click\", \"coordinate\": [462, 1030]}}\n</tool_call>",
            "{'name': 'mobile_use', 'arguments': {'action': 'click', 'coordinate': (462.0, 1030.0)}}",
        ] {
            assert_eq!(Action::parse(s).unwrap(), want, "{s}");
        }
    }

    #[test]
    fn non_finite_and_absurd_numbers_are_refused() {
        for bad in [
            r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": ["nan", 5]}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [1, "inf"]}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [1e400, 1]}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [1e12, 1]}}"#,
            r#"{"name": "computer_use", "arguments": {"action": "scroll", "pixels": "-infinity"}}"#,
            r#"{"name": "mobile_use", "arguments": {"action": "wait", "time": "NaN"}}"#,
        ] {
            let e = Action::parse(bad).expect_err(bad);
            // 1e400 is refused by the JSON and Python readers themselves; the rest name the field.
            assert!(e.to_string().contains("arguments.") || bad.contains("1e400"), "{bad}: {e}");
        }
        let ok = Action::parse(r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": ["12.5", 7]}}"#).unwrap();
        assert_eq!(ok.point(), Some(Point::new(12.5, 7.0)));
        // Found by the fuzz harness: a legal but absurd coordinate scaled to the screen left the
        // range the reader accepts, so the journal could not be read back. Conversions saturate.
        let far = Action::parse(r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [1, 1e9]}}"#).unwrap();
        let screen = far.from_space(Size::new(1080, 2400), CoordinateSpace::Resized { size: Size::new(1092, 2100) });
        assert_eq!(Action::parse(&screen.to_json_string()).unwrap(), screen);
    }

    #[test]
    fn errors_name_the_field() {
        let check = |s: &str, field: &str| match Action::parse(s) {
            Err(ActionParseError::Field { field: f, .. }) => assert_eq!(f, field, "{s}"),
            other => panic!("{s}: {other:?}"),
        };
        check(r#"{"name": "mobile_use", "arguments": {"action": "click"}}"#, "arguments.coordinate");
        check(r#"{"name": "mobile_use", "arguments": {"action": "fly"}}"#, "arguments.action");
        check(r#"{"name": "desk", "arguments": {"action": "click"}}"#, "name");
        check(r#"{"name": "mobile_use", "arguments": {"action": "system_button", "button": "Up"}}"#, "arguments.button");
        check(r#"{"name": "computer_use", "arguments": {"action": "scroll"}}"#, "arguments.pixels");
        assert!(matches!(Action::parse("click(1, 2)"), Err(ActionParseError::Syntax(_))));
    }

    #[test]
    fn tool_definitions_are_json() {
        for space in [ActionSpace::MobileUse, ActionSpace::ComputerUse] {
            let d = tool_definition(space, Size::new(924, 2100));
            assert_eq!(d["function"]["name"], space.tool_name());
            assert!(d["function"]["description"].as_str().unwrap().contains("resolution is 924x2100"));
        }
    }

    #[test]
    fn converts_between_spaces() {
        let screen = Size::new(1080, 2400);
        let resized = CoordinateSpace::Resized { size: Size::new(924, 2100) };
        let a = Action::parse(r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [462, 1050]}}"#).unwrap();
        let on_screen = a.from_space(screen, resized);
        assert_eq!(on_screen.point(), Some(Point::new(540.0, 1200.0)));
        assert_eq!(on_screen.to_space(screen, resized), a);
        assert_eq!(
            on_screen.to_space(screen, CoordinateSpace::Normalized1000).to_json_string(),
            r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [500, 500]}}"#
        );
    }
}
