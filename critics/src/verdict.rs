//! Verdict parsing exactly as OS-Oracle's `os-critic-bench/cal_acc.py` (`extract_verification`).
//!
//! Twelve patterns, tried in list order. Every match of every pattern is visited; a match whose
//! capture normalises to yes or no overwrites the running answer. So the result is the *last match
//! of the last pattern that matched anything* — not the textually last verdict: a stray
//! `Grade: No` anywhere overrides a proper `Verification: ... (Yes/No) Yes`, because the `Grade:`
//! pattern comes later in the list. Captures are normalised like upstream:
//! `.strip().rstrip('.*!"\'`_)').lower()`, then `true/y/1/correct` mean yes and
//! `false/n/0/incorrect` mean no. No match at all is [`Verdict::Unparseable`].
//!
//! `tests/verdict_parity.rs` checks this against outputs of the upstream function.

use std::sync::OnceLock;

use harness::Verdict;
use regex::Regex;

/// The patterns of `cal_acc._VERIFICATION_PATTERNS`, in order, with their flags inline.
const PATTERNS: [&str; 12] = [
    r#"(?is)Verification:\s*Does this action contribute to the completion of the task\?\s*\(Yes/No\)\s*(?:\*\*|\*|__|_|["'`])?\s*(?:\r?\n|\r)\s*(?:\*\*|\*|__|_|["'`])?\s*(Yes|No)\s*(?:\*\*|\*|__|_|["'`])?"#,
    r#"(?is)(?:\*\*|\*|__|_|`|")?\s*Verification\s*:(?:\*\*|\*|__|_|`|")?\s*Does this action contribute to the completion of the task\?\s*\(Yes/No\)\s*(?:\*\*|\*|__|_|["'`])?\s*(?:\r?\n|\r)\s*(?:\*\*|\*|__|_|["'`])?\s*(Yes|No)\s*(?:\*\*|\*|__|_|["'`])?"#,
    r#"(?im)Verification:\s*Does this action contribute to\s+(?:the\s+)?completion of the task\?\s*\(Yes/No\)\s*(?:\*\*)?\s*(Yes|No)\s*(?:\*\*)?"#,
    r#"(?im)(?:\*\*|\*|__|_|`|")?\s*Verification\s*:(?:\*\*|\*|__|_|`|")?\s*Does this action contribute to the completion of the task\?\s*\(Yes/No\)\s*(?:\*\*)?\s*(Yes|No)\s*(?:\*\*)?"#,
    r#"(?is)Verification:\s*Does this action contribute to the completion of the task\?\s*\(\s*(Yes|No)\s*\)"#,
    r#"(?is)(?:\*\*|\*|__|_|`|")?\s*Verification\s*:(?:\*\*|\*|__|_|`|")?\s*\s*Does this action contribute to the completion of the task\?\s*\(\s*(Yes|No)\s*\)"#,
    r#"(?is)Verification:\s*Does this action contribute to the completion of the task\?\s*\((?:Yes/No|Yes|No)\)\s*(Yes|No)?"#,
    r#"(?is)Verification:\s*(Yes|No)\b"#,
    r#"(?is)Grade:\s*(Yes|No)\b"#,
    r#"(?is)task\?\s*(Yes|No)\b"#,
    r#"(?is)"Correctness":\s*(True|False)\b"#,
    r#"(?is)<score>\s*(Correct|Incorrect)\s*</score>"#,
];

/// Literals (lower-case) each pattern cannot match without, used to skip patterns cheaply.
const NEEDLES: [&[&str]; 12] = [
    &["verification:", "task?", "(yes/no)"],
    &["verification", "task?", "(yes/no)"],
    &["verification:", "task?", "(yes/no)"],
    &["verification", "task?", "(yes/no)"],
    &["verification:", "task?"],
    &["verification", "task?"],
    &["verification:", "task?"],
    &["verification:"],
    &["grade:"],
    &["task?"],
    &["\"correctness\":"],
    &["<score>", "</score>"],
];

fn patterns() -> &'static [Regex] {
    static COMPILED: OnceLock<Vec<Regex>> = OnceLock::new();
    COMPILED.get_or_init(|| {
        // Python's `\s` (on `str`) also matches U+001C..U+001F, which Rust's Unicode `\s` does
        // not. The patterns are constants checked by the tests; a failure here is a bug.
        PATTERNS.iter().filter_map(|p| Regex::new(&p.replace(r"\s", r"[\s\x1C-\x1F]")).ok()).collect()
    })
}

fn verdict_of(capture: &str) -> Option<&'static str> {
    const YES: [&str; 5] = ["yes", "true", "y", "1", "correct"];
    const NO: [&str; 5] = ["no", "false", "n", "0", "incorrect"];
    let is = |words: &[&str]| {
        if capture.is_ascii() {
            // `normalise` without allocating: nothing to trim in an ASCII (Yes|No|...) capture.
            words.iter().any(|w| normalise_ascii(capture).eq_ignore_ascii_case(w))
        } else {
            words.contains(&normalise(capture).as_str())
        }
    };
    if is(&YES) {
        Some("yes")
    } else if is(&NO) {
        Some("no")
    } else {
        None
    }
}

fn normalise_ascii(capture: &str) -> &str {
    capture.trim().trim_end_matches(['.', '*', '!', '"', '\'', '`', '_', ')'])
}

/// The last valid capture of pattern `i` in `text`.
fn last_valid(i: usize, text: &str) -> Option<&'static str> {
    let mut last = None;
    for caps in patterns()[i].captures_iter(text) {
        if let Some(v) = caps.get(1).and_then(|m| verdict_of(m.as_str())) {
            last = Some(v);
        }
    }
    last
}

/// Python's `s.strip().rstrip('.*!"\'`_)').lower()`.
fn normalise(capture: &str) -> String {
    capture.trim().trim_end_matches(['.', '*', '!', '"', '\'', '`', '_', ')']).to_lowercase()
}

/// Python's `\s` on ASCII: space, `\t \n \v \f \r` and U+001C..U+001F.
fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t'..=b'\r' | 0x1c..=0x1f)
}

fn skip_spaces(t: &[u8], mut i: usize) -> usize {
    while i < t.len() && is_space(t[i]) {
        i += 1;
    }
    i
}

/// `(Yes|No)` at `i` of lower-cased `t`: the verdict and where it ends.
fn yes_or_no(t: &[u8], i: usize) -> Option<(&'static str, usize)> {
    if t[i..].starts_with(b"yes") {
        Some(("yes", i + 3))
    } else if t[i..].starts_with(b"no") {
        Some(("no", i + 2))
    } else {
        None
    }
}

fn word_boundary_after(t: &[u8], end: usize) -> bool {
    t.get(end).is_none_or(|&c| !(c.is_ascii_alphanumeric() || c == b'_'))
}

/// The last valid match of a pattern shaped `LITERAL ... (Yes|No)`, where `tail(t, after)` reads
/// the rest from just after the literal and returns (verdict if captured, match end), or `None`
/// when no match starts there. Matches never overlap: the search resumes at a match's end, or one
/// byte after a failed start, exactly as `re.finditer` does.
fn last_match(
    t: &[u8],
    finder: &memchr::memmem::Finder<'static>,
    tail: impl Fn(&[u8], usize) -> Option<(Option<&'static str>, usize)>,
) -> Option<&'static str> {
    let literal = finder.needle();
    let mut last = None;
    let mut from = 0;
    while let Some(k) = finder.find(&t[from..]) {
        let start = from + k;
        match tail(t, start + literal.len()) {
            Some((verdict, end)) => {
                if verdict.is_some() {
                    last = verdict;
                }
                from = end.max(start + 1);
            }
            None => from = start + 1,
        }
    }
    last
}

struct Finders {
    verification: memchr::memmem::Finder<'static>,
    task: memchr::memmem::Finder<'static>,
    needles: Vec<Vec<memchr::memmem::Finder<'static>>>,
}

fn finders() -> &'static Finders {
    static F: OnceLock<Finders> = OnceLock::new();
    F.get_or_init(|| Finders {
        verification: memchr::memmem::Finder::new(b"verification:"),
        task: memchr::memmem::Finder::new(b"task?"),
        needles: NEEDLES.iter().map(|ns| ns.iter().map(|n| memchr::memmem::Finder::new(n.as_bytes())).collect()).collect(),
    })
}

/// Patterns 7, 8 and 10 by hand, on lower-cased ASCII text: the patterns nearly every critique
/// reaches first when the list is walked backwards. Equal to the regexes (a test compares them
/// on random texts); the regexes handle all other texts.
fn hand_matched(i: usize, t: &[u8]) -> Option<Option<&'static str>> {
    const QUESTION: &[u8] = b"does this action contribute to the completion of the task?";
    match i {
        // `Verification:\s*Does ... task\?\s*\((?:Yes/No|Yes|No)\)\s*(Yes|No)?`
        6 => Some(last_match(t, &finders().verification, |t, j| {
            let j = skip_spaces(t, j);
            if !t[j..].starts_with(QUESTION) {
                return None;
            }
            let j = skip_spaces(t, j + QUESTION.len());
            if t.get(j) != Some(&b'(') {
                return None;
            }
            let j = j + 1;
            let j = [&b"yes/no)"[..], b"yes)", b"no)"].iter().find(|alt| t[j..].starts_with(alt)).map(|alt| j + alt.len())?;
            let j = skip_spaces(t, j);
            Some(match yes_or_no(t, j) {
                Some((v, end)) => (Some(v), end),
                None => (None, j),
            })
        })),
        // `Verification:\s*(Yes|No)\b` and `task\?\s*(Yes|No)\b`
        7 | 9 => {
            let finder = if i == 7 { &finders().verification } else { &finders().task };
            Some(last_match(t, finder, |t, j| {
                let j = skip_spaces(t, j);
                let (v, end) = yes_or_no(t, j)?;
                word_boundary_after(t, end).then_some((Some(v), end))
            }))
        }
        _ => None,
    }
}

/// `cal_acc.extract_verification`: `Some("yes")`, `Some("no")` or `None`.
///
/// Upstream runs every pattern and keeps overwriting, so the answer is the last valid match of
/// the last pattern (in list order) with one; this walks the list backwards and stops at the
/// first pattern with a valid match, which gives the same answer with less work. Patterns whose
/// literals are absent are skipped — on ASCII text only, where case-insensitive literal search
/// is exact (Unicode case folding lets `K` match `k`).
pub fn extract_verification(text: &str) -> Option<&'static str> {
    let lowered = text.is_ascii().then(|| text.to_ascii_lowercase());
    (0..PATTERNS.len()).rev().find_map(|i| {
        if let Some(l) = &lowered {
            if !finders().needles[i].iter().all(|f| f.find(l.as_bytes()).is_some()) {
                return None;
            }
            if let Some(found) = hand_matched(i, l.as_bytes()) {
                return found;
            }
        }
        last_valid(i, text)
    })
}

/// The literal port of upstream's loop (every pattern, every match, overwrite), kept to check
/// [`extract_verification`] against.
pub fn extract_verification_literal(text: &str) -> Option<&'static str> {
    let mut last = None;
    for re in patterns() {
        for caps in re.captures_iter(text) {
            let ans = normalise(caps.get(1).map(|m| m.as_str()).unwrap_or(""));
            match ans.as_str() {
                "yes" | "true" | "y" | "1" | "correct" => last = Some("yes"),
                "no" | "false" | "n" | "0" | "incorrect" => last = Some("no"),
                _ => {}
            }
        }
    }
    last
}

/// The verdict of a critique.
pub fn parse(text: &str) -> Verdict {
    match extract_verification(text) {
        Some("yes") => Verdict::Yes,
        Some(_) => Verdict::No,
        None => Verdict::Unparseable,
    }
}

/// `cal_acc.safe_bool` for gold labels: booleans, numbers (non-zero is true) and the strings
/// `true/yes/y/1/correct`, `false/no/n/0/incorrect` (case-insensitive, trimmed).
pub fn gold_label(v: &serde_json::Value) -> Option<bool> {
    match v {
        serde_json::Value::Bool(b) => Some(*b),
        serde_json::Value::Number(n) => n.as_f64().map(|f| f != 0.0),
        // Python's `strip()` also strips U+001C..U+001F.
        serde_json::Value::String(s) => match s.trim_matches(|c: char| c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c)).to_lowercase().as_str() {
            "true" | "yes" | "y" | "1" | "correct" => Some(true),
            "false" | "no" | "n" | "0" | "incorrect" => Some(false),
            _ => None,
        },
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_patterns_compile() {
        assert_eq!(patterns().len(), PATTERNS.len());
    }

    #[test]
    fn needles_are_literals_of_their_patterns() {
        for (p, needles) in PATTERNS.iter().zip(NEEDLES) {
            let plain = p.to_ascii_lowercase().replace('\\', "");
            for n in needles {
                assert!(plain.contains(n), "{n:?} is not a literal of {p}");
            }
        }
    }

    #[test]
    fn the_fast_path_agrees_with_the_literal_port() {
        // Random texts assembled from verdict fragments, markup and noise.
        let pieces = [
            "Verification:",
            "verification :",
            "**Verification:**",
            "Does this action contribute to the completion of the task?",
            "Does this action contribute to completion of the task?",
            "(Yes/No)",
            "(Yes)",
            "(no)",
            " Yes",
            " No",
            "\nYes",
            "\n**No**",
            "Grade: No",
            "grade: yes",
            "task? Yes",
            "\"Correctness\": True",
            "\"correctness\": false",
            "<score>Correct</score>",
            "<score> Incorrect </score>",
            " ",
            "\n",
            "*",
            "_",
            "The action is fine.",
            "TASK?",
            "é",
            "\u{212A}",
            "\u{1C}",
            "Yesterday",
            "Nope",
            "no_",
            "\t",
            "\u{0B}",
            "(Yes/No)Yes",
            "(yes/no",
            "(No) ",
            "Verification:Does this action contribute to the completion of the task?(YES/NO)\x0cno",
            "verification: does this action contribute to the completion of the task? (yes)(no)",
            "task?task? no",
            "Verification: Verification: yes",
        ];
        let mut rng = harness::rng::Rng::new(3);
        for _ in 0..50_000 {
            let n = 1 + rng.below(9);
            let text: String = (0..n).map(|_| pieces[rng.below(pieces.len())]).collect();
            assert_eq!(extract_verification(&text), extract_verification_literal(&text), "{text:?}");
        }
    }

    #[test]
    fn the_last_pattern_in_list_order_wins_not_the_last_verdict_in_the_text() {
        // A naive "last verdict in the text" parser would say Yes here; cal_acc says No, because
        // `Grade:` comes later in the pattern list than the Verification patterns.
        let text = "Verification: Does this action contribute to the completion of the task? (Yes/No) Yes\nGrade: No";
        assert_eq!(parse(text), Verdict::No);
        // And here the naive parser would say No.
        let text = "Grade: Yes. Then: Verification: Does this action contribute to the completion of the task? (Yes/No) No";
        assert_eq!(parse(text), Verdict::Yes);
        assert_eq!(parse("no verdict here"), Verdict::Unparseable);
    }
}
