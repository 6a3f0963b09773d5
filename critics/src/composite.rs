//! Composite critics.
//!
//! - `cascade(A, B, ...)`: ask A; a rejection stands; a Yes, an unreadable verdict or an
//!   abstention is passed on to B, and so on. The cheap critic first (`cascade(rules, gpt-4o)`)
//!   saves the expensive calls on proposals the cheap one already rejects. The verdict is the last
//!   asked member's, except that abstaining members are skipped: the verdict is the last
//!   non-abstaining one's, and the cascade abstains only when every member did.
//! - `vote(A, B, C, ...)`: ask all; the majority of readable verdicts decides (abstentions and
//!   unreadable verdicts do not vote); a tie is decided by `tie=yes|no` (default yes: an undecided
//!   panel does not block the agent). With no vote at all the panel abstains when every member
//!   abstained, and is unreadable otherwise. The critique ends with a verification line for the
//!   panel's verdict, so `cal_acc.py` reads the decision; p(Yes) is the mean over the members that
//!   gave one.
//!
//! Usage is summed over the members that were asked; the critique text keeps each member's text
//! under its name, with the deciding member last (so `cal_acc.py` reads the decision).
//!
//! Privilege: a composite is privileged when a member is (so the loop hands it the step label),
//! and it hands the label on only to the members that are privileged themselves
//! ([`harness::CriticContext::narrowed_for`]).

use async_trait::async_trait;
use harness::{ComponentError, ComponentInfo, Critic, CriticContext, Critique, Privilege, Proposal, Spec, SpecError, Usage, Verdict};

/// Builds a member critic from its spec.
pub type MemberBuilder<'a> = dyn Fn(&Spec) -> Result<Box<dyn Critic>, SpecError> + 'a;

/// How members are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// First rejection wins.
    Cascade,
    /// Majority.
    Vote {
        /// Verdict on a tie.
        tie_yes: bool,
    },
}

/// A composite critic.
pub struct Composite {
    spec: String,
    mode: Mode,
    members: Vec<Box<dyn Critic>>,
    /// The members' descriptions, taken once: they decide what each member may see.
    member_infos: Vec<ComponentInfo>,
}

impl std::fmt::Debug for Composite {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Composite").field("spec", &self.spec).field("mode", &self.mode).finish()
    }
}

impl Composite {
    /// Build from `cascade(...)` or `vote(...)`, building members with `build`.
    pub fn from_spec(spec: &Spec, build: &MemberBuilder<'_>) -> Result<Self, SpecError> {
        let mode = match spec.name.as_str() {
            "cascade" => {
                spec.expect_params(&[])?;
                Mode::Cascade
            }
            _ => {
                spec.expect_params(&["tie"])?;
                let tie_yes = match spec.param("tie") {
                    None | Some("yes") => true,
                    Some("no") => false,
                    Some(o) => return Err(SpecError { input: spec.to_string(), message: format!("`tie`: {o:?} is neither yes nor no") }),
                };
                Mode::Vote { tie_yes }
            }
        };
        if spec.children.len() < 2 {
            return Err(SpecError { input: spec.to_string(), message: format!("`{}` needs at least two critics", spec.name) });
        }
        let members = spec.children.iter().map(build).collect::<Result<Vec<_>, _>>()?;
        let member_infos = members.iter().map(|m| m.info()).collect();
        Ok(Composite { spec: spec.to_string(), mode, members, member_infos })
    }
}

fn section(name: &str, c: &Critique) -> String {
    format!("[{name}]\n{}", c.text)
}

#[async_trait]
impl Critic for Composite {
    fn info(&self) -> ComponentInfo {
        let privilege = self.member_infos.iter().map(|i| i.privilege).find(|p| *p != Privilege::None).unwrap_or(Privilege::None);
        let what = match self.mode {
            Mode::Cascade => "cascade: the first rejection wins, a Yes passes to the next",
            Mode::Vote { .. } => "majority vote",
        };
        let names: Vec<&str> = self.member_infos.iter().map(|i| i.spec.as_str()).collect();
        ComponentInfo::new(self.spec.clone(), format!("{what} of {}", names.join(", "))).with_privilege(privilege)
    }

    async fn judge(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Critique, ComponentError> {
        let mut usage = Usage::default();
        let mut faults = vec![];
        let mut texts = vec![];
        let members = self.members.iter().zip(&self.member_infos);
        match self.mode {
            Mode::Cascade => {
                let mut deciding: Option<Critique> = None;
                for (m, info) in members {
                    let c = m.judge(&ctx.narrowed_for(info), proposal).await?;
                    usage += c.usage;
                    faults.extend(c.faults.iter().cloned());
                    texts.push(section(&info.spec, &c));
                    let stop = c.verdict == Verdict::No;
                    if c.verdict != Verdict::Abstained || deciding.is_none() {
                        deciding = Some(c);
                    }
                    if stop {
                        break;
                    }
                }
                let deciding = deciding.ok_or_else(|| ComponentError::fatal("cascade has no members"))?;
                // The last section must carry the decision for a reader of the text.
                if let Some(line) = verification_line(deciding.verdict) {
                    if texts.last().is_some_and(|t| !t.ends_with(&line)) {
                        texts.push(line);
                    }
                }
                Ok(Critique { text: texts.join("\n\n"), verdict: deciding.verdict, p_yes: deciding.p_yes, usage, faults, as_generated: None })
            }
            Mode::Vote { tie_yes } => {
                let (mut yes, mut no, mut abstained) = (0, 0, 0);
                let mut ps = vec![];
                for (m, info) in members {
                    let c = m.judge(&ctx.narrowed_for(info), proposal).await?;
                    usage += c.usage;
                    faults.extend(c.faults.iter().cloned());
                    match c.verdict {
                        Verdict::Yes => yes += 1,
                        Verdict::No => no += 1,
                        Verdict::Abstained => abstained += 1,
                        Verdict::Unparseable => {}
                    }
                    if c.verdict != Verdict::Abstained {
                        ps.extend(c.p_yes);
                    }
                    texts.push(section(&info.spec, &c));
                }
                let verdict = match (yes + no, yes.cmp(&no)) {
                    (0, _) if abstained == self.members.len() => Verdict::Abstained,
                    (0, _) => Verdict::Unparseable,
                    (_, std::cmp::Ordering::Greater) => Verdict::Yes,
                    (_, std::cmp::Ordering::Less) => Verdict::No,
                    _ if tie_yes => Verdict::Yes,
                    _ => Verdict::No,
                };
                let tally = if abstained > 0 { format!("Vote: {yes} Yes, {no} No, {abstained} abstained.") } else { format!("Vote: {yes} Yes, {no} No.") };
                let line = match verification_line(verdict) {
                    None => tally,
                    Some(v) => format!("{tally}\n{v}"),
                };
                texts.push(line);
                let p_yes = (!ps.is_empty()).then(|| ps.iter().sum::<f64>() / ps.len() as f64);
                Ok(Critique { text: texts.join("\n\n"), verdict, p_yes, usage, faults, as_generated: None })
            }
        }
    }
}

/// The paper's closing line for a decided verdict.
fn verification_line(v: Verdict) -> Option<String> {
    match v {
        Verdict::Yes | Verdict::No => Some(format!("{} {v}", harness::record::VERIFICATION_QUESTION)),
        Verdict::Unparseable | Verdict::Abstained => None,
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use harness::{Action, MobileAction, Observation, Platform, Point, Screenshot, Size, StepLabel, TaskInfo};

    use super::*;

    /// A member with a fixed answer that records what it was shown.
    struct Probe {
        name: String,
        verdict: Verdict,
        p_yes: Option<f64>,
        privilege: Privilege,
        /// (saw a label) per call.
        calls: Arc<Mutex<Vec<bool>>>,
    }

    #[async_trait]
    impl Critic for Probe {
        fn info(&self) -> ComponentInfo {
            ComponentInfo::new(self.name.clone(), "probe").with_privilege(self.privilege)
        }
        async fn judge(&self, ctx: &CriticContext<'_>, _p: &Proposal) -> Result<Critique, ComponentError> {
            self.calls.lock().unwrap().push(ctx.label.is_some());
            let mut c = match self.verdict {
                Verdict::Yes => Critique::with_verification(format!("{} approves", self.name), true),
                Verdict::No => Critique::with_verification(format!("{} objects", self.name), false),
                Verdict::Abstained => Critique::abstention(format!("{} cannot see", self.name)),
                Verdict::Unparseable => Critique::new(format!("{} rambles", self.name), Verdict::Unparseable),
            };
            c.p_yes = self.p_yes;
            c.usage.calls = 1;
            Ok(c)
        }
    }

    type Calls = Vec<(String, Arc<Mutex<Vec<bool>>>)>;

    /// Build `spec` whose members are probes named `yes`, `no`, `abstain`, `garbled`, `yes-oracle`
    /// (privileged); `p=` suffixes are not needed: `yes` says p 0.9, `no` p 0.2.
    fn composite(spec: &str) -> (Composite, Calls) {
        let calls: Arc<Mutex<Calls>> = Arc::new(Mutex::new(vec![]));
        let c2 = calls.clone();
        let build = move |s: &Spec| -> Result<Box<dyn Critic>, SpecError> {
            let (verdict, p_yes, privilege) = match s.name.as_str() {
                "yes" => (Verdict::Yes, Some(0.9), Privilege::None),
                "no" => (Verdict::No, Some(0.2), Privilege::None),
                "abstain" => (Verdict::Abstained, None, Privilege::None),
                "garbled" => (Verdict::Unparseable, None, Privilege::None),
                "yes-oracle" => (Verdict::Yes, None, Privilege::StepLabels),
                other => panic!("no probe {other}"),
            };
            let log = Arc::new(Mutex::new(vec![]));
            c2.lock().unwrap().push((s.name.clone(), log.clone()));
            Ok(Box::new(Probe { name: s.name.clone(), verdict, p_yes, privilege, calls: log }))
        };
        let c = Composite::from_spec(&Spec::parse(spec).unwrap(), &build).unwrap();
        let calls = calls.lock().unwrap().clone();
        (c, calls)
    }

    async fn judge(c: &Composite, with_label: bool) -> Critique {
        let task = TaskInfo { id: "t".into(), platform: Platform::Mobile, app: "a".into(), title: "t".into(), max_steps: None, instruction: None };
        let obs = Observation {
            platform: Platform::Mobile,
            instruction: "t".into(),
            screenshot: Screenshot::from_png(b"x".to_vec(), Size::new(10, 10)),
            elements: None,
        };
        let label = StepLabel { acceptable: false, error: None, reason: "bad".into() };
        let ctx =
            CriticContext { task: &task, observation: &obs, history: &[], step: 1, attempt: 1, seed: 0, label: with_label.then_some(&label), recorded: None };
        let action = Action::Mobile(MobileAction::Click { coordinate: Point::new(1.0, 1.0) });
        c.judge(&ctx, &Proposal::parsed("click", action)).await.unwrap()
    }

    fn asked(calls: &Calls) -> Vec<usize> {
        calls.iter().map(|(_, l)| l.lock().unwrap().len()).collect()
    }

    #[tokio::test]
    async fn a_cascade_stops_at_the_first_no_and_skips_abstentions() {
        let (c, calls) = composite("cascade(yes, no, yes)");
        let out = judge(&c, false).await;
        assert_eq!(out.verdict, Verdict::No);
        assert_eq!(asked(&calls), vec![1, 1, 0], "the third member is never asked");
        assert_eq!(out.usage.calls, 2, "usage sums the members asked");
        assert_eq!(out.p_yes, Some(0.2), "p(Yes) is the deciding member's");
        assert_eq!(crate::verdict::parse(&out.text), Verdict::No, "cal_acc.py reads the decision from the text");

        let (c, _) = composite("cascade(yes, abstain)");
        let out = judge(&c, false).await;
        assert_eq!(out.verdict, Verdict::Yes, "an abstaining last member does not decide");
        assert_eq!(crate::verdict::parse(&out.text), Verdict::Yes, "the text still ends on the decision: {}", out.text);
        assert_eq!(judge(&composite("cascade(abstain, abstain)").0, false).await.verdict, Verdict::Abstained);
        assert_eq!(judge(&composite("cascade(yes, garbled)").0, false).await.verdict, Verdict::Unparseable, "the last asked member's verdict stands");
    }

    #[tokio::test]
    async fn a_vote_takes_the_majority_breaks_ties_and_ignores_abstentions() {
        let (c, calls) = composite("vote(yes, no, no)");
        let out = judge(&c, false).await;
        assert_eq!((out.verdict, asked(&calls)), (Verdict::No, vec![1, 1, 1]));
        assert!((out.p_yes.unwrap() - (0.9 + 0.2 + 0.2) / 3.0).abs() < 1e-12, "p(Yes) is the mean");
        assert!(out.text.contains("Vote: 1 Yes, 2 No."));
        assert_eq!(crate::verdict::parse(&out.text), Verdict::No);

        assert_eq!(judge(&composite("vote(yes, no)").0, false).await.verdict, Verdict::Yes, "tie=yes by default");
        let tie_no = judge(&composite("vote(yes, no, tie=no)").0, false).await;
        assert_eq!((tie_no.verdict, crate::verdict::parse(&tie_no.text)), (Verdict::No, Verdict::No));
        let out = judge(&composite("vote(yes, abstain, abstain)").0, false).await;
        assert_eq!(out.verdict, Verdict::Yes, "abstentions do not vote: {}", out.text);
        assert!(out.text.contains("2 abstained"));
        assert_eq!(judge(&composite("vote(abstain, abstain)").0, false).await.verdict, Verdict::Abstained);
        let none = judge(&composite("vote(garbled, abstain)").0, false).await;
        assert_eq!((none.verdict, crate::verdict::parse(&none.text)), (Verdict::Unparseable, Verdict::Unparseable), "no vote, no verdict line");
    }

    #[tokio::test]
    async fn only_privileged_members_see_the_label() {
        for spec in ["cascade(yes-oracle, yes)", "vote(yes, yes-oracle, no)"] {
            let (c, calls) = composite(spec);
            assert_eq!(c.info().privilege, Privilege::StepLabels, "{spec}: privileged, so the loop hands it the label");
            judge(&c, true).await;
            for (name, log) in &calls {
                assert_eq!(*log.lock().unwrap(), vec![name == "yes-oracle"], "{spec}: what `{name}` saw");
            }
        }
    }
}
