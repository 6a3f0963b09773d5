//! Printing a [`ScoreReport`]: exactly what `cal_acc.py` prints ([`render_cal_acc`]), and
//! precritic's fuller text report ([`render_text`]).

use super::*;

/// `cal_acc.pretty_pct`.
pub fn pct(x: f64) -> String {
    format!("{:.2}%", x * 100.0)
}

/// Exactly what `cal_acc.py` prints for these inputs (all rows pooled; failed rows ignored, as
/// upstream never sees them).
pub fn render_cal_acc(report: &ScoreReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for p in &report.pooled.printed_invalid {
        let _ = writeln!(s, "{p}");
    }
    let files = report.files.len();
    let _ = writeln!(s, "\n=== Critic Evaluation (by domain) ===");
    for d in Domain::ALL {
        let Some(c) = report.pooled.domains.get(&d).filter(|c| c.total_with_gold > 0) else { continue };
        let m = c.metrics();
        let cf = &c.confusion;
        let _ = writeln!(s, "\n[Domain: {}]", d.as_str());
        let _ = writeln!(s, "  Files Scanned: {files}  (global count)");
        let _ = writeln!(s, "  Total (with gold): {}", c.total_with_gold);
        let _ = writeln!(s, "  Confusion: TP={}  TN={}  FP={}  FN={}", cf.tp, cf.tn, cf.fp, cf.fn_);
        write_rates(&mut s, &m);
        let _ = writeln!(
            s,
            "  Invalid-as-error: {}  ({})  |  split FP={}, FN={}",
            c.invalid,
            pct(c.invalid as f64 / c.total_with_gold as f64),
            c.invalid_fp,
            c.invalid_fn
        );
    }
    let o = &report.pooled.overall;
    let cf = &o.confusion;
    let _ = writeln!(s, "\n=== Critic Evaluation (overall) ===");
    let _ = writeln!(s, "  Files Scanned: {files}");
    let _ = writeln!(s, "  Total (with gold): {} | Counted in confusion: {}", o.total_with_gold, cf.total());
    let _ = writeln!(s, "  Confusion: TP={}  TN={}  FP={}  FN={}", cf.tp, cf.tn, cf.fp, cf.fn_);
    write_rates(&mut s, &o.metrics());
    let inv = harness::stats::ratio(o.invalid as f64, o.total_with_gold as f64);
    let _ = writeln!(s, "  Invalid-as-error (overall): {}  ({})  | split FP={}, FN={}", o.invalid, pct(inv), o.invalid_fp, o.invalid_fn);
    s
}

fn write_rates(s: &mut String, m: &Metrics) {
    use std::fmt::Write;
    let _ = writeln!(s, "  Accuracy:    {}", pct(m.accuracy));
    let _ = writeln!(s, "  Precision:   {}", pct(m.precision));
    let _ = writeln!(s, "  Recall:      {}", pct(m.recall));
    let _ = writeln!(s, "  F1:          {}", pct(m.f1));
    let _ = writeln!(s, "  Specificity: {}", pct(m.specificity));
    let _ = writeln!(s, "  NPV:         {}", pct(m.npv));
}

/// The human-readable report: per critic a domain table with intervals, the breakdowns,
/// consistency and p(yes); then the paired comparisons.
pub fn render_text(report: &ScoreReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} file(s), {} row(s) read, {} without gold (skipped, as cal_acc.py does)",
        report.files.len(),
        report.rows_read,
        report.rows_without_gold
    );
    if !report.skipped.is_empty() {
        let _ = writeln!(s, "{} malformed line(s) skipped (--on-bad-row skip); first: {}", report.skipped.len(), report.skipped[0].reason);
    }
    for c in &report.critics {
        let _ = writeln!(s, "\n## {}\n", c.critic);
        let _ = writeln!(
            s,
            "{:<8} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>13} {:>7}",
            "domain", "n", "TP", "TN", "FP", "FN", "acc", "prec", "recall", "F1", "spec", "NPV", "invalid FP/FN", "failed"
        );
        let mut lines: Vec<(String, &DomainScore)> = Domain::ALL.iter().filter_map(|d| c.domains.get(d).map(|s| (d.as_str().to_string(), s))).collect();
        lines.push(("overall".into(), &c.overall));
        for (name, d) in lines {
            let m = d.metrics();
            let cf = &d.confusion;
            let inv = format!("{} ({}/{})", d.invalid, d.invalid_fp, d.invalid_fn);
            let _ = writeln!(
                s,
                "{name:<8} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {inv:>13} {:>7}",
                d.total_with_gold,
                cf.tp,
                cf.tn,
                cf.fp,
                cf.fn_,
                pct(m.accuracy),
                pct(m.precision),
                pct(m.recall),
                pct(m.f1),
                pct(m.specificity),
                pct(m.npv),
                d.failed
            );
        }
        if let Some(b) = &c.bootstrap {
            let _ = writeln!(
                s,
                "\noverall accuracy 95% CI [{}, {}], F1 95% CI [{}, {}] (percentile bootstrap, {} resamples, stratified by domain)",
                pct(b.accuracy.lo),
                pct(b.accuracy.hi),
                pct(b.f1.lo),
                pct(b.f1.hi),
                b.resamples
            );
        }
        if c.overall.failed > 0 {
            let how = if report.strict { "counted as invalid-as-error (--strict)" } else { "not counted; --strict counts them as invalid-as-error" };
            let _ = writeln!(s, "{} row(s) failed after retries and are not in the output: {how}", c.overall.failed);
        }
        let cs = &c.consistency;
        let _ = (cs.determined > 0)
            && writeln!(
                s,
                "reasoning/verdict consistency: {} ({} of {} determined; {} undetermined)",
                pct(cs.rate),
                cs.consistent,
                cs.determined,
                cs.undetermined
            )
            .is_ok();
        if let Some(p) = &c.probability {
            let auc = p.auc.map_or("n/a (one class)".to_string(), |a| format!("{a:.4}"));
            let _ = writeln!(s, "p(yes) on {} rows: AUC {auc}, ECE {:.4}, Brier {:.4}", p.n, p.calibration.ece, p.calibration.brier);
            for b in &p.calibration.bins {
                let _ = writeln!(s, "  p in [{:.1}, {:.1}): n={:<6} mean p={:.3}  observed correct={:.3}", b.lo, b.hi, b.count, b.mean_predicted, b.observed);
            }
        }
        for (title, slices) in [("action type", &c.by_action_type), ("source", &c.by_source)] {
            if slices.is_empty() || (slices.len() == 1 && slices[0].name == "(none)") {
                continue;
            }
            let _ = writeln!(s, "\nby {title}:");
            for sl in slices {
                let _ = writeln!(
                    s,
                    "  {:<16} n={:<6} acc {:>8}  F1 {:>8}  invalid {}",
                    sl.name,
                    sl.score.total_with_gold,
                    pct(sl.metrics.accuracy),
                    pct(sl.metrics.f1),
                    sl.score.invalid
                );
            }
        }
        if !c.by_error_type.is_empty() {
            let _ = writeln!(s, "\nby error type (correct actions accepted, mistakes caught):");
            for sl in &c.by_error_type {
                let (verb, k) = if sl.name == "correct" { ("accepted", sl.score.confusion.tp) } else { ("caught", sl.score.confusion.tn) };
                let _ =
                    writeln!(s, "  {:<16} n={:<6} {verb} {k} ({})  invalid {}", sl.name, sl.score.total_with_gold, pct(sl.metrics.accuracy), sl.score.invalid);
            }
        }
    }
    if !report.comparisons.is_empty() {
        let _ = writeln!(s, "\n## Paired comparisons (rows both critics judged)\n");
        s.push_str(&crate::bench::compare::render(&report.comparisons));
    }
    s
}
