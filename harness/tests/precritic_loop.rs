//! The pre-critic loop's contract, checked with small purpose-built components: attempt bound,
//! feedback, history, all-rejected policies, unparseable proposals and verdicts, privilege.

#![allow(clippy::unwrap_used, clippy::type_complexity)]

use std::sync::{Arc, Mutex};

use async_trait::async_trait;
use harness::precritic::{EpisodeObserver, EpisodeSetup, StepDecision};
use harness::{
    Action, Agent, AgentContext, AllRejectedPolicy, Attempt, ComponentError, ComponentInfo, Critic, CriticContext, Critique, Decision, Environment, LoopConfig,
    MobileAction, Observation, Platform, Point, Privilege, Proposal, Screenshot, Size, StepLabel, StepOutcome, StopReason, TaskInfo, TerminateStatus,
    Transition, UnparseableVerdictPolicy, Verdict,
};

/// A counter world: each executed action increments a counter; the screen shows it. It also holds
/// the observer's record, and at every `step` checks that the decision to execute that very action
/// — and the attempt it came from — were already observed (journaled), recording any violation.
#[derive(Default)]
struct Counter {
    executed: Vec<Action>,
    journal: Arc<Mutex<Record>>,
    violations: Vec<String>,
}

fn screen(n: usize) -> Observation {
    Observation {
        platform: Platform::Mobile,
        instruction: "count to two, then stop".into(),
        screenshot: Screenshot::from_png(format!("screen {n}").into_bytes(), Size::new(10, 10)),
        elements: None,
    }
}

#[async_trait]
impl Environment for Counter {
    async fn reset(&mut self, _task: &TaskInfo, _seed: u64) -> Result<Observation, ComponentError> {
        self.executed.clear();
        Ok(screen(0))
    }
    async fn step(&mut self, action: &Action) -> Result<Transition, ComponentError> {
        let step = self.executed.len() + 1;
        {
            let journal = self.journal.lock().unwrap();
            match journal.decisions.last() {
                Some(d) if d.step == step && d.action.as_ref() == Some(action) => {
                    let attempt_seen =
                        journal.attempts.iter().any(|(s, a)| *s == step && Some(a.attempt) == d.executed && a.proposal.action.as_ref() == Some(action));
                    if !attempt_seen {
                        self.violations.push(format!("step {step}: the executed attempt was not observed before `step`"));
                    }
                }
                other => self.violations.push(format!("step {step}: executing {action:?} but the last observed decision is {other:?}")),
            }
        }
        self.executed.push(action.clone());
        Ok(Transition { observation: screen(self.executed.len()), done: false })
    }
    async fn evaluate(&mut self) -> Result<f64, ComponentError> {
        Ok(if self.executed.len() >= 2 && self.executed.last().is_some_and(Action::is_terminate) { 1.0 } else { 0.0 })
    }
    fn label(&self, action: &Action) -> Option<StepLabel> {
        Some(StepLabel { acceptable: action.point().is_some_and(|p| p.x == 1.0), error: None, reason: "x must be 1".into() })
    }
}

fn click(x: f64) -> Action {
    Action::Mobile(MobileAction::Click { coordinate: Point::new(x, 0.0) })
}

fn stop() -> Action {
    Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Success })
}

/// Proposes from a fixed queue and records what it was shown.
struct QueueAgent {
    queue: Mutex<Vec<Proposal>>,
    seen: Mutex<Vec<(usize, usize, usize, Vec<String>)>>,
}

impl QueueAgent {
    fn new(items: Vec<Proposal>) -> Self {
        QueueAgent { queue: Mutex::new(items.into_iter().rev().collect()), seen: Mutex::new(vec![]) }
    }
}

#[async_trait]
impl Agent for QueueAgent {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("queue", "test agent")
    }
    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        let feedback: Vec<String> = ctx.feedback.iter().map(|f| f.critique.as_ref().map(|c| c.text.clone()).unwrap_or_else(|| "unparseable".into())).collect();
        self.seen.lock().unwrap().push((ctx.step, ctx.attempt, ctx.history.len(), feedback));
        assert!(ctx.expert.is_none(), "an unprivileged agent never gets expert hints");
        Ok(self.queue.lock().unwrap().pop().unwrap_or_else(|| Proposal::parsed("stop", stop())))
    }
}

/// Returns verdicts from a fixed queue (Yes when empty) and records whether it saw labels.
struct QueueCritic {
    verdicts: Mutex<Vec<Verdict>>,
    privilege: Privilege,
    saw_label: Mutex<Vec<bool>>,
}

impl QueueCritic {
    fn new(v: Vec<Verdict>, privilege: Privilege) -> Self {
        QueueCritic { verdicts: Mutex::new(v.into_iter().rev().collect()), privilege, saw_label: Mutex::new(vec![]) }
    }
}

#[async_trait]
impl Critic for QueueCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("queue", "test critic").with_privilege(self.privilege)
    }
    async fn judge(&self, ctx: &CriticContext<'_>, p: &Proposal) -> Result<Critique, ComponentError> {
        let action = p.action.as_ref().unwrap();
        self.saw_label.lock().unwrap().push(ctx.label.is_some());
        let v = self.verdicts.lock().unwrap().pop().unwrap_or(Verdict::Yes);
        Ok(Critique::new(format!("critique of {}", action.kind()), v))
    }
}

#[derive(Default)]
struct Record {
    attempts: Vec<(usize, Attempt)>,
    decisions: Vec<StepDecision>,
}

struct Recorder(Arc<Mutex<Record>>);

#[async_trait]
impl EpisodeObserver for Recorder {
    async fn attempt(&mut self, step: usize, attempt: &Attempt) -> Result<(), ComponentError> {
        self.0.lock().unwrap().attempts.push((step, attempt.clone()));
        Ok(())
    }
    async fn decision(&mut self, decision: &StepDecision) -> Result<(), ComponentError> {
        self.0.lock().unwrap().decisions.push(decision.clone());
        Ok(())
    }
}

fn task() -> TaskInfo {
    TaskInfo { id: "count".into(), platform: Platform::Mobile, app: "test".into(), title: "count".into(), max_steps: Some(6), instruction: None }
}

async fn play(agent: &QueueAgent, critic: &QueueCritic, config: LoopConfig) -> (harness::precritic::EpisodeSummary, Record, Vec<Action>) {
    let rec = Arc::new(Mutex::new(Record::default()));
    let mut env = Counter { journal: rec.clone(), ..Counter::default() };
    let mut obs = Recorder(rec.clone());
    let t = task();
    let setup = EpisodeSetup { task: &t, seed: 1, config: &config };
    let summary = harness::run_episode(&mut env, agent, critic, setup, &mut obs).await.unwrap();
    assert!(env.violations.is_empty(), "the loop executed before observing: {:#?}", env.violations);
    let record = std::mem::take(&mut *rec.lock().unwrap());
    (summary, record, env.executed)
}

fn p(a: Action) -> Proposal {
    Proposal::parsed(a.to_json_string(), a)
}

#[tokio::test]
async fn rejections_regenerate_with_feedback_and_never_enter_history() {
    let agent = QueueAgent::new(vec![p(click(9.0)), p(click(1.0)), p(click(1.0)), p(stop())]);
    let critic = QueueCritic::new(vec![Verdict::No, Verdict::Yes, Verdict::Yes, Verdict::Yes], Privilege::None);
    let (summary, rec, executed) = play(&agent, &critic, LoopConfig::default()).await;
    assert_eq!(executed, vec![click(1.0), click(1.0), stop()], "the rejected click at x=9 never executed");
    assert_eq!(summary.stop_reason, StopReason::Terminated);
    assert_eq!(summary.score, Some(1.0));
    let seen = agent.seen.lock().unwrap().clone();
    // (step, attempt, history length, feedback texts)
    assert_eq!(seen[0], (1, 1, 0, vec![]));
    assert_eq!(seen[1], (1, 2, 0, vec!["critique of click".to_string()]), "the critique reaches the regeneration");
    assert_eq!(seen[2], (2, 1, 1, vec![]), "history holds only the executed action; feedback resets per step");
    assert_eq!(rec.attempts.len(), 4);
    assert_eq!(rec.attempts[0].1.decision, Decision::Rejected);
    assert_eq!(*critic.saw_label.lock().unwrap(), vec![false; 4], "an unprivileged critic never sees labels");
    // Labels are still recorded on the attempts for the online metrics.
    assert!(rec.attempts.iter().all(|(_, a)| a.label.is_some()));
}

#[tokio::test]
async fn attempts_are_bounded_and_the_all_rejected_policy_decides() {
    for (policy, executed_first, outcome) in [
        (AllRejectedPolicy::ExecuteLast, Some(click(3.0)), StepOutcome::AllRejectedExecuted),
        (AllRejectedPolicy::ExecuteFirst, Some(click(1.0)), StepOutcome::AllRejectedExecuted),
        (AllRejectedPolicy::Stop, None, StepOutcome::AllRejectedStopped),
    ] {
        let agent = QueueAgent::new(vec![p(click(1.0)), p(click(2.0)), p(click(3.0)), p(stop())]);
        let critic = QueueCritic::new(vec![Verdict::No; 3], Privilege::None);
        let config = LoopConfig { all_rejected: policy, ..LoopConfig::default() };
        let (summary, rec, executed) = play(&agent, &critic, config).await;
        assert_eq!(rec.attempts.iter().filter(|(s, _)| *s == 1).count(), 3, "{policy:?}: three attempts, no more");
        assert_eq!(rec.decisions[0].outcome, outcome, "{policy:?}");
        assert_eq!(executed.first().cloned(), executed_first, "{policy:?}");
        if policy == AllRejectedPolicy::Stop {
            assert_eq!(summary.stop_reason, StopReason::AllRejected);
            assert_eq!(summary.steps, 0);
        }
    }
    let agent = QueueAgent::new(vec![p(click(1.0)), p(click(2.0)), p(stop())]);
    let critic = QueueCritic::new(vec![Verdict::No; 5], Privilege::None);
    let (_, rec, _) = play(&agent, &critic, LoopConfig { max_attempts: 1, ..LoopConfig::default() }).await;
    assert_eq!(rec.attempts.iter().filter(|(s, _)| *s == 1).count(), 1);
}

#[tokio::test]
async fn unparseable_proposals_are_recorded_unjudged_and_regenerated() {
    let agent = QueueAgent::new(vec![Proposal::unparseable("click(??)", "no action"), p(click(1.0)), p(click(1.0)), p(stop())]);
    let critic = QueueCritic::new(vec![], Privilege::None);
    let (_, rec, executed) = play(&agent, &critic, LoopConfig::default()).await;
    assert_eq!(rec.attempts[0].1.decision, Decision::Unparseable);
    assert!(rec.attempts[0].1.critique.is_none(), "nothing to judge");
    assert_eq!(critic.saw_label.lock().unwrap().len(), 3, "the critic judged only parseable proposals");
    assert_eq!(agent.seen.lock().unwrap()[1].3, vec!["unparseable".to_string()]);
    assert_eq!(executed[0], click(1.0));

    let agent = QueueAgent::new(vec![Proposal::unparseable("?", "x"); 3]);
    let (summary, rec, executed) = play(&agent, &critic, LoopConfig::default()).await;
    assert!(executed.is_empty());
    assert_eq!(rec.decisions[0].outcome, StepOutcome::NoParseableAction);
    assert_eq!(summary.stop_reason, StopReason::NoParseableAction);
}

#[tokio::test]
async fn unparseable_verdicts_follow_the_policy() {
    for (policy, want) in [(UnparseableVerdictPolicy::Accept, Decision::Accepted), (UnparseableVerdictPolicy::Reject, Decision::Rejected)] {
        let agent = QueueAgent::new(vec![p(click(1.0)), p(click(1.0)), p(click(1.0)), p(stop())]);
        let critic = QueueCritic::new(vec![Verdict::Unparseable], Privilege::None);
        let (_, rec, _) = play(&agent, &critic, LoopConfig { unparseable_verdict: policy, ..LoopConfig::default() }).await;
        assert_eq!(rec.attempts[0].1.decision, want, "{policy:?}");
        assert_eq!(rec.attempts[0].1.critique.as_ref().unwrap().verdict, Verdict::Unparseable, "the verdict itself is kept");
    }
}

#[tokio::test]
async fn only_label_privileged_critics_see_labels() {
    let agent = QueueAgent::new(vec![p(click(1.0)), p(click(1.0)), p(stop())]);
    let critic = QueueCritic::new(vec![], Privilege::StepLabels);
    play(&agent, &critic, LoopConfig::default()).await;
    assert_eq!(*critic.saw_label.lock().unwrap(), vec![true; 3]);
    let agent = QueueAgent::new(vec![p(click(1.0)), p(click(1.0)), p(stop())]);
    let critic = QueueCritic::new(vec![], Privilege::ExpertPolicy);
    play(&agent, &critic, LoopConfig::default()).await;
    assert_eq!(*critic.saw_label.lock().unwrap(), vec![false; 3], "another privilege does not unlock labels");
}

#[tokio::test]
async fn every_attempt_is_observed_before_its_step_executes() {
    // `Counter::step` checks, at execution time, that the decision and its attempt were already
    // observed (`play` fails on any violation); the counts below check nothing was skipped.
    let agent = QueueAgent::new(vec![p(click(5.0)), p(click(1.0)), p(stop())]);
    let critic = QueueCritic::new(vec![Verdict::No], Privilege::None);
    let (_, rec, executed) = play(&agent, &critic, LoopConfig::default()).await;
    assert_eq!(executed.len(), 2, "both steps executed");
    assert_eq!(rec.decisions.len(), executed.len());
    for (i, d) in rec.decisions.iter().enumerate() {
        let step_attempts = rec.attempts.iter().filter(|(s, _)| *s == d.step).count();
        assert!(step_attempts >= 1, "step {i} has journaled attempts");
        assert_eq!(d.action.as_ref(), Some(&executed[i]));
    }
}

/// Fails its first `n` calls, then answers Yes.
struct FailingCritic {
    left: Mutex<usize>,
}

#[async_trait]
impl Critic for FailingCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("failing", "test critic")
    }
    async fn judge(&self, _ctx: &CriticContext<'_>, _p: &Proposal) -> Result<Critique, ComponentError> {
        let mut left = self.left.lock().unwrap();
        if *left > 0 {
            *left -= 1;
            return Err(ComponentError::transient("the critic's server is down"));
        }
        Ok(Critique::with_verification("fine", true))
    }
}

async fn play_failing(
    policy: harness::CriticErrorPolicy,
) -> Result<(Record, Vec<Action>, Vec<(usize, usize, usize, Vec<String>)>), harness::precritic::EpisodeError> {
    let agent = QueueAgent::new(vec![p(click(1.0)), p(click(1.0)), p(click(1.0)), p(stop())]);
    let critic = FailingCritic { left: Mutex::new(1) };
    let rec = Arc::new(Mutex::new(Record::default()));
    let mut env = Counter { journal: rec.clone(), ..Counter::default() };
    let config = LoopConfig { on_critic_error: policy, ..LoopConfig::default() };
    let t = task();
    let r = harness::run_episode(&mut env, &agent, &critic, EpisodeSetup { task: &t, seed: 1, config: &config }, &mut Recorder(rec.clone())).await;
    assert!(env.violations.is_empty(), "{:?}", env.violations);
    r.map(|_| (std::mem::take(&mut *rec.lock().unwrap()), env.executed, agent.seen.lock().unwrap().clone()))
}

#[tokio::test]
async fn a_failed_critic_call_errors_the_episode_or_goes_on_as_the_policy_says() {
    use harness::CriticErrorPolicy;
    let err = play_failing(CriticErrorPolicy::Error).await.err().expect("the default policy errors the episode");
    assert_eq!((err.role, err.step), (harness::precritic::FailedRole::Critic, 1));

    let (rec, executed, _) = play_failing(CriticErrorPolicy::Accept).await.unwrap();
    let first = &rec.attempts[0].1;
    assert_eq!(first.decision, Decision::Accepted);
    assert!(first.critique.is_none() && first.error.as_ref().is_some_and(|e| e.message.contains("down")), "the failure is on the attempt");
    assert_eq!(executed[0], click(1.0), "accepted: the proposal executed");
    assert_eq!(rec.attempts.iter().filter(|(s, _)| *s == 1).count(), 1);

    let (rec, _, seen) = play_failing(CriticErrorPolicy::Reject).await.unwrap();
    assert_eq!(rec.attempts[0].1.decision, Decision::Rejected);
    assert_eq!(rec.attempts.iter().filter(|(s, _)| *s == 1).count(), 2, "rejected: the agent regenerated");
    let (_, attempt, _, feedback) = &seen[1];
    assert_eq!(*attempt, 2);
    assert!(feedback[0].contains("could not judge"), "the agent is told why, not that its output was unreadable: {feedback:?}");
}

/// Abstains on every call.
struct Abstainer;

#[async_trait]
impl Critic for Abstainer {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("abstainer", "test critic")
    }
    async fn judge(&self, _ctx: &CriticContext<'_>, _p: &Proposal) -> Result<Critique, ComponentError> {
        Ok(Critique::abstention("nothing to judge by"))
    }
}

#[tokio::test]
async fn an_abstention_lets_the_proposal_execute_and_is_recorded_as_such() {
    let agent = QueueAgent::new(vec![p(click(5.0)), p(stop())]);
    let rec = Arc::new(Mutex::new(Record::default()));
    let mut env = Counter { journal: rec.clone(), ..Counter::default() };
    let t = task();
    let config = LoopConfig { unparseable_verdict: UnparseableVerdictPolicy::Reject, ..LoopConfig::default() };
    harness::run_episode(&mut env, &agent, &Abstainer, EpisodeSetup { task: &t, seed: 1, config: &config }, &mut Recorder(rec.clone())).await.unwrap();
    let rec = rec.lock().unwrap();
    assert_eq!(env.executed, vec![click(5.0), stop()], "never rejected, even where unreadable verdicts are");
    assert_eq!(rec.attempts.len(), 2);
    assert!(rec.attempts.iter().all(|(_, a)| a.critique.as_ref().is_some_and(|c| c.verdict == Verdict::Abstained)));
}

/// Records the seed of every call.
struct SeedAgent {
    spec: &'static str,
    seeds: Mutex<Vec<(usize, usize, u64)>>,
}

#[async_trait]
impl Agent for SeedAgent {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new(self.spec, "test agent")
    }
    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        self.seeds.lock().unwrap().push((ctx.step, ctx.attempt, ctx.seed));
        Ok(Proposal::parsed("click", if ctx.step < 3 { click(1.0) } else { stop() }))
    }
}

/// A critic with a name of its choosing that rejects every first attempt.
struct NamedCritic(&'static str);

#[async_trait]
impl Critic for NamedCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new(self.0, "test critic")
    }
    async fn judge(&self, ctx: &CriticContext<'_>, _p: &Proposal) -> Result<Critique, ComponentError> {
        Ok(Critique::with_verification("", ctx.attempt > 1))
    }
}

async fn agent_seeds(agent: &'static str, critic: &'static str, cell_seed: u64, task_id: &str) -> Vec<(usize, usize, u64)> {
    let a = SeedAgent { spec: agent, seeds: Mutex::new(vec![]) };
    let mut env = Counter::default();
    let t = TaskInfo { id: task_id.into(), ..task() };
    let config = LoopConfig::default();
    harness::run_episode(
        &mut env,
        &a,
        &NamedCritic(critic),
        EpisodeSetup { task: &t, seed: cell_seed, config: &config },
        &mut Recorder(Arc::new(Mutex::new(Record::default()))),
    )
    .await
    .unwrap();
    a.seeds.into_inner().unwrap()
}

#[tokio::test]
async fn the_agent_seed_depends_on_the_cell_never_on_the_critic() {
    // The counter world ignores the seed, so only the loop's seeding can make the draws differ.
    let base = agent_seeds("a", "rules", 1, "count").await;
    assert_eq!(base.len(), 6, "three steps of two attempts: {base:?}");
    assert_eq!(agent_seeds("a", "gpt-4o", 1, "count").await, base, "another critic: the same draws (common random numbers)");
    let distinct = |v: &[(usize, usize, u64)]| v.iter().map(|x| x.2).collect::<std::collections::BTreeSet<_>>().len();
    assert_eq!(distinct(&base), 6, "every (step, attempt) draws afresh");
    for other in [agent_seeds("a", "rules", 2, "count").await, agent_seeds("b", "rules", 1, "count").await, agent_seeds("a", "rules", 1, "other").await] {
        assert_eq!(other.len(), base.len());
        assert!(other.iter().zip(&base).all(|(x, y)| x.2 != y.2), "the cell's seed, agent and task change every draw");
    }
}

/// An environment whose evaluation must never be asked for.
struct NoChecker(Counter);

#[async_trait]
impl Environment for NoChecker {
    async fn reset(&mut self, task: &TaskInfo, seed: u64) -> Result<Observation, ComponentError> {
        self.0.reset(task, seed).await
    }
    async fn step(&mut self, action: &Action) -> Result<Transition, ComponentError> {
        self.0.step(action).await
    }
    async fn evaluate(&mut self) -> Result<f64, ComponentError> {
        Err(ComponentError::fatal("evaluate() was called for an instruction-only task"))
    }
}

#[tokio::test]
async fn an_instruction_only_task_ends_unscored_without_evaluation() {
    let agent = QueueAgent::new(vec![p(click(1.0)), p(stop())]);
    let critic = QueueCritic::new(vec![Verdict::Yes, Verdict::Yes], Privilege::None);
    let rec = Arc::new(Mutex::new(Record::default()));
    let mut env = NoChecker(Counter { journal: rec.clone(), ..Counter::default() });
    let t = TaskInfo { instruction: Some("count to one, then stop".into()), ..task() };
    assert!(!t.is_scored());
    let config = LoopConfig::default();
    let setup = EpisodeSetup { task: &t, seed: 1, config: &config };
    let summary = harness::run_episode(&mut env, &agent, &critic, setup, &mut Recorder(rec.clone())).await.unwrap();
    assert_eq!((summary.score, summary.steps, summary.stop_reason), (None, 2, StopReason::Terminated));
}

/// Clicks five times, then stops; reads two history screenshots and checks what it is shown.
struct WindowedAgent {
    seen: Mutex<Vec<Vec<bool>>>,
}

#[async_trait]
impl Agent for WindowedAgent {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("windowed", "reads two history screenshots")
    }
    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        self.seen.lock().unwrap().push(ctx.history.iter().map(|h| h.screenshot.png().is_ok()).collect());
        Ok(if ctx.history.len() < 5 { p(click(1.0)) } else { p(stop()) })
    }
    fn history_screenshots(&self) -> usize {
        2
    }
}

#[tokio::test]
async fn history_screenshots_past_the_window_the_components_read_are_released() {
    let agent = WindowedAgent { seen: Mutex::new(vec![]) };
    let rec = Arc::new(Mutex::new(Record::default()));
    let mut env = Counter { journal: rec.clone(), ..Counter::default() };
    let t = TaskInfo { max_steps: Some(10), ..task() };
    let config = LoopConfig::default();
    let setup = EpisodeSetup { task: &t, seed: 1, config: &config };
    harness::run_episode(&mut env, &agent, &QueueCritic::new(vec![], Privilege::None), setup, &mut Recorder(rec)).await.unwrap();
    let seen = agent.seen.into_inner().unwrap();
    assert_eq!(seen.len(), 6);
    for (step, pixels) in seen.iter().enumerate() {
        let kept = pixels.iter().rev().take_while(|p| **p).count();
        assert_eq!(kept, step.min(2), "step {}: the last two history screenshots keep their pixels: {pixels:?}", step + 1);
        assert!(pixels.iter().rev().skip(2).all(|p| !p), "step {}: older ones are released: {pixels:?}", step + 1);
    }
}

/// Prepares every history screenshot (as UI-TARS sends them) and records, before it does, how many
/// prepared images each one holds.
struct PreparingAgent {
    held: Mutex<Vec<Vec<usize>>>,
}

fn fake_prepare(png: &[u8]) -> Result<harness::model::ImageData, String> {
    Ok(harness::model::ImageData::new("image/png", Arc::from(png), "ab".repeat(32), Size::new(10, 10)))
}

#[async_trait]
impl Agent for PreparingAgent {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("preparing", "prepares its history screenshots")
    }
    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        self.held.lock().unwrap().push(ctx.history.iter().map(|h| h.screenshot.prepared_count()).collect());
        for shot in std::iter::once(&ctx.observation.screenshot).chain(ctx.history.iter().rev().take(3).map(|h| &h.screenshot)) {
            shot.prepared(harness::model::ImagePolicy::NATIVE_PNG, fake_prepare).unwrap();
        }
        Ok(if ctx.history.len() < 4 { p(click(1.0)) } else { p(stop()) })
    }
    fn history_screenshots(&self) -> usize {
        3
    }
}

/// Prepares the screen it judges under another policy (as OS-Oracle's client does) and reads no
/// history.
struct PreparingCritic;

#[async_trait]
impl Critic for PreparingCritic {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("preparing", "prepares the current screenshot")
    }
    async fn judge(&self, ctx: &CriticContext<'_>, _: &Proposal) -> Result<Critique, ComponentError> {
        ctx.observation.screenshot.prepared(harness::model::ImagePolicy::OS_ORACLE_API, fake_prepare).unwrap();
        Ok(Critique::new("fine", Verdict::Yes))
    }
}

#[tokio::test]
async fn history_screenshots_keep_only_the_images_still_asked_for() {
    let agent = PreparingAgent { held: Mutex::new(vec![]) };
    let rec = Arc::new(Mutex::new(Record::default()));
    let mut env = Counter { journal: rec.clone(), ..Counter::default() };
    let t = TaskInfo { max_steps: Some(10), ..task() };
    let config = LoopConfig::default();
    let setup = EpisodeSetup { task: &t, seed: 1, config: &config };
    harness::run_episode(&mut env, &agent, &PreparingCritic, setup, &mut Recorder(rec)).await.unwrap();
    let held = agent.held.into_inner().unwrap();
    assert_eq!(held.len(), 5);
    for (step, counts) in held.iter().enumerate() {
        // The screen of the step before still holds the agent's and the critic's images; older ones
        // in the window only the agent's, which it asks for every step; past the window, nothing.
        let expected: Vec<usize> = (0..step)
            .map(|i| {
                if i + 1 == step {
                    2
                } else if i + 3 < step {
                    0
                } else {
                    1
                }
            })
            .collect();
        assert_eq!(counts, &expected, "step {}", step + 1);
    }
}

/// Stores every observation's PNG in a folder, as the run directory does, and hands the loop
/// copies that read it back.
struct StoringRecorder {
    inner: Recorder,
    dir: std::path::PathBuf,
}

#[async_trait]
impl EpisodeObserver for StoringRecorder {
    async fn observation(&mut self, _step: usize, observation: &Observation) -> Result<(), ComponentError> {
        let shot = &observation.screenshot;
        std::fs::write(self.dir.join(format!("{}.png", shot.id())), &*shot.png().unwrap()).unwrap();
        Ok(())
    }
    async fn attempt(&mut self, step: usize, attempt: &Attempt) -> Result<(), ComponentError> {
        self.inner.attempt(step, attempt).await
    }
    async fn decision(&mut self, decision: &StepDecision) -> Result<(), ComponentError> {
        self.inner.decision(decision).await
    }
    fn stored_copy(&self, screenshot: &Screenshot) -> Option<Screenshot> {
        Some(screenshot.stored_at(self.dir.join(format!("{}.png", screenshot.id()))))
    }
}

/// Records each history screenshot's state and bytes as it reads them.
struct ReadingAgent {
    seen: Mutex<Vec<Vec<(bool, Option<Vec<u8>>)>>>,
}

#[async_trait]
impl Agent for ReadingAgent {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("reading", "reads two history screenshots")
    }
    async fn propose(&self, ctx: &AgentContext<'_>) -> Result<Proposal, ComponentError> {
        self.seen.lock().unwrap().push(ctx.history.iter().map(|h| (h.screenshot.is_stored(), h.screenshot.png().ok().map(|b| b.to_vec()))).collect());
        Ok(if ctx.history.len() < 5 { p(click(1.0)) } else { p(stop()) })
    }
    fn history_screenshots(&self) -> usize {
        2
    }
}

#[tokio::test]
async fn history_screenshots_are_read_back_from_where_the_observer_stored_them() {
    let tmp = tempfile::tempdir().unwrap();
    let agent = ReadingAgent { seen: Mutex::new(vec![]) };
    let rec = Arc::new(Mutex::new(Record::default()));
    let mut env = Counter { journal: rec.clone(), ..Counter::default() };
    let t = TaskInfo { max_steps: Some(10), ..task() };
    let config = LoopConfig::default();
    let setup = EpisodeSetup { task: &t, seed: 1, config: &config };
    let mut observer = StoringRecorder { inner: Recorder(rec), dir: tmp.path().to_path_buf() };
    harness::run_episode(&mut env, &agent, &QueueCritic::new(vec![], Privilege::None), setup, &mut observer).await.unwrap();
    let seen = agent.seen.into_inner().unwrap();
    assert_eq!(seen.len(), 6);
    for (step, history) in seen.iter().enumerate() {
        for (i, (stored, png)) in history.iter().enumerate() {
            if i + 2 >= history.len() {
                assert!(*stored, "step {}: history screenshot {i} is read from its file", step + 1);
                let want = std::fs::read(tmp.path().join(format!("{}.png", harness::observation::hex_sha256(png.as_deref().unwrap())))).unwrap();
                assert_eq!(png.as_deref(), Some(&want[..]), "step {}: the stored bytes", step + 1);
                assert!(want.starts_with(b"screen "), "{want:?}");
            } else {
                assert!(png.is_none(), "step {}: past the window, released", step + 1);
            }
        }
    }
}
