//! The trajectory viewer: a self-contained static site written into a run directory
//! (`viewer/`), plus its plots (`plots/`).
//!
//! - `viewer/index.html`: the comparison table (the same one `report.md` has, converted), costs
//!   per role, the plots, and every cell in a filterable, keyboard-navigable list.
//! - `viewer/episode.html#N` (or `#N/S` for its step S, counted from 0): one finished episode — per step the screenshot with the proposed
//!   action drawn over it ([`marks`]), every attempt with its proposal, critique, verdict, p(yes),
//!   decision and step label, which one executed, and the final screen and score.
//! - `viewer/data/index.js` and `viewer/data/cells/N.js`: the data, as scripts calling a global
//!   callback, so pages open from the file system (no server, no `fetch`) and load an episode's
//!   data only when it is opened. Screenshots are the run's own `images/<id>.png`, never inlined;
//!   simulator runs store scenes, so [`ViewerOptions::render_missing`] renders the ones the viewer
//!   shows (or `precritic report --serve` renders them on request, [`serve`]).
//!
//! Only the reported (last finished) try of each cell has an episode page; errored and cut-off
//! cells are listed with their status.

pub mod marks;
pub mod plots;
pub mod serve;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::{json, Value};

use crate::error::Error;
use crate::journal::read as read_journal;
use crate::observation::ScreenshotRef;
use crate::recorded::{finished_episodes, RecordedEpisode};
use crate::report::{summary_table, Report, SUCCESS_THRESHOLD};
use crate::rundir::{Manifest, RunDir, SceneRenderers};

/// The static files, shared with the benchmark viewer.
pub const VIEWER_JS: &str = include_str!("assets/viewer.js");
/// The stylesheet.
pub const VIEWER_CSS: &str = include_str!("assets/viewer.css");
const INDEX_HTML: &str = include_str!("assets/index.html");
const EPISODE_HTML: &str = include_str!("assets/episode.html");
/// The benchmark page template (`{{META}}`, `{{SCORES}}`).
pub const BENCH_HTML: &str = include_str!("assets/bench.html");

/// How to write the viewer.
#[derive(Debug, Clone, Copy)]
pub struct ViewerOptions {
    /// The font plots are drawn with (a TrueType file's bytes).
    pub font: &'static [u8],
    /// Renderers of stored scenes.
    pub renderers: SceneRenderers,
    /// Render every screenshot the viewer shows that has no PNG yet.
    pub render_missing: bool,
}

/// What was written.
#[derive(Debug, Clone, Serialize)]
pub struct ViewerSummary {
    /// `viewer/index.html`.
    pub index: PathBuf,
    /// Episode pages.
    pub episodes: usize,
    /// Screenshots the viewer shows.
    pub screenshots: usize,
    /// Of those, rendered by this call.
    pub rendered_now: usize,
    /// Of those, still without a PNG.
    pub missing: usize,
}

/// HTML-escape `s`.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

fn inline_code(s: &str) -> String {
    // `x` -> <code>x</code>, everything escaped.
    let mut out = String::new();
    for (i, part) in s.split('`').enumerate() {
        if i % 2 == 1 {
            out.push_str("<code>");
            out.push_str(&escape(part));
            out.push_str("</code>");
        } else {
            out.push_str(&escape(part));
        }
    }
    out
}

/// The Markdown tables of [`summary_table`] (or any pipe tables with headings between them) as
/// HTML, so the viewer shows exactly the report's numbers.
pub fn markdown_tables_to_html(md: &str) -> String {
    let mut out = String::new();
    let mut rows: Vec<Vec<String>> = Vec::new();
    let mut align: Vec<bool> = Vec::new();
    let flush = |rows: &mut Vec<Vec<String>>, align: &[bool], out: &mut String| {
        if rows.is_empty() {
            return;
        }
        out.push_str("<table>");
        for (i, r) in rows.iter().enumerate() {
            out.push_str("<tr>");
            for (j, cell) in r.iter().enumerate() {
                let tag = if i == 0 { "th" } else { "td" };
                let class = if align.get(j).copied().unwrap_or(false) { " class=\"num\"" } else { "" };
                out.push_str(&format!("<{tag}{class}>{}</{tag}>", inline_code(cell)));
            }
            out.push_str("</tr>");
        }
        out.push_str("</table>\n");
        rows.clear();
    };
    for line in md.lines() {
        let t = line.trim();
        if t.starts_with('|') {
            let cells: Vec<String> = t.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect();
            if cells.iter().all(|c| !c.is_empty() && c.chars().all(|ch| matches!(ch, '-' | ':'))) {
                align = cells.iter().map(|c| c.ends_with(':')).collect();
            } else {
                rows.push(cells);
            }
        } else {
            flush(&mut rows, &align, &mut out);
            if !t.is_empty() {
                out.push_str(&format!("<p>{}</p>\n", inline_code(t)));
            }
        }
    }
    flush(&mut rows, &align, &mut out);
    out
}

fn cost_table(report: &Report) -> String {
    let mut s = String::from("<table><tr><th>agent</th><th>critic</th><th class=\"num\">agent $ / step</th><th class=\"num\">critic $ / step</th><th class=\"num\">agent tokens</th><th class=\"num\">critic tokens</th><th class=\"num\">critic calls (cached)</th></tr>");
    for g in &report.groups {
        s.push_str(&format!(
            "<tr><td><code>{}</code></td><td><code>{}</code></td><td class=\"num\">{:.5}</td><td class=\"num\">{:.5}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{} ({})</td></tr>",
            escape(&g.agent),
            escape(&g.critic),
            g.cost_per_step.agent,
            g.cost_per_step.critic,
            g.usage.agent.tokens(),
            g.usage.critic.tokens(),
            g.usage.critic.calls,
            g.usage.critic.cached_calls
        ));
    }
    s.push_str("</table>");
    s
}

fn write_file(dir: &RunDir, path: &Path, bytes: &[u8]) -> Result<(), Error> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    dir.write_atomic(path, bytes)
}

/// A data file that hands `value` to the page's callback `callback`.
fn script(callback: &str, value: &Value) -> Result<Vec<u8>, Error> {
    let json = serde_json::to_string(value).map_err(|e| Error::Serialize(e.to_string()))?;
    // `</script>` inside strings would end an inline script; these files are loaded by src, but
    // escaping `<` keeps them safe to inline too.
    Ok(format!("{callback}({});\n", json.replace('<', "\\u003c")).into_bytes())
}

struct Shots<'a> {
    dir: &'a RunDir,
    opts: &'a ViewerOptions,
    known: BTreeMap<String, bool>,
    rendered_now: usize,
}

impl Shots<'_> {
    /// Whether `r` has a PNG (rendering it first when asked to).
    fn available(&mut self, r: &ScreenshotRef) -> Result<bool, Error> {
        if let Some(&a) = self.known.get(&r.id) {
            return Ok(a);
        }
        let path = self.dir.image_path(&r.id);
        let mut ok = path.exists();
        if !ok && self.opts.render_missing {
            match self.dir.load_screenshot(r, self.opts.renderers).and_then(|s| s.png().map(|b| b.to_vec()).map_err(Error::Serialize)) {
                Ok(png) => {
                    self.dir.write_atomic(&path, &png)?;
                    self.rendered_now += 1;
                    ok = true;
                }
                Err(e) => tracing::warn!(screenshot = %r.id, "cannot render: {e}"),
            }
        }
        self.known.insert(r.id.clone(), ok);
        Ok(ok)
    }
}

fn image_rel(id: &str) -> String {
    format!("../images/{id}.png")
}

fn episode_json(n: usize, ep: &RecordedEpisode, shots: &mut Shots<'_>) -> Result<Value, Error> {
    let mut steps = Vec::new();
    for st in &ep.steps {
        let screen = crate::geometry::Size::new(st.screenshot.width, st.screenshot.height);
        let attempts: Vec<Value> = st
            .attempts
            .iter()
            .map(|a| {
                json!({
                    "attempt": a.attempt,
                    "raw": a.proposal.raw,
                    "thought": a.proposal.thought,
                    "parse_error": a.proposal.parse_error,
                    "action": a.proposal.action.as_ref().map(|x| x.to_json_string()),
                    "marks": a.proposal.action.as_ref().map(|x| marks::marks(x, screen)).unwrap_or_default(),
                    "critique": a.critique.as_ref().map(|c| json!({"text": c.text, "verdict": c.verdict, "p_yes": c.p_yes})),
                    "decision": a.decision,
                    "label": a.label,
                    "error": a.error,
                })
            })
            .collect();
        steps.push(json!({
            "step": st.step,
            "image": image_rel(&st.screenshot.id),
            "width": st.screenshot.width,
            "height": st.screenshot.height,
            "rendered": shots.available(&st.screenshot)?,
            "executed": st.decision.as_ref().and_then(|d| d.executed),
            "outcome": st.decision.as_ref().map(|d| serde_json::to_value(d.outcome).unwrap_or(Value::Null)),
            "attempts": attempts,
        }));
    }
    let final_shot = match &ep.final_screenshot {
        Some(f) => Some(json!({"image": image_rel(&f.id), "width": f.width, "height": f.height, "rendered": shots.available(f)?})),
        None => None,
    };
    Ok(json!({
        "n": n,
        "task": ep.cell.task,
        "seed": ep.cell.seed,
        "agent": ep.cell.agent,
        "critic": ep.cell.critic,
        "try": ep.try_no,
        "instruction": ep.instruction,
        "score": ep.score,
        "stop_reason": ep.stop_reason,
        "success": ep.score.is_some_and(|s| s >= SUCCESS_THRESHOLD),
        "unscored": ep.score.is_none(),
        "steps": steps,
        "final": final_shot,
    }))
}

/// Write the viewer and the plots into `dir`.
pub fn write(dir: &RunDir, manifest: &Manifest, report: &Report, opts: &ViewerOptions) -> Result<ViewerSummary, Error> {
    let root = dir.root().join("viewer");
    let (events, _) = read_journal(&dir.journal_path())?;
    let episodes = finished_episodes(manifest, &events);
    let mut shots = Shots { dir, opts, known: BTreeMap::new(), rendered_now: 0 };

    // Episode pages, numbered in cell order.
    let mut number_of: BTreeMap<(String, u64, String, String), usize> = BTreeMap::new();
    for (n, ep) in episodes.iter().enumerate() {
        let value = episode_json(n, ep, &mut shots)?;
        write_file(dir, &root.join("data/cells").join(format!("{n}.js")), &script("window.precriticCell", &value)?)?;
        number_of.insert((ep.cell.task.clone(), ep.cell.seed, ep.cell.agent.clone(), ep.cell.critic.clone()), n);
    }

    // The index: every cell, with its flip against its agent's baseline.
    let baseline_of: BTreeMap<&str, &str> =
        report.groups.iter().filter_map(|g| g.vs_baseline.as_ref().map(|v| (g.agent.as_str(), v.baseline.as_str()))).collect();
    let success_of: BTreeMap<(&str, u64, &str, &str), bool> = report
        .cells
        .iter()
        .filter(|c| c.status == crate::report::CellState::Finished)
        .map(|c| ((c.task.as_str(), c.seed, c.agent.as_str(), c.critic.as_str()), c.success))
        .collect();
    let cells: Vec<Value> = report
        .cells
        .iter()
        .map(|c| {
            let flip = baseline_of.get(c.agent.as_str()).filter(|b| **b != c.critic).and_then(|b| {
                let base = success_of.get(&(c.task.as_str(), c.seed, c.agent.as_str(), b))?;
                let mine = success_of.get(&(c.task.as_str(), c.seed, c.agent.as_str(), c.critic.as_str()))?;
                match (base, mine) {
                    (false, true) => Some("helped"),
                    (true, false) => Some("hurt"),
                    _ => None,
                }
            });
            let n = matches!(c.status, crate::report::CellState::Finished | crate::report::CellState::Unscored)
                .then(|| number_of.get(&(c.task.clone(), c.seed, c.agent.clone(), c.critic.clone())).copied())
                .flatten();
            json!({
                "n": n, "task": c.task, "seed": c.seed, "agent": c.agent, "critic": c.critic, "status": c.status,
                "instruction": c.instruction, "score": c.score, "success": c.success, "steps": c.steps,
                "attempts": c.attempts, "rejected": c.rejected, "flip": flip,
            })
        })
        .collect();
    let screenshots = shots.known.len();
    let missing = shots.known.values().filter(|a| !**a).count();
    let index = json!({"environment": report.run.environment, "cells": cells, "missing_screenshots": missing});
    write_file(dir, &root.join("data/index.js"), &script("window.PRECRITIC_INDEX = ", &index)?)?;

    // Plots.
    let plot_err = |e: String| Error::Serialize(format!("drawing a plot: {e}"));
    write_file(dir, &dir.root().join("plots/success.png"), &plots::success_chart(report, opts.font).map_err(plot_err)?)?;
    write_file(dir, &dir.root().join("plots/task_flips.png"), &plots::flip_grid(report, opts.font).map_err(plot_err)?)?;

    // Pages.
    let note = if missing > 0 {
        format!(
            "<div class=\"note\">{missing} of {screenshots} screenshots have no PNG yet (simulator runs store scenes): run <code>precritic report {} --html</code> to render them, or browse with <code>--serve</code>.</div>",
            escape(&dir.root().display().to_string())
        )
    } else {
        String::new()
    };
    let meta = format!(
        "{} · {} cells ({} finished, {} unscored, {} errored, {} incomplete) · precritic {} ({})",
        escape(&report.run.environment),
        report.run.cells,
        report.run.finished,
        report.run.unscored,
        report.run.errored,
        report.run.incomplete,
        escape(&report.run.precritic_version),
        escape(&report.run.git_revision)
    );
    let index_html = INDEX_HTML
        .replace("{{TITLE}}", &escape(&dir.root().display().to_string()))
        .replace("{{META}}", &meta)
        .replace("{{NOTE}}", &note)
        .replace("{{SUMMARY_TABLE}}", &markdown_tables_to_html(&summary_table(report)))
        .replace("{{COST_TABLE}}", &cost_table(report));
    write_file(dir, &root.join("index.html"), index_html.as_bytes())?;
    write_file(dir, &root.join("episode.html"), EPISODE_HTML.as_bytes())?;
    write_file(dir, &root.join("viewer.js"), VIEWER_JS.as_bytes())?;
    write_file(dir, &root.join("viewer.css"), VIEWER_CSS.as_bytes())?;
    Ok(ViewerSummary { index: root.join("index.html"), episodes: episodes.len(), screenshots, rendered_now: shots.rendered_now, missing })
}
