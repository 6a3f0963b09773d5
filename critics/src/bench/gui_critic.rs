//! GUI-Critic-Test (GUI-Critic-R1, arXiv 2506.04614), scored as its authors score it: the rows as
//! released (`gui_i.jsonl`, `gui_s.jsonl`, `gui_web.jsonl`: the rendered prompt in `problem`, the
//! label and reference suggestion in `solution`, the screenshot by path), answers read as
//! `test.py` reads them, and the metrics `statistic.py` prints, to the byte.
//!
//! The reading rules, as the authors' code has them (`critics/tests/gui_critic_parity.rs` checks
//! each against that code, run by `scripts/golden_gui_critic.py`):
//! - **critic result** ([`critic_result`]): the text after the *last* `<score>` up to the next
//!   `</score>` (the whole rest when unclosed, the whole answer when there is no tag), trimmed as
//!   Python's `str.strip` trims, with every space and newline removed (tabs and `\r` stay).
//! - **prediction** ([`Prediction::of`]): `Incorrect` anywhere in the result is Incorrect, else
//!   `Correct` anywhere is Correct (case-sensitive substrings), else a format error, which counts
//!   as wrong.
//! - **label** ([`Row::gold`]): Correct unless `solution` contains `Incorrect` — never the image's
//!   folder name (in GUI-S 58 of 114 folders disagree with the label).
//! - **metrics** ([`Metrics`]): accuracy, and precision / recall / F1 with *Correct* as the positive
//!   class, the accuracy on each class, and the format-error rate; undefined ratios are 0, and a
//!   run whose labels and predictions hold one class only is where `statistic.py` stops with an
//!   error ([`Metrics::reference_fails`]).
//! - **suggestion score** ([`suggestion_request`]): the judge (qwen2.5-72b-instruct upstream) is asked
//!   whether the second line of `solution` and the suggestion describe a similar action, and
//!   answers Yes when its reply contains `Yes`. The suggestion is read from `<suggestionion>` tags
//!   (sic), so an answer with ordinary `<suggestion>` tags is sent whole; the verdict must then be
//!   exactly `Correct` or `Incorrect` (spaces kept), else the row scores 0 without a call; a
//!   solution without a second line scores 1. The score is the mean over *all* rows.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::BenchError;

/// The three subsets and the files they come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Subset {
    /// Mobile, in domain (AMEX screens).
    #[serde(rename = "GUI-I")]
    GuiI,
    /// Mobile, out of domain (GUI-Odyssey screens).
    #[serde(rename = "GUI-S")]
    GuiS,
    /// Web (GUIAct screens).
    #[serde(rename = "GUI-W")]
    GuiW,
}

impl Subset {
    /// Every subset with its file, in the release's order.
    pub const FILES: [(Subset, &'static str); 3] = [(Subset::GuiI, "gui_i.jsonl"), (Subset::GuiS, "gui_s.jsonl"), (Subset::GuiW, "gui_web.jsonl")];

    /// The paper's name.
    pub fn name(self) -> &'static str {
        match self {
            Subset::GuiI => "GUI-I",
            Subset::GuiS => "GUI-S",
            Subset::GuiW => "GUI-W",
        }
    }

    /// The subset a test file (or its `test.py` output, `gui_i_output.jsonl`) holds, by name.
    pub fn of_file(path: &Path) -> Option<Subset> {
        let stem = path.file_stem()?.to_str()?;
        let stem = stem.strip_suffix("_output").unwrap_or(stem);
        Subset::FILES.iter().find(|(_, f)| f.strip_suffix(".jsonl") == Some(stem)).map(|(s, _)| *s)
    }
}

/// The system prompt `test.py` sends before each row's `problem`.
pub const SYSTEM_PROMPT: &str = "You are a helpful critic agent for GUI operation.";
/// `test.py`'s image bound (the processor's `max_pixels`).
pub const MAX_PIXELS: u64 = 602_112;
/// `test.py`'s `max_new_tokens`.
pub const MAX_NEW_TOKENS: usize = 2048;

/// One released row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Its subset.
    pub subset: Subset,
    /// The file it came from.
    pub path: PathBuf,
    /// 1-based line.
    pub line: usize,
    /// The screenshot's path, relative to the images directory.
    pub image: String,
    /// The rendered user prompt (it starts with `<image>\n`).
    pub problem: String,
    /// The label and the reference suggestion.
    pub solution: String,
    /// The row as released (outputs echo it, as `test.py`'s do).
    pub record: serde_json::Map<String, Value>,
}

impl Row {
    /// The label: Correct unless `solution` says Incorrect (statistic.py's rule).
    pub fn gold(&self) -> bool {
        gold_of(&self.solution)
    }
}

/// statistic.py's label rule on a `solution`.
pub fn gold_of(solution: &str) -> bool {
    !solution.contains("Incorrect")
}

/// Read one subset file; a malformed row is an error naming file, line and field.
pub fn read_file(path: &Path, subset: Subset) -> Result<Vec<Row>, BenchError> {
    let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, e))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |field: Option<&str>, message: String| BenchError::Row { path: path.to_path_buf(), line: i + 1, field: field.map(str::to_string), message };
        let record: serde_json::Map<String, Value> = serde_json::from_str(line).map_err(|e| bad(None, format!("not a JSON object: {e}")))?;
        let text_field = |name: &str| -> Result<String, BenchError> {
            record.get(name).and_then(Value::as_str).map(str::to_string).ok_or_else(|| bad(Some(name), "missing, or not a string".into()))
        };
        let image = match record.get("images").and_then(Value::as_array).map(Vec::as_slice) {
            Some([Value::String(p)]) => p.clone(),
            _ => return Err(bad(Some("images"), "expected a list of exactly one image path".into())),
        };
        let problem = text_field("problem")?;
        if !problem.contains("<image>") {
            return Err(bad(Some("problem"), "no <image> marker for the screenshot".into()));
        }
        let solution = text_field("solution")?;
        rows.push(Row { subset, path: path.to_path_buf(), line: i + 1, image, problem, solution, record });
    }
    Ok(rows)
}

/// Every subset file present in `dir`, in the release's order.
pub fn load(dir: &Path) -> Result<Vec<Row>, BenchError> {
    let mut rows = Vec::new();
    let mut found = false;
    for (subset, file) in Subset::FILES {
        let path = dir.join(file);
        if path.is_file() {
            found = true;
            rows.extend(read_file(&path, subset)?);
        }
    }
    if !found {
        return Err(BenchError::Input { path: dir.to_path_buf(), message: "no gui_i.jsonl, gui_s.jsonl or gui_web.jsonl (GUI-Critic-Test's files)".into() });
    }
    Ok(rows)
}

/// Whether `dir` holds GUI-Critic-Test files.
pub fn is_gui_critic_dir(dir: &Path) -> bool {
    Subset::FILES.iter().any(|(_, f)| dir.join(f).is_file())
}

/// Python's `str.isspace` for one character (Rust's `char::is_whitespace` lacks U+001C–U+001F).
fn python_space(c: char) -> bool {
    c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c)
}

/// Python's `str.strip()`.
fn python_strip(s: &str) -> &str {
    s.trim_matches(python_space)
}

/// `s.split(open)[-1].split(close)[0]`, as Python splits.
fn last_tagged<'a>(s: &'a str, open: &str, close: &str) -> &'a str {
    let after = s.rsplit(open).next().unwrap_or(s);
    after.split(close).next().unwrap_or(after)
}

/// `test.py`'s critic result of a response.
pub fn critic_result(response: &str) -> String {
    python_strip(last_tagged(response, "<score>", "</score>")).replace([' ', '\n'], "")
}

/// What a critic result predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The action is wrong.
    Incorrect,
    /// The action is right.
    Correct,
    /// Neither word: counted as wrong.
    FormatError,
}

impl Prediction {
    /// statistic.py's reading of a critic result.
    pub fn of(critic_result: &str) -> Prediction {
        if critic_result.contains("Incorrect") {
            Prediction::Incorrect
        } else if critic_result.contains("Correct") {
            Prediction::Correct
        } else {
            Prediction::FormatError
        }
    }

    /// The verdict as a label (`None`: a format error).
    pub fn as_label(self) -> Option<bool> {
        match self {
            Prediction::Correct => Some(true),
            Prediction::Incorrect => Some(false),
            Prediction::FormatError => None,
        }
    }
}

/// The counts behind statistic.py's metrics (a format error counted as the wrong class).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    /// Correct rows predicted Correct.
    pub tp: usize,
    /// Incorrect rows predicted Correct (or unreadable).
    pub fp: usize,
    /// Incorrect rows predicted Incorrect.
    pub tn: usize,
    /// Correct rows predicted Incorrect (or unreadable).
    pub fn_: usize,
    /// Rows whose prediction was unreadable.
    pub format_errors: usize,
}

impl Counts {
    /// Tally (label, prediction) pairs.
    pub fn of(pairs: impl IntoIterator<Item = (bool, Prediction)>) -> Counts {
        let mut c = Counts::default();
        for (gold, pred) in pairs {
            let predicted = match pred.as_label() {
                Some(p) => p,
                None => {
                    c.format_errors += 1;
                    !gold
                }
            };
            match (gold, predicted) {
                (true, true) => c.tp += 1,
                (false, true) => c.fp += 1,
                (false, false) => c.tn += 1,
                (true, false) => c.fn_ += 1,
            }
        }
        c
    }

    /// Rows counted.
    pub fn total(&self) -> usize {
        self.tp + self.fp + self.tn + self.fn_
    }
}

/// statistic.py's `calculate_metrics_binary`, as fractions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Right predictions over all rows (format errors are wrong).
    pub overall_accuracy: f64,
    /// TP / (TP + FP), Correct the positive class.
    pub precision: f64,
    /// TP / (TP + FN).
    pub recall: f64,
    /// The harmonic mean of precision and recall.
    pub f1: f64,
    /// TN / (TN + FP): accuracy on Incorrect rows.
    pub accuracy_class_0: f64,
    /// TP / (TP + FN): accuracy on Correct rows.
    pub accuracy_class_1: f64,
    /// Unreadable predictions over all rows.
    pub format_error: f64,
    /// Labels and predictions hold one class only: statistic.py's confusion matrix is then 1x1
    /// and it stops with an error instead of printing.
    pub reference_fails: bool,
}

fn ratio(a: usize, b: usize) -> f64 {
    if b > 0 {
        a as f64 / b as f64
    } else {
        0.0
    }
}

impl Metrics {
    /// From counts, in statistic.py's arithmetic.
    pub fn of(c: &Counts) -> Metrics {
        let total = c.total();
        let precision = ratio(c.tp, c.tp + c.fp);
        let recall = ratio(c.tp, c.tp + c.fn_);
        let f1 = if precision + recall > 0.0 { 2.0 * (precision * recall) / (precision + recall) } else { 0.0 };
        let classes_seen = usize::from(c.tp + c.fn_ + c.fp > 0) + usize::from(c.tn + c.fp + c.fn_ > 0);
        Metrics {
            overall_accuracy: ratio(c.tp + c.tn, total),
            precision,
            recall,
            f1,
            accuracy_class_0: ratio(c.tn, c.tn + c.fp),
            accuracy_class_1: ratio(c.tp, c.tp + c.fn_),
            format_error: ratio(c.format_errors, total),
            reference_fails: classes_seen < 2 || total == 0,
        }
    }

    /// The metric lines statistic.py prints, in its order (`Name: 12.34`, percentages).
    pub fn statistic_lines(&self) -> String {
        let mut s = String::new();
        for (name, value) in [
            ("Overall Accuracy", self.overall_accuracy),
            ("Precision", self.precision),
            ("Recall", self.recall),
            ("F1 Score", self.f1),
            ("Accuracy Class 0", self.accuracy_class_0),
            ("Accuracy Class 1", self.accuracy_class_1),
            ("Format Error", self.format_error),
        ] {
            s.push_str(&format!("{name}: {:.2}\n", value * 100.0));
        }
        s
    }
}

/// What statistic.py prints for one output file: the metric lines, the row count twice, and the
/// suggestion score when one was measured.
pub fn render_statistic(metrics: &Metrics, rows: usize, suggestion_mean: Option<f64>) -> String {
    let mut s = metrics.statistic_lines();
    s.push_str(&format!("Test_Num: {rows}\n{rows}\n"));
    if let Some(mean) = suggestion_mean {
        s.push_str(&format!("Suggestion score {:.2}\n", mean * 100.0));
    }
    s
}

/// The suggestion judge's prompt (statistic.py's, trailing spaces included).
pub fn judge_prompt(reference: &str, prediction: &str) -> String {
    format!(
        "The following two sentences describe actions on a mobile: \n1. {reference}\n2. {prediction}\nDetermine whether these two sentences describe a similar action? If yes, answer **Yes**, if not **No**, no explanation required.  \n"
    )
}

/// The judge's system prompt.
pub const JUDGE_SYSTEM_PROMPT: &str = "You are a helpful assistant.";

/// How a row's suggestion is scored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SuggestionRequest {
    /// No judge call: the row scores this (1 without a reference, 0 without a readable verdict).
    Fixed(u8),
    /// Ask the judge this prompt; its reply scores 1 when it contains `Yes`.
    Ask(String),
}

/// statistic.py's `calculate_suggestion_acc` up to the judge call.
pub fn suggestion_request(response: &str, solution: &str) -> SuggestionRequest {
    let Some(reference) = solution.split('\n').nth(1) else { return SuggestionRequest::Fixed(1) };
    let answer = python_strip(last_tagged(response, "<score>", "</score>"));
    if answer != "Correct" && answer != "Incorrect" {
        return SuggestionRequest::Fixed(0);
    }
    let suggestion = python_strip(last_tagged(response, "<suggestionion>", "</suggestionion>"));
    SuggestionRequest::Ask(judge_prompt(reference, suggestion))
}

/// The judge's reply as a score (statistic.py: `Yes` anywhere is 1, otherwise 0).
pub fn judge_says_similar(reply: &str) -> bool {
    reply.contains("Yes")
}

/// One scored row of a `test.py`-format output file.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputRow {
    /// 1-based line.
    pub line: usize,
    /// The row's `solution` (label and reference suggestion).
    pub solution: String,
    /// `test.py`'s `critic_result`.
    pub critic_result: String,
    /// The raw answer, when the file keeps it.
    pub critic_response: Option<String>,
    /// statistic.py's judged suggestion score, when the file has one.
    pub suggestion_score: Option<f64>,
}

/// Read a `test.py` output file (`gui_i_output.jsonl`: the released row plus `critic_response`,
/// `critic_result`, `accuracy_value`, and `suggestion_score` once statistic.py has run). A row
/// without `critic_result` is read from its `critic_response` as `test.py` would have.
pub fn read_outputs(path: &Path) -> Result<Vec<OutputRow>, BenchError> {
    let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, e))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |field: &str, message: &str| BenchError::Row { path: path.to_path_buf(), line: i + 1, field: Some(field.into()), message: message.into() };
        let v: Value = serde_json::from_str(line).map_err(|e| BenchError::Row {
            path: path.to_path_buf(),
            line: i + 1,
            field: None,
            message: format!("not JSON: {e}"),
        })?;
        let solution = v.get("solution").and_then(Value::as_str).ok_or_else(|| bad("solution", "missing, or not a string"))?.to_string();
        let critic_response = v.get("critic_response").and_then(Value::as_str).map(str::to_string);
        let critic_result = match (v.get("critic_result").and_then(Value::as_str), &critic_response) {
            (Some(r), _) => r.to_string(),
            (None, Some(response)) => critic_result(response),
            (None, None) => return Err(bad("critic_result", "missing, and no critic_response to read it from")),
        };
        let suggestion_score = match v.get("suggestion_score") {
            None | Some(Value::Null) => None,
            Some(x) => Some(x.as_f64().ok_or_else(|| bad("suggestion_score", "not a number"))?),
        };
        rows.push(OutputRow { line: i + 1, solution, critic_result, critic_response, suggestion_score });
    }
    Ok(rows)
}

/// One output file scored.
#[derive(Debug, Clone, Serialize)]
pub struct FileScore {
    /// The file.
    pub path: PathBuf,
    /// Its subset, from its name.
    pub subset: Option<Subset>,
    /// Rows.
    pub rows: usize,
    /// The confusion counts.
    pub counts: Counts,
    /// statistic.py's metrics.
    pub metrics: Metrics,
    /// 95 % Wilson interval of the accuracy.
    pub accuracy_interval: harness::stats::Interval,
    /// 95 % Wilson interval of the precision.
    pub precision_interval: harness::stats::Interval,
    /// The mean suggestion score, when every row has one.
    pub suggestion_mean: Option<f64>,
    /// Rows without a suggestion score.
    pub unjudged_suggestions: usize,
}

/// Score one output file's rows.
pub fn score_rows(path: &Path, rows: &[OutputRow]) -> FileScore {
    let counts = Counts::of(rows.iter().map(|r| (gold_of(&r.solution), Prediction::of(&r.critic_result))));
    let metrics = Metrics::of(&counts);
    let judged: Vec<f64> = rows.iter().filter_map(|r| r.suggestion_score).collect();
    let unjudged = rows.len() - judged.len();
    let suggestion_mean = (unjudged == 0 && !rows.is_empty()).then(|| judged.iter().sum::<f64>() / rows.len() as f64);
    let z = harness::stats::Z95;
    FileScore {
        path: path.to_path_buf(),
        subset: Subset::of_file(path),
        rows: rows.len(),
        counts,
        metrics,
        accuracy_interval: harness::stats::wilson((counts.tp + counts.tn) as u64, counts.total() as u64, z),
        precision_interval: harness::stats::wilson(counts.tp as u64, (counts.tp + counts.fp) as u64, z),
        suggestion_mean,
        unjudged_suggestions: unjudged,
    }
}

/// precritic's table of scored output files: statistic.py's metrics with intervals, one row a file.
pub fn render_table(scores: &[FileScore]) -> String {
    let pct = |x: f64| format!("{:.1}", x * 100.0);
    let ci = |i: &harness::stats::Interval| format!("[{:.1}, {:.1}]", i.lo * 100.0, i.hi * 100.0);
    let mut s = String::from(
        "| file | subset | rows | accuracy | 95% CI | precision | 95% CI | recall | F1 | acc. Incorrect | acc. Correct | format errors | suggestion |\n|---|---|---:|---:|---|---:|---|---:|---:|---:|---:|---:|---:|\n",
    );
    for f in scores {
        let m = &f.metrics;
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            f.path.display(),
            f.subset.map(Subset::name).unwrap_or("?"),
            f.rows,
            pct(m.overall_accuracy),
            ci(&f.accuracy_interval),
            pct(m.precision),
            ci(&f.precision_interval),
            pct(m.recall),
            pct(m.f1),
            pct(m.accuracy_class_0),
            pct(m.accuracy_class_1),
            pct(m.format_error),
            f.suggestion_mean.map(pct).unwrap_or_else(|| format!("– ({} unjudged)", f.unjudged_suggestions)),
        ));
    }
    s
}

/// The suggestion judge: a model asked statistic.py's question (upstream qwen2.5-72b-instruct).
#[derive(Debug, Clone)]
pub struct SuggestionJudge {
    spec: String,
    endpoint: harness::model::Endpoint,
    generation: harness::model::Generation,
    client: harness::model::ModelClient,
}

impl SuggestionJudge {
    /// The judge a model spec names (an API critic kind).
    pub fn from_spec(spec: &harness::Spec, backends: &harness::model::Backends) -> Result<SuggestionJudge, harness::SpecError> {
        let Some((family, default_model)) = crate::api::kind(&spec.name) else {
            return Err(harness::SpecError { input: spec.to_string(), message: format!("the suggestion judge is a model: {}", crate::api::kind_names()) });
        };
        spec.expect_params(harness::model::backends::ENDPOINT_PARAMS)?;
        let generation = harness::model::Generation { temperature: Some(0.0), max_tokens: Some(16), ..Default::default() };
        let (endpoint, generation) =
            harness::model::backends::resolve(spec, family, default_model, &backends.config, harness::model::ImagePolicy::NATIVE_PNG, generation)?;
        Ok(SuggestionJudge { spec: spec.to_string(), endpoint, generation, client: backends.client.clone() })
    }

    /// Give every row without a `suggestion_score` one, as statistic.py does (a row without its
    /// raw answer cannot be judged and is an error); `jobs` calls at once. Returns the calls made.
    pub async fn score(&self, path: &Path, rows: &mut [OutputRow], jobs: usize) -> Result<usize, BenchError> {
        use harness::model::{ChatMessage, ChatRequest, Role};
        let limit = std::sync::Arc::new(tokio::sync::Semaphore::new(jobs.max(1)));
        let mut calls = tokio::task::JoinSet::new();
        for (i, row) in rows.iter_mut().enumerate().filter(|(_, r)| r.suggestion_score.is_none()) {
            let Some(response) = &row.critic_response else {
                return Err(BenchError::Row {
                    path: path.to_path_buf(),
                    line: row.line,
                    field: Some("critic_response".into()),
                    message: "needed to judge the suggestion".into(),
                });
            };
            match suggestion_request(response, &row.solution) {
                SuggestionRequest::Fixed(s) => row.suggestion_score = Some(f64::from(s)),
                SuggestionRequest::Ask(prompt) => {
                    let request = ChatRequest {
                        messages: vec![ChatMessage::text(Role::System, JUDGE_SYSTEM_PROMPT), ChatMessage::text(Role::User, prompt)],
                        generation: self.generation.clone(),
                    };
                    let (client, endpoint, limit, key) =
                        (self.client.clone(), self.endpoint.clone(), limit.clone(), format!("gui-critic-suggestion|{}", self.spec));
                    calls.spawn(async move {
                        let _permit = limit.acquire_owned().await;
                        (i, client.chat(&endpoint, request, &key).await.map(|a| a.text))
                    });
                }
            }
        }
        let mut made = 0;
        while let Some(done) = calls.join_next().await {
            let (i, answer) = done.map_err(|e| BenchError::Input { path: path.to_path_buf(), message: format!("a judge call failed: {e}") })?;
            let answer = answer.map_err(|e| BenchError::Input { path: path.to_path_buf(), message: format!("the suggestion judge {}: {e}", self.spec) })?;
            rows[i].suggestion_score = Some(f64::from(u8::from(judge_says_similar(&answer))));
            made += 1;
        }
        Ok(made)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_score_tag_decides_and_spaces_go() {
        assert_eq!(critic_result("<score>Correct</score> then <score> In correct </score>"), "Incorrect");
        assert_eq!(critic_result("<score> Cor\t re\r\nct\r \n </score>"), "Cor\tre\rct", "ends stripped first; inner tabs and carriage returns stay");
        assert_eq!(Prediction::of(&critic_result("no tag, but Incorrect")), Prediction::Incorrect);
        assert_eq!(Prediction::of(&critic_result("<score>incorrect</score>")), Prediction::FormatError);
        assert_eq!(critic_result("<score>\u{1c}Correct\u{1c}</score>"), "Correct", "Python strips U+001C");
    }

    #[test]
    fn labels_come_from_the_solution() {
        assert!(gold_of("Correct \n Tap Apply."));
        assert!(!gold_of("Incorrect \n\"Click X.\""));
        assert_eq!(Subset::of_file(Path::new("out/gui_web_output.jsonl")), Some(Subset::GuiW));
        assert_eq!(Subset::of_file(Path::new("gui_s.jsonl")), Some(Subset::GuiS));
    }
}
