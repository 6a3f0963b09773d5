//! OS-Critic Bench, offline: load a benchmark directory, judge every row with one or more
//! critics, score outputs exactly as OS-Oracle's `cal_acc.py` does (and more), compare critics on
//! the same rows, and make new benchmarks from simulator runs.
//!
//! It lives in `critics` because every part of it needs the critic-side code: the prompt builder
//! (outputs quote the exact messages), the verdict parser (scoring) and the consistency lexicons.
//!
//! - [`dataset`]: the input layout (`mobile.jsonl`, `desktop.jsonl`, `web.jsonl`, `images/`),
//!   validated row by row; rows are keyed by (file, line), never by `episode_id`.
//! - [`run`]: judge rows with bounded concurrency into `OUT/<critic>/critic_merged.jsonl`, in
//!   OS-Oracle's output format plus a few extra fields; resumable; failed calls recorded apart.
//! - [`score`]: read outputs (files, directories, globs, as `cal_acc.py`), compute its numbers to
//!   the last digit, plus bootstrap intervals, breakdowns, AUC, calibration, consistency.
//! - [`compare`]: two or more critics on the same rows, paired.
//! - [`agent_reward`]: AgentRewardBench's annotations and judgments, scored as its
//!   `score_judgments.py` scores them.
//! - [`gui_critic`]: GUI-Critic-Test's rows, answers and metrics, as GUI-Critic-R1's scripts read
//!   and print them.
//! - [`make`]: a benchmark directory from a precritic run directory.
//! - [`report`]: an HTML viewer of a benchmark run's outputs.

pub mod agent_reward;
pub mod agent_reward_run;
pub mod compare;
pub mod cua_reward;
pub mod dataset;
pub mod gui_critic;
pub mod gui_critic_run;
pub mod jsonscan;
pub mod make;
pub mod perf;
pub mod report;
pub mod run;
pub mod score;
pub mod table;

use std::path::{Path, PathBuf};

/// Errors of the benchmark tools. Every input error names the file, and where it has one the
/// line and the field.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A file or directory could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A row that is not what the format says.
    #[error("{}", row_message(path, *line, field.as_deref(), message))]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The field at fault, if one is.
        field: Option<String>,
        /// What is wrong.
        message: String,
    },
    /// Inputs that cannot be used at all (no files, a directory of another run, ...).
    #[error("{path}: {message}")]
    Input {
        /// The path.
        path: PathBuf,
        /// What is wrong and what to do.
        message: String,
    },
    /// An error of the run directory or the append-only files.
    #[error(transparent)]
    Harness(#[from] harness::Error),
}

fn row_message(path: &Path, line: usize, field: Option<&str>, message: &str) -> String {
    match field {
        Some(f) => format!("{}, line {line}, field `{f}`: {message}", path.display()),
        None => format!("{}, line {line}: {message}", path.display()),
    }
}

impl BenchError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        BenchError::Io { path: path.to_path_buf(), source }
    }

    pub(crate) fn row(path: &Path, line: usize, field: Option<&str>, message: impl Into<String>) -> Self {
        BenchError::Row { path: path.to_path_buf(), line, field: field.map(str::to_string), message: message.into() }
    }
}

/// What to do with a row that fails validation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BadRowPolicy {
    /// Stop with an error naming the file, line and field (the default).
    #[default]
    Error,
    /// Skip the row, count it and keep the reason (reported at the end).
    Skip,
}

/// A row left out under [`BadRowPolicy::Skip`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SkippedRow {
    /// The file.
    pub file: PathBuf,
    /// 1-based line.
    pub line: usize,
    /// Why, naming the field.
    pub reason: String,
}

pub use harness::spec::slug;

/// A screenshot file of a benchmark, with its size read from the image.
pub(crate) fn screenshot_file(path: &Path) -> Result<harness::Screenshot, BenchError> {
    let png = std::fs::read(path).map_err(|e| BenchError::io(path, e))?;
    let (w, h) = image::image_dimensions(path).map_err(|e| BenchError::Input { path: path.to_path_buf(), message: format!("not an image: {e}") })?;
    Ok(harness::Screenshot::from_png(png, harness::Size::new(w, h)))
}

/// The subdirectories of `dir`, sorted.
pub(crate) fn sorted_subdirs(dir: &Path) -> Result<Vec<PathBuf>, BenchError> {
    let entries = std::fs::read_dir(dir).map_err(|e| BenchError::io(dir, e))?;
    let mut out: Vec<PathBuf> = entries.filter_map(Result::ok).map(|e| e.path()).filter(|p| p.is_dir()).collect();
    out.sort();
    Ok(out)
}

/// Wait for judging tasks that each answer (judge index, whether its call succeeded): `count`
/// tallies one and returns its judge's name for `observer`. The first error closes `limit`, so
/// queued tasks end without calling, and is returned once the running ones have finished.
pub(crate) async fn drain_judgements(
    mut tasks: tokio::task::JoinSet<Result<(usize, bool), BenchError>>,
    limit: &tokio::sync::Semaphore,
    out: &Path,
    observer: &dyn run::RunObserver,
    mut count: impl FnMut(usize, bool) -> String,
) -> Result<(), BenchError> {
    let mut first_error = None;
    while let Some(joined) = tasks.join_next().await {
        match joined.unwrap_or_else(|e| Err(BenchError::Input { path: out.to_path_buf(), message: format!("a judging task panicked: {e}") })) {
            Ok((judge, ok)) => observer.judged(&count(judge, ok), ok),
            Err(e) => {
                if first_error.is_none() {
                    limit.close();
                    first_error = Some(e);
                }
            }
        }
    }
    first_error.map_or(Ok(()), Err)
}
