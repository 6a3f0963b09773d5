//! The one gate for ground truth. Every driver — the loop, `replay`, `bench run` and composite
//! critics handing a context to their members — asks here whether a component may see the step
//! label or the expert's hint; nothing else compares privileges.

use crate::component::{ComponentInfo, Privilege};
use crate::record::StepLabel;
use crate::traits::CriticContext;

/// The step label as `critic` may see it: itself for a critic that declares
/// [`Privilege::StepLabels`], `None` for every other.
pub fn step_label_for<'a>(critic: &ComponentInfo, label: Option<&'a StepLabel>) -> Option<&'a StepLabel> {
    if critic.privilege == Privilege::StepLabels {
        label
    } else {
        None
    }
}

/// Whether `agent` may read the environment's expert hints.
pub fn reads_expert_hints(agent: &ComponentInfo) -> bool {
    agent.privilege == Privilege::ExpertPolicy
}

impl<'a> CriticContext<'a> {
    /// This context as `member` (a critic inside a composite) may see it: the label goes only to a
    /// member that is privileged itself, whatever the composite holding it is.
    pub fn narrowed_for(&self, member: &ComponentInfo) -> CriticContext<'a> {
        CriticContext {
            task: self.task,
            observation: self.observation,
            history: self.history,
            step: self.step,
            attempt: self.attempt,
            seed: self.seed,
            label: step_label_for(member, self.label),
            recorded: self.recorded,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_step_label_critics_get_labels() {
        let label = StepLabel { acceptable: false, error: None, reason: "r".into() };
        let plain = ComponentInfo::new("rules", "");
        let oracle = ComponentInfo::new("oracle", "").with_privilege(Privilege::StepLabels);
        let expert = ComponentInfo::new("scripted", "").with_privilege(Privilege::ExpertPolicy);
        assert!(step_label_for(&plain, Some(&label)).is_none());
        assert!(step_label_for(&expert, Some(&label)).is_none(), "another privilege does not unlock labels");
        assert_eq!(step_label_for(&oracle, Some(&label)), Some(&label));
        assert!(reads_expert_hints(&expert) && !reads_expert_hints(&oracle) && !reads_expert_hints(&plain));
    }
}
