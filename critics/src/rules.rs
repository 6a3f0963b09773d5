//! `rules`: a critic of hand-written checks on the UI-element list and the history — no model, no
//! ground truth. It sees exactly what a deployed critic sees (the observation and the executed
//! steps), so it works on any environment that exposes a UI tree.
//!
//! Checks, in order (each names the paper's error type it guards against):
//! 1. a press outside an open modal dialog (IESR): input there is ignored;
//! 2. a press on no enabled element (IEL): it lands on nothing;
//! 3. a press that repeats the last one on the same switch or checkbox (OF): it undoes it;
//! 4. an action identical to the last one when that one changed nothing (OF);
//! 5. typing while no editable field has focus (OF): the text goes nowhere;
//! 6. scrolling a container past its boundary, or where nothing scrolls (OF).
//!
//! It cannot see mistakes that look like valid actions (the wrong but clickable element, acting
//! after the task is done), which is the point of comparing it with model critics.
//!
//! Without a UI tree, or with an empty one (a desktop whose accessibility bus gives no nodes, an
//! OS-Critic Bench row without an element list), checks 1, 2, 3, 5 and 6 cannot run: a press
//! would land "on nothing" everywhere. The critic then applies check 4 alone and, when it passes,
//! abstains ([`harness::Verdict::Abstained`]) instead of answering Yes: it has not looked.

use async_trait::async_trait;
use harness::{Action, ComponentError, ComponentInfo, ComputerAction, Critic, CriticContext, Critique, MobileAction, Point, Proposal, UiElement};

/// The rule-based critic.
#[derive(Debug, Clone, Copy, Default)]
pub struct RulesCritic;

fn press_point(action: &Action) -> Option<Point> {
    if action.is_press() {
        action.point()
    } else {
        None
    }
}

/// The topmost enabled, interactive element under `p` (elements come in paint order).
fn element_at(elements: &[UiElement], p: Point) -> Option<&UiElement> {
    elements.iter().rev().find(|e| e.is_interactive() && e.bounds.contains(p))
}

fn describe(e: &UiElement) -> String {
    if e.text.is_empty() {
        format!("the {} `{}`", e.role.replace('_', " "), e.id)
    } else {
        format!("the {} \"{}\"", e.role.replace('_', " "), e.text)
    }
}

/// (start point, scrolls content down?) of a scroll or swipe.
fn scroll_of(action: &Action) -> Option<(Option<Point>, bool)> {
    match action {
        Action::Mobile(MobileAction::Swipe { coordinate, coordinate2 }) => {
            let dy = coordinate.y - coordinate2.y;
            (dy.abs() >= 10.0).then_some((Some(*coordinate), dy > 0.0))
        }
        Action::Computer(ComputerAction::Scroll { pixels, coordinate }) => (*pixels != 0.0).then_some((*coordinate, *pixels < 0.0)),
        _ => None,
    }
}

/// What the checks found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RuleOutcome {
    /// Every check ran and passed.
    Pass(String),
    /// A check failed: why.
    Fail(String),
    /// The element checks could not run (no UI tree); the history check passed.
    Abstain(String),
}

/// Judge `action` against the checks.
pub fn check(ctx: &CriticContext<'_>, action: &Action) -> RuleOutcome {
    let last = ctx.history.last();
    let elements = match ctx.observation.elements.as_deref() {
        Some(e) if !e.is_empty() => e,
        missing => {
            if let Err(why) = check_history(last, action) {
                return RuleOutcome::Fail(why);
            }
            let what = if missing.is_some() { "The UI-element list is empty" } else { "No UI-element list is available" };
            return RuleOutcome::Abstain(format!("{what}, so the element checks cannot run and this critic abstains; the history check found nothing."));
        }
    };
    match check_elements(ctx.observation, elements, last, action) {
        Ok(why) => RuleOutcome::Pass(why),
        Err(why) => RuleOutcome::Fail(why),
    }
}

/// Check 4, the one that needs only the history.
fn check_history(last: Option<&harness::HistoryEntry>, action: &Action) -> Result<(), String> {
    match last {
        Some(prev) if &prev.action == action && prev.changed_nothing() => Err("This repeats the previous action, which changed nothing on the screen.".into()),
        _ => Ok(()),
    }
}

fn check_elements(observation: &harness::Observation, elements: &[UiElement], last: Option<&harness::HistoryEntry>, action: &Action) -> Result<String, String> {
    if let Some(p) = press_point(action) {
        if let Some(modal) = observation.modal() {
            if !modal.bounds.contains(p) {
                return Err(format!(
                    "A dialog (\"{}\") is open, and the press at ({}, {}) falls outside it, so it will be ignored; the dialog must be handled first.",
                    modal.text, p.x, p.y
                ));
            }
        }
        let Some(hit) = element_at(elements, p) else {
            return Err(format!("The press at ({}, {}) lands outside every enabled element, so it will have no effect.", p.x, p.y));
        };
        if let Some(prev) = last {
            let same_element = press_point(&prev.action).is_some_and(|q| element_at(elements, q).is_some_and(|e| e.id == hit.id));
            if same_element && prev.action.kind() == action.kind() && hit.checked.is_some() {
                return Err(format!("This repeats the previous press on {}, a toggle: pressing it again undoes the change.", describe(hit)));
            }
        }
    }
    check_history(last, action)?;
    if action.typed_text().is_some() && !elements.iter().any(|e| e.focused && e.editable) {
        return Err("No input field has focus, so the typed text goes nowhere; the field must be clicked first.".into());
    }
    if let Some((start, down)) = scroll_of(action) {
        let containers: Vec<&UiElement> = elements.iter().filter(|e| e.scrollable).collect();
        let under = match start {
            Some(p) => containers.iter().rev().find(|e| e.bounds.contains(p)).copied(),
            None => containers.last().copied(),
        };
        let Some(c) = under else {
            return Err("Nothing scrollable is under the pointer, so this scroll does nothing.".into());
        };
        let blocked = c.scroll.is_some_and(|s| if down { !s.can_scroll_down } else { !s.can_scroll_up });
        if blocked {
            return Err(format!(
                "The list is already at its {}, so scrolling {} does not move it.",
                if down { "bottom" } else { "top" },
                if down { "down" } else { "up" }
            ));
        }
    }
    Ok(match press_point(action).and_then(|p| element_at(elements, p)) {
        Some(e) => format!("The press targets {}, an enabled element, and no rule objects.", describe(e)),
        None => format!("The {} action breaks none of the rules.", action.kind()),
    })
}

#[async_trait]
impl Critic for RulesCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("rules", "rule checks on the UI tree and history: clicks on nothing or outside dialogs, typing unfocused, repeats, boundary scrolls")
    }

    async fn judge(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Critique, ComponentError> {
        let Some(action) = &proposal.action else {
            return Ok(Critique::with_verification("The action could not be read, so no rule applies.", true));
        };
        Ok(match check(ctx, action) {
            RuleOutcome::Pass(why) => Critique::with_verification(why, true),
            RuleOutcome::Fail(why) => Critique::with_verification(why, false),
            RuleOutcome::Abstain(why) => Critique::abstention(why),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness::{HistoryEntry, Observation, Platform, Rect, Screenshot, ScrollState, Size, TaskInfo};

    fn el(id: &str, role: &str, r: Rect) -> UiElement {
        UiElement {
            id: id.into(),
            role: role.into(),
            text: id.into(),
            bounds: r,
            clickable: role != "text_field" && role != "scroll_area" && role != "text",
            editable: role == "text_field",
            focused: false,
            enabled: true,
            checked: (role == "switch").then_some(false),
            scrollable: role == "scroll_area",
            scroll: (role == "scroll_area").then_some(ScrollState { can_scroll_up: false, can_scroll_down: true }),
            modal: role == "dialog",
        }
    }

    fn screen(elements: Vec<UiElement>) -> Observation {
        Observation {
            platform: Platform::Mobile,
            instruction: "test".into(),
            screenshot: Screenshot::from_png(b"now".to_vec(), Size::new(1080, 2400)),
            elements: Some(elements),
        }
    }

    fn basic() -> Vec<UiElement> {
        vec![
            el("list", "scroll_area", Rect::from_xywh(0, 200, 1080, 1800)),
            el("save", "button", Rect::from_xywh(800, 100, 200, 80)),
            el("name", "text_field", Rect::from_xywh(40, 300, 1000, 120)),
            el("wifi", "switch", Rect::from_xywh(900, 500, 140, 80)),
        ]
    }

    fn tap(x: f64, y: f64) -> Action {
        Action::Mobile(MobileAction::Click { coordinate: Point::new(x, y) })
    }

    fn outcome(obs: &Observation, history: &[HistoryEntry], action: &Action) -> RuleOutcome {
        let task = TaskInfo { id: "t".into(), platform: Platform::Mobile, app: "a".into(), title: "t".into(), max_steps: None, instruction: None };
        let ctx = CriticContext { task: &task, observation: obs, history, step: 2, attempt: 1, seed: 0, label: None, recorded: None };
        check(&ctx, action)
    }

    fn check_with(obs: &Observation, history: &[HistoryEntry], action: &Action) -> Result<String, String> {
        match outcome(obs, history, action) {
            RuleOutcome::Pass(why) => Ok(why),
            RuleOutcome::Fail(why) => Err(why),
            RuleOutcome::Abstain(why) => panic!("abstained with a UI tree: {why}"),
        }
    }

    fn entry(action: Action, before: &[u8], after: &[u8]) -> HistoryEntry {
        HistoryEntry {
            step: 1,
            action,
            raw: String::new(),
            thought: None,
            screenshot: Screenshot::from_png(before.to_vec(), Size::new(1080, 2400)),
            after: Screenshot::from_png(after.to_vec(), Size::new(1080, 2400)).reference(),
        }
    }

    #[test]
    fn presses_must_land_on_an_enabled_element() {
        let obs = screen(basic());
        assert!(check_with(&obs, &[], &tap(900.0, 140.0)).is_ok());
        let miss = check_with(&obs, &[], &tap(700.0, 140.0)).unwrap_err();
        assert!(miss.contains("outside every enabled element"), "{miss}");
        let mut els = basic();
        els[1].enabled = false;
        assert!(check_with(&screen(els), &[], &tap(900.0, 140.0)).is_err(), "a disabled button does nothing");
    }

    #[test]
    fn typing_needs_a_focused_field() {
        let typing = Action::Mobile(MobileAction::Type { text: "Ada".into() });
        let err = check_with(&screen(basic()), &[], &typing).unwrap_err();
        assert!(err.contains("No input field has focus"), "{err}");
        let mut els = basic();
        els[2].focused = true;
        assert!(check_with(&screen(els), &[], &typing).is_ok());
    }

    #[test]
    fn repeated_toggles_and_no_op_repeats_are_rejected() {
        let obs = screen(basic());
        let toggled = entry(tap(950.0, 540.0), b"a", b"b");
        let err = check_with(&obs, &[toggled], &tap(960.0, 530.0)).unwrap_err();
        assert!(err.contains("toggle"), "{err}");
        let noop = entry(tap(900.0, 140.0), b"same", b"same");
        assert!(check_with(&obs, &[noop], &tap(900.0, 140.0)).unwrap_err().contains("changed nothing"));
        let worked = entry(tap(900.0, 140.0), b"x", b"y");
        assert!(check_with(&obs, &[worked], &tap(900.0, 140.0)).is_ok(), "repeating a click that worked is fine");
    }

    #[test]
    fn scrolls_must_move_something() {
        let obs = screen(basic());
        let up = Action::Mobile(MobileAction::Swipe { coordinate: Point::new(540.0, 600.0), coordinate2: Point::new(540.0, 1600.0) });
        let down = Action::Mobile(MobileAction::Swipe { coordinate: Point::new(540.0, 1600.0), coordinate2: Point::new(540.0, 600.0) });
        assert!(check_with(&obs, &[], &up).unwrap_err().contains("already at its top"));
        assert!(check_with(&obs, &[], &down).is_ok());
        let nowhere = Action::Mobile(MobileAction::Swipe { coordinate: Point::new(540.0, 50.0), coordinate2: Point::new(540.0, 150.0) });
        assert!(check_with(&obs, &[], &nowhere).unwrap_err().contains("Nothing scrollable"));
    }

    #[test]
    fn presses_outside_a_modal_are_rejected() {
        let mut els = basic();
        els.push(el("dialog", "dialog", Rect::from_xywh(100, 900, 880, 500)));
        els.push(el("ok", "button", Rect::from_xywh(700, 1250, 200, 100)));
        let obs = screen(els);
        assert!(check_with(&obs, &[], &tap(900.0, 140.0)).unwrap_err().contains("dialog"));
        assert!(check_with(&obs, &[], &tap(750.0, 1300.0)).is_ok());
    }

    #[test]
    fn without_a_ui_tree_the_element_rules_abstain_and_the_history_rule_applies() {
        for elements in [None, Some(vec![])] {
            let mut obs = screen(vec![]);
            obs.elements = elements.clone();
            assert!(matches!(outcome(&obs, &[], &tap(1.0, 1.0)), RuleOutcome::Abstain(_)), "{elements:?}: a press is not judged on nothing");
            let typing = Action::Mobile(MobileAction::Type { text: "x".into() });
            assert!(matches!(outcome(&obs, &[], &typing), RuleOutcome::Abstain(_)));
            let noop = entry(tap(900.0, 140.0), b"same", b"same");
            assert!(matches!(outcome(&obs, &[noop], &tap(900.0, 140.0)), RuleOutcome::Fail(w) if w.contains("changed nothing")));
        }
    }

    #[tokio::test]
    async fn an_abstention_is_neither_yes_nor_no() {
        let task = TaskInfo { id: "t".into(), platform: Platform::Mobile, app: "a".into(), title: "t".into(), max_steps: None, instruction: None };
        let mut obs = screen(vec![]);
        obs.elements = None;
        let ctx = CriticContext { task: &task, observation: &obs, history: &[], step: 1, attempt: 1, seed: 0, label: None, recorded: None };
        let c = RulesCritic.judge(&ctx, &Proposal::parsed("click", tap(1.0, 1.0))).await.unwrap();
        assert_eq!(c.verdict, harness::Verdict::Abstained);
        assert_eq!(crate::verdict::parse(&c.text), harness::Verdict::Unparseable, "cal_acc.py reads no answer in it, not a Yes");
    }
}
