//! `precritic bench report OUT`: the viewer for a benchmark run — per row the screenshot with the
//! action drawn, each critic's critique and verdict, and the gold label, filterable by domain,
//! critic, gold (correct or the error type) and whether the critic was right.
//!
//! Rows are joined back to the benchmark through `bench-run.json` (the data directory) and each
//! output's `source`, so images and actions come from the benchmark itself.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use harness::viewer::{escape, marks, BENCH_HTML, VIEWER_CSS, VIEWER_JS};
use serde_json::{json, Value};

use super::dataset::Bench;
use super::run::{RunManifest, Source, OUTPUT_FILE};
use super::score::{collect_paths, pct, score, ScoreOptions};
use super::{BadRowPolicy, BenchError};

/// `to` relative to the directory `from` (both made absolute first), for links between files.
fn relative(from: &Path, to: &Path) -> PathBuf {
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (from, to) = (abs(from), abs(to));
    let f: Vec<Component> = from.components().collect();
    let t: Vec<Component> = to.components().collect();
    let common = f.iter().zip(&t).take_while(|(a, b)| a == b).count();
    let mut out = PathBuf::new();
    for _ in common..f.len() {
        out.push("..");
    }
    for c in &t[common..] {
        out.push(c.as_os_str());
    }
    out
}

/// What was written.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchReportSummary {
    /// The page.
    pub page: PathBuf,
    /// Rows shown (one per critic and benchmark row).
    pub rows: usize,
}

/// Write `OUT/viewer/bench.html` for the outputs of the `bench run` in `out`.
pub fn write(out: &Path) -> Result<BenchReportSummary, BenchError> {
    let manifest_path = out.join("bench-run.json");
    let text = std::fs::read_to_string(&manifest_path).map_err(|e| BenchError::io(&manifest_path, e))?;
    let manifest: RunManifest =
        serde_json::from_str(&text).map_err(|e| BenchError::Input { path: manifest_path.clone(), message: format!("not a benchmark-run manifest ({e})") })?;
    let bench = Bench::load(&manifest.data, BadRowPolicy::Skip)?;
    let by_source: HashMap<(String, usize), &super::dataset::BenchRow> = bench.rows.iter().map(|r| (r.key(), r)).collect();
    let viewer = out.join("viewer");
    std::fs::create_dir_all(viewer.join("data")).map_err(|e| BenchError::io(&viewer, e))?;

    let mut rows = Vec::new();
    let mut outputs = Vec::new();
    for entry in &manifest.critics {
        let path = out.join(&entry.dir).join(OUTPUT_FILE);
        if !path.exists() {
            continue;
        }
        outputs.push(path.to_string_lossy().into_owned());
        let text = std::fs::read_to_string(&path).map_err(|e| BenchError::io(&path, e))?;
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let v: Value = serde_json::from_str(line).map_err(|e| BenchError::row(&path, i + 1, None, format!("not JSON ({e})")))?;
            let source: Source = serde_json::from_value(v.get("source").cloned().unwrap_or(Value::Null))
                .map_err(|e| BenchError::row(&path, i + 1, Some("source"), e.to_string()))?;
            let Some(row) = by_source.get(&(source.file.clone(), source.line)) else { continue };
            let critique = v.get("critic_output").and_then(Value::as_str).unwrap_or("");
            let verdict = crate::verdict::extract_verification(critique);
            let shown_marks = row.action().map(|a| marks::marks(&a, row.image_size)).unwrap_or_default();
            let image = relative(&viewer, &bench.root.join(&row.image));
            rows.push(json!({
                "source": format!("{}:{}", source.file, source.line),
                "file_index": bench.files.iter().position(|f| *f == source.file).unwrap_or(usize::MAX),
                "line": source.line,
                "domain": row.domain.as_str(),
                "critic": entry.info.spec,
                "gold": row.gold,
                "error_type": row.error_type.map(|e| e.code()),
                "verdict": verdict,
                "correct": verdict.is_some_and(|v| (v == "yes") == row.gold),
                "image": image.to_string_lossy(),
                "width": row.image_size.width,
                "height": row.image_size.height,
                "marks": shown_marks,
                "instruction": row.instruction,
                "action": row.current_action,
                "critique": critique,
            }));
        }
    }
    // Critic by critic, each in benchmark order (outputs are in completion order).
    let order = |v: &Value| (v["critic"].as_str().unwrap_or("").to_string(), v["file_index"].as_u64().unwrap_or(0), v["line"].as_u64().unwrap_or(0));
    rows.sort_by_key(order);
    let report = score(&collect_paths(&outputs)?, &ScoreOptions { bootstrap: 0, ..ScoreOptions::default() })?;
    let mut scores = String::from("<table><tr><th>critic</th><th class=\"num\">rows</th><th class=\"num\">accuracy</th><th class=\"num\">F1</th><th class=\"num\">specificity</th><th class=\"num\">invalid</th></tr>");
    for c in &report.critics {
        let m = c.overall.metrics();
        scores.push_str(&format!(
            "<tr><td><code>{}</code></td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
            escape(&c.critic),
            c.overall.total_with_gold,
            pct(m.accuracy),
            pct(m.f1),
            pct(m.specificity),
            c.overall.invalid
        ));
    }
    scores.push_str("</table>");
    let data = json!({"rows": rows});
    let js = format!(
        "window.PRECRITIC_BENCH = {};\n",
        serde_json::to_string(&data).map_err(|e| BenchError::Input { path: viewer.clone(), message: e.to_string() })?.replace('<', "\\u003c")
    );
    let meta = format!(
        "{} · {} rows · {}",
        escape(&manifest.data.display().to_string()),
        bench.rows.len(),
        manifest.critics.iter().map(|c| escape(&c.info.spec)).collect::<Vec<_>>().join(", ")
    );
    let page = viewer.join("bench.html");
    for (path, bytes) in [
        (viewer.join("data/bench.js"), js.into_bytes()),
        (page.clone(), BENCH_HTML.replace("{{META}}", &meta).replace("{{SCORES}}", &scores).into_bytes()),
        (viewer.join("viewer.js"), VIEWER_JS.as_bytes().to_vec()),
        (viewer.join("viewer.css"), VIEWER_CSS.as_bytes().to_vec()),
    ] {
        std::fs::write(&path, bytes).map_err(|e| BenchError::io(&path, e))?;
    }
    Ok(BenchReportSummary { page, rows: rows.len() })
}
