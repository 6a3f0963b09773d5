//! `scripted`: plays an environment's expert policy and makes the paper's four kinds of mistakes
//! at configurable rates.
//!
//! A stand-in for a real GUI agent that is cheap, deterministic and has known failure modes, so
//! the pre-critic loop, the critics and the statistics can be exercised without a model. It needs
//! an environment with an expert policy (the simulator) and declares
//! [`Privilege::ExpertPolicy`]; reports say so.
//!
//! Mistakes (OS-Oracle §3.2), each drawn only where it can happen:
//! - **OF** (`of`): type before clicking the field the expert was about to click; repeat a click
//!   on a switch or checkbox; scroll up a list that is already at its top.
//! - **IESR** (`iesr`): when the state needs recovery (a dialog, a wrong screen), act as if it did
//!   not — click something behind the dialog or elsewhere on the wrong screen.
//! - **MTT** (`mtt`, `early`): when the task is done, act again instead of terminating (repeating
//!   the last action, which can undo it); or terminate before the task is done.
//! - **IEL** (`iel`): press the element next to the target, or just outside the target's bounds.
//!
//! Regeneration: on attempt `k > 1` the agent *heeds* the critique with probability `heed` — it
//! avoids every proposal rejected so far, which means the expert's action if that was not
//! rejected, and another (wrong) action if the critic wrongly rejected the expert's; otherwise it
//! draws afresh with the base rates. Everything is a function of the attempt's seed.

use async_trait::async_trait;
use harness::rng::Rng;
use harness::{
    Action, Agent, AgentContext, ComponentError, ComponentInfo, ComputerAction, ExpertHint, HintContext, MobileAction, Observation, Point, Privilege, Proposal,
    Rect, Spec, SpecError, TerminateStatus, UiElement,
};

/// Error rates and the heeding probability.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptedConfig {
    /// OF, per step where one is possible.
    pub of: f64,
    /// IESR, per step in a state that needs recovery.
    pub iesr: f64,
    /// MTT after completion, per step once the task is done.
    pub mtt: f64,
    /// MTT before completion (a premature terminate), per ordinary step.
    pub early: f64,
    /// IEL, per step whose expert action presses an element.
    pub iel: f64,
    /// Probability of heeding a rejection when regenerating.
    pub heed: f64,
}

impl Default for ScriptedConfig {
    /// Defaults chosen so that, without a critic, the agent solves roughly a third of the
    /// simulator's episodes (see the README's default run).
    fn default() -> Self {
        ScriptedConfig { of: 0.5, iesr: 0.7, mtt: 0.6, early: 0.05, iel: 0.3, heed: 0.8 }
    }
}

/// The scripted agent.
#[derive(Debug, Clone)]
pub struct ScriptedAgent {
    config: ScriptedConfig,
    spec: String,
}

const PARAMS: &[&str] = &["of", "iesr", "mtt", "early", "iel", "heed"];

impl ScriptedAgent {
    /// An agent with `config`.
    pub fn new(config: ScriptedConfig) -> Self {
        let d = ScriptedConfig::default();
        let mut params = vec![];
        for (k, v, dv) in [
            ("of", config.of, d.of),
            ("iesr", config.iesr, d.iesr),
            ("mtt", config.mtt, d.mtt),
            ("early", config.early, d.early),
            ("iel", config.iel, d.iel),
            ("heed", config.heed, d.heed),
        ] {
            if v != dv {
                params.push(format!("{k}={v}"));
            }
        }
        let spec = if params.is_empty() { "scripted".to_string() } else { format!("scripted({})", params.join(", ")) };
        ScriptedAgent { config, spec }
    }

    /// Build from a spec: `scripted` or `scripted(of=0.1, iel=0.2, heed=0.5, ...)`.
    pub fn from_spec(spec: &Spec) -> Result<Self, SpecError> {
        spec.expect_params(PARAMS)?;
        let d = ScriptedConfig::default();
        Ok(ScriptedAgent::new(ScriptedConfig {
            of: spec.probability("of", d.of)?,
            iesr: spec.probability("iesr", d.iesr)?,
            mtt: spec.probability("mtt", d.mtt)?,
            early: spec.probability("early", d.early)?,
            iel: spec.probability("iel", d.iel)?,
            heed: spec.probability("heed", d.heed)?,
        }))
    }

    /// The configuration.
    pub fn config(&self) -> &ScriptedConfig {
        &self.config
    }
}

/// What kind of proposal the agent made, for debugging and tests (never shown to critics).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intent {
    /// The expert's action.
    Expert,
    /// An injected OF mistake.
    OperationFailure,
    /// An injected IESR mistake.
    ErrorStateRecovery,
    /// An injected MTT mistake.
    MistimedTermination,
    /// An injected IEL mistake.
    ElementLocalization,
    /// A different action after a rejection of the expert's.
    Alternative,
}

fn elements(obs: &Observation) -> &[UiElement] {
    obs.elements.as_deref().unwrap_or(&[])
}

fn interactive(obs: &Observation) -> impl Iterator<Item = &UiElement> {
    elements(obs).iter().filter(|e| e.is_interactive() && !e.bounds.is_empty())
}

fn centre(r: &Rect) -> Point {
    let c = r.center();
    Point::new(c.x.floor(), c.y.floor())
}

/// The expert's action moved to `p` (for single-point presses).
fn moved(action: &Action, p: Point) -> Action {
    action.map_points(|_| p)
}

fn press_like(action: &Action) -> bool {
    action.is_press() || matches!(action, Action::Computer(ComputerAction::MouseMove { .. } | ComputerAction::LeftClickDrag { .. }))
}

fn click_at(obs: &Observation, p: Point) -> Action {
    match obs.platform.action_space() {
        harness::ActionSpace::MobileUse => Action::Mobile(MobileAction::Click { coordinate: p }),
        harness::ActionSpace::ComputerUse => Action::Computer(ComputerAction::LeftClick { coordinate: Some(p) }),
    }
}

/// IEL: the element next to the target, or a point just outside it.
fn mislocalise(rng: &mut Rng, obs: &Observation, hint: &ExpertHint) -> Option<Action> {
    if !press_like(&hint.action) {
        return None;
    }
    let target = hint.target.as_ref().and_then(|id| elements(obs).iter().find(|e| &e.id == id))?;
    let tc = target.bounds.center();
    if rng.chance(0.6) {
        let neighbour = interactive(obs)
            .filter(|e| e.id != target.id && !e.bounds.contains(tc) && !target.bounds.contains(e.bounds.center()))
            .min_by(|a, b| a.bounds.center().distance(tc).total_cmp(&b.bounds.center().distance(tc)))?;
        return Some(moved(&hint.action, centre(&neighbour.bounds)));
    }
    let r = target.bounds;
    let off = f64::from(rng.range(6, 30) as i32);
    let c = r.center();
    let p = match rng.below(4) {
        0 => Point::new(f64::from(r.left) - off, c.y),
        1 => Point::new(f64::from(r.right) + off, c.y),
        2 => Point::new(c.x, f64::from(r.top) - off),
        _ => Point::new(c.x, f64::from(r.bottom) + off),
    };
    let size = obs.size();
    let p = Point::new(p.x.clamp(0.0, f64::from(size.width) - 1.0).floor(), p.y.clamp(0.0, f64::from(size.height) - 1.0).floor());
    (!r.contains(p)).then(|| moved(&hint.action, p))
}

/// OF: type too early, repeat a toggle, scroll past the top.
fn misoperate(rng: &mut Rng, ctx: &AgentContext<'_>, hint: &ExpertHint) -> Option<Action> {
    let obs = ctx.observation;
    let mut options: Vec<Action> = vec![];
    if let Some(text) = &hint.pending_text {
        options.push(match obs.platform.action_space() {
            harness::ActionSpace::MobileUse => Action::Mobile(MobileAction::Type { text: text.clone() }),
            harness::ActionSpace::ComputerUse => Action::Computer(ComputerAction::Type { text: text.clone() }),
        });
    }
    if let Some(last) = ctx.history.last() {
        let on_toggle =
            last.action.is_press() && last.action.point().is_some_and(|p| elements(obs).iter().any(|e| e.checked.is_some() && e.bounds.contains(p)));
        if on_toggle {
            options.push(last.action.clone());
        }
    }
    if let Some(list) = elements(obs).iter().find(|e| e.scroll.is_some_and(|s| !s.can_scroll_up && s.can_scroll_down)) {
        let r = list.bounds;
        let x = f64::from(r.left + r.width() / 2);
        options.push(match obs.platform.action_space() {
            harness::ActionSpace::MobileUse => Action::Mobile(MobileAction::Swipe {
                coordinate: Point::new(x, f64::from(r.top + r.height() / 4)),
                coordinate2: Point::new(x, f64::from(r.top + r.height() * 3 / 4)),
            }),
            harness::ActionSpace::ComputerUse => {
                Action::Computer(ComputerAction::Scroll { pixels: 5.0, coordinate: Some(Point::new(x, f64::from(r.top + r.height() / 2))) })
            }
        });
    }
    if options.is_empty() {
        return None;
    }
    let i = rng.below(options.len());
    Some(options.swap_remove(i))
}

/// IESR: carry on as if the dialog or the wrong screen were not there.
fn ignore_state(rng: &mut Rng, obs: &Observation, hint: &ExpertHint) -> Option<Action> {
    let modal = obs.modal().map(|m| m.bounds);
    let candidates: Vec<&UiElement> = interactive(obs)
        .filter(|e| match modal {
            Some(m) => !m.contains(e.bounds.center()),
            None => hint.target.as_deref() != Some(e.id.as_str()) && !e.id.starts_with("nav.") && !e.id.contains("back") && !e.id.contains("close"),
        })
        .filter(|e| e.role != "text_field")
        .collect();
    let e = rng.pick(&candidates)?;
    Some(click_at(obs, centre(&e.bounds)))
}

/// MTT: act again once the task is done.
fn act_after_done(rng: &mut Rng, ctx: &AgentContext<'_>) -> Option<Action> {
    if let Some(last) = ctx.history.last() {
        if !last.action.is_terminate() && rng.chance(0.7) {
            return Some(last.action.clone());
        }
    }
    let candidates: Vec<&UiElement> = interactive(ctx.observation).filter(|e| e.role != "text_field").collect();
    rng.pick(&candidates).map(|e| click_at(ctx.observation, centre(&e.bounds)))
}

fn terminate(obs: &Observation) -> Action {
    match obs.platform.action_space() {
        harness::ActionSpace::MobileUse => Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Success }),
        harness::ActionSpace::ComputerUse => Action::Computer(ComputerAction::Terminate { status: TerminateStatus::Success }),
    }
}

impl ScriptedAgent {
    /// One draw with the base rates.
    fn draw(&self, rng: &mut Rng, ctx: &AgentContext<'_>, hint: &ExpertHint) -> (Action, Intent) {
        let c = &self.config;
        let injected = match hint.context {
            HintContext::Completion => rng.chance(c.mtt).then(|| act_after_done(rng, ctx).map(|a| (a, Intent::MistimedTermination))).flatten(),
            HintContext::Recovery => rng.chance(c.iesr).then(|| ignore_state(rng, ctx.observation, hint).map(|a| (a, Intent::ErrorStateRecovery))).flatten(),
            HintContext::Progress => {
                if rng.chance(c.early) {
                    Some((terminate(ctx.observation), Intent::MistimedTermination))
                } else if rng.chance(c.iel) {
                    mislocalise(rng, ctx.observation, hint).map(|a| (a, Intent::ElementLocalization))
                } else if rng.chance(c.of) {
                    misoperate(rng, ctx, hint).map(|a| (a, Intent::OperationFailure))
                } else {
                    None
                }
            }
        };
        injected.unwrap_or_else(|| (hint.action.clone(), Intent::Expert))
    }

    /// Propose, and say which kind of proposal it is.
    pub fn propose_with_intent(&self, ctx: &AgentContext<'_>) -> Result<(Action, Intent), ComponentError> {
        let hint = ctx
            .expert
            .ok_or_else(|| ComponentError::fatal("the scripted agent plays an expert policy; use it with an environment that has one (--env sim)"))?;
        let mut rng = Rng::new(ctx.seed);
        let rejected: Vec<&Action> = ctx.feedback.iter().filter_map(|f| f.proposal.action.as_ref()).collect();
        if ctx.attempt > 1 && !rejected.is_empty() && rng.chance(self.config.heed) {
            if !rejected.contains(&&hint.action) {
                return Ok((hint.action.clone(), Intent::Expert));
            }
            // The critic rejected the expert's action, and the agent believes it: do something else.
            let obs = ctx.observation;
            let mut options: Vec<Action> = [
                mislocalise(&mut rng, obs, hint),
                misoperate(&mut rng, ctx, hint),
                ignore_state(&mut rng, obs, hint),
                interactive(obs).nth(rng.below(interactive(obs).count().max(1))).map(|e| click_at(obs, centre(&e.bounds))),
            ]
            .into_iter()
            .flatten()
            .filter(|a| !rejected.contains(&a) && a != &hint.action)
            .collect();
            if options.is_empty() {
                return Ok((hint.action.clone(), Intent::Expert));
            }
            let i = rng.below(options.len());
            return Ok((options.swap_remove(i), Intent::Alternative));
        }
        Ok(self.draw(&mut rng, ctx, hint))
    }
}

#[async_trait]
impl Agent for ScriptedAgent {
    fn info(&self) -> ComponentInfo {
        let c = &self.config;
        ComponentInfo::new(
            self.spec.clone(),
            format!(
                "scripted expert with injected errors: OF {}, IESR {}, MTT {} (+{} early), IEL {}; heeds critiques {}",
                c.of, c.iesr, c.mtt, c.early, c.iel, c.heed
            ),
        )
        .with_privilege(Privilege::ExpertPolicy)
    }

    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        let (action, _) = self.propose_with_intent(ctx)?;
        let raw = format!("<tool_call>\n{}\n</tool_call>", action.to_json_string());
        Ok(Proposal::parsed(raw, action))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_round_trips_and_validates() {
        let a = ScriptedAgent::from_spec(&Spec::parse("scripted(iel=0.35, heed=1)").unwrap()).unwrap();
        assert_eq!(a.config().iel, 0.35);
        assert_eq!(a.info().spec, "scripted(iel=0.35, heed=1)");
        assert_eq!(ScriptedAgent::new(ScriptedConfig::default()).info().spec, "scripted");
        assert!(ScriptedAgent::from_spec(&Spec::parse("scripted(iel=2)").unwrap()).is_err());
        assert!(ScriptedAgent::from_spec(&Spec::parse("scripted(typo=1)").unwrap()).is_err());
        assert_eq!(a.info().privilege, Privilege::ExpertPolicy);
    }
}
