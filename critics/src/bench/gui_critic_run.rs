//! GUI-Critic-Test judged by model critics, as `test.py` judges it: per row the system prompt
//! ([`SYSTEM_PROMPT`]), then the row's `problem` verbatim and its screenshot, decoded greedily up
//! to 2048 tokens; the answers written as `test.py` writes them (`{subset}_output.jsonl`: the
//! released row plus `critic_response`, `critic_result`, `accuracy_value`), one directory per
//! critic, so GUI-Critic-R1's own `statistic.py` reads them unchanged and `bench score
//! --benchmark gui-critic-test` scores them.
//!
//! Resumable and append-only: every line also records `row_line` (the row's line in its subset
//! file); a re-run skips rows already answered and retries failed calls, which are never written.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use harness::geometry::ResizeParams;
use harness::jsonl::AppendLog;
use harness::model::{Backends, ChatMessage, ChatRequest, Endpoint, Generation, ImagePolicy, ModelClient, Part, Role};
use harness::{Size, Spec, SpecError};
use serde::Serialize;
use serde_json::Value;
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use super::gui_critic::{critic_result, Row, Subset, MAX_NEW_TOKENS, MAX_PIXELS, SYSTEM_PROMPT};
use super::run::RunObserver;
use super::BenchError;

/// The bound `test.py`'s processor resizes screenshots to (Qwen2.5-VL's smart resize).
pub const IMAGE_BOUNDS: ResizeParams = ResizeParams { factor: 28, min_pixels: 4 * 28 * 28, max_pixels: MAX_PIXELS };

/// The model kinds that answer GUI-Critic-Test rows: every API critic kind, and
/// `gui-critic-r1:URL` (GUI-Critic-R1 on your vLLM/SGLang server).
pub const GUI_CRITIC_R1: (&str, harness::model::backends::Family, Option<&str>) =
    ("gui-critic-r1", harness::model::backends::Family::Local, Some("GUI-Critic-R1"));

/// A model that answers rows.
#[derive(Debug, Clone)]
pub struct RowModel {
    spec: String,
    endpoint: Endpoint,
    generation: Generation,
    client: ModelClient,
}

impl RowModel {
    /// The model `spec` names (an API critic kind or `gui-critic-r1:URL`), greedy, 2048 tokens,
    /// screenshots smart-resized to `test.py`'s bound and sent as PNG.
    pub fn from_spec(spec: &Spec, backends: &Backends) -> Result<RowModel, SpecError> {
        spec.expect_params(harness::model::backends::ENDPOINT_PARAMS)?;
        let r1 = (spec.name == GUI_CRITIC_R1.0).then_some((GUI_CRITIC_R1.1, GUI_CRITIC_R1.2));
        let Some((family, default_model)) = crate::api::kind(&spec.name).or(r1) else {
            return Err(SpecError {
                input: spec.to_string(),
                message: format!(
                    "GUI-Critic-Test rows carry their own prompt, so they are judged by models: {}, {}",
                    crate::api::kind_names(),
                    GUI_CRITIC_R1.0
                ),
            });
        };
        let generation = Generation { temperature: Some(0.0), max_tokens: Some(MAX_NEW_TOKENS as u32), ..Generation::default() };
        let images = ImagePolicy { resize: Some(IMAGE_BOUNDS), jpeg_quality: None };
        let (endpoint, generation) = harness::model::backends::resolve(spec, family, default_model, &backends.config, images, generation)?;
        Ok(RowModel { spec: spec.to_string(), endpoint, generation, client: backends.client.clone() })
    }

    /// Its spec, canonical.
    pub fn spec(&self) -> &str {
        &self.spec
    }

    /// The messages `test.py` sends for `row` with its screenshot `png` of `size`.
    pub fn messages(&self, row: &Row, png: &[u8], size: Size) -> Result<Vec<ChatMessage>, String> {
        let image = harness::model::image::prepare(png, size, self.endpoint.images).map_err(|e| e.to_string())?;
        Ok(vec![
            ChatMessage::text(Role::System, SYSTEM_PROMPT),
            ChatMessage { role: Role::User, content: vec![Part::Text(row.problem.clone()), Part::Image(image)] },
        ])
    }
}

/// Where and how a run goes.
#[derive(Debug, Clone)]
pub struct RowRunOptions {
    /// The output directory (a directory per critic inside).
    pub out: PathBuf,
    /// The images directory the rows' paths are relative to.
    pub images: PathBuf,
    /// Calls in flight at once, over all critics.
    pub jobs: usize,
}

/// What one critic's run did.
#[derive(Debug, Clone, Serialize)]
pub struct RowRunSummary {
    /// The critic's spec.
    pub critic: String,
    /// Its output directory.
    pub dir: PathBuf,
    /// The output files written, one per subset.
    pub outputs: Vec<PathBuf>,
    /// Rows answered now.
    pub judged: usize,
    /// Rows answered by earlier runs.
    pub already_done: usize,
    /// Calls that failed after the client's retries (not written; a re-run retries them).
    pub failed: usize,
}

/// The output file of `subset` under `dir`.
pub fn output_path(dir: &Path, subset: Subset) -> PathBuf {
    let file = Subset::FILES.iter().find(|(s, _)| *s == subset).map(|(_, f)| *f).unwrap_or("gui_i.jsonl");
    dir.join(file.replace(".jsonl", "_output.jsonl"))
}

/// Judge every row with every model into `opts.out/<critic>/`.
pub async fn run(
    rows: Arc<Vec<Row>>,
    models: Vec<Arc<RowModel>>,
    opts: &RowRunOptions,
    observer: Arc<dyn RunObserver>,
) -> Result<Vec<RowRunSummary>, BenchError> {
    // Every screenshot is checked before any call.
    let mut sizes = Vec::with_capacity(rows.len());
    for row in rows.iter() {
        let path = opts.images.join(&row.image);
        let (w, h) = image::image_dimensions(&path).map_err(|e| BenchError::Row {
            path: row.path.clone(),
            line: row.line,
            field: Some("images".into()),
            message: format!("{}: {e}", path.display()),
        })?;
        sizes.push(Size::new(w, h));
    }
    let sizes = Arc::new(sizes);
    let limit = Arc::new(Semaphore::new(opts.jobs.max(1)));
    let mut summaries = Vec::new();
    let mut tasks = JoinSet::new();
    let mut planned = 0;
    let mut done_before = 0;
    for model in &models {
        let dir = opts.out.join(harness::spec::slug(model.spec()));
        let mut logs = Vec::new();
        let mut done: HashSet<(Subset, usize)> = HashSet::new();
        for (subset, _) in Subset::FILES {
            if !rows.iter().any(|r| r.subset == subset) {
                continue;
            }
            let path = output_path(&dir, subset);
            let (log, existing) = AppendLog::open(&path, true, |line, text| {
                let v: Value = serde_json::from_str(text).map_err(|e| harness::Error::Line { path: path.clone(), line, message: e.to_string() })?;
                v.get("row_line").and_then(Value::as_u64).ok_or_else(|| harness::Error::Line { path: path.clone(), line, message: "no row_line".into() })
            })?;
            done.extend(existing.records.into_iter().map(|l| (subset, l as usize)));
            logs.push((subset, Arc::new(log), path));
        }
        let summary = RowRunSummary {
            critic: model.spec().to_string(),
            dir: dir.clone(),
            outputs: logs.iter().map(|(_, _, p)| p.clone()).collect(),
            judged: 0,
            already_done: done.len(),
            failed: 0,
        };
        done_before += done.len();
        let index = summaries.len();
        summaries.push(summary);
        for (i, row) in rows.iter().enumerate() {
            if done.contains(&(row.subset, row.line)) {
                continue;
            }
            planned += 1;
            let Some((_, log, _)) = logs.iter().find(|(s, _, _)| *s == row.subset) else { continue };
            let (log, model, rows, sizes, limit, images, observer) =
                (log.clone(), model.clone(), rows.clone(), sizes.clone(), limit.clone(), opts.images.clone(), observer.clone());
            tasks.spawn(async move {
                let _permit = limit.acquire_owned().await;
                let row = &rows[i];
                let answered = async {
                    let png = std::fs::read(images.join(&row.image)).map_err(|e| e.to_string())?;
                    let messages = model.messages(row, &png, sizes[i])?;
                    let request = ChatRequest { messages, generation: model.generation.clone() };
                    let key = format!("gui-critic-test|{}|{}|{}", row.subset.name(), row.line, model.spec());
                    model.client.chat(&model.endpoint, request, &key).await.map_err(|e| e.to_string())
                }
                .await;
                let ok = match answered {
                    Ok(response) => {
                        let result = critic_result(&response.text);
                        let mut record = row.record.clone();
                        // test.py compares the result with the whole solution (always unequal on
                        // the release's rows); kept as it computes it.
                        let accuracy_value = u8::from(result == row.solution);
                        record.insert("critic_response".into(), Value::from(response.text));
                        record.insert("critic_result".into(), Value::from(result));
                        record.insert("accuracy_value".into(), Value::from(accuracy_value));
                        record.insert("row_line".into(), Value::from(row.line));
                        record.insert("critic".into(), Value::from(model.spec()));
                        log.append(&Value::Object(record), true).map_err(|e| e.to_string())
                    }
                    Err(e) => Err(e),
                };
                observer.judged(model.spec(), ok.is_ok());
                if let Err(e) = &ok {
                    tracing::warn!(critic = model.spec(), file = %row.path.display(), line = row.line, "{e}");
                }
                (index, ok.is_ok())
            });
        }
    }
    observer.planned(planned + done_before, done_before);
    while let Some(done) = tasks.join_next().await {
        match done {
            Ok((index, true)) => summaries[index].judged += 1,
            Ok((index, false)) => summaries[index].failed += 1,
            Err(e) => return Err(BenchError::Input { path: opts.out.clone(), message: format!("a judging task failed: {e}") }),
        }
    }
    Ok(summaries)
}
