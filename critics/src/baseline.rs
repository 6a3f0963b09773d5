//! Reference critics: `none` (the no-critic baseline), `random:P` (a calibration baseline) and
//! `oracle` (the privileged upper bound).

use async_trait::async_trait;
use harness::rng::Rng;
use harness::{ComponentError, ComponentInfo, Critic, CriticContext, Critique, Privilege, Proposal, Spec, SpecError};

/// `none`: accepts everything without a call — the agent alone.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoCritic;

#[async_trait]
impl Critic for NoCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("none", "no critic: every proposal executes")
    }

    async fn judge(&self, _ctx: &CriticContext<'_>, _proposal: &Proposal) -> Result<Critique, ComponentError> {
        Ok(Critique::with_verification("No critic: every proposal executes.", true))
    }
}

/// `random:P`: rejects each proposal with probability `P`, independently of what it is. A critic
/// that cannot beat this is noise.
#[derive(Debug, Clone, Copy)]
pub struct RandomCritic {
    reject: f64,
}

impl RandomCritic {
    /// Build from `random:P` (P in [0, 1]; default 0.3).
    pub fn from_spec(spec: &Spec) -> Result<Self, SpecError> {
        spec.expect_params(&[])?;
        let reject = match &spec.arg {
            None => 0.3,
            Some(a) => harness::spec::parse_probability(a).map_err(|m| SpecError { input: spec.to_string(), message: m })?,
        };
        Ok(RandomCritic { reject })
    }
}

#[async_trait]
impl Critic for RandomCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new(format!("random:{}", self.reject), format!("rejects a random {:.0}% of proposals", self.reject * 100.0))
    }

    async fn judge(&self, ctx: &CriticContext<'_>, _proposal: &Proposal) -> Result<Critique, ComponentError> {
        let yes = !Rng::new(ctx.seed).chance(self.reject);
        Ok(Critique::with_verification("Random baseline: this verdict ignores the screen and the action.", yes))
    }
}

/// `oracle`: reads the environment's step labels. Privileged — an upper bound on what a critic
/// can do, and a check that the loop turns good verdicts into success. Simulator only.
#[derive(Debug, Clone, Copy, Default)]
pub struct OracleCritic;

#[async_trait]
impl Critic for OracleCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("oracle", "privileged: judges with the simulator's step labels (an upper bound, not a deployable critic)")
            .with_privilege(Privilege::StepLabels)
    }

    async fn judge(&self, ctx: &CriticContext<'_>, _proposal: &Proposal) -> Result<Critique, ComponentError> {
        let label = ctx.label.ok_or_else(|| ComponentError::fatal("the oracle critic needs step labels, which only the simulator provides (--env sim)"))?;
        let body = match (label.acceptable, label.error) {
            (true, _) => format!("Oracle: acceptable — {}.", label.reason),
            (false, Some(e)) => format!("Oracle: not acceptable ({e}) — {}.", label.reason),
            (false, None) => format!("Oracle: not acceptable — {}.", label.reason),
        };
        Ok(Critique::with_verification(body, label.acceptable))
    }
}
