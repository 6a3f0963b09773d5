//! Statistics for honest comparisons: Wilson intervals, the exact McNemar test, Newcombe's
//! interval for a paired difference of proportions, bootstrap intervals for classifier metrics,
//! ROC AUC and calibration tables.
//!
//! Online success rates are proportions over a few hundred episodes at best, so intervals matter;
//! critics are compared on *identical* (task, seed) cells or benchmark rows, so the tests are paired.

use serde::{Deserialize, Serialize};

/// The two-sided 95 % normal quantile.
pub const Z95: f64 = 1.959_963_984_540_054;

/// A closed interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

/// Wilson score interval for `successes` out of `n` at normal quantile `z`.
/// With `n == 0` the interval is the whole `[0, 1]`.
pub fn wilson(successes: u64, n: u64, z: f64) -> Interval {
    if n == 0 {
        return Interval { lo: 0.0, hi: 1.0 };
    }
    let n_f = n as f64;
    let p = successes as f64 / n_f;
    let z2 = z * z;
    let denom = 1.0 + z2 / n_f;
    let centre = (p + z2 / (2.0 * n_f)) / denom;
    let half = z * ((p * (1.0 - p) + z2 / (4.0 * n_f)) / n_f).sqrt() / denom;
    Interval { lo: (centre - half).max(0.0), hi: (centre + half).min(1.0) }
}

/// `P(X <= k)` for `X ~ Binomial(n, 1/2)`, in `O(k)`: each term from the last by
/// `C(n, i + 1) = C(n, i) (n - i) / (i + 1)`, in logs so large `n` does not underflow the start.
pub fn binomial_half_cdf(k: u64, n: u64) -> f64 {
    if k >= n {
        return 1.0;
    }
    let mut ln_term = n as f64 * 0.5f64.ln();
    let mut total = 0.0;
    for i in 0..=k {
        total += ln_term.exp();
        ln_term += ((n - i) as f64).ln() - ((i + 1) as f64).ln();
    }
    total.min(1.0)
}

/// Exact two-sided McNemar test on the discordant pairs: `b` pairs where the first condition
/// succeeded and the second failed, `c` the reverse. `p = min(1, 2 * P(X <= min(b, c)))` with
/// `X ~ Binomial(b + c, 1/2)`, as `statsmodels.stats.contingency_tables.mcnemar(exact=True)`.
/// Returns 1 when there are no discordant pairs.
pub fn mcnemar_exact(b: u64, c: u64) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    (2.0 * binomial_half_cdf(b.min(c), n)).min(1.0)
}

/// A 2x2 table of paired binary outcomes: `a` both succeed, `b` only the first, `c` only the
/// second, `d` neither.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PairedCounts {
    /// Both succeed.
    pub both: u64,
    /// Only the first succeeds.
    pub only_first: u64,
    /// Only the second succeeds.
    pub only_second: u64,
    /// Neither succeeds.
    pub neither: u64,
}

impl PairedCounts {
    /// Number of pairs.
    pub fn n(&self) -> u64 {
        self.both + self.only_first + self.only_second + self.neither
    }

    /// Difference of success rates, first minus second.
    pub fn difference(&self) -> f64 {
        let n = self.n();
        if n == 0 {
            0.0
        } else {
            (self.only_first as f64 - self.only_second as f64) / n as f64
        }
    }

    /// Exact McNemar p-value.
    pub fn mcnemar_p(&self) -> f64 {
        mcnemar_exact(self.only_first, self.only_second)
    }

    /// Newcombe's square-and-add (hybrid score) interval for the paired difference, first minus
    /// second (Newcombe 1998, *Statistics in Medicine* 17:2635, method 10), with the correlation
    /// estimate corrected towards zero as Fagerland, Lydersen & Laake (2014) give it.
    pub fn newcombe_interval(&self, z: f64) -> Interval {
        let n = self.n();
        if n == 0 {
            return Interval { lo: -1.0, hi: 1.0 };
        }
        let n_f = n as f64;
        let (a, b, c, d) = (self.both as f64, self.only_first as f64, self.only_second as f64, self.neither as f64);
        let (first_yes, first_no) = (a + b, c + d);
        let (second_yes, second_no) = (a + c, b + d);
        let p1 = first_yes / n_f;
        let p2 = second_yes / n_f;
        let w1 = wilson(self.both + self.only_first, n, z);
        let w2 = wilson(self.both + self.only_second, n, z);
        let psi = if first_yes == 0.0 || first_no == 0.0 || second_yes == 0.0 || second_no == 0.0 {
            0.0
        } else {
            let scale = (first_yes * first_no * second_yes * second_no).sqrt();
            let cross = a * d - b * c;
            if cross > n_f / 2.0 {
                (cross - n_f / 2.0) / scale
            } else if cross >= 0.0 {
                0.0
            } else {
                cross / scale
            }
        };
        let dl = ((p1 - w1.lo).powi(2) + (w2.hi - p2).powi(2) - 2.0 * psi * (p1 - w1.lo) * (w2.hi - p2)).max(0.0).sqrt();
        let du = ((p2 - w2.lo).powi(2) + (w1.hi - p1).powi(2) - 2.0 * psi * (p2 - w2.lo) * (w1.hi - p1)).max(0.0).sqrt();
        let diff = p1 - p2;
        Interval { lo: (diff - dl).max(-1.0), hi: (diff + du).min(1.0) }
    }
}

/// Precision, recall and F1 of a binary detector, with 0 for empty denominators (as `cal_acc.py`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Confusion {
    /// Flagged and truly positive.
    pub tp: u64,
    /// Flagged but negative.
    pub fp: u64,
    /// Not flagged and negative.
    pub tn: u64,
    /// Not flagged but positive. Written as `"fn"` in JSON (files from before 0.2 wrote `"fn_"`,
    /// which is still read).
    #[serde(rename = "fn", alias = "fn_")]
    pub fn_: u64,
}

/// `num / den`, or 0 when `den` is 0.
pub fn ratio(num: f64, den: f64) -> f64 {
    if den == 0.0 {
        0.0
    } else {
        num / den
    }
}

impl Confusion {
    /// Count one observation.
    pub fn add(&mut self, flagged: bool, positive: bool) {
        match (flagged, positive) {
            (true, true) => self.tp += 1,
            (true, false) => self.fp += 1,
            (false, false) => self.tn += 1,
            (false, true) => self.fn_ += 1,
        }
    }

    /// All observations.
    pub fn total(&self) -> u64 {
        self.tp + self.fp + self.tn + self.fn_
    }

    /// TP / (TP + FP).
    pub fn precision(&self) -> f64 {
        ratio(self.tp as f64, (self.tp + self.fp) as f64)
    }

    /// TP / (TP + FN).
    pub fn recall(&self) -> f64 {
        ratio(self.tp as f64, (self.tp + self.fn_) as f64)
    }

    /// Harmonic mean of precision and recall.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        ratio(2.0 * p * r, p + r)
    }

    /// (TP + TN) / all.
    pub fn accuracy(&self) -> f64 {
        ratio((self.tp + self.tn) as f64, self.total() as f64)
    }

    /// TN / (TN + FP).
    pub fn specificity(&self) -> f64 {
        ratio(self.tn as f64, (self.tn + self.fp) as f64)
    }

    /// TN / (TN + FN), the negative predictive value.
    pub fn npv(&self) -> f64 {
        ratio(self.tn as f64, (self.tn + self.fn_) as f64)
    }
}

impl std::ops::AddAssign for Confusion {
    fn add_assign(&mut self, o: Confusion) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.tn += o.tn;
        self.fn_ += o.fn_;
    }
}

/// A binary judge that may abstain: the confusion of its decided answers, plus the cases it left
/// undecided. Scored as CUARewardBench scores its unanimous ensemble: an undecided case counts
/// against recall, specificity and overall accuracy (it is neither found nor rejected) but not
/// against precision or NPV (nothing was claimed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct AbstainingConfusion {
    /// The decided answers (flagged = judged positive).
    pub decided: Confusion,
    /// Truly positive, left undecided.
    pub undecided_positive: u64,
    /// Truly negative, left undecided.
    pub undecided_negative: u64,
}

impl AbstainingConfusion {
    /// Count one case: `judged` is `None` when the judge gave no answer.
    pub fn add(&mut self, judged: Option<bool>, positive: bool) {
        match (judged, positive) {
            (Some(j), p) => self.decided.add(j, p),
            (None, true) => self.undecided_positive += 1,
            (None, false) => self.undecided_negative += 1,
        }
    }

    /// Every case, undecided ones included.
    pub fn total(&self) -> u64 {
        self.decided.total() + self.undecided_positive + self.undecided_negative
    }

    /// TP / (TP + FP): undecided cases claim nothing.
    pub fn precision(&self) -> f64 {
        self.decided.precision()
    }

    /// TN / (TN + FN).
    pub fn npv(&self) -> f64 {
        self.decided.npv()
    }

    /// TP / all positives, undecided ones included.
    pub fn recall(&self) -> f64 {
        let c = &self.decided;
        ratio(c.tp as f64, (c.tp + c.fn_ + self.undecided_positive) as f64)
    }

    /// TN / all negatives, undecided ones included.
    pub fn specificity(&self) -> f64 {
        let c = &self.decided;
        ratio(c.tn as f64, (c.tn + c.fp + self.undecided_negative) as f64)
    }

    /// (TP + TN) / every case.
    pub fn accuracy(&self) -> f64 {
        ratio((self.decided.tp + self.decided.tn) as f64, self.total() as f64)
    }

    /// Harmonic mean of precision and (abstention-penalised) recall.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        ratio(2.0 * p * r, p + r)
    }

    /// Wilson intervals (95 %) of precision, NPV, recall, specificity and accuracy, in that order.
    pub fn intervals(&self) -> [Interval; 5] {
        let c = &self.decided;
        [
            wilson(c.tp, c.tp + c.fp, Z95),
            wilson(c.tn, c.tn + c.fn_, Z95),
            wilson(c.tp, c.tp + c.fn_ + self.undecided_positive, Z95),
            wilson(c.tn, c.tn + c.fp + self.undecided_negative, Z95),
            wilson(c.tp + c.tn, self.total(), Z95),
        ]
    }
}

/// The metrics of an [`AbstainingConfusion`], as CUARewardBench reports them, with Wilson
/// intervals (95 %) of the five proportions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AbstainingMetrics {
    /// The counts.
    pub confusion: AbstainingConfusion,
    /// TP / (TP + FP).
    pub precision: f64,
    /// TN / (TN + FN).
    pub npv: f64,
    /// TP / positives.
    pub recall: f64,
    /// TN / negatives.
    pub specificity: f64,
    /// (TP + TN) / all.
    pub accuracy: f64,
    /// Harmonic mean of precision and recall.
    #[serde(default)]
    pub f1: f64,
    /// Wilson intervals of precision, NPV, recall, specificity and accuracy.
    pub intervals: [Interval; 5],
}

impl AbstainingMetrics {
    /// From a confusion.
    pub fn of(c: AbstainingConfusion) -> Self {
        AbstainingMetrics {
            confusion: c,
            precision: c.precision(),
            npv: c.npv(),
            recall: c.recall(),
            specificity: c.specificity(),
            accuracy: c.accuracy(),
            f1: c.f1(),
            intervals: c.intervals(),
        }
    }
}

impl std::ops::AddAssign for AbstainingConfusion {
    fn add_assign(&mut self, o: AbstainingConfusion) {
        self.decided += o.decided;
        self.undecided_positive += o.undecided_positive;
        self.undecided_negative += o.undecided_negative;
    }
}

/// Percentile bootstrap intervals for accuracy and F1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BootstrapIntervals {
    /// Accuracy.
    pub accuracy: Interval,
    /// F1.
    pub f1: Interval,
    /// Resamples drawn.
    pub resamples: u32,
}

/// Percentile bootstrap (level `1 - alpha`) of accuracy and F1 over rows, stratified by `strata`
/// (each stratum keeps its size, as a benchmark's domains do).
///
/// Resampling rows with replacement only changes how many rows land in each confusion cell, so
/// each stratum is drawn as a multinomial over its four cells — exact, and independent of the
/// number of rows (a million rows cost what a hundred do). Deterministic in `seed`.
pub fn bootstrap_confusion(strata: &[Confusion], resamples: u32, alpha: f64, seed: u64) -> BootstrapIntervals {
    let mut rng = crate::rng::Rng::new(seed);
    let mut accs = Vec::with_capacity(resamples as usize);
    let mut f1s = Vec::with_capacity(resamples as usize);
    for _ in 0..resamples {
        let mut total = Confusion::default();
        for s in strata {
            total += multinomial_confusion(&mut rng, s);
        }
        accs.push(total.accuracy());
        f1s.push(total.f1());
    }
    BootstrapIntervals { accuracy: percentile_interval(&mut accs, alpha), f1: percentile_interval(&mut f1s, alpha), resamples }
}

fn multinomial_confusion(rng: &mut crate::rng::Rng, c: &Confusion) -> Confusion {
    let n = c.total();
    if n == 0 {
        return Confusion::default();
    }
    let nf = n as f64;
    let mut left = n;
    let mut mass = 1.0;
    let mut draw = |count: u64| -> u64 {
        let p = count as f64 / nf;
        let k = if mass <= 0.0 { 0 } else { rng.binomial(left, (p / mass).min(1.0)) };
        left -= k;
        mass -= p;
        k
    };
    let tp = draw(c.tp);
    let fp = draw(c.fp);
    let tn = draw(c.tn);
    Confusion { tp, fp, tn, fn_: left }
}

/// The `alpha/2` and `1 - alpha/2` empirical quantiles (linear interpolation, as numpy's default).
fn percentile_interval(xs: &mut [f64], alpha: f64) -> Interval {
    if xs.is_empty() {
        return Interval { lo: 0.0, hi: 1.0 };
    }
    xs.sort_by(f64::total_cmp);
    Interval { lo: quantile_sorted(xs, alpha / 2.0), hi: quantile_sorted(xs, 1.0 - alpha / 2.0) }
}

/// The `q` quantile of sorted, non-empty values, interpolated linearly between ranks.
pub fn quantile_sorted(xs: &[f64], q: f64) -> f64 {
    let pos = q * (xs.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    xs[lo] + (xs[hi] - xs[lo]) * (pos - lo as f64)
}

/// Area under the ROC curve of `score` for separating `true` from `false` labels: the
/// Mann–Whitney probability that a random positive scores above a random negative, ties counting
/// one half (what `sklearn.metrics.roc_auc_score` computes). `None` without both classes.
pub fn roc_auc(scored: &[(f64, bool)]) -> Option<f64> {
    let pos = scored.iter().filter(|s| s.1).count();
    let neg = scored.len() - pos;
    if pos == 0 || neg == 0 {
        return None;
    }
    let mut sorted: Vec<(f64, bool)> = scored.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Sum of the (mid-)ranks of the positives.
    let mut rank_sum = 0.0;
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j < sorted.len() && sorted[j].0 == sorted[i].0 {
            j += 1;
        }
        let mid_rank = (i + 1 + j) as f64 / 2.0;
        rank_sum += mid_rank * sorted[i..j].iter().filter(|s| s.1).count() as f64;
        i = j;
    }
    let (p, n) = (pos as f64, neg as f64);
    Some((rank_sum - p * (p + 1.0) / 2.0) / (p * n))
}

/// One bin of a calibration table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrationBin {
    /// Lower edge (inclusive).
    pub lo: f64,
    /// Upper edge (exclusive, except the last bin's 1.0).
    pub hi: f64,
    /// Predictions in the bin.
    pub count: u64,
    /// Their mean predicted probability.
    pub mean_predicted: f64,
    /// The share of them whose label is `true`.
    pub observed: f64,
}

/// A reliability table with `bins` equal-width bins, the expected calibration error (bin-size
/// weighted mean of |observed - predicted|) and the Brier score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Non-empty bins, low to high.
    pub bins: Vec<CalibrationBin>,
    /// Expected calibration error.
    pub ece: f64,
    /// Mean squared error of the probability.
    pub brier: f64,
    /// Predictions counted.
    pub n: u64,
}

/// Calibration of probabilities `p` for labels (see [`Calibration`]).
pub fn calibration(scored: &[(f64, bool)], bins: usize) -> Calibration {
    let bins = bins.max(1);
    let mut acc = vec![(0u64, 0.0f64, 0u64); bins];
    let mut brier = 0.0;
    for &(p, y) in scored {
        let p = p.clamp(0.0, 1.0);
        let b = ((p * bins as f64) as usize).min(bins - 1);
        acc[b].0 += 1;
        acc[b].1 += p;
        acc[b].2 += u64::from(y);
        brier += (p - f64::from(u8::from(y))).powi(2);
    }
    let n = scored.len() as u64;
    let mut ece = 0.0;
    let mut out = Vec::new();
    for (i, (count, sum_p, yes)) in acc.into_iter().enumerate() {
        if count == 0 {
            continue;
        }
        let mean_predicted = sum_p / count as f64;
        let observed = yes as f64 / count as f64;
        ece += count as f64 / n as f64 * (observed - mean_predicted).abs();
        out.push(CalibrationBin { lo: i as f64 / bins as f64, hi: (i + 1) as f64 / bins as f64, count, mean_predicted, observed });
    }
    Calibration { bins: out, ece, brier: ratio(brier, n as f64), n }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn abstentions_count_against_recall_specificity_and_accuracy_only() {
        let mut c = AbstainingConfusion::default();
        for (judged, positive) in
            [(Some(true), true), (Some(true), false), (Some(false), false), (Some(false), true), (None, true), (None, false), (None, false)]
        {
            c.add(judged, positive);
        }
        assert_eq!(c.total(), 7);
        assert!(close(c.precision(), 0.5, 1e-12) && close(c.npv(), 0.5, 1e-12));
        assert!(close(c.recall(), 1.0 / 3.0, 1e-12), "{}", c.recall());
        assert!(close(c.specificity(), 1.0 / 4.0, 1e-12), "{}", c.specificity());
        assert!(close(c.accuracy(), 2.0 / 7.0, 1e-12));
    }

    #[test]
    fn wilson_matches_statsmodels() {
        // statsmodels.stats.proportion.proportion_confint(count, nobs, method="wilson"), 0.14.
        for (x, n, lo, hi) in [
            (8u64, 10u64, 0.4901625, 0.9433178),
            (0, 10, 0.0, 0.2775328),
            (10, 10, 0.7224672, 1.0),
            (81, 263, 0.2552885, 0.3662096),
            (1, 2, 0.0945312, 0.9054688),
        ] {
            let w = wilson(x, n, Z95);
            assert!(close(w.lo, lo, 1e-6) && close(w.hi, hi, 1e-6), "wilson({x}, {n}) = {w:?}, want ({lo}, {hi})");
        }
        assert_eq!(wilson(0, 0, Z95), Interval { lo: 0.0, hi: 1.0 });
    }

    #[test]
    fn mcnemar_matches_statsmodels() {
        // statsmodels.stats.contingency_tables.mcnemar([[a, b], [c, d]], exact=True).pvalue.
        for (b, c, p) in [(3u64, 12u64, 0.03515625), (0, 5, 0.0625), (10, 10, 1.0), (1, 0, 1.0), (25, 40, 0.08168153), (2, 9, 0.06542969)] {
            let got = mcnemar_exact(b, c);
            assert!(close(got, p, 1e-7), "mcnemar({b}, {c}) = {got}, want {p}");
        }
        assert_eq!(mcnemar_exact(0, 0), 1.0);
    }

    #[test]
    fn newcombe_interval_matches_published_examples() {
        // Fagerland, Lydersen & Laake, "Recommended tests and confidence intervals for paired
        // binomial proportions" (Stat. Med. 2014), Newcombe square-and-add interval:
        // Bentur et al. (1, 1, 7, 12): -0.286 (-0.507 to -0.026);
        // Cavo et al. (59, 6, 16, 80): -0.062 (-0.119 to -0.005).
        for (t, est, lo, hi) in [
            (PairedCounts { both: 1, only_first: 1, only_second: 7, neither: 12 }, -0.2857, -0.5069, -0.0256),
            (PairedCounts { both: 59, only_first: 6, only_second: 16, neither: 80 }, -0.0621, -0.1186, -0.0046),
        ] {
            assert!(close(t.difference(), est, 1e-4), "{t:?}");
            let ci = t.newcombe_interval(Z95);
            assert!(close(ci.lo, lo, 1e-4) && close(ci.hi, hi, 1e-4), "{t:?}: {ci:?}");
        }
        let none = PairedCounts::default();
        assert_eq!(none.newcombe_interval(Z95), Interval { lo: -1.0, hi: 1.0 });
    }

    #[test]
    fn confusion_rates() {
        let c = Confusion { tp: 8, fp: 2, tn: 5, fn_: 5 };
        assert_eq!(serde_json::to_string(&c).unwrap(), r#"{"tp":8,"fp":2,"tn":5,"fn":5}"#, "the JSON keys are an interface");
        let old: Confusion = serde_json::from_str(r#"{"tp":8,"fp":2,"tn":5,"fn_":5}"#).unwrap();
        assert_eq!(old, c, "files written before still read");
        assert!(close(c.precision(), 0.8, 1e-12));
        assert!(close(c.recall(), 8.0 / 13.0, 1e-12));
        assert!(close(c.accuracy(), 13.0 / 20.0, 1e-12));
        assert_eq!(Confusion::default().f1(), 0.0);
        assert!(close(c.specificity(), 5.0 / 7.0, 1e-12));
        assert!(close(c.npv(), 0.5, 1e-12));
    }

    #[test]
    fn mcnemar_scales_to_large_discordant_counts() {
        // Symmetric: p = 1; and a lopsided large table is tiny but finite and non-negative.
        assert!(close(mcnemar_exact(50_000, 50_000), 1.0, 1e-9));
        let p = mcnemar_exact(49_000, 51_000);
        // Normal approximation: z = 2000 / sqrt(100000) = 6.32, two-sided p ~ 2.5e-10.
        assert!(p > 1e-11 && p < 1e-9, "{p}");
    }

    #[test]
    fn auc_matches_sklearn() {
        // sklearn.metrics.roc_auc_score([1,1,0,0,1,0], [0.9,0.4,0.4,0.1,0.8,0.7]) = 0.8333333.
        let s = [(0.9, true), (0.4, true), (0.4, false), (0.1, false), (0.8, true), (0.7, false)];
        assert!(close(roc_auc(&s).unwrap(), 0.8333333, 1e-6));
        assert_eq!(roc_auc(&[(0.2, true)]), None);
    }

    #[test]
    fn calibration_table() {
        let s = [(0.05, false), (0.15, false), (0.95, true), (0.85, true), (0.9, false)];
        let c = calibration(&s, 10);
        assert_eq!(c.n, 5);
        assert_eq!(c.bins.len(), 4);
        let top = c.bins.last().unwrap();
        assert_eq!((top.count, top.observed), (2, 0.5));
        assert!(close(c.brier, (0.05f64.powi(2) + 0.15f64.powi(2) + 0.05f64.powi(2) + 0.15f64.powi(2) + 0.81) / 5.0, 1e-12));
    }

    #[test]
    fn bootstrap_brackets_the_estimate_and_is_deterministic() {
        let strata = [Confusion { tp: 200, fp: 60, tn: 150, fn_: 28 }, Confusion { tp: 50, fp: 20, tn: 60, fn_: 22 }];
        let a = bootstrap_confusion(&strata, 2000, 0.05, 7);
        assert_eq!(a, bootstrap_confusion(&strata, 2000, 0.05, 7));
        let mut total = Confusion::default();
        for s in strata {
            total += s;
        }
        let acc = total.accuracy();
        assert!(a.accuracy.lo < acc && acc < a.accuracy.hi, "{a:?}");
        assert!(a.f1.lo < total.f1() && total.f1() < a.f1.hi);
        // Width close to the normal approximation 2 * 1.96 * sqrt(p(1-p)/n).
        let n = total.total() as f64;
        let want = 2.0 * Z95 * (acc * (1.0 - acc) / n).sqrt();
        let got = a.accuracy.hi - a.accuracy.lo;
        assert!((got / want - 1.0).abs() < 0.15, "width {got} vs {want}");
    }
}
