//! Reading an OS-Critic-Bench-format directory (Hugging Face `OS-Copilot/OS-Critic-Bench`):
//! `mobile.jsonl`, `desktop.jsonl`, `web.jsonl` and the `images/` they point into.
//!
//! Every row is validated when the directory is loaded, so a bad row stops a run before any
//! money is spent (or, under [`BadRowPolicy::Skip`], is counted with its reason):
//! - a line that is not a JSON object;
//! - a missing or empty `episode_id`, `image` or `instruction`, or a missing image file;
//! - a missing `current_action`, or one that is neither JSON nor a Python-literal dict (as
//!   upstream's `_parse_action_str` reads them); the same for each `history_actions` entry;
//! - a `pred_label` that `cal_acc.safe_bool` would not read (rows without gold cannot be scored).
//!
//! Row counts come from the files; nothing assumes 738.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use harness::{Action, CoordinateSpace, ErrorType, Platform, Size, UiElement};
use serde_json::{Map, Value};

use super::{BadRowPolicy, BenchError, SkippedRow};
use crate::prompts::{parse_action_value, resized_resolution};

/// The files of a benchmark directory, in the order they are read, with their domains.
pub const DOMAIN_FILES: [(&str, Platform); 3] = [("mobile.jsonl", Platform::Mobile), ("desktop.jsonl", Platform::Desktop), ("web.jsonl", Platform::Web)];

/// One validated row.
#[derive(Debug, Clone)]
pub struct BenchRow {
    /// The file it came from, relative to the benchmark directory (`mobile.jsonl`).
    pub file: String,
    /// 1-based line in that file.
    pub line: usize,
    /// The record as read, for fields passed through to outputs.
    pub record: Map<String, Value>,
    /// `episode_id` as text (it may repeat across the steps of an episode).
    pub episode_id: String,
    /// The row's `domain`, or the file's when the row has none.
    pub domain: Platform,
    /// `image`, relative to the benchmark directory.
    pub image: String,
    /// The image's size, read from its header.
    pub image_size: Size,
    /// `history_images`, relative paths (upstream never sends them; `rules` uses them to tell
    /// whether the last action changed the screen).
    pub history_images: Vec<String>,
    /// The task instruction.
    pub instruction: String,
    /// Executed actions before this step, verbatim.
    pub history_actions: Vec<String>,
    /// The action to judge, verbatim.
    pub current_action: String,
    /// The gold label: true when the action is correct.
    pub gold: bool,
    /// The error type of a negative, where the benchmark records one (precritic's own benchmarks do).
    pub error_type: Option<ErrorType>,
    /// The UI-element list in screen pixels, where the benchmark records one (precritic's own).
    pub elements: Option<Vec<UiElement>>,
}

impl BenchRow {
    /// `(file, line)`, the row's identity.
    pub fn key(&self) -> (String, usize) {
        (self.file.clone(), self.line)
    }

    /// The coordinate space the row's action strings use: the smart-resized screenshot.
    pub fn action_space(&self) -> CoordinateSpace {
        CoordinateSpace::Resized { size: resized_resolution(self.domain, Some(self.image_size)) }
    }

    /// The current action as a typed action in screen pixels, when it reads as one.
    pub fn action(&self) -> Option<Action> {
        Action::parse(&self.current_action).ok().map(|a| a.from_space(self.image_size, self.action_space()))
    }

    /// The `action` argument of the current action (`click`, `swipe`, `terminate`, ...).
    pub fn action_type(&self) -> Option<String> {
        action_type_of(&self.current_action)
    }

    /// The image's source folder (`images/<source>/...`), as OS-Critic Bench groups images by
    /// source dataset.
    pub fn source(&self) -> Option<String> {
        source_of_image(&self.image)
    }
}

/// The `arguments.action` of an action string.
pub fn action_type_of(action: &str) -> Option<String> {
    parse_action_value(action)?.get("arguments")?.get("action")?.as_str().map(str::to_string)
}

/// `ac` for `images/ac/ep_1_2.png` (the folder right under `images/`), else the parent folder.
pub fn source_of_image(image: &str) -> Option<String> {
    source_folder(image).map(str::to_string)
}

/// [`source_of_image`], borrowed.
pub fn source_folder(image: &str) -> Option<&str> {
    let mut parts = image.split(['/', '\\']).filter(|p| !p.is_empty());
    while let Some(p) = parts.next() {
        if p == "images" {
            // A folder between `images/` and the file name.
            if let (Some(folder), Some(_)) = (parts.next(), parts.next()) {
                return Some(folder);
            }
            break;
        }
    }
    let mut back = image.rsplit(['/', '\\']).filter(|p| !p.is_empty());
    back.next()?;
    back.next()
}

/// A loaded benchmark.
#[derive(Debug, Clone)]
pub struct Bench {
    /// The directory.
    pub root: PathBuf,
    /// Valid rows, file by file in [`DOMAIN_FILES`] order, then by line.
    pub rows: Vec<BenchRow>,
    /// Rows skipped under [`BadRowPolicy::Skip`].
    pub skipped: Vec<SkippedRow>,
    /// Which files were read.
    pub files: Vec<String>,
}

impl Bench {
    /// Read and validate the benchmark in `dir`.
    pub fn load(dir: &Path, policy: BadRowPolicy) -> Result<Bench, BenchError> {
        if !dir.is_dir() {
            return Err(BenchError::Input {
                path: dir.to_path_buf(),
                message: "not a directory (want a benchmark directory with mobile.jsonl, desktop.jsonl and/or web.jsonl)".into(),
            });
        }
        let mut bench = Bench { root: dir.to_path_buf(), rows: Vec::new(), skipped: Vec::new(), files: Vec::new() };
        for (name, platform) in DOMAIN_FILES {
            let path = dir.join(name);
            if !path.exists() {
                continue;
            }
            bench.files.push(name.to_string());
            let text = std::fs::read_to_string(&path).map_err(|e| BenchError::io(&path, e))?;
            for (i, line) in text.lines().enumerate() {
                if line.trim().is_empty() {
                    continue;
                }
                match read_row(dir, name, &path, i + 1, line, platform) {
                    Ok(row) => bench.rows.push(row),
                    Err(e) => match policy {
                        BadRowPolicy::Error => return Err(e),
                        BadRowPolicy::Skip => {
                            tracing::warn!("skipping a bad row: {e}");
                            bench.skipped.push(SkippedRow { file: path.clone(), line: i + 1, reason: e.to_string() });
                        }
                    },
                }
            }
        }
        if bench.files.is_empty() {
            return Err(BenchError::Input { path: dir.to_path_buf(), message: "no mobile.jsonl, desktop.jsonl or web.jsonl here".into() });
        }
        Ok(bench)
    }

    /// Valid rows per domain.
    pub fn counts(&self) -> BTreeMap<Platform, usize> {
        let mut m = BTreeMap::new();
        for r in &self.rows {
            *m.entry(r.domain).or_insert(0) += 1;
        }
        m
    }

    /// A fingerprint of the rows (file, line and content), to tell whether an output directory
    /// was made from this benchmark.
    pub fn fingerprint(&self) -> String {
        let mut all = Vec::new();
        for r in &self.rows {
            all.extend_from_slice(r.file.as_bytes());
            all.extend_from_slice(&(r.line as u64).to_le_bytes());
            all.extend_from_slice(serde_json::to_string(&r.record).unwrap_or_default().as_bytes());
            all.push(0);
        }
        harness::observation::hex_sha256(&all)
    }
}

fn read_row(dir: &Path, name: &str, path: &Path, line: usize, text: &str, file_platform: Platform) -> Result<BenchRow, BenchError> {
    let dimensions = |image: &str| -> Result<Size, String> {
        let image_path = dir.join(image);
        match image::image_dimensions(&image_path) {
            Ok((w, h)) => Ok(Size::new(w, h)),
            Err(image::ImageError::IoError(e)) => Err(format!("{}: {e}", image_path.display())),
            Err(e) => Err(format!("{}: not a readable image ({e})", image_path.display())),
        }
    };
    parse_row(RowOrigin { file: name, path, line }, text, file_platform, &dimensions)
}

/// Where a row comes from, for its record and its errors.
#[derive(Debug, Clone, Copy)]
pub struct RowOrigin<'a> {
    /// The file's name inside the benchmark (`mobile.jsonl`).
    pub file: &'a str,
    /// Its path, for errors.
    pub path: &'a Path,
    /// The 1-based line.
    pub line: usize,
}

/// Read one row of a benchmark file: `text` is the line, `file_platform` the platform its file
/// stands for, `dimensions` looks up the size of the image the row names (the benchmark reader
/// reads image headers; the fuzz harness answers without a disk). Errors name the file, the line
/// and the field.
pub fn parse_row(
    origin: RowOrigin<'_>,
    text: &str,
    file_platform: Platform,
    dimensions: &dyn Fn(&str) -> Result<Size, String>,
) -> Result<BenchRow, BenchError> {
    let RowOrigin { file: name, path, line } = origin;
    let err = |field: Option<&str>, msg: String| BenchError::row(path, line, field, msg);
    let value: Value = serde_json::from_str(text).map_err(|e| err(None, format!("not valid JSON ({e})")))?;
    let Value::Object(record) = value else {
        return Err(err(None, "not a JSON object".into()));
    };
    let text_field = |field: &str| -> Result<String, BenchError> {
        match record.get(field) {
            Some(Value::String(s)) if !s.trim().is_empty() => Ok(s.clone()),
            Some(Value::String(_)) => Err(err(Some(field), "is empty".into())),
            Some(other) => Err(err(Some(field), format!("expected a string, got {}", kind(other)))),
            None => Err(err(Some(field), "missing".into())),
        }
    };
    let episode_id = match record.get("episode_id") {
        Some(Value::String(s)) if !s.is_empty() => s.clone(),
        Some(Value::Number(n)) => n.to_string(),
        Some(other) => return Err(err(Some("episode_id"), format!("expected a non-empty string, got {}", short(other)))),
        None => return Err(err(Some("episode_id"), "missing".into())),
    };
    let domain = match record.get("domain") {
        None | Some(Value::Null) => file_platform,
        Some(Value::String(s)) => match s.trim().parse::<Platform>() {
            Ok(p) => p,
            Err(_) if s.trim().is_empty() => file_platform,
            Err(e) => return Err(err(Some("domain"), e)),
        },
        Some(other) => return Err(err(Some("domain"), format!("expected a string, got {}", kind(other)))),
    };
    let image = text_field("image")?;
    let image_size = dimensions(&image).map_err(|m| err(Some("image"), m))?;
    let instruction = text_field("instruction")?;
    let strings = |field: &str| -> Result<Vec<String>, BenchError> {
        match record.get(field) {
            None | Some(Value::Null) => Ok(Vec::new()),
            Some(Value::Array(items)) => items
                .iter()
                .enumerate()
                .map(|(i, v)| match v {
                    Value::String(s) => Ok(s.clone()),
                    other => Err(err(Some(&format!("{field}[{i}]")), format!("expected a string, got {}", kind(other)))),
                })
                .collect(),
            Some(other) => Err(err(Some(field), format!("expected a list, got {}", kind(other)))),
        }
    };
    let history_actions = strings("history_actions")?;
    for (i, a) in history_actions.iter().enumerate() {
        if parse_action_value(a).is_none() {
            return Err(err(Some(&format!("history_actions[{i}]")), format!("{} is neither a JSON nor a Python-literal dict", short_str(a))));
        }
    }
    let history_images = strings("history_images")?;
    let current_action = text_field("current_action")?;
    if parse_action_value(&current_action).is_none() {
        return Err(err(Some("current_action"), format!("{} is neither a JSON nor a Python-literal dict", short_str(&current_action))));
    }
    let gold = match record.get("pred_label") {
        None => return Err(err(Some("pred_label"), "missing (rows without a gold label cannot be scored)".into())),
        Some(v) => crate::verdict::gold_label(v)
            .ok_or_else(|| err(Some("pred_label"), format!("{} is not a label (true/false, yes/no, 1/0, correct/incorrect)", short(v))))?,
    };
    let error_type = match record.get("error_type") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) => Some(ErrorType::from_code(s).ok_or_else(|| err(Some("error_type"), format!("{s:?} is not one of OF, IESR, MTT, IEL")))?),
        Some(other) => return Err(err(Some("error_type"), format!("expected a string, got {}", kind(other)))),
    };
    let elements = match record.get("ui_elements") {
        None | Some(Value::Null) => None,
        Some(v) => Some(serde_json::from_value::<Vec<UiElement>>(v.clone()).map_err(|e| err(Some("ui_elements"), format!("not a UI-element list ({e})")))?),
    };
    Ok(BenchRow {
        file: name.to_string(),
        line,
        record,
        episode_id,
        domain,
        image,
        image_size,
        history_images,
        instruction,
        history_actions,
        current_action,
        gold,
        error_type,
        elements,
    })
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

fn short(v: &Value) -> String {
    short_str(&v.to_string())
}

fn short_str(s: &str) -> String {
    let mut out: String = s.chars().take(80).collect();
    if out.len() < s.len() {
        out.push_str("...");
    }
    format!("{out:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_and_action_types() {
        assert_eq!(source_of_image("images/ac/ep_11840_02.png").as_deref(), Some("ac"));
        assert_eq!(source_of_image("test_jsonl/images/odyssey/x.png").as_deref(), Some("odyssey"));
        assert_eq!(source_of_image("shots/x.png").as_deref(), Some("shots"));
        assert_eq!(source_of_image("x.png"), None);
        assert_eq!(action_type_of(r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [1, 2]}}"#).as_deref(), Some("click"));
        assert_eq!(action_type_of("{'name': 'computer_use', 'arguments': {'action': 'scroll', 'pixels': -5}}").as_deref(), Some("scroll"));
        assert_eq!(action_type_of("click(1, 2)"), None);
    }
}
