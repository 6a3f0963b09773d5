//! What the fleet benchmark (`precritic perf fleet`) measures of one coordinator: steps per second
//! in the steady part of a time-bounded run against Little's law (concurrency over the step's
//! latency), the coordinator process's CPU per step, its resident memory and open sockets over
//! time, the bytes its run directory grows by per step, and the spread of step times. Whoever runs
//! it supplies the run (components talking to loopback servers in another process, so that the
//! servers' CPU is not the coordinator's); this module only watches and sums up.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use serde::Serialize;

use crate::cpu_stages::{self, Stage};
use crate::journal::CellKey;
use crate::runner::{CellOutcome, RunObserver};

/// Records when each step's decision reached the journal, per cell.
#[derive(Debug)]
pub struct StepProbe {
    start: Instant,
    steps: Mutex<Vec<f64>>,
    last_by_cell: Mutex<HashMap<String, f64>>,
    /// Each step's decision time and the time since its cell's previous decision.
    step_times: Mutex<Vec<(f64, f64)>>,
    errored: AtomicU64,
}

impl StepProbe {
    /// A probe whose clock starts now.
    pub fn new() -> StepProbe {
        StepProbe {
            start: Instant::now(),
            steps: Mutex::new(Vec::new()),
            last_by_cell: Mutex::new(HashMap::new()),
            step_times: Mutex::new(Vec::new()),
            errored: AtomicU64::new(0),
        }
    }

    /// Seconds since the probe started.
    pub fn elapsed(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
        m.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Steps whose decision came within `[from, to)` seconds.
    pub fn steps_between(&self, from: f64, to: f64) -> usize {
        Self::lock(&self.steps).iter().filter(|t| **t >= from && **t < to).count()
    }

    /// Steps so far.
    pub fn steps(&self) -> usize {
        Self::lock(&self.steps).len()
    }

    /// Times between one cell's consecutive decisions, sorted.
    pub fn step_times(&self) -> Vec<f64> {
        let mut v: Vec<f64> = Self::lock(&self.step_times).iter().map(|&(_, took)| took).collect();
        v.sort_by(f64::total_cmp);
        v
    }

    /// Mean time between one cell's consecutive decisions, over the steps decided within
    /// `[from, to)`; `None` when there are none.
    pub fn mean_step_time_between(&self, from: f64, to: f64) -> Option<f64> {
        let times = Self::lock(&self.step_times);
        let (sum, n) = times.iter().filter(|(at, _)| *at >= from && *at < to).fold((0.0, 0usize), |(sum, n), (_, took)| (sum + took, n + 1));
        (n > 0).then(|| sum / n as f64)
    }

    /// [`RunObserver::step_done`] at `t` seconds.
    fn record_step(&self, cell: &CellKey, t: f64) {
        Self::lock(&self.steps).push(t);
        let previous = Self::lock(&self.last_by_cell).insert(cell.to_string(), t);
        if let Some(p) = previous {
            Self::lock(&self.step_times).push((t, t - p));
        }
    }

    /// Episodes that errored.
    pub fn errored(&self) -> u64 {
        self.errored.load(Ordering::Relaxed)
    }
}

impl Default for StepProbe {
    fn default() -> Self {
        StepProbe::new()
    }
}

impl RunObserver for StepProbe {
    fn step_done(&self, cell: &CellKey) {
        self.record_step(cell, self.elapsed());
    }

    fn cell_done(&self, _cell: &CellKey, outcome: &CellOutcome) {
        if outcome.status == crate::journal::CellStatus::Errored {
            self.errored.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// One look at the coordinator process.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProcessSample {
    /// Seconds since the run began.
    pub at: f64,
    /// CPU seconds the process used so far (user + system, all threads).
    pub cpu_seconds: f64,
    /// Of those, the seconds that taking the earlier samples cost: the benchmark's instrument,
    /// not the coordinator's work (counting sockets reads a link per open file, ~2 000 a sample at
    /// 1 024 episodes: a fifth of a millisecond a step if it were counted).
    pub sampling_cpu_seconds: f64,
    /// Resident memory, bytes.
    pub rss_bytes: u64,
    /// Open sockets.
    pub sockets: usize,
    /// CPU seconds counted per stage so far ([`cpu_stages::totals`], in [`Stage::ALL`]'s order;
    /// zeros unless counting is on).
    pub stage_cpu_seconds: [f64; Stage::ALL.len()],
}

/// Sample this process from `/proc/self` (Linux); `None` elsewhere.
pub fn sample_process(at: f64) -> Option<ProcessSample> {
    static SAMPLING_NANOS: AtomicU64 = AtomicU64::new(0);
    let started = cpu_stages::thread_cpu_nanos();
    // Read before this sample's own work, as `/proc/self/stat` is.
    let sampling_cpu_seconds = SAMPLING_NANOS.load(Ordering::Relaxed) as f64 / 1e9;
    let sample = look_at_process(at, sampling_cpu_seconds);
    SAMPLING_NANOS.fetch_add(cpu_stages::thread_cpu_nanos().saturating_sub(started), Ordering::Relaxed);
    sample
}

fn look_at_process(at: f64, sampling_cpu_seconds: f64) -> Option<ProcessSample> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name, which sits in parentheses and may hold spaces.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the whole line, 11 and 12 after the name.
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let rss_kb: u64 = status.lines().find_map(|l| l.strip_prefix("VmRSS:"))?.split_whitespace().next()?.parse().ok()?;
    let sockets = std::fs::read_dir("/proc/self/fd")
        .ok()?
        .flatten()
        .filter(|e| std::fs::read_link(e.path()).is_ok_and(|t| t.to_string_lossy().starts_with("socket:")))
        .count();
    // Linux reports CPU time in USER_HZ ticks, 100 per second on every architecture it supports.
    let mut stage_cpu_seconds = [0.0; Stage::ALL.len()];
    for (slot, (_, seconds)) in stage_cpu_seconds.iter_mut().zip(cpu_stages::totals()) {
        *slot = seconds;
    }
    Some(ProcessSample { at, cpu_seconds: ticks / 100.0, sampling_cpu_seconds, rss_bytes: rss_kb * 1024, sockets, stage_cpu_seconds })
}

/// Bytes under `dir`.
pub fn bytes_under(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => bytes_under(&e.path()),
            Ok(_) => e.metadata().map(|m| m.len()).unwrap_or(0),
            Err(_) => 0,
        })
        .sum()
}

/// One concurrency level of the benchmark.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FleetRow {
    /// Episodes at once.
    pub concurrent: usize,
    /// The injected latency of one step (agent, critic, action, settle, screenshot), seconds.
    pub step_latency_s: f64,
    /// Little's law: concurrency over step latency.
    pub ideal_steps_per_s: f64,
    /// Steps per second over the steady window, counted.
    pub steps_per_s: f64,
    /// `steps_per_s / ideal_steps_per_s`.
    pub share_of_ideal: f64,
    /// Steps per second by Little's law from the steps' own durations: episodes at once over the
    /// mean time between an episode's consecutive decisions within the steady window. Episodes
    /// that start together step in waves, and a count moves with how many waves the window holds
    /// (a 40 s window over 15 s steps holds two or three); this does not.
    pub littles_law_steps_per_s: f64,
    /// `littles_law_steps_per_s / ideal_steps_per_s`: the injected step latency over the mean
    /// step's duration.
    pub littles_law_share_of_ideal: f64,
    /// Coordinator CPU per step over the steady window, milliseconds (the benchmark's own
    /// sampling of the process taken out).
    pub cpu_ms_per_step: f64,
    /// The part of `cpu_ms_per_step` each stage took (`cpu_stages`), then `other`: what no stage
    /// counts (HTTP over the sockets, the async runtime, the kernel's copies, the loop itself).
    pub cpu_ms_per_step_by_stage: Vec<StageShare>,
    /// Coordinator CPU over the steady window, in cores.
    pub cpu_cores: f64,
    /// Resident memory at the start of the steady window, MB.
    pub rss_start_mb: f64,
    /// Resident memory at the end, MB.
    pub rss_end_mb: f64,
    /// Peak resident memory, MB.
    pub rss_peak_mb: f64,
    /// Peak open sockets.
    pub sockets_peak: usize,
    /// Run-directory bytes per step.
    pub bytes_per_step: f64,
    /// Median time between one episode's decisions, seconds.
    pub step_time_p50_s: f64,
    /// 99th percentile of it.
    pub step_time_p99_s: f64,
    /// Steps in the whole run.
    pub steps: usize,
    /// Episodes that errored (0 expected).
    pub errored: u64,
    /// The steady window, seconds from the start.
    pub window_s: (f64, f64),
    /// The coordinator at each tenth of the run: whether memory levels off or keeps growing.
    pub timeline: Vec<TimelinePoint>,
}

/// The coordinator at one moment of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimelinePoint {
    /// Seconds from the start.
    pub at_s: f64,
    /// Resident memory, MB.
    pub rss_mb: f64,
    /// Open sockets.
    pub sockets: usize,
    /// Steps done so far.
    pub steps: usize,
}

/// One stage's CPU per step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageShare {
    /// A [`Stage`]'s name, or `other`.
    pub stage: &'static str,
    /// Milliseconds per step.
    pub ms_per_step: f64,
}

/// Sum up a run: `samples` in time order, the steady window `[from, to)`.
pub fn summarise(concurrent: usize, step_latency_s: f64, probe: &StepProbe, samples: &[ProcessSample], window: (f64, f64), run_dir_bytes: u64) -> FleetRow {
    let (from, to) = window;
    let steps_in_window = probe.steps_between(from, to);
    let span = (to - from).max(1e-9);
    let steps_per_s = steps_in_window as f64 / span;
    let ideal = concurrent as f64 / step_latency_s.max(1e-9);
    let littles_law = probe.mean_step_time_between(from, to).map_or(f64::NAN, |mean| concurrent as f64 / mean.max(1e-9));
    let at_or_before = |t: f64| samples.iter().rev().find(|s| s.at <= t).or(samples.first()).copied();
    let (start, end) = (at_or_before(from), at_or_before(to));
    let (cpu, rss_start, rss_end, sample_span) = match (start, end) {
        (Some(a), Some(b)) => {
            ((b.cpu_seconds - a.cpu_seconds) - (b.sampling_cpu_seconds - a.sampling_cpu_seconds), a.rss_bytes, b.rss_bytes, (b.at - a.at).max(1e-9))
        }
        _ => (f64::NAN, 0, 0, span),
    };
    let steps_in_samples = match (start, end) {
        (Some(a), Some(b)) => probe.steps_between(a.at, b.at),
        _ => steps_in_window,
    };
    let per_step = |seconds: f64| 1000.0 * seconds / steps_in_samples.max(1) as f64;
    let mut by_stage: Vec<StageShare> = match (start, end) {
        (Some(a), Some(b)) => Stage::ALL
            .iter()
            .enumerate()
            .map(|(i, s)| StageShare { stage: s.as_str(), ms_per_step: per_step(b.stage_cpu_seconds[i] - a.stage_cpu_seconds[i]) })
            .collect(),
        _ => vec![],
    };
    let counted: f64 = by_stage.iter().map(|s| s.ms_per_step).sum();
    by_stage.push(StageShare { stage: "other", ms_per_step: per_step(cpu) - counted });
    let times = probe.step_times();
    let quantile = |xs: &[f64], q| if xs.is_empty() { f64::NAN } else { crate::stats::quantile_sorted(xs, q) };
    let mb = |b: u64| b as f64 / 1e6;
    let steps = probe.steps();
    FleetRow {
        concurrent,
        step_latency_s,
        ideal_steps_per_s: ideal,
        steps_per_s,
        share_of_ideal: steps_per_s / ideal,
        littles_law_steps_per_s: littles_law,
        littles_law_share_of_ideal: littles_law / ideal,
        cpu_ms_per_step: per_step(cpu),
        cpu_ms_per_step_by_stage: by_stage,
        cpu_cores: cpu / sample_span,
        rss_start_mb: mb(rss_start),
        rss_end_mb: mb(rss_end),
        rss_peak_mb: mb(samples.iter().map(|s| s.rss_bytes).max().unwrap_or(0)),
        sockets_peak: samples.iter().map(|s| s.sockets).max().unwrap_or(0),
        bytes_per_step: run_dir_bytes as f64 / steps.max(1) as f64,
        step_time_p50_s: quantile(&times, 0.5),
        step_time_p99_s: quantile(&times, 0.99),
        steps,
        errored: probe.errored(),
        window_s: window,
        timeline: (1..=10)
            .filter_map(|tenth| at_or_before(to * f64::from(tenth) / 10.0))
            .map(|s| TimelinePoint { at_s: s.at, rss_mb: mb(s.rss_bytes), sockets: s.sockets, steps: probe.steps_between(0.0, s.at) })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_can_be_sampled() {
        let s = sample_process(0.0).expect("/proc/self on Linux");
        assert!(s.rss_bytes > 1_000_000 && s.cpu_seconds >= 0.0);
        let next = sample_process(0.0).expect("/proc/self on Linux");
        assert!(next.sampling_cpu_seconds > s.sampling_cpu_seconds, "the first sample's own CPU is counted as the instrument's");
    }

    #[test]
    fn a_probe_counts_steps_and_step_times_per_cell() {
        let probe = StepProbe::new();
        let cell = |t: &str| CellKey { task: t.into(), seed: 0, agent: "a".into(), critic: "c".into() };
        probe.step_done(&cell("x"));
        probe.step_done(&cell("y"));
        std::thread::sleep(std::time::Duration::from_millis(20));
        probe.step_done(&cell("x"));
        assert_eq!(probe.steps(), 3);
        let times = probe.step_times();
        assert_eq!(times.len(), 1, "one cell had two steps");
        assert!(times[0] >= 0.02);
        let samples = [
            ProcessSample {
                at: 0.0,
                cpu_seconds: 1.0,
                sampling_cpu_seconds: 0.01,
                rss_bytes: 10_000_000,
                sockets: 3,
                stage_cpu_seconds: [0.0; Stage::ALL.len()],
            },
            // 0.06 s of the 0.36 s were the samples' own: not the coordinator's.
            ProcessSample {
                at: 10.0,
                cpu_seconds: 1.36,
                sampling_cpu_seconds: 0.07,
                rss_bytes: 12_000_000,
                sockets: 5,
                stage_cpu_seconds: [0.03, 0.0, 0.0, 0.0, 0.0, 0.0, 0.09, 0.0],
            },
        ];
        let row = summarise(2, 4.0, &probe, &samples, (0.0, 10.0), 3000);
        assert_eq!(row.ideal_steps_per_s, 0.5);
        assert!((row.cpu_ms_per_step - 100.0).abs() < 1e-6, "0.3 s of CPU over 3 steps: {}", row.cpu_ms_per_step);
        assert_eq!((row.sockets_peak, row.bytes_per_step), (5, 1000.0));
        let ms = |name: &str| row.cpu_ms_per_step_by_stage.iter().find(|s| s.stage == name).map(|s| s.ms_per_step).unwrap();
        assert!((ms("screenshot_decode") - 10.0).abs() < 1e-6 && (ms("journal") - 30.0).abs() < 1e-6);
        assert!((ms("other") - 60.0).abs() < 1e-6, "what no stage counted: {}", ms("other"));
        // Each tenth of the run reads the last sample taken by then.
        let at: Vec<(f64, f64, usize)> = row.timeline.iter().map(|p| (p.at_s, p.rss_mb, p.sockets)).collect();
        assert_eq!(at.len(), 10);
        assert_eq!((at[0], at[9]), ((0.0, 10.0, 3), (10.0, 12.0, 5)));
    }

    #[test]
    fn littles_law_does_not_move_with_where_the_window_falls_among_waves() {
        // Eight episodes started together, each stepping every 15 s: their decisions come in
        // waves at 15, 30, 45 ... s. A 40 s window holds two or three waves depending on where it
        // starts; the mean step duration is 15 s wherever it is.
        let probe = StepProbe::new();
        for wave in 1..=8 {
            for episode in 0..8 {
                let cell = CellKey { task: format!("t{episode}"), seed: 0, agent: "a".into(), critic: "c".into() };
                probe.record_step(&cell, 15.0 * wave as f64 + 0.01 * episode as f64);
            }
        }
        let sample =
            |at| ProcessSample { at, cpu_seconds: 0.0, sampling_cpu_seconds: 0.0, rss_bytes: 0, sockets: 0, stage_cpu_seconds: [0.0; Stage::ALL.len()] };
        let ideal = 8.0 / 15.0;
        let mut counted = Vec::new();
        for from in [20.0, 29.0] {
            let row = summarise(8, 15.0, &probe, &[sample(0.0), sample(from + 40.0)], (from, from + 40.0), 0);
            assert!((row.littles_law_steps_per_s - ideal).abs() < 1e-9, "{} from {from}", row.littles_law_steps_per_s);
            assert!((row.littles_law_share_of_ideal - 1.0).abs() < 1e-9);
            counted.push(row.share_of_ideal);
        }
        // The count holds two waves from 20 s (30, 45) and three from 29 s (30, 45, 60).
        assert_eq!(counted, [16.0 / 40.0 / ideal, 24.0 / 40.0 / ideal]);
        assert_eq!(probe.mean_step_time_between(0.0, 15.5), None, "the first wave has no previous decision");
    }
}
