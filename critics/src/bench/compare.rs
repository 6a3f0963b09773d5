//! Critics side by side on the same rows: paired differences with an exact McNemar test.
//!
//! Two critics are compared on the rows both judged (matched by [`super::score::RowKey`]: the
//! benchmark row for precritic's outputs, a hash of domain, episode, image and action otherwise).
//! Per pair: how many rows matched, both accuracies, the difference with Newcombe's paired 95 %
//! interval, the discordant counts and the exact McNemar p-value — paired, because critics that
//! judge the same rows are correlated and unpaired intervals would be too wide.

use std::collections::HashMap;

use harness::stats::{Interval, PairedCounts, Z95};
use serde::Serialize;

use super::score::{pct, CriticScore, RowKey};

/// One pair of critics.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The first critic.
    pub first: String,
    /// The second critic.
    pub second: String,
    /// Rows both judged.
    pub matched: u64,
    /// Accuracy of the first on those rows.
    pub first_accuracy: f64,
    /// Accuracy of the second on those rows.
    pub second_accuracy: f64,
    /// The paired table (correct = "success").
    pub counts: PairedCounts,
    /// First minus second.
    pub difference: f64,
    /// Newcombe's 95 % interval of the difference.
    pub interval: Interval,
    /// Exact McNemar p-value.
    pub mcnemar_p: f64,
}

/// Compare every pair of critics, in their order.
pub fn pairwise(critics: &[CriticScore]) -> Vec<Comparison> {
    let mut out = Vec::new();
    for (i, a) in critics.iter().enumerate() {
        for b in &critics[i + 1..] {
            out.push(compare(a, b));
        }
    }
    out
}

/// Compare `a` with `b`.
pub fn compare(a: &CriticScore, b: &CriticScore) -> Comparison {
    // A key judged twice by one critic (two output files of one run) counts once: its last outcome.
    let second: HashMap<RowKey, bool> = b.keyed_outcomes().iter().copied().collect();
    let first: HashMap<RowKey, bool> = a.keyed_outcomes().iter().copied().collect();
    let mut counts = PairedCounts::default();
    for (k, ca) in &first {
        let Some(cb) = second.get(k) else { continue };
        match (ca, cb) {
            (true, true) => counts.both += 1,
            (true, false) => counts.only_first += 1,
            (false, true) => counts.only_second += 1,
            (false, false) => counts.neither += 1,
        }
    }
    let n = counts.n();
    let rate = |k: u64| harness::stats::ratio(k as f64, n as f64);
    Comparison {
        first: a.critic.clone(),
        second: b.critic.clone(),
        matched: n,
        first_accuracy: rate(counts.both + counts.only_first),
        second_accuracy: rate(counts.both + counts.only_second),
        difference: counts.difference(),
        interval: counts.newcombe_interval(Z95),
        mcnemar_p: counts.mcnemar_p(),
        counts,
    }
}

/// A table of comparisons.
pub fn render(comparisons: &[Comparison]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<24} {:<24} {:>7} {:>8} {:>8} {:>8} {:>20} {:>9} {:>9} {:>10}",
        "A", "B", "rows", "acc A", "acc B", "A - B", "95% CI (Newcombe)", "only A ok", "only B ok", "McNemar p"
    );
    for c in comparisons {
        let ci = format!("[{:+.2}, {:+.2}] pp", c.interval.lo * 100.0, c.interval.hi * 100.0);
        let _ = writeln!(
            s,
            "{:<24} {:<24} {:>7} {:>8} {:>8} {:>+7.2}pp {:>20} {:>9} {:>9} {:>10.4}",
            c.first,
            c.second,
            c.matched,
            pct(c.first_accuracy),
            pct(c.second_accuracy),
            c.difference * 100.0,
            ci,
            c.counts.only_first,
            c.counts.only_second,
            c.mcnemar_p
        );
        if c.matched == 0 {
            let _ = writeln!(s, "  (no rows in common: were they run on the same benchmark?)");
        }
    }
    s
}
