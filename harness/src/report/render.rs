//! Rendering a [`Report`]: the terminal table, `report.md`, `report.csv` (through the `csv`
//! crate) and writing the three into the run directory. Nothing here aggregates.

use std::fmt::Write as _;

use serde::Serialize;

use super::{CellReport, CellState, GroupReport, Report};
use crate::record::{ErrorType, Usage};
use crate::stats::ratio;

fn pct(x: f64) -> String {
    format!("{:.1}%", x * 100.0)
}

fn signed_pp(x: f64) -> String {
    format!("{:+.1} pp", x * 100.0)
}

fn p_value(p: f64) -> String {
    if p < 0.001 {
        "<0.001".into()
    } else {
        format!("{p:.3}")
    }
}

fn money(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x < 0.01 {
        format!("{x:.4}")
    } else {
        format!("{x:.2}")
    }
}

fn critic_label(g: &GroupReport) -> String {
    if g.critic_privileged {
        format!("{} (privileged)", g.critic)
    } else {
        g.critic.clone()
    }
}

/// The main comparison table as Markdown (also what `precritic run` prints).
pub fn summary_table(report: &Report) -> String {
    let mut s = String::new();
    let mut agents: Vec<&str> = report.groups.iter().map(|g| g.agent.as_str()).collect();
    agents.dedup();
    for agent in agents {
        let _ = writeln!(s, "agent `{agent}`\n");
        s.push_str("| critic | episodes | success | 95% CI | Δ vs baseline | 95% CI | McNemar p | helped/hurt | attempts/step | rejected | P / R / F1 vs labels | critic calls | tokens | cost $ | ms/call |\n");
        s.push_str("|---|---:|---:|---|---:|---|---:|---:|---:|---:|---|---:|---:|---:|---:|\n");
        for g in report.groups.iter().filter(|g| g.agent == agent) {
            let (diff, dci, p, hh) = match &g.vs_baseline {
                Some(v) => (
                    format!("{} vs {}", signed_pp(v.difference), v.baseline),
                    format!("[{:+.1}, {:+.1}]", v.ci95.lo * 100.0, v.ci95.hi * 100.0),
                    p_value(v.mcnemar_p),
                    format!("{}/{}", v.helped, v.hurt),
                ),
                None => ("baseline".into(), "".into(), "".into(), "".into()),
            };
            let online = match &g.online {
                Some(o) => format!("{:.2} / {:.2} / {:.2}", o.precision, o.recall, o.f1),
                None => "n/a".into(),
            };
            let mut errs = if g.errored + g.incomplete > 0 { format!(" (+{} errored, {} incomplete)", g.errored, g.incomplete) } else { String::new() };
            if g.unscored > 0 {
                errs.push_str(&format!(" (+{} unscored)", g.unscored));
            }
            // No scored episode: no success rate (unscored episodes are not failures).
            let scored = g.episodes > 0;
            let or_dash = |x: f64| if scored { pct(x) } else { "–".into() };
            let _ = writeln!(
                s,
                "| {} | {}{} | {} | [{}, {}] | {} | {} | {} | {} | {:.2} | {} | {} | {} | {} | {} | {:.1} |",
                critic_label(g),
                g.episodes,
                errs,
                or_dash(g.success_rate),
                or_dash(g.ci95.lo),
                or_dash(g.ci95.hi),
                diff,
                dci,
                p,
                hh,
                g.attempts_per_step,
                pct(g.rejection_rate),
                online,
                g.usage.critic.calls,
                g.usage.critic.tokens(),
                money(g.usage.critic.cost_usd),
                g.critic_ms_per_call,
            );
        }
        s.push('\n');
    }
    s
}

/// One stop at a limit, in a sentence.
pub fn render_stop(stop: &super::StopRecord) -> String {
    if let Some(judge) = &stop.outcome_critic {
        return format!(
            "**Stopped at a limit** ({}): {}, while the outcome critic `{judge}` judged the finished episodes; {} judgement(s) were \
             running and were left to finish, the rest were not started. Re-running the same command with a higher --max-cost \
             judges them.",
            stop.time, stop.reason, stop.in_flight
        );
    }
    format!(
        "**Stopped at a limit** ({}): {}; {} episode(s) were running and {}. Re-running the same command{} resumes the run.",
        stop.time,
        stop.reason,
        stop.in_flight,
        if stop.cut_in_flight { "were cut off (they resume on the next run)" } else { "were left to finish" },
        match stop.stop {
            crate::journal::RunStop::Cost { .. } => " with a higher --max-cost",
            crate::journal::RunStop::ErrorRate { .. } => " (after fixing the cause)",
        }
    )
}

/// The full Markdown report.
pub fn render_markdown(report: &Report) -> String {
    let r = &report.run;
    let mut s = String::new();
    let _ = writeln!(s, "# precritic run report\n");
    let _ = writeln!(
        s,
        "Environment `{}` · created {} · precritic {} ({}) · {} invocation(s)\n",
        r.environment, r.created, r.precritic_version, r.git_revision, r.invocations
    );
    let _ = writeln!(
        s,
        "Cells: {} ({} finished, {}{} errored, {} incomplete) · tries: {}{}\n",
        r.cells,
        r.finished,
        if r.unscored > 0 { format!("{} unscored (instruction-only tasks: no success or failure), ", r.unscored) } else { String::new() },
        r.errored,
        r.incomplete,
        r.tries,
        if r.retried > 0 { format!(" · {} re-run on another server after theirs failed", r.retried) } else { String::new() }
    );
    for stop in &r.stops {
        let _ = writeln!(s, "{}\n", render_stop(stop));
    }
    let _ = writeln!(s, "## Success rate with the pre-critic loop\n");
    s.push_str(&summary_table(report));
    s.push_str(
        "Success: episodes scoring 1. 95% CI: Wilson. Δ vs baseline: paired difference on identical (task, seed) cells, \
         Newcombe interval, exact McNemar test; helped/hurt count the discordant pairs. Rejected: share of judged \
         proposals the critic rejected. P / R / F1 vs labels: rejections against the environment's step labels.\n\n",
    );
    if report.groups.iter().any(|g| g.critic_privileged) {
        s.push_str(
            "**Privileged critics** read the environment's step labels: they are upper bounds and sanity checks, \
             not deployable critics.\n\n",
        );
    }
    for g in report.groups.iter().filter(|g| g.abstained + g.critic_failures > 0) {
        let _ = writeln!(
            s,
            "- `{}` with `{}`: {} attempt(s) abstained (nothing to judge by, e.g. no UI tree) and {} went on after the critic's call failed; \
             both are left out of `rejected` and of the comparison with labels.",
            critic_label(g),
            g.agent,
            g.abstained,
            g.critic_failures
        );
    }
    if !r.faults.is_empty() {
        let kinds: Vec<String> = r.faults.iter().map(|(k, n)| format!("{k} {n}")).collect();
        let _ = writeln!(s, "\nFailed tries of model calls (retried or given up), all tries: {}.\n", kinds.join(", "));
    }
    if report.groups.iter().any(|g| g.online.is_some()) {
        let _ = writeln!(s, "## Online critic recall by error type\n");
        s.push_str("| agent | critic | OF | IESR | MTT | IEL | false rejections |\n|---|---|---:|---:|---:|---:|---:|\n");
        for g in &report.groups {
            let Some(o) = &g.online else { continue };
            let cell = |e: ErrorType| match o.by_error.get(&e) {
                Some(c) if c.proposals > 0 => format!("{}/{} ({})", c.rejected, c.proposals, pct(ratio(c.rejected as f64, c.proposals as f64))),
                _ => "–".into(),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {}/{} |",
                g.agent,
                critic_label(g),
                cell(ErrorType::OperationFailure),
                cell(ErrorType::ErrorStateRecovery),
                cell(ErrorType::MistimedTermination),
                cell(ErrorType::ElementLocalization),
                o.confusion.fp,
                o.confusion.fp + o.confusion.tn,
            );
        }
        s.push('\n');
    }
    let _ = writeln!(s, "## Cost by role\n");
    s.push_str("| agent | critic | agent calls | agent tokens | agent $ | agent $/step | critic calls | critic tokens | critic $ | critic $/step | critic $/attempt | cached calls | spent incl. cut-off tries $ |\n");
    s.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for g in &report.groups {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            g.agent,
            g.critic,
            g.usage.agent.calls,
            g.usage.agent.tokens(),
            money(g.usage.agent.cost_usd),
            money(g.cost_per_step.agent),
            g.usage.critic.calls,
            g.usage.critic.tokens(),
            money(g.usage.critic.cost_usd),
            money(g.cost_per_step.critic),
            money(g.cost_per_attempt.critic),
            g.usage.agent.cached_calls + g.usage.critic.cached_calls,
            money(g.spent.agent.cost_usd + g.spent.critic.cost_usd),
        );
    }
    s.push('\n');
    if !report.tasks.is_empty() {
        let _ = writeln!(s, "## Per task (successes / episodes)\n");
        let critics: Vec<String> = report.tasks[0].by_critic.iter().map(|(c, _, _)| c.clone()).collect();
        let _ = writeln!(s, "| task | agent | {} |", critics.join(" | "));
        let _ = writeln!(s, "|---|---|{}|", critics.iter().map(|_| "---:").collect::<Vec<_>>().join("|"));
        for row in &report.tasks {
            let cols: Vec<String> = row.by_critic.iter().map(|(_, k, n)| format!("{k}/{n}")).collect();
            let _ = writeln!(s, "| {} | {} | {} |", row.task, row.agent, cols.join(" | "));
        }
        s.push('\n');
    }
    if !report.outcomes.is_empty() {
        let _ = writeln!(s, "## Judged outcomes (outcome critics)\n");
        let _ = writeln!(s, "An outcome critic's answer is a judgement, not a score: it never enters the success rates above.\n");
        for o in &report.outcomes {
            let _ = writeln!(s, "```\n{}```\n", crate::outcome::render_summary(o));
        }
    }
    let errored: Vec<&CellReport> = report.cells.iter().filter(|c| c.status == CellState::Errored).collect();
    if !errored.is_empty() {
        let _ = writeln!(s, "## Errored cells\n");
        for c in errored {
            let _ = writeln!(s, "- `{}` seed {} agent `{}` critic `{}`: {}", c.task, c.seed, c.agent, c.critic, c.error.as_deref().unwrap_or("?"));
        }
        s.push('\n');
    }
    s
}

/// One row of `report.csv`: a group, flat. The `csv` crate quotes and escapes.
#[derive(Debug, Serialize)]
struct CsvRow<'a> {
    agent: &'a str,
    critic: &'a str,
    critic_privileged: bool,
    episodes: u64,
    errored: u64,
    incomplete: u64,
    successes: u64,
    success_rate: f64,
    ci95_lo: f64,
    ci95_hi: f64,
    mean_score: f64,
    baseline: Option<&'a str>,
    diff_vs_baseline: Option<f64>,
    diff_ci95_lo: Option<f64>,
    diff_ci95_hi: Option<f64>,
    mcnemar_p: Option<f64>,
    helped: Option<u64>,
    hurt: Option<u64>,
    attempts_per_step: f64,
    rejection_rate: f64,
    abstained: u64,
    critic_failures: u64,
    unparseable_verdicts: u64,
    unparseable_proposals: u64,
    online_precision: Option<f64>,
    online_recall: Option<f64>,
    online_f1: Option<f64>,
    agent_calls: u64,
    agent_tokens: u64,
    agent_cost_usd: f64,
    critic_calls: u64,
    critic_tokens: u64,
    critic_cost_usd: f64,
    critic_ms_per_call: f64,
    spent_cost_usd: f64,
}

/// `report.csv`: one row per group (RFC 4180, written by the `csv` crate).
pub fn render_csv(report: &Report) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    for g in &report.groups {
        let v = g.vs_baseline.as_ref();
        let o = g.online.as_ref();
        let u: &Usage = &g.usage.critic;
        let row = CsvRow {
            agent: &g.agent,
            critic: &g.critic,
            critic_privileged: g.critic_privileged,
            episodes: g.episodes,
            errored: g.errored,
            incomplete: g.incomplete,
            successes: g.successes,
            success_rate: g.success_rate,
            ci95_lo: g.ci95.lo,
            ci95_hi: g.ci95.hi,
            mean_score: g.mean_score,
            baseline: v.map(|v| v.baseline.as_str()),
            diff_vs_baseline: v.map(|v| v.difference),
            diff_ci95_lo: v.map(|v| v.ci95.lo),
            diff_ci95_hi: v.map(|v| v.ci95.hi),
            mcnemar_p: v.map(|v| v.mcnemar_p),
            helped: v.map(|v| v.helped),
            hurt: v.map(|v| v.hurt),
            attempts_per_step: g.attempts_per_step,
            rejection_rate: g.rejection_rate,
            abstained: g.abstained,
            critic_failures: g.critic_failures,
            unparseable_verdicts: g.unparseable_verdicts,
            unparseable_proposals: g.unparseable_proposals,
            online_precision: o.map(|o| o.precision),
            online_recall: o.map(|o| o.recall),
            online_f1: o.map(|o| o.f1),
            agent_calls: g.usage.agent.calls,
            agent_tokens: g.usage.agent.tokens(),
            agent_cost_usd: g.usage.agent.cost_usd,
            critic_calls: u.calls,
            critic_tokens: u.tokens(),
            critic_cost_usd: u.cost_usd,
            critic_ms_per_call: g.critic_ms_per_call,
            spent_cost_usd: g.spent.agent.cost_usd + g.spent.critic.cost_usd,
        };
        // Serialising plain fields into memory cannot fail; a failure would be a bug, not input.
        if let Err(e) = w.serialize(row) {
            tracing::error!("report.csv: {e}");
        }
    }
    let bytes = w.into_inner().unwrap_or_default();
    String::from_utf8(bytes).unwrap_or_default()
}

/// Write `report.md`, `report.csv` and `report.json` into the run directory.
pub fn write(dir: &crate::rundir::RunDir, report: &Report) -> Result<(), crate::Error> {
    let json = serde_json::to_vec_pretty(report).map_err(|e| crate::Error::Serialize(e.to_string()))?;
    dir.write_atomic(&dir.root().join("report.json"), &json)?;
    dir.write_atomic(&dir.root().join("report.md"), render_markdown(report).as_bytes())?;
    dir.write_atomic(&dir.root().join("report.csv"), render_csv(report).as_bytes())
}
