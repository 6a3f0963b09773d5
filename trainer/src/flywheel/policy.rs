//! Filter policies: which executed steps of judged episodes become training samples.
//!
//! The paper fine-tunes on "the curated subset of trajectories assessed by the critic as being
//! valuable", after judging "the correctness of actions within each sample". That fits more than
//! one reading, so each is a policy:
//!
//! | policy | keeps | reading |
//! |---|---|---|
//! | `steps` | every executed step judged Yes (its history is what happened before it) | step-level: a sample is a step, and the critic judged each action's correctness |
//! | `all` | every step of trajectories whose steps were all judged Yes | trajectory-level: a trajectory is valuable when none of its actions is wrong |
//! | `share=X` | every step of trajectories with at least a share X of Yes steps | trajectory-level, tolerant |
//! | `cut` | each trajectory's steps up to its first No | prefix: what happened after a mistake is learnt from a wrong state |
//!
//! `+success` (e.g. `all+success`) also requires a score of 1 where the episode has a score;
//! unscored episodes pass. `+judged-success` requires instead that an outcome critic
//! (`flywheel filter --outcome-critic SPEC`) judged the episode completed — scored or not: the
//! judge decides, and the report shows how it agrees with the scores where there are some.
//! Verdicts other than Yes (No, unreadable, abstained, or none because the judge's call failed)
//! never keep a step; neither does an outcome judgement that is missing or unreadable.

use super::{FlywheelError, JudgedEpisode};

/// How much of a trajectory a policy looks at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scope {
    /// Steps one by one.
    Steps,
    /// Whole trajectories with at least this share of Yes steps (1.0: all of them).
    Trajectories {
        /// The share.
        min_share: f64,
    },
    /// The prefix before the first step not judged Yes.
    Prefix,
}

/// What a policy asks of an episode's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutcomeRequirement {
    /// Nothing.
    Any,
    /// `+success`: a scored episode must have succeeded; unscored ones pass.
    ScoredSuccess,
    /// `+judged-success`: the outcome critic judged the episode completed.
    JudgedSuccess,
}

/// A filter policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Policy {
    /// What it keeps.
    pub scope: Scope,
    /// What the episode's outcome must be.
    pub outcome: OutcomeRequirement,
}

impl Policy {
    /// Parse `steps`, `all`, `share=0.8`, `cut`, each optionally with `+success` or
    /// `+judged-success`.
    pub fn parse(s: &str) -> Result<Policy, FlywheelError> {
        let (base, outcome) = if let Some(b) = s.strip_suffix("+judged-success") {
            (b, OutcomeRequirement::JudgedSuccess)
        } else if let Some(b) = s.strip_suffix("+success") {
            (b, OutcomeRequirement::ScoredSuccess)
        } else {
            (s, OutcomeRequirement::Any)
        };
        let scope = match base {
            "steps" => Scope::Steps,
            "all" => Scope::Trajectories { min_share: 1.0 },
            "cut" => Scope::Prefix,
            other => match other.strip_prefix("share=").map(str::parse::<f64>) {
                Some(Ok(x)) if (0.0..=1.0).contains(&x) => Scope::Trajectories { min_share: x },
                _ => {
                    return Err(FlywheelError::Usage(format!(
                        "--policy {s:?}: expected steps, all, share=X (0–1) or cut, optionally +success or +judged-success"
                    )))
                }
            },
        };
        Ok(Policy { scope, outcome })
    }

    /// The canonical name (a folder name too).
    pub fn name(&self) -> String {
        let base = match self.scope {
            Scope::Steps => "steps".to_string(),
            Scope::Trajectories { min_share } if min_share >= 1.0 => "all".to_string(),
            Scope::Trajectories { min_share } => format!("share={min_share}"),
            Scope::Prefix => "cut".to_string(),
        };
        match self.outcome {
            OutcomeRequirement::Any => base,
            OutcomeRequirement::ScoredSuccess => format!("{base}+success"),
            OutcomeRequirement::JudgedSuccess => format!("{base}+judged-success"),
        }
    }

    /// Indices of `ep.steps` the policy keeps.
    pub fn select(&self, ep: &JudgedEpisode) -> Vec<usize> {
        let passes = match self.outcome {
            OutcomeRequirement::Any => true,
            OutcomeRequirement::ScoredSuccess => ep.succeeded() != Some(false),
            OutcomeRequirement::JudgedSuccess => ep.judged_completed == Some(true),
        };
        if !passes {
            return vec![];
        }
        let yes: Vec<bool> = ep.steps.iter().map(|s| s.executed.accepted()).collect();
        match self.scope {
            Scope::Steps => (0..yes.len()).filter(|&i| yes[i]).collect(),
            Scope::Trajectories { min_share } => {
                let n = yes.len();
                let share = if n == 0 { 0.0 } else { yes.iter().filter(|&&y| y).count() as f64 / n as f64 };
                if n > 0 && share + 1e-12 >= min_share {
                    (0..n).collect()
                } else {
                    vec![]
                }
            }
            Scope::Prefix => (0..yes.iter().position(|&y| !y).unwrap_or(yes.len())).collect(),
        }
    }
}

/// (rejected, chosen) attempts at one step: the judge rejected a proposal and accepted the one
/// that executed. Both are answers to the same step of the same episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pair {
    /// Index into the episode's steps.
    pub step: usize,
    /// Index into that step's `others` (the rejected proposal).
    pub rejected: usize,
}

/// Every preference pair of `ep`.
pub fn pairs(ep: &JudgedEpisode) -> Vec<Pair> {
    let mut out = Vec::new();
    for (i, s) in ep.steps.iter().enumerate() {
        if !s.executed.accepted() {
            continue;
        }
        for (j, o) in s.others.iter().enumerate() {
            if o.rejected() && o.action != s.executed.action {
                out.push(Pair { step: i, rejected: j });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flywheel::{JudgedAttempt, JudgedStep};
    use harness::journal::CellKey;
    use harness::record::Verdict;
    use harness::{Action, MobileAction, Platform, Point, ScreenshotRef};

    fn attempt(n: usize, x: f64, verdict: Option<Verdict>) -> JudgedAttempt {
        JudgedAttempt {
            attempt: n,
            raw: String::new(),
            action: Action::Mobile(MobileAction::Click { coordinate: Point::new(x, 1.0) }),
            thought: None,
            verdict,
            critique: None,
            label: None,
        }
    }

    fn episode(verdicts: &[Option<Verdict>], score: Option<f64>) -> JudgedEpisode {
        JudgedEpisode {
            run: "r".into(),
            run_name: "r".into(),
            cell: CellKey { task: "t".into(), seed: 0, agent: "a".into(), critic: "c".into() },
            try_no: 1,
            instruction: "i".into(),
            platform: Platform::Mobile,
            score,
            judged_completed: None,
            steps: verdicts
                .iter()
                .enumerate()
                .map(|(i, v)| JudgedStep {
                    step: i + 1,
                    screenshot: ScreenshotRef { id: format!("s{i}"), width: 10, height: 10 },
                    executed: attempt(2, i as f64, *v),
                    others: vec![attempt(1, 100.0, Some(Verdict::No))],
                })
                .collect(),
        }
    }

    const Y: Option<Verdict> = Some(Verdict::Yes);
    const N: Option<Verdict> = Some(Verdict::No);

    #[test]
    fn each_policy_keeps_what_its_table_row_says() {
        let ep = episode(&[Y, N, Y, Some(Verdict::Unparseable), Y], Some(0.0));
        let keep = |p: &str| Policy::parse(p).unwrap_or_else(|e| panic!("{e}")).select(&ep);
        assert_eq!(keep("steps"), vec![0, 2, 4]);
        assert_eq!(keep("all"), Vec::<usize>::new());
        assert_eq!(keep("share=0.6"), vec![0, 1, 2, 3, 4]);
        assert_eq!(keep("share=0.61"), Vec::<usize>::new());
        assert_eq!(keep("cut"), vec![0]);
        assert_eq!(keep("steps+success"), Vec::<usize>::new(), "a failed episode");
        let clean = episode(&[Y, Y], None);
        assert_eq!(Policy::parse("all+success").unwrap_or_else(|e| panic!("{e}")).select(&clean), vec![0, 1], "unscored episodes pass +success");
        let judged = |completed: Option<bool>, score: Option<f64>| JudgedEpisode { judged_completed: completed, ..episode(&[Y, Y], score) };
        let keep_judged = |e: &JudgedEpisode| Policy::parse("all+judged-success").unwrap_or_else(|e| panic!("{e}")).select(e);
        assert_eq!(keep_judged(&judged(Some(true), None)), vec![0, 1], "an unscored episode judged completed");
        assert_eq!(keep_judged(&judged(Some(true), Some(0.0))), vec![0, 1], "the judge decides, not the score");
        assert_eq!(keep_judged(&judged(Some(false), Some(1.0))), Vec::<usize>::new());
        assert_eq!(keep_judged(&judged(None, None)), Vec::<usize>::new(), "no readable judgement keeps nothing");
        for p in ["steps", "all", "share=0.5", "cut+success", "steps+judged-success"] {
            assert_eq!(Policy::parse(p).unwrap_or_else(|e| panic!("{e}")).name(), p);
        }
        assert!(Policy::parse("share=2").is_err() && Policy::parse("most").is_err());
    }

    #[test]
    fn pairs_need_a_rejection_and_an_accepted_execution_at_the_same_step() {
        let ep = episode(&[Y, N, None], Some(1.0));
        assert_eq!(pairs(&ep), vec![Pair { step: 0, rejected: 0 }]);
    }
}
