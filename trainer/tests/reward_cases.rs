//! The reward against expectations written down by hand (`tests/golden/reward_cases.txt`: per
//! component, with the reason), not computed by precritic.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use trainer::reward::{score, Weights};

const V: &str = "Verification: Does this action contribute to the completion of the task? (Yes/No)";

#[test]
fn every_hand_written_case_scores_as_written() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/reward_cases.txt");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut failures = Vec::new();
    let mut n = 0;
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        // label | components | why | response (the response may be empty: "| " or "|" at the end).
        let parts: Vec<&str> = line.splitn(3, " | ").collect();
        let [label, want, rest] = parts[..] else { panic!("line {}: expected 4 fields: {line}", i + 1) };
        let (why, response) = rest.split_once(" |").unwrap_or_else(|| panic!("line {}: expected 4 fields: {line}", i + 1));
        let response = response.strip_prefix(' ').unwrap_or(response);
        let label = match label.trim() {
            "yes" => true,
            "no" => false,
            other => panic!("line {}: label {other:?}", i + 1),
        };
        let want: Vec<f64> = want.split_whitespace().map(|x| x.parse().unwrap()).collect();
        let response = response.replace("\\r", "\r").replace("\\n", "\n").replace("{V}", V);
        let got = &score(&[response.as_str()], &[label], Weights::default(), None)[0];
        let have = [got.accuracy, got.format, got.consistency];
        let overall = 0.9 * want[0] + 0.05 * want[1] + 0.05 * want[2];
        if have[..] != want[..] || (got.overall - overall).abs() > 1e-12 {
            failures.push(format!("line {} ({why}): want {want:?}, got {have:?} {:?}", i + 1, got.notes));
        }
        n += 1;
    }
    assert!(n >= 200, "{n} cases");
    assert!(failures.is_empty(), "{} of {n} cases differ:\n{}", failures.len(), failures.join("\n"));
}
