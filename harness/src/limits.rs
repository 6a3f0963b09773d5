//! Runs that police themselves: wall-clock limits on episodes and on environment calls, and stops
//! at an error rate or a spending cap.
//!
//! - An environment call past `env_call` is abandoned: the instance is told
//!   ([`Environment::abandon`], a pooled VM leaves its pool) and the call fails as a transient
//!   environment error, so the runner re-runs the episode on another instance as it does for a VM
//!   that died.
//! - An episode past `episode` ends as errored (role [`FailedRole::Runner`]); when its time ran out
//!   inside an environment call, that instance is abandoned too and the episode counts as one
//!   whose environment failed.
//! - `max_error_rate` stops *scheduling* once enough episodes of this invocation ended and the
//!   share that errored passed the limit; running episodes finish.
//! - `max_cost_usd` stops once everything the run directory spent (its tries' calls and its
//!   outcome judgements, earlier invocations included: money spent is spent) reaches the cap, and
//!   cuts off the running tries at their next step; cut tries have no `cell_end`, so a re-run
//!   (with the cap raised) resumes them. The outcome critics' pass ([`crate::outcome::judge_run`])
//!   watches the same cap after the episodes, letting its running judgements finish.
//!
//! Each stop is one `run_stopped` journal line; the report lists them. The error rate judges this
//! invocation only, so a resumed run gets a fresh look after the cause is fixed.
//!
//! [`FailedRole::Runner`]: crate::precritic::FailedRole::Runner

use std::future::Future;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use async_trait::async_trait;
use tokio::sync::watch;

use crate::action::Action;
use crate::component::{ComponentError, TaskInfo};
use crate::error::Error;
use crate::journal::RunStop;
use crate::observation::Observation;
use crate::record::{ExpertHint, StepLabel};
use crate::traits::{Environment, Transition};

/// Ended episodes an error rate needs before it can stop a run, unless told otherwise.
pub const DEFAULT_ERROR_RATE_MIN_EPISODES: usize = 10;

/// The limits a run polices itself with; the default has none.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLimits {
    /// Wall-clock limit per episode (one try of a cell).
    pub episode: Option<Duration>,
    /// Wall-clock limit per environment call (reset, step, evaluate, close).
    pub env_call: Option<Duration>,
    /// Stop scheduling when this share of ended episodes errored, in (0, 1].
    pub max_error_rate: Option<f64>,
    /// Ended episodes needed before `max_error_rate` is judged.
    pub error_rate_min_episodes: usize,
    /// Stop when the run directory's spend reaches this many US dollars.
    pub max_cost_usd: Option<f64>,
}

impl Default for RunLimits {
    fn default() -> Self {
        RunLimits { episode: None, env_call: None, max_error_rate: None, error_rate_min_episodes: DEFAULT_ERROR_RATE_MIN_EPISODES, max_cost_usd: None }
    }
}

impl RunLimits {
    /// Check the limits make sense.
    pub fn validate(&self) -> Result<(), Error> {
        for (name, d) in [("--episode-timeout", self.episode), ("--env-call-timeout", self.env_call)] {
            if d.is_some_and(|d| d.is_zero()) {
                return Err(Error::Plan(format!("{name} must be more than 0 seconds")));
            }
        }
        if let Some(r) = self.max_error_rate {
            if !(r > 0.0 && r <= 1.0) {
                return Err(Error::Plan(format!("--max-error-rate must be in (0, 1] (a share of episodes, 0.5 = half), not {r}")));
            }
        }
        if self.error_rate_min_episodes == 0 {
            return Err(Error::Plan("--error-rate-min-episodes must be at least 1".into()));
        }
        if let Some(c) = self.max_cost_usd {
            if !(c.is_finite() && c >= 0.0) {
                return Err(Error::Plan(format!("--max-cost must be a non-negative number of US dollars, not {c}")));
            }
        }
        Ok(())
    }
}

/// Watches one invocation against its limits. Shared by every cell task.
#[derive(Debug)]
pub(crate) struct Monitor {
    limits: RunLimits,
    spent_usd: Mutex<f64>,
    ended: AtomicUsize,
    errored: AtomicUsize,
    running: AtomicUsize,
    stop: watch::Sender<Option<RunStop>>,
    gate: Mutex<()>,
}

impl Monitor {
    /// A monitor for a run directory whose earlier tries spent `spent_before` dollars.
    pub(crate) fn new(limits: RunLimits, spent_before: f64) -> Monitor {
        let (stop, _) = watch::channel(None);
        Monitor {
            limits,
            spent_usd: Mutex::new(spent_before),
            ended: AtomicUsize::new(0),
            errored: AtomicUsize::new(0),
            running: AtomicUsize::new(0),
            stop,
            gate: Mutex::new(()),
        }
    }

    /// The limits watched.
    pub(crate) fn limits(&self) -> &RunLimits {
        &self.limits
    }

    /// A cell task begins (counted as in flight until [`Monitor::leave`]).
    pub(crate) fn enter(&self) {
        self.running.fetch_add(1, Ordering::SeqCst);
    }

    /// A cell task ends.
    pub(crate) fn leave(&self) {
        self.running.fetch_sub(1, Ordering::SeqCst);
    }

    /// Held while a try's start is checked and journaled, and while a stop is journaled.
    pub(crate) fn start_gate(&self) -> std::sync::MutexGuard<'_, ()> {
        self.gate.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Tries running now.
    pub(crate) fn in_flight(&self) -> usize {
        self.running.load(Ordering::SeqCst)
    }

    /// Check the spend as it stands (the cap may already be reached when a run resumes).
    pub(crate) fn check_spend(&self) -> Option<RunStop> {
        self.add_spend(0.0)
    }

    /// Count `usd` more spent; returns the stop when this call is the one that caused it.
    pub(crate) fn add_spend(&self, usd: f64) -> Option<RunStop> {
        let spent = {
            let mut s = self.spent_usd.lock().unwrap_or_else(|p| p.into_inner());
            *s += usd;
            *s
        };
        let cap = self.limits.max_cost_usd?;
        (spent >= cap).then_some(RunStop::Cost { spent_usd: spent, max_cost_usd: cap }).and_then(|stop| self.trigger(stop))
    }

    /// Count an ended episode; returns the stop when this call is the one that caused it.
    pub(crate) fn episode_ended(&self, errored: bool) -> Option<RunStop> {
        let ended = self.ended.fetch_add(1, Ordering::SeqCst) + 1;
        let errored = if errored { self.errored.fetch_add(1, Ordering::SeqCst) + 1 } else { self.errored.load(Ordering::SeqCst) };
        let limit = self.limits.max_error_rate?;
        let min = self.limits.error_rate_min_episodes;
        let past = ended >= min && errored as f64 > limit * ended as f64;
        past.then_some(RunStop::ErrorRate { errored, ended, max_error_rate: limit, min_episodes: min }).and_then(|stop| self.trigger(stop))
    }

    fn trigger(&self, stop: RunStop) -> Option<RunStop> {
        let mut fired = None;
        self.stop.send_if_modified(|current| {
            if current.is_some() {
                return false;
            }
            *current = Some(stop.clone());
            fired = Some(stop.clone());
            true
        });
        fired
    }

    /// The stop, once there is one.
    pub(crate) fn stopped(&self) -> Option<RunStop> {
        self.stop.borrow().clone()
    }

    /// Resolves when the run stops at a limit.
    pub(crate) async fn wait_stop(&self) {
        let mut rx = self.stop.subscribe();
        // The sender lives as long as `self`, so the wait ends only by a stop.
        let _ = rx.wait_for(Option::is_some).await;
    }

    /// Resolves when the run stops at a limit that cuts off running tries.
    pub(crate) async fn wait_cut(&self) {
        let mut rx = self.stop.subscribe();
        let _ = rx.wait_for(|s| s.as_ref().is_some_and(cuts_in_flight)).await;
    }
}

/// Whether a stop cuts off the tries that are running (a spending cap) or lets them finish.
pub(crate) fn cuts_in_flight(stop: &RunStop) -> bool {
    matches!(stop, RunStop::Cost { .. })
}

/// Run `call` under `limit`; `Err(())` when the time ran out.
pub(crate) async fn bounded<T>(limit: Option<Duration>, call: impl Future<Output = T>) -> Result<T, ()> {
    match limit {
        Some(d) => tokio::time::timeout(d, call).await.map_err(|_| ()),
        None => Ok(call.await),
    }
}

/// An environment whose calls are bounded in time, and which knows which call was under way when
/// its episode was dropped.
pub(crate) struct TimedEnvironment<'a> {
    inner: &'a mut dyn Environment,
    limit: Option<Duration>,
    in_call: Option<&'static str>,
}

impl<'a> TimedEnvironment<'a> {
    pub(crate) fn new(inner: &'a mut dyn Environment, limit: Option<Duration>) -> Self {
        TimedEnvironment { inner, limit, in_call: None }
    }

    /// The call that was under way when the episode stopped polling (its own limit ran out).
    pub(crate) fn interrupted_call(&self) -> Option<&'static str> {
        self.in_call
    }

    /// Tell the instance it is given up on.
    pub(crate) fn abandon(&mut self, why: &str) {
        self.inner.abandon(why);
    }

    fn settle<T>(&mut self, call: &'static str, r: Result<Result<T, ComponentError>, ()>) -> Result<T, ComponentError> {
        self.in_call = None;
        match r {
            Ok(r) => r,
            Err(()) => {
                let secs = self.limit.map(|d| d.as_secs_f64()).unwrap_or_default();
                let why = format!("the environment's `{call}` call did not answer within --env-call-timeout {secs} s; the instance was abandoned");
                self.inner.abandon(&why);
                Err(ComponentError::transient(why))
            }
        }
    }
}

#[async_trait]
impl Environment for TimedEnvironment<'_> {
    async fn reset(&mut self, task: &TaskInfo, seed: u64) -> Result<Observation, ComponentError> {
        self.in_call = Some("reset");
        let r = bounded(self.limit, self.inner.reset(task, seed)).await;
        self.settle("reset", r)
    }

    async fn step(&mut self, action: &Action) -> Result<Transition, ComponentError> {
        self.in_call = Some("step");
        let r = bounded(self.limit, self.inner.step(action)).await;
        self.settle("step", r)
    }

    async fn evaluate(&mut self) -> Result<f64, ComponentError> {
        self.in_call = Some("evaluate");
        let r = bounded(self.limit, self.inner.evaluate()).await;
        self.settle("evaluate", r)
    }

    fn expert_hint(&self) -> Option<ExpertHint> {
        self.inner.expert_hint()
    }

    fn label(&self, action: &Action) -> Option<StepLabel> {
        self.inner.label(action)
    }

    fn abandon(&mut self, why: &str) {
        self.inner.abandon(why);
    }

    async fn close(&mut self) {
        if bounded(self.limit, self.inner.close()).await.is_err() {
            self.inner.abandon("closing it did not answer within --env-call-timeout");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(rate: Option<f64>, cost: Option<f64>) -> RunLimits {
        RunLimits { max_error_rate: rate, error_rate_min_episodes: 4, max_cost_usd: cost, ..RunLimits::default() }
    }

    #[test]
    fn the_error_rate_waits_for_its_minimum_then_fires_once() {
        let m = Monitor::new(limits(Some(0.5), None), 0.0);
        assert_eq!(m.episode_ended(true), None);
        assert_eq!(m.episode_ended(true), None);
        assert_eq!(m.episode_ended(true), None, "3 of 3 errored, but the minimum is 4");
        let stop = m.episode_ended(false).expect("3 of 4 > 50 %");
        assert_eq!(stop, RunStop::ErrorRate { errored: 3, ended: 4, max_error_rate: 0.5, min_episodes: 4 });
        assert_eq!(m.episode_ended(true), None, "a stop fires once");
        assert_eq!(m.stopped(), Some(stop));
        assert!(!cuts_in_flight(&m.stopped().unwrap()));
    }

    #[test]
    fn exactly_at_the_rate_does_not_stop() {
        let m = Monitor::new(limits(Some(0.5), None), 0.0);
        for errored in [true, false, true, false] {
            assert_eq!(m.episode_ended(errored), None);
        }
    }

    #[test]
    fn the_spend_counts_earlier_tries_and_stops_at_the_cap() {
        let m = Monitor::new(limits(None, Some(1.0)), 0.75);
        assert_eq!(m.check_spend(), None);
        assert_eq!(m.add_spend(0.2), None);
        let stop = m.add_spend(0.1).expect("1.05 reaches 1.00");
        assert!(matches!(stop, RunStop::Cost { spent_usd, max_cost_usd } if (spent_usd - 1.05).abs() < 1e-9 && max_cost_usd == 1.0));
        assert!(cuts_in_flight(&stop));
        assert_eq!(Monitor::new(limits(None, Some(1.0)), 1.0).check_spend().map(|s| cuts_in_flight(&s)), Some(true), "already at the cap");
        assert_eq!(Monitor::new(limits(None, None), 1e9).check_spend(), None, "no cap, no stop");
    }

    #[test]
    fn limits_are_validated() {
        assert!(limits(Some(0.0), None).validate().is_err());
        assert!(limits(Some(1.5), None).validate().is_err());
        assert!(limits(None, Some(-1.0)).validate().is_err());
        assert!(RunLimits { episode: Some(Duration::ZERO), ..RunLimits::default() }.validate().is_err());
        assert!(limits(Some(1.0), Some(0.0)).validate().is_ok());
    }

    #[tokio::test]
    async fn a_hung_call_is_abandoned_as_a_transient_error() {
        struct Recorder(Vec<String>);
        #[async_trait]
        impl Environment for Recorder {
            async fn reset(&mut self, _task: &TaskInfo, _seed: u64) -> Result<Observation, ComponentError> {
                std::future::pending().await
            }
            async fn step(&mut self, _action: &Action) -> Result<Transition, ComponentError> {
                std::future::pending().await
            }
            async fn evaluate(&mut self) -> Result<f64, ComponentError> {
                Ok(0.5)
            }
            fn abandon(&mut self, why: &str) {
                self.0.push(why.to_string());
            }
        }
        let task = TaskInfo { id: "t".into(), platform: crate::Platform::Desktop, app: "a".into(), title: "t".into(), max_steps: None, instruction: None };
        let mut env = Recorder(vec![]);
        let mut timed = TimedEnvironment::new(&mut env, Some(Duration::from_millis(20)));
        let e = timed.reset(&task, 0).await.unwrap_err();
        assert_eq!(e.class, crate::ErrorClass::Transient);
        assert!(e.message.contains("`reset`") && e.message.contains("--env-call-timeout"), "{}", e.message);
        assert_eq!(timed.interrupted_call(), None, "the call ended (by its limit)");
        assert_eq!(timed.evaluate().await.unwrap(), 0.5, "calls that answer pass through");
        assert_eq!(env.0.len(), 1, "abandoned once: {:?}", env.0);

        // Dropped mid-call (the episode's own limit), the wrapper says which call was under way.
        let mut hangs = Recorder(vec![]);
        let mut timed = TimedEnvironment::new(&mut hangs, None);
        assert!(tokio::time::timeout(Duration::from_millis(20), timed.reset(&task, 0)).await.is_err());
        assert_eq!(timed.interrupted_call(), Some("reset"));
    }
}
