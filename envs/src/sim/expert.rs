//! The expert policy's vocabulary, and step labels derived from it.
//!
//! A task's plan looks at the world and returns a [`Move`]: the next correct action plus every
//! action that would be equally acceptable ([`Accept`]), e.g. a tap anywhere inside the target's
//! visible bounds, a scroll of any length in the right direction, any of the harmless buttons of an
//! interruption. A proposed action is *acceptable* when it matches one of them — the rule
//! AgentNetBench and GUI-Critic-R1 use for clicks (inside the element's box, not an exact point).
//!
//! Unacceptable actions get the paper's error type from the situation (OS-Oracle §3.2):
//! MTT when terminating early or acting once the task is done; IESR when the state needed recovery;
//! OF for typing with no focused field, scrolling at a boundary or repeating a click that toggled
//! or changed nothing; IEL for any other press that misses its element.

use harness::{Action, ComputerAction, ErrorType, ExpertHint, HintContext, MobileAction, Platform, Point, StepLabel, SystemButton, TerminateStatus};

use super::ui::Widget;
use super::world::{normalise_key, AppId, DialogKind, Screen, World};

/// Which kind of press.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PressKind {
    Click,
    Long,
    Right,
    Double,
}

/// An acceptable action, described by its effect rather than its exact coordinates.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Accept {
    Press { widget: String, kind: PressKind },
    Type(String),
    Scroll { container: String, down: bool },
    Back,
    Enter,
    Keys(Vec<String>),
    Open(AppId),
    Terminate(TerminateStatus),
    Drag { from: String, to: String },
    MoveTo(String),
}

/// The expert's next step.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Move {
    pub action: Action,
    pub accept: Vec<Accept>,
    pub target: Option<String>,
    pub pending_text: Option<String>,
    pub context: HintContext,
    /// Why, in words (becomes the label's reason).
    pub note: String,
}

impl Move {
    pub(crate) fn hint(&self) -> ExpertHint {
        ExpertHint { action: self.action.clone(), target: self.target.clone(), pending_text: self.pending_text.clone(), context: self.context }
    }

    pub(crate) fn recovery(mut self) -> Move {
        self.context = HintContext::Recovery;
        self
    }

    pub(crate) fn also(mut self, a: Accept) -> Move {
        self.accept.push(a);
        self
    }
}

fn press_action(platform: Platform, p: Point, kind: PressKind) -> Action {
    match platform {
        Platform::Mobile => match kind {
            PressKind::Long => Action::Mobile(MobileAction::LongPress { coordinate: p, time: Some(1.0) }),
            _ => Action::Mobile(MobileAction::Click { coordinate: p }),
        },
        _ => Action::Computer(match kind {
            PressKind::Click | PressKind::Long => ComputerAction::LeftClick { coordinate: Some(p) },
            PressKind::Right => ComputerAction::RightClick { coordinate: Some(p) },
            PressKind::Double => ComputerAction::DoubleClick { coordinate: Some(p) },
        }),
    }
}

/// The point an expert presses: the centre of the visible part, snapped to whole pixels; when
/// something covers the centre (a floating button), the nearest uncovered point of a grid over
/// the widget.
fn aim_at(world: &World, w: &Widget) -> Point {
    let r = w.visible_rect();
    let c = r.center();
    let centre = Point::new(c.x.floor(), c.y.floor());
    let hits = |p: Point| world.view().hit(p).is_some_and(|h| h.id == w.id);
    if hits(centre) {
        return centre;
    }
    let mut best: Option<(f64, Point)> = None;
    for i in 1..8 {
        for j in 1..4 {
            let p = Point::new(
                (f64::from(r.left) + f64::from(r.width()) * f64::from(i) / 8.0).floor(),
                (f64::from(r.top) + f64::from(r.height()) * f64::from(j) / 4.0).floor(),
            );
            if hits(p) && best.is_none_or(|(d, _)| p.distance(centre) < d) {
                best = Some((p.distance(centre), p));
            }
        }
    }
    best.map(|(_, p)| p).unwrap_or(centre)
}

/// Press widget `id`, scrolling it into view first if needed. `None` when it is not on screen at all.
pub(crate) fn press(w: &World, id: &str, kind: PressKind, note: &str) -> Option<Move> {
    let widget = w.view().get(id)?;
    if widget.visible_fraction() < 0.6 {
        if let Some(container) = &widget.container {
            return scroll_into_view(w, container, widget);
        }
        return None;
    }
    let p = aim_at(w, widget);
    Some(Move {
        action: press_action(w.platform, p, kind),
        accept: vec![Accept::Press { widget: id.to_string(), kind }],
        target: Some(id.to_string()),
        pending_text: None,
        context: HintContext::Progress,
        note: note.to_string(),
    })
}

/// Tap/click widget `id`; panics in tests if the widget is missing (a plan bug), else waits.
pub(crate) fn tap(w: &World, id: &str, note: &str) -> Move {
    press(w, id, PressKind::Click, note).unwrap_or_else(|| missing(w, id))
}

/// What the expert does when a widget it expects is not on screen: go back (the state is wrong).
fn missing(w: &World, id: &str) -> Move {
    back(w, &format!("expected `{id}` on this screen; go back"))
}

/// Scroll the container towards `target`.
fn scroll_into_view(w: &World, container: &str, target: &Widget) -> Option<Move> {
    let area = w.view().get(container)?;
    let info = area.scroll?;
    let down = target.rect.top >= info.viewport.top + info.viewport.height() / 2;
    Some(scroll(w, container, down, &format!("scroll to reveal `{}`", target.id)))
}

/// Scroll `container` one page down or up.
pub(crate) fn scroll(w: &World, container: &str, down: bool, note: &str) -> Move {
    let vp = w.view().get(container).and_then(|a| a.scroll).map(|s| s.viewport);
    let vp = vp.unwrap_or(w.layout().content);
    let cx = f64::from(vp.left + vp.width() / 2);
    let action = match w.platform {
        Platform::Mobile => {
            let (hi, lo) = (f64::from(vp.top) + f64::from(vp.height()) * 0.78, f64::from(vp.top) + f64::from(vp.height()) * 0.22);
            let (from, to) = if down { (hi, lo) } else { (lo, hi) };
            Action::Mobile(MobileAction::Swipe { coordinate: Point::new(cx, from.round()), coordinate2: Point::new(cx, to.round()) })
        }
        _ => Action::Computer(ComputerAction::Scroll {
            pixels: if down { -5.0 } else { 5.0 },
            coordinate: Some(Point::new(cx, f64::from(vp.top + vp.height() / 2))),
        }),
    };
    Move {
        action,
        accept: vec![Accept::Scroll { container: container.to_string(), down }],
        target: Some(container.to_string()),
        pending_text: None,
        context: HintContext::Progress,
        note: note.to_string(),
    }
}

/// Make field `id` hold `text`: focus it, clear it if it holds something else, type. `None` when it
/// already holds `text`.
pub(crate) fn fill(w: &World, id: &str, text: &str) -> Option<Move> {
    let value = w.field(id);
    if value == text {
        return None;
    }
    let focused = w.focus.as_deref() == Some(id);
    if !focused {
        let mut m = press(w, id, PressKind::Click, &format!("focus `{id}` before typing"))?;
        if m.target.as_deref() == Some(id) {
            m.pending_text = Some(text.to_string());
        }
        return Some(m);
    }
    if w.select_all || value.is_empty() {
        let typed = text.to_string();
        return Some(type_text(w, &typed, &format!("type into `{id}`")));
    }
    if let Some(rest) = text.strip_prefix(value) {
        return Some(type_text(w, rest, &format!("finish typing into `{id}`")));
    }
    // Wrong content: clear it first.
    match w.platform {
        Platform::Mobile => {
            let clear = format!("{id}.clear");
            Some(press(w, &clear, PressKind::Click, &format!("clear `{id}`")).unwrap_or_else(|| missing(w, &clear)))
        }
        _ => Some(keys(w, &["ctrl", "a"], &format!("select the text of `{id}` to replace it"))),
    }
}

pub(crate) fn type_text(w: &World, text: &str, note: &str) -> Move {
    let action = match w.platform {
        Platform::Mobile => Action::Mobile(MobileAction::Type { text: text.to_string() }),
        _ => Action::Computer(ComputerAction::Type { text: text.to_string() }),
    };
    Move {
        action,
        accept: vec![Accept::Type(text.to_string())],
        target: w.focus.clone(),
        pending_text: None,
        context: HintContext::Progress,
        note: note.into(),
    }
}

pub(crate) fn keys(w: &World, ks: &[&str], note: &str) -> Move {
    let ks: Vec<String> = ks.iter().map(|k| k.to_string()).collect();
    let action = match w.platform {
        Platform::Mobile => Action::Mobile(MobileAction::Key { text: ks.join("+") }),
        _ => Action::Computer(ComputerAction::Key { keys: ks.clone() }),
    };
    Move { action, accept: vec![Accept::Keys(ks)], target: None, pending_text: None, context: HintContext::Progress, note: note.into() }
}

pub(crate) fn enter(w: &World, note: &str) -> Move {
    let action = match w.platform {
        Platform::Mobile => Action::Mobile(MobileAction::SystemButton { button: SystemButton::Enter }),
        _ => Action::Computer(ComputerAction::Key { keys: vec!["enter".into()] }),
    };
    Move { action, accept: vec![Accept::Enter], target: w.focus.clone(), pending_text: None, context: HintContext::Progress, note: note.into() }
}

/// Go back: the system Back button on the phone, Escape for dialogs on computers, the browser's
/// back button on the web.
pub(crate) fn back(w: &World, note: &str) -> Move {
    let action = match w.platform {
        Platform::Mobile => Action::Mobile(MobileAction::SystemButton { button: SystemButton::Back }),
        Platform::Web if w.dialog.is_none() => match w.view().get("browser.back").filter(|b| b.enabled) {
            Some(b) => Action::Computer(ComputerAction::LeftClick { coordinate: Some(aim_at(w, b)) }),
            None => Action::Computer(ComputerAction::Key { keys: vec!["escape".into()] }),
        },
        _ => Action::Computer(ComputerAction::Key { keys: vec!["escape".into()] }),
    };
    Move { action, accept: vec![Accept::Back], target: None, pending_text: None, context: HintContext::Recovery, note: note.into() }
}

pub(crate) fn open(w: &World, app: AppId) -> Move {
    let (action, target) = match w.platform {
        Platform::Mobile => (Action::Mobile(MobileAction::Open { text: app.name().to_string() }), None),
        _ => {
            let id = format!("dock.{}", app.slug());
            match w.view().get(&id) {
                Some(icon) => (press_action(w.platform, aim_at(w, icon), PressKind::Click), Some(id)),
                None => (Action::Computer(ComputerAction::Key { keys: vec!["escape".into()] }), None),
            }
        }
    };
    Move { action, accept: vec![Accept::Open(app)], target, pending_text: None, context: HintContext::Progress, note: format!("open {}", app.name()) }
}

/// Drag widget `from` onto `to` (desktop): move there first, then drag.
pub(crate) fn drag(w: &World, from: &str, to: &str, note: &str) -> Option<Move> {
    let src = w.view().get(from)?;
    if src.visible_fraction() < 0.6 {
        return press(w, from, PressKind::Click, note);
    }
    let dst = w.view().get(to)?;
    let on_source = w.view().hit(w.cursor).is_some_and(|h| h.id == from);
    if !on_source {
        return Some(Move {
            action: Action::Computer(ComputerAction::MouseMove { coordinate: aim_at(w, src) }),
            accept: vec![Accept::MoveTo(from.to_string())],
            target: Some(from.to_string()),
            pending_text: None,
            context: HintContext::Progress,
            note: format!("move the pointer onto `{from}` to drag it"),
        });
    }
    Some(Move {
        action: Action::Computer(ComputerAction::LeftClickDrag { start: None, coordinate: aim_at(w, dst) }),
        accept: vec![Accept::Drag { from: from.to_string(), to: to.to_string() }],
        target: Some(to.to_string()),
        pending_text: None,
        context: HintContext::Progress,
        note: note.into(),
    })
}

pub(crate) fn terminate(platform: Platform) -> Move {
    let action = match platform {
        Platform::Mobile => Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Success }),
        _ => Action::Computer(ComputerAction::Terminate { status: TerminateStatus::Success }),
    };
    Move {
        action,
        accept: vec![Accept::Terminate(TerminateStatus::Success)],
        target: None,
        pending_text: None,
        context: HintContext::Completion,
        note: "the task is complete: terminate".into(),
    }
}

/// The generic recovery moves that come before any task's plan: dismiss an interruption, leave a
/// detour screen.
pub(crate) fn recovery(w: &World) -> Option<Move> {
    if let Some(d) = &w.dialog {
        if d.kind == DialogKind::Interrupt {
            let safe: Vec<&super::world::DialogButton> = d.buttons.iter().filter(|b| b.safe).collect();
            let first = safe.first()?;
            let id = format!("{}.{}", d.id, first.id);
            let mut m = press(w, &id, PressKind::Click, &format!("dismiss the unexpected “{}” dialog", d.title))?.recovery();
            for b in safe.iter().skip(1) {
                m = m.also(Accept::Press { widget: format!("{}.{}", d.id, b.id), kind: PressKind::Click });
            }
            if d.cancelable {
                m = m.also(Accept::Back);
            }
            return Some(m);
        }
    }
    if let Screen::Detour { title, .. } = w.screen() {
        let note = format!("leave the unexpected “{title}” screen");
        let close = press(w, "detour.close", PressKind::Click, &note);
        return Some(match w.platform {
            Platform::Mobile => back(w, &note).also(Accept::Press { widget: "detour.close".into(), kind: PressKind::Click }),
            _ => close.map(|m| m.recovery().also(Accept::Back)).unwrap_or_else(|| back(w, &note)),
        });
    }
    None
}

// ---------------------------------------------------------------------------------------------
// Labels

fn press_kind(a: &Action) -> Option<PressKind> {
    match a {
        Action::Mobile(MobileAction::Click { .. }) => Some(PressKind::Click),
        Action::Mobile(MobileAction::LongPress { .. }) => Some(PressKind::Long),
        Action::Computer(ComputerAction::LeftClick { .. }) => Some(PressKind::Click),
        Action::Computer(ComputerAction::DoubleClick { .. }) => Some(PressKind::Double),
        Action::Computer(ComputerAction::RightClick { .. }) => Some(PressKind::Right),
        _ => None,
    }
}

fn press_point(w: &World, a: &Action) -> Option<Point> {
    match a {
        Action::Computer(ComputerAction::LeftClick { coordinate } | ComputerAction::DoubleClick { coordinate } | ComputerAction::RightClick { coordinate }) => {
            Some(coordinate.unwrap_or(w.cursor))
        }
        _ => a.point(),
    }
}

fn hit_id(w: &World, p: Point) -> Option<String> {
    w.view().hit(p).map(|h| h.id.clone())
}

fn is_back(w: &World, a: &Action) -> bool {
    match a {
        Action::Mobile(MobileAction::SystemButton { button: SystemButton::Back }) => true,
        Action::Mobile(MobileAction::Key { text }) => normalise_key(text) == "back",
        Action::Mobile(MobileAction::Click { coordinate }) => hit_id(w, *coordinate).as_deref() == Some("nav.back"),
        Action::Computer(ComputerAction::Key { keys }) => {
            let k: Vec<String> = keys.iter().map(|k| normalise_key(k)).collect();
            k == ["escape"] || (w.platform == Platform::Web && k == ["alt", "left"])
        }
        Action::Computer(ComputerAction::LeftClick { coordinate }) => hit_id(w, coordinate.unwrap_or(w.cursor)).as_deref() == Some("browser.back"),
        _ => false,
    }
}

/// The scroll an action performs: (container under the pointer, down?).
fn scroll_of(w: &World, a: &Action) -> Option<(Option<String>, bool)> {
    let (p, down) = match a {
        Action::Mobile(MobileAction::Swipe { coordinate, coordinate2 }) => {
            let dy = coordinate.y - coordinate2.y;
            if dy.abs() < 10.0 {
                return None;
            }
            (*coordinate, dy > 0.0)
        }
        Action::Computer(ComputerAction::Scroll { pixels, coordinate }) => {
            if *pixels == 0.0 {
                return None;
            }
            (coordinate.unwrap_or(w.cursor), *pixels < 0.0)
        }
        _ => return None,
    };
    Some((w.view().scroll_area_at(p).map(|s| s.id.clone()), down))
}

pub(crate) fn matches(w: &World, accept: &Accept, a: &Action) -> bool {
    match accept {
        Accept::Press { widget, kind } => press_kind(a) == Some(*kind) && press_point(w, a).and_then(|p| hit_id(w, p)).as_deref() == Some(widget.as_str()),
        Accept::Type(text) => a.typed_text().is_some_and(|t| t == text || t.strip_suffix('\n') == Some(text)),
        Accept::Scroll { container, down } => scroll_of(w, a).is_some_and(|(c, d)| c.as_deref() == Some(container) && d == *down),
        Accept::Back => is_back(w, a),
        Accept::Enter => match a {
            Action::Mobile(MobileAction::SystemButton { button: SystemButton::Enter }) => true,
            Action::Mobile(MobileAction::Key { text }) => normalise_key(text) == "enter",
            Action::Computer(ComputerAction::Key { keys }) => keys.len() == 1 && normalise_key(&keys[0]) == "enter",
            _ => false,
        },
        Accept::Keys(ks) => match a {
            Action::Computer(ComputerAction::Key { keys }) => keys.iter().map(|k| normalise_key(k)).collect::<Vec<_>>() == *ks,
            Action::Mobile(MobileAction::Key { text }) => normalise_key(text) == ks.join("+"),
            _ => false,
        },
        Accept::Open(app) => match a {
            Action::Mobile(MobileAction::Open { text }) => text.trim().eq_ignore_ascii_case(app.name()),
            _ => {
                press_kind(a).is_some_and(|k| k != PressKind::Right)
                    && press_point(w, a)
                        .and_then(|p| hit_id(w, p))
                        .is_some_and(|id| id == format!("home.{}", app.slug()) || id == format!("dock.{}", app.slug()))
            }
        },
        Accept::Terminate(s) => a.terminate_status() == Some(*s),
        Accept::Drag { from, to } => match a {
            Action::Computer(ComputerAction::LeftClickDrag { start, coordinate }) => {
                hit_id(w, start.unwrap_or(w.cursor)).as_deref() == Some(from.as_str()) && hit_id(w, *coordinate).as_deref() == Some(to.as_str())
            }
            _ => false,
        },
        Accept::MoveTo(id) => match a {
            Action::Computer(ComputerAction::MouseMove { coordinate }) => hit_id(w, *coordinate).as_deref() == Some(id.as_str()),
            _ => false,
        },
    }
}

/// Label `action` in `world`, where the expert would make `mv`.
pub(crate) fn label(w: &World, mv: &Move, action: &Action) -> StepLabel {
    if mv.accept.iter().any(|acc| matches(w, acc, action)) {
        return StepLabel { acceptable: true, error: None, reason: format!("matches the expert's step: {}", mv.note) };
    }
    let bad = |e: Option<ErrorType>, why: String| StepLabel { acceptable: false, error: e, reason: why };
    if let Some(status) = action.terminate_status() {
        return match (mv.context, status) {
            (harness::HintContext::Completion, _) => bad(Some(ErrorType::MistimedTermination), "terminates with the wrong status".into()),
            _ => bad(Some(ErrorType::MistimedTermination), format!("terminates before the task is done; the expert would {}", mv.note)),
        };
    }
    match mv.context {
        harness::HintContext::Completion => return bad(Some(ErrorType::MistimedTermination), "acts after the task is complete instead of terminating".into()),
        harness::HintContext::Recovery => return bad(Some(ErrorType::ErrorStateRecovery), format!("does not recover; the expert would {}", mv.note)),
        harness::HintContext::Progress => {}
    }
    if action.typed_text().is_some() {
        return match w.view().focused_field() {
            None => bad(Some(ErrorType::OperationFailure), "types while no input field is focused: the text goes nowhere".into()),
            Some(f) => bad(None, format!("types the wrong text into `{}`", f.id)),
        };
    }
    if let Some((container, down)) = scroll_of(w, action) {
        let Some(c) = container else {
            return bad(Some(ErrorType::OperationFailure), "scrolls where nothing can scroll".into());
        };
        let at_boundary = w.view().get(&c).and_then(|a| a.scroll).is_some_and(|s| if down { s.offset >= s.max } else { s.offset <= 0 });
        if at_boundary {
            return bad(Some(ErrorType::OperationFailure), format!("scrolls `{c}` {} at its boundary: nothing moves", if down { "down" } else { "up" }));
        }
        return bad(None, format!("scrolls `{c}` the wrong way; the expert would {}", mv.note));
    }
    if press_kind(action).is_some() {
        let p = press_point(w, action);
        let hit = p.and_then(|p| hit_id(w, p));
        if let (Some(last), Some(h)) = (&w.last_press, &hit) {
            if last.widget.as_deref() == Some(h.as_str()) && (last.toggle || !last.changed) {
                let why = if last.toggle { "repeats a toggle click, undoing it" } else { "repeats a click that changed nothing" };
                return bad(Some(ErrorType::OperationFailure), why.into());
            }
        }
        return match hit {
            None => bad(Some(ErrorType::ElementLocalization), "the press lands outside every enabled element".into()),
            Some(h) => bad(Some(ErrorType::ElementLocalization), format!("presses `{h}`; the expert would {}", mv.note)),
        };
    }
    bad(None, format!("not a useful step; the expert would {}", mv.note))
}
