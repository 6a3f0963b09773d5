//! Multimodal-Mind2Web (`osunlp/Multimodal-Mind2Web`): Parquet shards
//! `{train,test_task,test_website,test_domain}-NNNNN-of-NNNNN.parquet`, one row per action; the
//! rows of one task share `annotation_id` and are ordered by `target_action_index`.
//!
//! Read through the `parquet` crate's row API with a projection, so the two HTML columns (most of
//! a row's bytes besides the screenshot) are never decoded. A task's rows must be contiguous (they
//! are in the release): the reader holds one task at a time.
//!
//! Conventions converted here:
//! - The screenshot is the whole page (1280 px wide, up to ~12k px tall). Each step is given a
//!   **viewport crop**: the page's full width and `viewport=HEIGHT` pixels (default 720, a 16:9
//!   window), centred vertically on the target element and clamped to the page. It is a view the
//!   user could have had, not necessarily the one they had (the release does not record the
//!   scroll position). Coordinates and element bounds are then pixels of the crop.
//! - Candidates' `bounding_box_rect` is `"x,y,width,height"` in page pixels (`-1,-1,-1,-1`:
//!   invisible). The action is element-based: `CLICK` (which also stands for the original HOVER
//!   and ENTER) clicks the centre of the first positive candidate; `TYPE` types `value` (Mind2Web
//!   records it on the field it fills, which its own step has focused); `SELECT` has no
//!   `computer_use` equivalent and cuts the trajectory there, as does a step whose target is
//!   unknown (no visible positive candidate — about a quarter of train episodes have one).
//! - Elements: the positive and negative candidates inside the crop (IEL's wrong elements).
//! - No terminate: episodes just end (no completion signal).
//! - The split is the shard's file-name prefix (`train`, `test_task`, `test_website`,
//!   `test_domain`); the contamination guard leaves out every `test_*` split.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use harness::{Action, ComputerAction, Platform, Point, Rect, Size, UiElement};
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::reader::RowIter;
use parquet::record::{Field, Row};
use serde_json::Value;

use super::{bad, ReadTrajectory, Reader};
use crate::synth::trajectory::{Extractor, Provenance, TrajStep, Trajectory};
use crate::synth::SynthError;

/// The columns read; the HTML columns are left in the file.
const COLUMNS: [&str; 7] = ["annotation_id", "confirmed_task", "operation", "pos_candidates", "neg_candidates", "screenshot", "target_action_index"];
const STEP_REPR: &str = "target_action_reprs";

/// Open one Parquet file or a folder of them (`*.parquet`, in name order). `viewport` is the
/// crop's height in pixels.
pub fn open(path: &Path, viewport: Option<&str>, extractor: Extractor) -> Result<Reader, SynthError> {
    let viewport = match viewport {
        None => 720,
        Some(v) => v
            .parse::<u32>()
            .ok()
            .filter(|&h| h >= 64)
            .ok_or_else(|| SynthError::Usage(format!("mind2web:{}: viewport={v} is not a height in pixels (≥ 64)", path.display())))?,
    };
    let files = if path.is_dir() {
        super::walk_sorted(path, &|p| p.extension().is_some_and(|e| e == "parquet"))?
    } else if path.is_file() {
        vec![path.to_path_buf()]
    } else {
        return Err(SynthError::Usage(format!("mind2web:{}: no such file or folder", path.display())));
    };
    if files.is_empty() {
        return Err(SynthError::Usage(format!("mind2web:{}: no .parquet files in it", path.display())));
    }
    let mut seen = HashSet::new();
    let tasks = files.into_iter().flat_map(move |file| -> Box<dyn Iterator<Item = Result<ReadTrajectory, SynthError>> + Send> {
        match Tasks::open(&file, viewport, extractor.clone()) {
            Ok(t) => Box::new(t),
            Err(e) => Box::new(std::iter::once(Err(e))),
        }
    });
    // A task split across files, or not contiguous within one, would be read as two episodes.
    Ok(Box::new(tasks.map(move |t| {
        let t = t?;
        if !seen.insert(t.trajectory.provenance.episode.clone()) {
            return Err(bad(
                &t.trajectory.provenance.path,
                format!("task {}", t.trajectory.provenance.episode),
                "annotation_id",
                "this task's rows are not contiguous (it appeared before)",
            ));
        }
        Ok(t)
    })))
}

/// The tasks of one file.
struct Tasks {
    path: PathBuf,
    split: Option<String>,
    rows: RowIter<'static>,
    row_index: u64,
    pending: Option<(u64, Row)>,
    viewport: u32,
    extractor: Extractor,
    done: bool,
}

impl Tasks {
    fn open(path: &Path, viewport: u32, extractor: Extractor) -> Result<Tasks, SynthError> {
        let file = std::fs::File::open(path).map_err(|e| SynthError::io(path, e))?;
        let reader = SerializedFileReader::new(file).map_err(|e| bad(path, "file", "(parquet)", format!("not a Parquet file: {e}")))?;
        let schema = reader.metadata().file_metadata().schema();
        let mut fields = Vec::new();
        for want in COLUMNS.iter().copied().chain([STEP_REPR]) {
            match schema.get_fields().iter().find(|f| f.name() == want) {
                Some(f) => fields.push(f.clone()),
                None if want == STEP_REPR => {}
                None => return Err(bad(path, "schema", want, "no such column (is this Multimodal-Mind2Web?)")),
            }
        }
        let projection = parquet::schema::types::Type::group_type_builder(schema.name())
            .with_fields(fields)
            .build()
            .map_err(|e| bad(path, "schema", "(projection)", e.to_string()))?;
        let rows = RowIter::from_file_into(Box::new(reader)).project(Some(projection)).map_err(|e| bad(path, "schema", "(projection)", e.to_string()))?;
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let split = name.split_once('-').map(|(s, _)| s.to_string()).filter(|s| s == "train" || s.starts_with("test"));
        Ok(Tasks { path: path.to_path_buf(), split, rows, row_index: 0, pending: None, viewport, extractor, done: false })
    }

    fn next_row(&mut self) -> Option<Result<(u64, Row), SynthError>> {
        if let Some(p) = self.pending.take() {
            return Some(Ok(p));
        }
        let row = self.rows.next()?;
        let i = self.row_index;
        self.row_index += 1;
        Some(row.map(|r| (i, r)).map_err(|e| bad(&self.path, format!("row {i}"), "(parquet)", e.to_string())))
    }
}

impl Iterator for Tasks {
    type Item = Result<ReadTrajectory, SynthError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let mut group: Vec<(u64, Row)> = Vec::new();
        let mut task: Option<String> = None;
        loop {
            match self.next_row() {
                None => break,
                Some(Err(e)) => {
                    // A row that cannot be decoded leaves the column readers out of step.
                    self.done = true;
                    return Some(Err(e));
                }
                Some(Ok((i, row))) => {
                    let id = match text(&row, "annotation_id") {
                        Some(id) => id.to_string(),
                        None => return Some(Err(bad(&self.path, format!("row {i}"), "annotation_id", "missing, or not a string"))),
                    };
                    match &task {
                        Some(t) if *t != id => {
                            self.pending = Some((i, row));
                            break;
                        }
                        _ => {
                            task = Some(id);
                            group.push((i, row));
                        }
                    }
                }
            }
        }
        let task = task?;
        Some(self.trajectory(&task, group))
    }
}

fn column<'a>(row: &'a Row, name: &str) -> Option<&'a Field> {
    row.get_column_iter().find(|(n, _)| n.as_str() == name).map(|(_, f)| f)
}

fn text<'a>(row: &'a Row, name: &str) -> Option<&'a str> {
    match column(row, name) {
        Some(Field::Str(s)) => Some(s),
        _ => None,
    }
}

fn strings(row: &Row, name: &str) -> Option<Vec<String>> {
    match column(row, name) {
        Some(Field::ListInternal(l)) => l.elements().iter().map(|f| if let Field::Str(s) = f { Some(s.clone()) } else { None }).collect(),
        Some(Field::Null) => Some(vec![]),
        _ => None,
    }
}

/// A candidate's page box and label.
#[derive(Debug, Clone)]
struct Candidate {
    id: String,
    tag: String,
    label: String,
    /// `x, y, w, h` in page pixels; `None` when invisible (`-1,-1,-1,-1`) or empty.
    bounds: Option<(f64, f64, f64, f64)>,
}

fn candidate(json: &str, path: &Path, record: &str, field: &str) -> Result<Candidate, SynthError> {
    let v: Value = serde_json::from_str(json).map_err(|e| bad(path, record, field, format!("not JSON: {e}")))?;
    let attributes: Value = match v.get("attributes") {
        Some(Value::String(s)) => serde_json::from_str(s).map_err(|e| bad(path, record, format!("{field}.attributes"), format!("not JSON: {e}")))?,
        Some(o @ Value::Object(_)) => o.clone(),
        _ => return Err(bad(path, record, format!("{field}.attributes"), "missing")),
    };
    let rect = attributes
        .get("bounding_box_rect")
        .and_then(Value::as_str)
        .ok_or_else(|| bad(path, record, format!("{field}.attributes.bounding_box_rect"), "missing, or not a string"))?;
    let nums: Result<Vec<f64>, _> = rect.split(',').map(|p| p.trim().parse::<f64>()).collect();
    let Ok([x, y, w, h]) = nums.as_deref().map(|n| <[f64; 4]>::try_from(n).unwrap_or([f64::NAN; 4])) else {
        return Err(bad(path, record, format!("{field}.attributes.bounding_box_rect"), format!("{rect:?} is not \"x,y,width,height\"")));
    };
    if [x, y, w, h].iter().any(|v| !v.is_finite()) {
        return Err(bad(path, record, format!("{field}.attributes.bounding_box_rect"), format!("{rect:?} is not \"x,y,width,height\"")));
    }
    let label = ["aria_label", "text", "value", "placeholder", "name", "title"]
        .iter()
        .find_map(|k| attributes.get(*k).and_then(Value::as_str).filter(|s| !s.trim().is_empty()))
        .unwrap_or_default()
        .trim()
        .to_string();
    let id = match v.get("backend_node_id") {
        Some(Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
        None => String::new(),
    };
    Ok(Candidate { id, tag: v.get("tag").and_then(Value::as_str).unwrap_or_default().to_string(), label, bounds: (w > 0.0 && h > 0.0).then_some((x, y, w, h)) })
}

fn role_of(tag: &str) -> &'static str {
    match tag {
        "input" | "textarea" => "text_field",
        "select" => "combo_box",
        "a" => "link",
        "button" => "button",
        _ => "view",
    }
}

impl Tasks {
    fn trajectory(&self, task: &str, mut rows: Vec<(u64, Row)>) -> Result<ReadTrajectory, SynthError> {
        let path = &self.path;
        let mut indexed = Vec::with_capacity(rows.len());
        for (i, row) in rows.drain(..) {
            let record = format!("row {i} (task {task})");
            let index = text(&row, "target_action_index")
                .and_then(|s| s.trim().parse::<usize>().ok())
                .ok_or_else(|| bad(path, &record, "target_action_index", "missing, or not a decimal index"))?;
            indexed.push((index, record, row));
        }
        indexed.sort_by_key(|(index, _, _)| *index);
        let instruction =
            text(&indexed[0].2, "confirmed_task").ok_or_else(|| bad(path, &indexed[0].1, "confirmed_task", "missing, or not a string"))?.to_string();
        let mut steps = Vec::with_capacity(indexed.len());
        let mut truncated = None;
        for (expected, (index, record, row)) in indexed.iter().enumerate() {
            if *index != expected {
                truncated = Some(format!("action {expected} of the task is missing from the file"));
                break;
            }
            match self.step(row, record)? {
                Ok(step) => steps.push(step),
                Err(why) => {
                    truncated = Some(why);
                    break;
                }
            }
        }
        Ok(ReadTrajectory {
            trajectory: Trajectory {
                provenance: Provenance {
                    dataset: "mind2web".into(),
                    episode: task.to_string(),
                    split: self.split.clone(),
                    path: path.clone(),
                    group: task.to_string(),
                },
                instruction,
                platform: Platform::Web,
                prior_history: vec![],
                steps,
                final_image: None,
                outcome: None,
                has_completion_signal: false,
                demonstration: true,
                replay: None,
            },
            truncated,
        })
    }

    fn step(&self, row: &Row, record: &str) -> Result<Result<TrajStep, String>, SynthError> {
        let path = &self.path;
        let op: Value = serde_json::from_str(text(row, "operation").ok_or_else(|| bad(path, record, "operation", "missing, or not a string"))?)
            .map_err(|e| bad(path, record, "operation", format!("not JSON: {e}")))?;
        let kind = op.get("op").and_then(Value::as_str).ok_or_else(|| bad(path, record, "operation.op", "missing, or not a string"))?;
        let pos = strings(row, "pos_candidates").ok_or_else(|| bad(path, record, "pos_candidates", "expected a list of JSON strings"))?;
        let neg = strings(row, "neg_candidates").ok_or_else(|| bad(path, record, "neg_candidates", "expected a list of JSON strings"))?;
        let target = match pos.first() {
            Some(json) => candidate(json, path, record, "pos_candidates[0]")?,
            None => return Ok(Err("a step without a positive candidate: its target is unknown".into())),
        };
        let Some(target_box) = target.bounds else {
            return Ok(Err("a step whose target is invisible (bounding_box_rect -1,-1,-1,-1)".into()));
        };
        let action = match kind {
            "CLICK" => None,
            "TYPE" => Some(Action::Computer(ComputerAction::Type {
                text: op.get("value").and_then(Value::as_str).ok_or_else(|| bad(path, record, "operation.value", "a TYPE without its text"))?.to_string(),
            })),
            "SELECT" => return Ok(Err("SELECT (choosing an option of a <select>) has no computer_use action".into())),
            other => return Err(bad(path, record, "operation.op", format!("{other:?} is not CLICK, TYPE or SELECT"))),
        };
        let bytes = match column(row, "screenshot") {
            Some(Field::Group(g)) => match column(g, "bytes") {
                Some(Field::Bytes(b)) => b.data().to_vec(),
                _ => return Err(bad(path, record, "screenshot.bytes", "missing")),
            },
            Some(Field::Bytes(b)) => b.data().to_vec(),
            _ => return Err(bad(path, record, "screenshot", "missing, or not an image")),
        };
        let page = image::load_from_memory(&bytes).map_err(|e| bad(path, record, "screenshot", format!("not a decodable image: {e}")))?;
        let (page_w, page_h) = (page.width(), page.height());
        let crop_h = self.viewport.min(page_h);
        let centre_y = target_box.1 + target_box.3 / 2.0;
        let top = (centre_y - f64::from(crop_h) / 2.0).round().clamp(0.0, f64::from(page_h - crop_h)) as u32;
        let crop = page.crop_imm(0, top, page_w, crop_h);
        let mut png = Vec::new();
        crop.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| SynthError::Image { what: format!("{} {record}", path.display()), message: e.to_string() })?;
        let size = Size::new(page_w, crop_h);
        let view = Rect::from_xywh(0, 0, i32::try_from(page_w).unwrap_or(i32::MAX), i32::try_from(crop_h).unwrap_or(i32::MAX));
        let in_view = |(x, y, w, h): (f64, f64, f64, f64)| -> Rect {
            let top = f64::from(top);
            Rect { left: x.floor() as i32, top: (y - top).floor() as i32, right: (x + w).ceil() as i32, bottom: (y + h - top).ceil() as i32 }.intersect(&view)
        };
        let centre = Point::new(target_box.0 + target_box.2 / 2.0, target_box.1 + target_box.3 / 2.0 - f64::from(top));
        if centre.x < 0.0 || centre.y < 0.0 || centre.x >= f64::from(page_w) || centre.y >= f64::from(crop_h) {
            return Ok(Err(format!(
                "a step whose target's centre ({:.0}, {:.0} on the page) lies outside the {page_w}x{page_h} screenshot",
                centre.x,
                centre.y + f64::from(top)
            )));
        }
        let mut elements = Vec::new();
        for (list, items) in [("pos_candidates", &pos), ("neg_candidates", &neg)] {
            for (i, json) in items.iter().enumerate() {
                let c = if list == "pos_candidates" && i == 0 { target.clone() } else { candidate(json, path, record, &format!("{list}[{i}]"))? };
                let Some(b) = c.bounds else { continue };
                let bounds = in_view(b);
                if bounds.right <= bounds.left || bounds.bottom <= bounds.top {
                    continue;
                }
                let mut e = UiElement::detected(format!("{list}/{}", c.id), role_of(&c.tag), c.label.clone(), bounds, true);
                e.editable = matches!(c.tag.as_str(), "input" | "textarea");
                elements.push(e);
            }
        }
        Ok(Ok(TrajStep {
            image: self.extractor.put(&png)?,
            size,
            elements: Some(elements),
            detected: None,
            action: action.unwrap_or(Action::Computer(ComputerAction::LeftClick { coordinate: Some(centre) })),
            step_instruction: text(row, STEP_REPR).map(str::to_string),
            thought: None,
            acceptable: None,
        }))
    }
}
