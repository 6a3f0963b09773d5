//! Where a coordinator's CPU goes, by stage of a step: screenshot decode, resize and encode,
//! content hashing, request and response JSON, journal appends, screenshot storage. Each stage
//! adds the calling thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`, so time spent preempted does
//! not count) to a process-wide total while counting is on; the fleet benchmark turns it on and
//! reads the totals. Off (the default), a measured section costs one relaxed atomic load.
//!
//! This module only counts; it knows nothing of the code it is called from.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use serde::Serialize;

/// A stage of a step that the coordinator spends CPU on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// PNG/JPEG bytes (or AndroidWorld's pixel lists) to pixels.
    ScreenshotDecode,
    /// Lanczos resampling to a model's bounds.
    ScreenshotResize,
    /// Pixels to the JPEG or PNG a request carries.
    ScreenshotEncode,
    /// SHA-256 of screenshots and prepared images (content ids, cache keys).
    ContentHash,
    /// Request bodies: JSON and the images' base64.
    RequestJson,
    /// Parsing model and environment responses.
    ResponseJson,
    /// Journal lines: serialising and writing (not the wait for the disk).
    Journal,
    /// Writing screenshots and scenes into the run directory.
    ScreenshotStorage,
}

impl Stage {
    /// Every stage, in report order.
    pub const ALL: [Stage; 8] = [
        Stage::ScreenshotDecode,
        Stage::ScreenshotResize,
        Stage::ScreenshotEncode,
        Stage::ContentHash,
        Stage::RequestJson,
        Stage::ResponseJson,
        Stage::Journal,
        Stage::ScreenshotStorage,
    ];

    /// Snake-case name, as in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::ScreenshotDecode => "screenshot_decode",
            Stage::ScreenshotResize => "screenshot_resize",
            Stage::ScreenshotEncode => "screenshot_encode",
            Stage::ContentHash => "content_hash",
            Stage::RequestJson => "request_json",
            Stage::ResponseJson => "response_json",
            Stage::Journal => "journal",
            Stage::ScreenshotStorage => "screenshot_storage",
        }
    }
}

static COUNTING: AtomicBool = AtomicBool::new(false);
static NANOS: [AtomicU64; Stage::ALL.len()] = [const { AtomicU64::new(0) }; Stage::ALL.len()];
// Stages nest (a hash inside a storage write): only the outermost one on a thread counts, so the
// totals add up without counting any CPU twice.
thread_local! {
    static DEPTH: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
}

/// Turn counting on or off for the whole process.
pub fn set_counting(on: bool) {
    COUNTING.store(on, Ordering::Relaxed);
}

/// CPU time this thread has used, nanoseconds (`CLOCK_THREAD_CPUTIME_ID`).
pub fn thread_cpu_nanos() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    u64::try_from(t.tv_sec).unwrap_or(0).saturating_mul(1_000_000_000).saturating_add(u64::try_from(t.tv_nsec).unwrap_or(0))
}

/// Run `f`, adding the CPU time it took on this thread to `stage` while counting is on.
pub fn measure<T>(stage: Stage, f: impl FnOnce() -> T) -> T {
    if !COUNTING.load(Ordering::Relaxed) {
        return f();
    }
    let outer = DEPTH.with(|d| {
        let depth = d.get();
        d.set(depth + 1);
        depth == 0
    });
    let start = if outer { thread_cpu_nanos() } else { 0 };
    let out = f();
    if outer {
        NANOS[stage as usize].fetch_add(thread_cpu_nanos().saturating_sub(start), Ordering::Relaxed);
    }
    DEPTH.with(|d| d.set(d.get().saturating_sub(1)));
    out
}

/// CPU seconds counted per stage so far, in [`Stage::ALL`]'s order.
pub fn totals() -> Vec<(Stage, f64)> {
    Stage::ALL.iter().map(|s| (*s, NANOS[*s as usize].load(Ordering::Relaxed) as f64 / 1e9)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spin(ms: u64) -> u64 {
        let until = std::time::Instant::now() + std::time::Duration::from_millis(ms);
        let mut n = 0u64;
        while std::time::Instant::now() < until {
            n = std::hint::black_box(n.wrapping_add(1));
        }
        n
    }

    #[test]
    fn counts_this_threads_cpu_once_when_stages_nest_and_nothing_when_off() {
        let of = |s: Stage| totals().into_iter().find(|(t, _)| *t == s).map(|(_, v)| v).unwrap_or_default();
        let before = (of(Stage::ScreenshotStorage), of(Stage::ContentHash), of(Stage::ResponseJson));
        set_counting(true);
        measure(Stage::ScreenshotStorage, || {
            spin(30);
            measure(Stage::ContentHash, || spin(30))
        });
        set_counting(false);
        measure(Stage::ResponseJson, || spin(30));
        let storage = of(Stage::ScreenshotStorage) - before.0;
        assert!(storage >= 0.05, "the outer stage holds both spins: {storage}");
        // Other tests of this binary may hash a little while counting is on; the 30 ms spin would show.
        assert!(of(Stage::ContentHash) - before.1 < 0.015, "the nested stage is not counted again");
        assert_eq!(of(Stage::ResponseJson), before.2, "nothing is counted while counting is off");
    }
}
