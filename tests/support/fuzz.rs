//! A fuzz harness for the parsers that read outside data, on the stable toolchain.
//!
//! cargo-fuzz needs nightly; this is a seeded mutation fuzzer in plain Rust instead: every target
//! starts from real inputs (the shipped OS-Critic Bench rows, the UI-TARS and Qwen2.5-VL output
//! cases of the unit tests, real OSWorld accessibility dumps, verdict goldens), mutates them with
//! structure-aware and byte-level operators — numbers swapped for `nan`, `inf`, `1e400` and other
//! edge values, tokens inserted, ranges deleted or duplicated, seeds spliced — and calls the parser
//! under `catch_unwind`, checking a property besides "no panic" where one holds (an action that
//! parses round-trips through JSON and the Python-literal form). Runs are deterministic in their
//! seed.
//!
//! Used by `cargo bench --bench fuzz_parsers` (millions of inputs, not in CI) and by the smoke
//! test `tests/fuzz_smoke.rs` (a few thousand per target, plus canaries that prove the mutator
//! reaches the inputs that once panicked).

#![allow(dead_code, unreachable_pub, missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use harness::rng::Rng;
use harness::{Action, Platform, Size};

/// One parser under test: its name, its seeds, and the call (which may panic to report a broken
/// property).
pub struct Target {
    pub name: &'static str,
    pub seeds: Vec<String>,
    pub run: fn(&str),
}

/// What a campaign on one target found.
#[derive(Debug, Clone, Default)]
pub struct Finding {
    pub target: &'static str,
    pub inputs: u64,
    pub panics: u64,
    /// The first panicking input and its message.
    pub first: Option<(String, String)>,
    pub elapsed: Duration,
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("fuzz seeds: {}: {e}", p.display()))
}

/// Seeds separated by lines of `=====`.
fn seed_file(name: &str) -> Vec<String> {
    read(&root().join("tests/fuzz_seeds").join(name)).split("\n=====\n").map(|s| s.trim_end_matches('\n').to_string()).collect()
}

fn bench_rows() -> Vec<String> {
    let mut rows = vec![];
    for f in ["mobile.jsonl", "desktop.jsonl", "web.jsonl"] {
        rows.extend(read(&root().join("bench/sim").join(f)).lines().step_by(7).take(40).map(str::to_string));
    }
    rows
}

fn bench_actions() -> Vec<String> {
    let mut out = vec![];
    for row in bench_rows() {
        let v: serde_json::Value = serde_json::from_str(&row).unwrap();
        out.push(v["current_action"].as_str().unwrap().to_string());
        if let Ok(a) = Action::parse(v["current_action"].as_str().unwrap()) {
            out.push(a.to_python_repr());
        }
    }
    out.sort();
    out.dedup();
    out
}

fn verdict_texts() -> Vec<String> {
    read(&root().join("critics/tests/golden/verdicts.jsonl"))
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["critic_output"].as_str().unwrap_or("").to_string())
        .collect()
}

fn a11y_dumps() -> Vec<String> {
    ["osworld_a11y_gedit.xml", "osworld_a11y_gtk.xml"].iter().map(|f| read(&root().join("envs/tests/data").join(f))).collect()
}

/// An action that parsed must survive a trip through its own serialisations unchanged: a value
/// JSON cannot hold (NaN, infinities) would come back as `null` and break this.
fn round_trips(a: &Action) {
    let json = a.to_json_string();
    let again = Action::parse(&json).unwrap_or_else(|e| panic!("{json} no longer parses: {e}"));
    assert_eq!(&again, a, "JSON round trip of {json}");
    let py = a.to_python_repr();
    let again = Action::parse(&py).unwrap_or_else(|e| panic!("{py} no longer parses: {e}"));
    assert_eq!(&again, a, "Python-literal round trip of {py}");
    let screen = Size::new(1920, 1080);
    let space = harness::CoordinateSpace::Resized { size: Size::new(1932, 1092) };
    let _ = a.to_space(screen, space).from_space(screen, space);
}

fn target_action(s: &str) {
    if let Ok(a) = Action::parse(s) {
        round_trips(&a);
    }
}

fn target_verdict(s: &str) {
    let _ = critics::verdict::parse(s);
    let _ = critics::verdict::extract_verification_literal(s);
}

const SCREENS: [(Platform, Size, Size); 3] = [
    (Platform::Desktop, Size { width: 1920, height: 1080 }, Size { width: 1920, height: 1080 }),
    (Platform::Mobile, Size { width: 1080, height: 2400 }, Size { width: 1092, height: 2408 }),
    (Platform::Web, Size { width: 1280, height: 800 }, Size { width: 1288, height: 812 }),
];

fn target_uitars(s: &str) {
    for (platform, screen, sent) in SCREENS {
        if let Ok((a, _)) = agents::uitars::parse_action(s, platform, sent, screen) {
            round_trips(&a);
        }
    }
}

fn target_function_call(s: &str) {
    for (platform, screen, sent) in SCREENS {
        let space = if platform == Platform::Mobile { harness::ActionSpace::MobileUse } else { harness::ActionSpace::ComputerUse };
        if let Ok(a) = agents::function_call::parse_answer(s, space, sent, screen) {
            round_trips(&a);
        }
    }
}

fn target_retry_after(s: &str) {
    if let Some(d) = harness::retry::parse_retry_after(s, chrono::Utc::now()) {
        assert!(d <= harness::retry::MAX_RETRY_AFTER, "{s:?} gave {d:?}");
    }
}

fn target_a11y(s: &str) {
    let screen = Size::new(1920, 1080);
    if let Ok(els) = envs::osworld::a11y::parse(s, screen) {
        for e in els {
            let b = e.bounds;
            assert!(b.left >= 0 && b.top >= 0 && b.right <= 1920 && b.bottom <= 1080 && !b.is_empty(), "{b:?} is off the screen");
        }
    }
}

fn target_bench_row(s: &str) {
    let origin = critics::bench::dataset::RowOrigin { file: "mobile.jsonl", path: Path::new("mobile.jsonl"), line: 1 };
    let size = |_: &str| Ok(Size::new(1080, 2400));
    if let Ok(row) = critics::bench::dataset::parse_row(origin, s, Platform::Mobile, &size) {
        if let Some(a) = row.action() {
            round_trips(&a);
        }
        let _ = (row.action_type(), row.source(), row.key());
    }
}

/// Retry-After as precritic read it before 0.2 (`Duration::from_secs_f64` on whatever parsed):
/// kept as a canary, so a test can prove the mutator reaches the inputs that made it panic.
fn canary_retry_after_before_the_fix(s: &str) {
    if let Ok(secs) = s.trim().parse::<f64>() {
        if secs >= 0.0 {
            let _ = Duration::from_secs_f64(secs);
        }
    }
}

/// Coordinates as precritic read them before 0.2 (a string `"nan"` or `"inf"` was a number), and
/// what the journal then held: a canary like the one above.
fn canary_coordinates_before_the_fix(s: &str) {
    let Ok(v) = harness::pyliteral::parse(s.trim()).or_else(|_| serde_json::from_str::<serde_json::Value>(s.trim())) else { return };
    let Some(items) = v["arguments"]["coordinate"].as_array() else { return };
    for item in items {
        let x = match item {
            serde_json::Value::Number(n) => n.as_f64(),
            serde_json::Value::String(t) => t.trim().parse::<f64>().ok(),
            _ => None,
        };
        if let Some(x) = x {
            assert!(!harness::action::number_value(x).is_null(), "{x} was journaled as null");
        }
    }
}

/// Every target on real inputs.
pub fn targets() -> Vec<Target> {
    vec![
        Target { name: "action (JSON and Python literal)", seeds: bench_actions(), run: target_action },
        Target { name: "verdict (cal_acc.py's rules)", seeds: verdict_texts(), run: target_verdict },
        Target { name: "UI-TARS-1.5 output", seeds: seed_file("uitars.txt"), run: target_uitars },
        Target { name: "Qwen2.5-VL function call", seeds: seed_file("function_call.txt"), run: target_function_call },
        Target { name: "Retry-After", seeds: seed_file("retry_after.txt"), run: target_retry_after },
        Target { name: "OSWorld a11y XML", seeds: a11y_dumps(), run: target_a11y },
        Target { name: "OS-Critic Bench row", seeds: bench_rows(), run: target_bench_row },
    ]
}

/// Targets that must panic: the fuzzer's own test.
pub fn canaries() -> Vec<Target> {
    vec![
        Target { name: "canary: Retry-After before the fix", seeds: seed_file("retry_after.txt"), run: canary_retry_after_before_the_fix },
        Target { name: "canary: coordinates before the fix", seeds: bench_actions(), run: canary_coordinates_before_the_fix },
    ]
}

const NUMBERS: &[&str] = &[
    "nan",
    "NaN",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "infinity",
    "Infinity",
    "1e400",
    "-1e400",
    "1e308",
    "1.7976931348623157e308",
    "1e-400",
    "9999999999999999999",
    "18446744073709551616",
    "2147483648",
    "-2147483649",
    "-0",
    "0",
    "-1",
    "1e9",
    "1e10",
    "0.5",
    "4294967296",
    // Models write numbers as strings too, which the readers take.
    "\"nan\"",
    "'nan'",
    "\"inf\"",
    "'-Infinity'",
    "\"1e400\"",
    "'1e12'",
    "\" 7 \"",
];

const TOKENS: &[&str] = &[
    "{",
    "}",
    "[",
    "]",
    "(",
    ")",
    "\"",
    "'",
    ",",
    ":",
    "\\",
    "\n",
    "\r\n",
    " ",
    "<",
    ">",
    "&amp;",
    "&#0;",
    "]]>",
    "<!--",
    "\u{0}",
    "é",
    "💥",
    "null",
    "None",
    "True",
    "true",
    "<|box_start|>",
    "<|box_end|>",
    "<point>",
    "</point>",
    "Verification:",
    "(Yes/No)",
    " Yes",
    " No",
    "Action: ",
    "Thought: ",
    "<tool_call>",
    "</tool_call>",
    "\"coordinate\": ",
    "\"action\": \"click\"",
    "state:showing=\"true\"",
];

/// The byte ranges of number-like runs (digits, signs, dots, exponents).
fn number_spans(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut spans = vec![];
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            let mut j = i;
            while j < b.len() && (b[j].is_ascii_digit() || b[j] == b'.' || b[j] == b'e' || b[j] == b'E') {
                j += 1;
            }
            spans.push((start, j));
            i = j;
        } else {
            i += 1;
        }
    }
    spans
}

fn char_boundary(s: &str, at: usize) -> usize {
    let mut i = at.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// One to four mutations of `seed` (with `other` for splices).
pub fn mutate(rng: &mut Rng, seed: &str, other: &str) -> String {
    let mut s = seed.to_string();
    for _ in 0..1 + rng.below(4) {
        let at = char_boundary(&s, rng.below(s.len() + 1));
        match rng.below(8) {
            0 | 1 => {
                let spans = number_spans(&s);
                if !spans.is_empty() {
                    let (a, b) = spans[rng.below(spans.len())];
                    s.replace_range(a..b, NUMBERS[rng.below(NUMBERS.len())]);
                } else {
                    s.insert_str(at, NUMBERS[rng.below(NUMBERS.len())]);
                }
            }
            2 => s.insert_str(at, TOKENS[rng.below(TOKENS.len())]),
            3 => {
                let end = char_boundary(&s, at + 1 + rng.below(16));
                s.replace_range(at..end.max(at), "");
            }
            4 => {
                let end = char_boundary(&s, at + 1 + rng.below(32));
                let piece = s[at..end.max(at)].to_string();
                s.insert_str(end.max(at), &piece);
            }
            5 => {
                let cut = char_boundary(other, rng.below(other.len() + 1));
                s = format!("{}{}", &s[..at], &other[cut..]);
            }
            6 => {
                let mut bytes = s.into_bytes();
                if !bytes.is_empty() {
                    let i = rng.below(bytes.len());
                    bytes[i] ^= 1 << rng.below(8);
                }
                s = String::from_utf8_lossy(&bytes).into_owned();
            }
            _ => s.truncate(at),
        }
    }
    s
}

/// Run `inputs` mutated inputs (plus every seed once) against `target`, deterministically from
/// `seed`. Panics are caught and counted; the first is kept.
pub fn campaign(target: &Target, inputs: u64, seed: u64) -> Finding {
    let mut rng = Rng::new(seed);
    let mut finding = Finding { target: target.name, ..Finding::default() };
    let started = Instant::now();
    let try_one = |input: &str, finding: &mut Finding| {
        finding.inputs += 1;
        if let Err(p) = catch_unwind(AssertUnwindSafe(|| (target.run)(input))) {
            finding.panics += 1;
            if finding.first.is_none() {
                let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default();
                finding.first = Some((input.to_string(), msg));
            }
        }
    };
    for s in &target.seeds {
        try_one(s, &mut finding);
    }
    let n = target.seeds.len().max(1);
    for _ in 0..inputs {
        let seed_text = target.seeds.get(rng.below(n)).map(String::as_str).unwrap_or("");
        let other = target.seeds.get(rng.below(n)).map(String::as_str).unwrap_or("");
        let input = mutate(&mut rng, seed_text, other);
        try_one(&input, &mut finding);
    }
    finding.elapsed = started.elapsed();
    finding
}

/// Silence the default panic printer while `f` runs (panics are expected and counted), so a
/// campaign does not print millions of messages.
pub fn quietly<T>(f: impl FnOnce() -> T) -> T {
    static LOCK: Mutex<()> = Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let previous = Arc::new(std::panic::take_hook());
    std::panic::set_hook(Box::new(|_| {}));
    let out = f();
    let _ = std::panic::take_hook();
    let prev = previous.clone();
    std::panic::set_hook(Box::new(move |info| prev(info)));
    out
}
