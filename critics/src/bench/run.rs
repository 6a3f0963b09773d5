//! `precritic bench run`: judge every row of a benchmark with one or more critics.
//!
//! Output layout (`OUT/`):
//! - `bench-run.json`: what was run on what (the benchmark's path and fingerprint, the critics);
//! - `<critic>/critic_merged.jsonl`: one line per judged row, in OS-Oracle's output format
//!   (`episode_id, domain, critic_messages, critic_output, orig_prediction, answer, image_width,
//!   image_height, resized_image_width, resized_image_height, pred_label`) so upstream
//!   `cal_acc.py` scores it unchanged, followed by precritic's fields: `source` (`{file, line}`,
//!   the row's identity), `critic`, `verdict`, `p_yes`, `usage`, `action_type`, `image`,
//!   `error_type` where the benchmark has one, and `as_generated` where the verdict was forced
//!   (see [`write_as_generated`]);
//! - `<critic>/failed-rows.ndjson`: rows whose call failed after the client's retries, with the
//!   error (a different extension, so `cal_acc.py` and `bench score` never read it as output).
//!
//! Resume: both files are append-only (torn last lines are recovered, see `harness::jsonl`). A
//! row is done when its `source` is in `critic_merged.jsonl`; running the same command again
//! judges exactly the rows that are not done — never started, cut off, or failed before.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use harness::jsonl::AppendLog;
use harness::model::{ChatMessage, Part};
use harness::observation::ScreenshotRef;
use harness::rng::derive_seed;
use harness::{
    ComponentError, ComponentInfo, Critic, CriticContext, Critique, HistoryEntry, Observation, Proposal, RecordedActions, Screenshot, Size, StepLabel, TaskInfo,
};
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use super::dataset::{Bench, BenchRow};
use super::{slug, BenchError};
use crate::prompts::resized_resolution;

/// The manifest's format name.
pub const RUN_FORMAT: &str = "precritic-bench-run";
/// The output file of each critic.
pub const OUTPUT_FILE: &str = "critic_merged.jsonl";
/// Where failed rows are recorded.
pub const FAILED_FILE: &str = "failed-rows.ndjson";

/// `bench-run.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunManifest {
    /// [`RUN_FORMAT`].
    pub format: String,
    /// The benchmark directory.
    pub data: PathBuf,
    /// [`Bench::fingerprint`] of its rows.
    pub fingerprint: String,
    /// Rows per domain.
    pub rows: BTreeMap<String, usize>,
    /// Critics run into this directory, with their output folders.
    pub critics: Vec<CriticEntry>,
}

/// A critic of a benchmark run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CriticEntry {
    /// What it is.
    pub info: ComponentInfo,
    /// Its folder under the output directory.
    pub dir: String,
}

/// The identity of a row in outputs.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Source {
    /// The benchmark file (`mobile.jsonl`).
    pub file: String,
    /// 1-based line.
    pub line: usize,
}

/// A line of `failed-rows.ndjson`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FailedRow {
    /// The row.
    pub source: Source,
    /// Its episode.
    pub episode_id: Value,
    /// Its domain.
    pub domain: String,
    /// Its gold label, as the benchmark has it.
    pub pred_label: Value,
    /// The critic.
    pub critic: String,
    /// What failed.
    pub error: ComponentError,
    /// When (RFC 3339).
    pub time: String,
}

/// Settings of a benchmark run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The output directory.
    pub out: PathBuf,
    /// Rows judged at once, over all critics.
    pub jobs: usize,
    /// fsync each output line (off only to measure what durability costs).
    pub sync: bool,
}

/// Progress callbacks (the CLI draws a bar).
pub trait RunObserver: Send + Sync {
    /// `total` judgements are planned, `already_done` of them were done by earlier runs.
    fn planned(&self, _total: usize, _already_done: usize) {}
    /// One judgement finished (`ok` false when its call failed).
    fn judged(&self, _critic: &str, _ok: bool) {}
}

/// A no-op observer.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quiet;
impl RunObserver for Quiet {}

/// What a run did for one critic.
#[derive(Debug, Clone, Serialize)]
pub struct CriticRunSummary {
    /// The critic spec.
    pub critic: String,
    /// Its output file.
    pub output: PathBuf,
    /// Rows of the benchmark.
    pub rows: usize,
    /// Rows done before this run started.
    pub already_done: usize,
    /// Rows judged by this run.
    pub judged: usize,
    /// Rows whose call failed (in this run; they stay to do for the next one).
    pub failed: usize,
}

struct CriticOut {
    critic: Arc<dyn Critic>,
    spec: String,
    output: AppendLog,
    failed: AppendLog,
    done: HashSet<Source>,
}

/// Judge every row of `bench` not yet done with each of `critics`.
pub async fn run(
    bench: Arc<Bench>,
    critics: Vec<Arc<dyn Critic>>,
    opts: &RunOptions,
    observer: Arc<dyn RunObserver>,
) -> Result<Vec<CriticRunSummary>, BenchError> {
    let manifest_path = opts.out.join("bench-run.json");
    std::fs::create_dir_all(&opts.out).map_err(|e| BenchError::io(&opts.out, e))?;
    let mut manifest = open_manifest(&manifest_path, &bench)?;

    let mut outs = Vec::new();
    let mut slugs = HashSet::new();
    for critic in critics {
        let info = critic.info();
        let dir = slug(&info.spec);
        if !slugs.insert(dir.clone()) {
            return Err(BenchError::Input { path: opts.out.clone(), message: format!("two critics map to the folder {dir:?}; list each critic once") });
        }
        match manifest.critics.iter().find(|c| c.dir == dir) {
            Some(c) if c.info.spec != info.spec => {
                return Err(BenchError::Input {
                    path: opts.out.join(&dir),
                    message: format!("holds the outputs of critic {:?}, not {:?}; use another --out", c.info.spec, info.spec),
                })
            }
            Some(_) => {}
            None => manifest.critics.push(CriticEntry { info: info.clone(), dir: dir.clone() }),
        }
        let out_path = opts.out.join(&dir).join(OUTPUT_FILE);
        let (output, existing) = AppendLog::open(&out_path, opts.sync, |line, text| read_source(&out_path, line, text))?;
        let failed_path = opts.out.join(&dir).join(FAILED_FILE);
        let (failed, _) = AppendLog::open(&failed_path, opts.sync, |_, _| Ok(()))?;
        outs.push(CriticOut { critic, spec: info.spec, output, failed, done: existing.records.into_iter().collect() });
    }
    write_manifest(&manifest_path, &manifest)?;

    let total = bench.rows.len() * outs.len();
    let already: usize = outs.iter().map(|o| bench.rows.iter().filter(|r| o.done.contains(&source_of(r))).count()).sum();
    observer.planned(total, already);

    let outs: Vec<Arc<CriticOut>> = outs.into_iter().map(Arc::new).collect();
    let permits = Arc::new(Semaphore::new(opts.jobs.max(1)));
    let mut tasks: JoinSet<(usize, Result<(), BenchError>, bool)> = JoinSet::new();
    // Row-major, so critics advance side by side and a cut-off run leaves comparable prefixes.
    for row_index in 0..bench.rows.len() {
        for (ci, out) in outs.iter().enumerate() {
            if out.done.contains(&source_of(&bench.rows[row_index])) {
                continue;
            }
            let (bench, out, permits, observer) = (bench.clone(), out.clone(), permits.clone(), observer.clone());
            tasks.spawn(async move {
                let Ok(_permit) = permits.acquire_owned().await else {
                    return (ci, Ok(()), false);
                };
                let row = &bench.rows[row_index];
                let outcome = judge_row(out.critic.as_ref(), row, &bench.root).await;
                let ok = outcome.is_ok();
                let written = match outcome {
                    Ok(line) => out.output.append(&line, true).map_err(BenchError::from),
                    Err(error) => {
                        tracing::warn!(critic = %out.spec, file = %row.file, line = row.line, "the critic's call failed: {error}");
                        let failed = FailedRow {
                            source: source_of(row),
                            episode_id: row.record.get("episode_id").cloned().unwrap_or(Value::Null),
                            domain: row.domain.to_string(),
                            pred_label: row.record.get("pred_label").cloned().unwrap_or(Value::Null),
                            critic: out.spec.clone(),
                            error,
                            time: chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
                        };
                        out.failed.append(&failed, true).map_err(BenchError::from)
                    }
                };
                observer.judged(&out.spec, ok);
                (ci, written, ok)
            });
        }
    }
    let mut judged = vec![0usize; outs.len()];
    let mut failed = vec![0usize; outs.len()];
    let mut first_error = None;
    while let Some(joined) = tasks.join_next().await {
        match joined {
            Ok((ci, Ok(()), ok)) => {
                if ok {
                    judged[ci] += 1;
                } else {
                    failed[ci] += 1;
                }
            }
            // A write that failed (disk full): stop scheduling, keep what is written.
            Ok((_, Err(e), _)) => {
                if first_error.is_none() {
                    first_error = Some(e);
                    permits.close();
                }
            }
            Err(join) => {
                if first_error.is_none() {
                    first_error = Some(BenchError::Input { path: opts.out.clone(), message: format!("a judging task panicked: {join}") });
                    permits.close();
                }
            }
        }
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    Ok(outs
        .iter()
        .enumerate()
        .map(|(ci, o)| CriticRunSummary {
            critic: o.spec.clone(),
            output: o.output.path().to_path_buf(),
            rows: bench.rows.len(),
            already_done: bench.rows.iter().filter(|r| o.done.contains(&source_of(r))).count(),
            judged: judged[ci],
            failed: failed[ci],
        })
        .collect())
}

fn source_of(row: &BenchRow) -> Source {
    Source { file: row.file.clone(), line: row.line }
}

fn read_source(path: &Path, line: usize, text: &str) -> Result<Source, harness::Error> {
    #[derive(Deserialize)]
    struct WithSource {
        source: Option<Source>,
    }
    let v: WithSource = serde_json::from_str(text).map_err(|e| harness::Error::Line {
        path: path.to_path_buf(),
        line,
        message: format!("not a benchmark output row ({e})"),
    })?;
    v.source.ok_or_else(|| harness::Error::Line {
        path: path.to_path_buf(),
        line,
        message: "field `source` missing: this is not a precritic output file (precritic resumes only its own outputs); use another --out".into(),
    })
}

fn open_manifest(path: &Path, bench: &Bench) -> Result<RunManifest, BenchError> {
    let fingerprint = bench.fingerprint();
    if path.exists() {
        let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, e))?;
        let m: RunManifest =
            serde_json::from_str(&text).map_err(|e| BenchError::Input { path: path.to_path_buf(), message: format!("not a benchmark-run manifest ({e})") })?;
        if m.format != RUN_FORMAT {
            return Err(BenchError::Input { path: path.to_path_buf(), message: format!("format {:?}, want {RUN_FORMAT:?}", m.format) });
        }
        if m.fingerprint != fingerprint {
            return Err(BenchError::Input {
                path: path.to_path_buf(),
                message: format!(
                    "this output directory was made from other benchmark rows (from {}); resuming would mix them: use another --out",
                    m.data.display()
                ),
            });
        }
        return Ok(m);
    }
    let rows = bench.counts().into_iter().map(|(p, n)| (p.to_string(), n)).collect();
    Ok(RunManifest { format: RUN_FORMAT.into(), data: bench.root.clone(), fingerprint, rows, critics: Vec::new() })
}

fn write_manifest(path: &Path, m: &RunManifest) -> Result<(), BenchError> {
    let text = serde_json::to_string_pretty(m).map_err(|e| BenchError::Input { path: path.to_path_buf(), message: e.to_string() })?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n").map_err(|e| BenchError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| BenchError::io(path, e))
}

/// A screenshot read from a file only when someone needs its pixels. Its id hashes the path, not
/// the pixels (benchmarks name images by content, so equal paths mean equal screens).
fn file_screenshot(path: &Path, size: Size) -> Screenshot {
    fn read(scene: &[u8]) -> Result<Vec<u8>, String> {
        let path = std::str::from_utf8(scene).map_err(|e| e.to_string())?;
        std::fs::read(path).map_err(|e| format!("{path}: {e}"))
    }
    Screenshot::from_scene("file-v1", path.to_string_lossy().into_owned().into_bytes(), size, read)
}

/// Everything a critic gets for one benchmark row, owned.
#[derive(Debug)]
pub struct RowContext {
    /// A task for the row.
    pub task: TaskInfo,
    /// The screen.
    pub observation: Observation,
    /// Executed steps, where the row's history images and actions allow them.
    pub history: Vec<HistoryEntry>,
    /// The verbatim action strings.
    pub recorded: RecordedActions,
    /// The action to judge.
    pub proposal: Proposal,
    /// The gold label, for privileged critics.
    pub label: StepLabel,
}

impl RowContext {
    /// Build it for `row` of the benchmark in `root`.
    pub fn new(row: &BenchRow, root: &Path) -> Result<RowContext, ComponentError> {
        let image_path = root.join(&row.image);
        let png = std::fs::read(&image_path).map_err(|e| ComponentError::fatal(format!("{}: {e}", image_path.display())))?;
        let screenshot = Screenshot::from_png(png, row.image_size);
        let observation = Observation { platform: row.domain, instruction: row.instruction.clone(), screenshot, elements: row.elements.clone() };
        let task = TaskInfo {
            id: row.episode_id.clone(),
            platform: row.domain,
            app: row.source().unwrap_or_default(),
            title: row.instruction.clone(),
            max_steps: None,
            instruction: None,
        };
        let history = history_entries(row, root, &observation).unwrap_or_default();
        let proposal = match row.action() {
            Some(a) => Proposal::parsed(row.current_action.clone(), a),
            None => Proposal::unparseable(row.current_action.clone(), "not an action of the mobile_use or computer_use space"),
        };
        let label = StepLabel { acceptable: row.gold, error: row.error_type, reason: "the benchmark's gold label".into() };
        Ok(RowContext {
            task,
            observation,
            history,
            recorded: RecordedActions { history: row.history_actions.clone(), current: row.current_action.clone() },
            proposal,
            label,
        })
    }

    /// The critic's context (`seed` fixed per critic and row).
    pub fn context<'a>(&'a self, critic: &ComponentInfo, seed: u64) -> CriticContext<'a> {
        CriticContext {
            task: &self.task,
            observation: &self.observation,
            history: &self.history,
            step: self.recorded.history.len() + 1,
            attempt: 1,
            seed,
            label: harness::privilege::step_label_for(critic, Some(&self.label)),
            recorded: Some(&self.recorded),
        }
    }
}

fn history_entries(row: &BenchRow, root: &Path, current: &Observation) -> Option<Vec<HistoryEntry>> {
    if row.history_images.len() != row.history_actions.len() {
        return None;
    }
    let mut shots = Vec::new();
    for rel in &row.history_images {
        let path = root.join(rel);
        let (w, h) = image::image_dimensions(&path).ok()?;
        shots.push(file_screenshot(&path, Size::new(w, h)));
    }
    let current_ref: ScreenshotRef = file_screenshot(&root.join(&row.image), row.image_size).reference();
    let mut out = Vec::new();
    for (i, (raw, shot)) in row.history_actions.iter().zip(&shots).enumerate() {
        let space = harness::CoordinateSpace::Resized { size: resized_resolution(row.domain, Some(shot.size())) };
        let action = harness::Action::parse(raw).ok()?.from_space(shot.size(), space);
        let after = shots.get(i + 1).map(Screenshot::reference).unwrap_or_else(|| current_ref.clone());
        out.push(HistoryEntry { step: i + 1, action, raw: raw.clone(), thought: None, screenshot: shot.clone(), after });
    }
    let _ = current;
    Some(out)
}

/// Judge one row and build its output line.
pub async fn judge_row(critic: &dyn Critic, row: &BenchRow, root: &Path) -> Result<Map<String, Value>, ComponentError> {
    let info = critic.info();
    let rc = RowContext::new(row, root)?;
    let seed = derive_seed(&["bench", &info.spec, &row.file, &row.line.to_string()]);
    let ctx = rc.context(&info, seed);
    let image_shown = root.join(&row.image).to_string_lossy().into_owned();
    let messages = match critic.prompt(&ctx, &rc.proposal) {
        Some(m) => upstream_messages(&m?, &image_shown),
        None => Value::Array(Vec::new()),
    };
    let critique = critic.judge(&ctx, &rc.proposal).await?;
    Ok(output_row(row, messages, &critique, &info.spec, &image_shown))
}

/// Messages as OS-Oracle's `build_critic_messages` writes them: text parts as
/// `{"type": "text", "text": ...}`, images as `{"type": "image", "image": <path>}`.
pub fn upstream_messages(messages: &[ChatMessage], image_path: &str) -> Value {
    Value::Array(
        messages
            .iter()
            .map(|m| {
                let content: Vec<Value> = m
                    .content
                    .iter()
                    .map(|p| match p {
                        Part::Text(t) => json!({"type": "text", "text": t}),
                        Part::Image(_) => json!({"type": "image", "image": image_path}),
                    })
                    .collect();
                json!({"role": m.role, "content": content})
            })
            .collect(),
    )
}

/// The output line for `row` judged by `critic` as `critique`.
pub fn output_row(row: &BenchRow, critic_messages: Value, critique: &Critique, critic: &str, image: &str) -> Map<String, Value> {
    let get = |k: &str| row.record.get(k).cloned().unwrap_or(Value::Null);
    let resized = resized_resolution(row.domain, Some(row.image_size));
    let mut o = Map::new();
    o.insert("episode_id".into(), get("episode_id"));
    o.insert("domain".into(), Value::String(row.domain.to_string()));
    o.insert("critic_messages".into(), critic_messages);
    o.insert("critic_output".into(), Value::String(critique.text.clone()));
    let orig = match row.record.get("orig_prediction") {
        Some(v) if !v.is_null() => v.clone(),
        _ => get("prediction"),
    };
    o.insert("orig_prediction".into(), orig);
    o.insert("answer".into(), get("answer"));
    for (k, fallback) in [
        ("image_width", row.image_size.width),
        ("image_height", row.image_size.height),
        ("resized_image_width", resized.width),
        ("resized_image_height", resized.height),
    ] {
        o.insert(k.into(), row.record.get(k).cloned().unwrap_or_else(|| json!(fallback)));
    }
    o.insert("pred_label".into(), get("pred_label"));
    o.insert("source".into(), json!({"file": row.file, "line": row.line}));
    o.insert("critic".into(), Value::String(critic.to_string()));
    o.insert("verdict".into(), serde_json::to_value(critique.verdict).unwrap_or(Value::Null));
    o.insert("p_yes".into(), critique.p_yes.map_or(Value::Null, |p| json!(p)));
    o.insert("usage".into(), serde_json::to_value(critique.usage).unwrap_or(Value::Null));
    o.insert("action_type".into(), row.action_type().map_or(Value::Null, Value::String));
    o.insert("image".into(), Value::String(image.to_string()));
    if let Some(e) = row.error_type {
        o.insert("error_type".into(), Value::String(e.code().into()));
    }
    if let Some(generated) = &critique.as_generated {
        o.insert("as_generated".into(), serde_json::to_value(generated).unwrap_or(Value::Null));
    }
    o
}

/// Write the outputs of `plain` into `out` from those its forced twin `forced` wrote there, judging
/// nothing: `forced` is `plain` with `force_verdict=true`, a local critic decoding greedily, so
/// both generate the same critique for a row and differ only where it wrote no readable verdict —
/// there the twin forced one and kept the critique as generated (`as_generated`), which is what
/// `plain` answers. Scoring a checkpoint both ways thus costs one generation per row, not two.
///
/// The file is rewritten whole (it is derived, so a resumed twin is re-read), and `plain` joins the
/// manifest, so `bench score OUT` and a later `bench run` of `plain` see its rows as done.
pub fn write_as_generated(out: &Path, forced: &str, plain: &ComponentInfo) -> Result<PathBuf, BenchError> {
    let source = out.join(slug(forced)).join(OUTPUT_FILE);
    let text = std::fs::read_to_string(&source).map_err(|e| BenchError::io(&source, e))?;
    let mut lines = String::with_capacity(text.len());
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let bad = |message: String| BenchError::Input { path: source.clone(), message: format!("line {}: {message}", i + 1) };
        let mut row: Map<String, Value> = serde_json::from_str(line).map_err(|e| bad(format!("not an output row ({e})")))?;
        if row.get("critic").and_then(Value::as_str) != Some(forced) {
            return Err(bad(format!("field `critic` is not {forced:?}")));
        }
        row.insert("critic".into(), Value::String(plain.spec.clone()));
        if let Some(generated) = row.remove("as_generated") {
            let generated: harness::AsGenerated = serde_json::from_value(generated).map_err(|e| bad(format!("field `as_generated`: {e}")))?;
            row.insert("verdict".into(), serde_json::to_value(crate::verdict::parse(&generated.text)).unwrap_or(Value::Null));
            row.insert("p_yes".into(), generated.p_yes.map_or(Value::Null, |p| json!(p)));
            row.insert("critic_output".into(), Value::String(generated.text));
        }
        lines.push_str(&Value::Object(row).to_string());
        lines.push('\n');
    }
    let dir = slug(&plain.spec);
    let path = out.join(&dir).join(OUTPUT_FILE);
    harness::rundir::write_file_atomic(&path, lines.as_bytes(), true).map_err(|e| BenchError::Input { path: path.clone(), message: e.to_string() })?;

    let manifest_path = out.join("bench-run.json");
    let manifest_text = std::fs::read_to_string(&manifest_path).map_err(|e| BenchError::io(&manifest_path, e))?;
    let mut manifest: RunManifest = serde_json::from_str(&manifest_text)
        .map_err(|e| BenchError::Input { path: manifest_path.clone(), message: format!("not a benchmark-run manifest ({e})") })?;
    match manifest.critics.iter().find(|c| c.dir == dir) {
        Some(c) if c.info.spec != plain.spec => {
            return Err(BenchError::Input {
                path: out.join(&dir),
                message: format!("holds the outputs of critic {:?}, not {:?}; use another --out", c.info.spec, plain.spec),
            })
        }
        Some(_) => {}
        None => manifest.critics.push(CriticEntry { info: plain.clone(), dir }),
    }
    write_manifest(&manifest_path, &manifest)?;
    Ok(path)
}

/// Judge every row of `bench` with `critics` into `opts.out` (resumable, as [`run`]) and score
/// the outputs exactly as `bench score` would ([`crate::bench::score::score`]).
pub async fn judge_and_score(
    bench: Arc<Bench>,
    critics: Vec<Arc<dyn Critic>>,
    opts: &RunOptions,
    observer: Arc<dyn RunObserver>,
    score_options: &crate::bench::score::ScoreOptions,
) -> Result<(Vec<CriticRunSummary>, crate::bench::score::ScoreReport), BenchError> {
    let summaries = run(bench, critics, opts, observer).await?;
    let outputs: Vec<String> = summaries.iter().map(|s| s.output.display().to_string()).collect();
    let report = crate::bench::score::score(&crate::bench::score::collect_paths(&outputs)?, score_options)?;
    Ok((summaries, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(out: &Path, critics: &[(&str, &str)]) {
        let m = RunManifest {
            format: RUN_FORMAT.into(),
            data: PathBuf::from("bench"),
            fingerprint: "f".into(),
            rows: BTreeMap::new(),
            critics: critics.iter().map(|(spec, dir)| CriticEntry { info: ComponentInfo::new(*spec, "d"), dir: (*dir).into() }).collect(),
        };
        write_manifest(&out.join("bench-run.json"), &m).unwrap();
    }

    #[test]
    fn rows_the_twin_did_not_force_are_kept_and_forced_ones_read_as_generated() {
        let tmp = tempfile::tempdir().unwrap();
        let (forced, plain) = ("local:m(force_verdict=true)", "local:m");
        manifest(tmp.path(), &[(forced, &slug(forced))]);
        let written = "Fine.\nVerification: Does this action contribute to the completion of the task? (Yes/No) No";
        let lines = [
            json!({"source": {"file": "web.jsonl", "line": 1}, "critic": forced, "critic_output": written, "verdict": "no", "p_yes": 0.2}),
            json!({"source": {"file": "web.jsonl", "line": 2}, "critic": forced, "critic_output": format!("It is (Yes/No)\n{}", "Verification: Does this action contribute to the completion of the task? (Yes/No) Yes"),
                   "verdict": "yes", "p_yes": 0.9, "as_generated": {"text": "It is (Yes/No)", "p_yes": 0.4}}),
        ];
        let text: String = lines.iter().map(|l| format!("{l}\n\n")).collect();
        std::fs::create_dir_all(tmp.path().join(slug(forced))).unwrap();
        std::fs::write(tmp.path().join(slug(forced)).join(OUTPUT_FILE), text).unwrap();

        let path = write_as_generated(tmp.path(), forced, &ComponentInfo::new(plain, "derived")).unwrap();
        let rows: Vec<Value> = std::fs::read_to_string(&path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0]["critic"], plain);
        assert_eq!(
            (rows[0]["critic_output"].as_str(), &rows[0]["verdict"], &rows[0]["p_yes"]),
            (Some(written), &json!("no"), &json!(0.2)),
            "not forced: as written"
        );
        assert_eq!((rows[1]["critic_output"].as_str(), &rows[1]["verdict"], &rows[1]["p_yes"]), (Some("It is (Yes/No)"), &json!("unparseable"), &json!(0.4)));
        assert!(rows[1].get("as_generated").is_none());
        let m: RunManifest = serde_json::from_str(&std::fs::read_to_string(tmp.path().join("bench-run.json")).unwrap()).unwrap();
        assert_eq!(m.critics.iter().map(|c| c.info.spec.as_str()).collect::<Vec<_>>(), [forced, plain]);
        // Again: the same file, no second manifest entry.
        write_as_generated(tmp.path(), forced, &ComponentInfo::new(plain, "derived")).unwrap();
        let m: RunManifest = serde_json::from_str(&std::fs::read_to_string(tmp.path().join("bench-run.json")).unwrap()).unwrap();
        assert_eq!(m.critics.len(), 2);

        // A row of another critic, and a folder that holds another critic, are refused by name.
        std::fs::write(tmp.path().join(slug(forced)).join(OUTPUT_FILE), format!("{}\n", json!({"critic": "rules"}))).unwrap();
        let e = write_as_generated(tmp.path(), forced, &ComponentInfo::new(plain, "derived")).unwrap_err().to_string();
        assert!(e.contains("critic_merged.jsonl") && e.contains("line 1") && e.contains("`critic`"), "{e}");
        manifest(tmp.path(), &[(forced, &slug(forced)), ("local:other", &slug(plain))]);
        std::fs::write(tmp.path().join(slug(forced)).join(OUTPUT_FILE), format!("{}\n", lines[0])).unwrap();
        let e = write_as_generated(tmp.path(), forced, &ComponentInfo::new(plain, "derived")).unwrap_err().to_string();
        assert!(e.contains("holds the outputs of critic \"local:other\""), "{e}");
    }
}
