//! Sheets (desktop): a grid of small, adjacent cells. Clicking a cell selects it and readies it for
//! typing (typing replaces its content); Enter moves down; dragging selects a range; Bold and Save
//! act on the selection and the file. Tasks are judged on the *saved* file.

use std::collections::{BTreeMap, BTreeSet};

use harness::rng::Rng;
use harness::Rect;

use super::title_bar;
use crate::sim::expert::{back, drag, fill, keys, tap, Accept, Move, PressKind};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, World};

pub(crate) const COLS: u8 = 8;
pub(crate) const ROWS: u32 = 18;
const CELL_W: i32 = 120;
const CELL_H: i32 = 28;
const HEADER_W: i32 = 48;

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct SavedSheet {
    pub cells: BTreeMap<String, String>,
    pub bold: BTreeSet<String>,
}

#[derive(Debug, Clone, Default)]
pub(crate) struct SheetData {
    pub file: String,
    pub selected: Option<String>,
    /// A dragged range (inclusive corners).
    pub range: Option<(String, String)>,
    pub bold: BTreeSet<String>,
    pub saved: Option<SavedSheet>,
}

impl SheetData {
    pub(crate) fn fingerprint(&self) -> String {
        format!("{:?}|{:?}|{:?}|{}", self.selected, self.range, self.bold, self.saved.is_some())
    }
}

pub(crate) fn cell_name(col: u8, row: u32) -> String {
    format!("{}{row}", char::from(b'A' + col))
}

pub(crate) fn parse_cell(name: &str) -> Option<(u8, u32)> {
    let mut chars = name.chars();
    let c = chars.next()?.to_ascii_uppercase();
    if !c.is_ascii_uppercase() {
        return None;
    }
    let row: u32 = chars.as_str().parse().ok()?;
    let col = c as u8 - b'A';
    (col < COLS && (1..=ROWS).contains(&row)).then_some((col, row))
}

fn cells_in(a: &str, b: &str) -> Vec<String> {
    let (Some((c1, r1)), Some((c2, r2))) = (parse_cell(a), parse_cell(b)) else { return vec![] };
    let mut out = vec![];
    for r in r1.min(r2)..=r1.max(r2) {
        for c in c1.min(c2)..=c1.max(c2) {
            out.push(cell_name(c, r));
        }
    }
    out
}

/// The cell values, from the text fields backing the cells.
pub(crate) fn cells(w: &World) -> BTreeMap<String, String> {
    w.fields.iter().filter_map(|(k, v)| k.strip_prefix("cell.").map(|c| (c.to_string(), v.clone()))).filter(|(_, v)| !v.is_empty()).collect()
}

/// Evaluate a cell: numbers, `=SUM(A1:B2)` and `=A1+B2+3`.
pub(crate) fn evaluate(values: &BTreeMap<String, String>, raw: &str, depth: usize) -> Option<f64> {
    let raw = raw.trim();
    if depth > 8 {
        return None;
    }
    let Some(formula) = raw.strip_prefix('=') else { return raw.parse().ok() };
    let f = formula.trim().to_ascii_uppercase();
    let value_of = |name: &str| -> Option<f64> { evaluate(values, values.get(name).map(String::as_str).unwrap_or("0"), depth + 1) };
    if let Some(inner) = f.strip_prefix("SUM(").and_then(|x| x.strip_suffix(')')) {
        let (a, b) = inner.split_once(':')?;
        return cells_in(a.trim(), b.trim()).iter().map(|c| value_of(c)).sum();
    }
    f.split('+').map(|t| t.trim()).map(|t| if parse_cell(t).is_some() { value_of(t) } else { t.parse().ok() }).sum()
}

fn display(values: &BTreeMap<String, String>, raw: &str) -> String {
    if raw.starts_with('=') {
        match evaluate(values, raw, 0) {
            Some(v) if v.fract() == 0.0 => format!("{v:.0}"),
            Some(v) => format!("{v:.2}"),
            None => "#ERROR".into(),
        }
    } else {
        raw.to_string()
    }
}

fn in_range(d: &SheetData, cell: &str) -> bool {
    match &d.range {
        Some((a, b)) => cells_in(a, b).iter().any(|c| c == cell),
        None => d.selected.as_deref() == Some(cell),
    }
}

pub(crate) fn view(w: &World, v: &mut ViewBuilder) {
    let c = w.layout().content;
    let d = &w.data.sheet;
    let dirty = d.saved.as_ref().is_none_or(|s| s.cells != cells(w) || s.bold != d.bold);
    title_bar(w, v, &format!("{}{} – Sheets", d.file, if dirty { " •" } else { "" }));
    let values = cells(w);
    v.widget("sheet.toolbar", Role::Panel, "", Rect { bottom: c.top + 40, ..c });
    v.widget("sheet.save", Role::Button, "Save", Rect::from_xywh(c.left + 12, c.top + 6, 64, 28)).click("save").font(13);
    v.widget("sheet.bold", Role::Button, "B", Rect::from_xywh(c.left + 84, c.top + 6, 32, 28))
        .click("bold")
        .selected(d.selected.as_ref().is_some_and(|s| d.bold.contains(s)))
        .font(14);
    let name = match &d.range {
        Some((a, b)) => format!("{a}:{b}"),
        None => d.selected.clone().unwrap_or_default(),
    };
    v.widget("sheet.name_box", Role::Text, name, Rect::from_xywh(c.left + 140, c.top + 6, 80, 28)).font(13);
    let raw = d.selected.as_ref().and_then(|s| values.get(s)).cloned().unwrap_or_default();
    v.widget("sheet.formula", Role::Text, format!("ƒx  {raw}"), Rect::from_xywh(c.left + 230, c.top + 6, 600, 28)).tone(Tone::Muted).font(13);
    let gx = c.left;
    let gy = c.top + 44;
    for col in 0..COLS {
        let x = gx + HEADER_W + i32::from(col) * CELL_W;
        v.widget(format!("col.{}", char::from(b'A' + col)), Role::HeaderCell, char::from(b'A' + col).to_string(), Rect::from_xywh(x, gy, CELL_W, CELL_H))
            .font(13);
    }
    for row in 1..=ROWS {
        let y = gy + row as i32 * CELL_H;
        v.widget(format!("row.{row}"), Role::HeaderCell, row.to_string(), Rect::from_xywh(gx, y, HEADER_W, CELL_H)).font(13);
        for col in 0..COLS {
            let name = cell_name(col, row);
            let id = format!("cell.{name}");
            let raw = values.get(&name).cloned().unwrap_or_default();
            let focused = w.focus.as_deref() == Some(id.as_str());
            let shown = if focused { raw.clone() } else { display(&values, &raw) };
            let x = gx + HEADER_W + i32::from(col) * CELL_W;
            let cell = v.widget(id.clone(), Role::Cell, shown, Rect::from_xywh(x, y, CELL_W, CELL_H));
            cell.editable = true;
            cell.focused = focused;
            cell.selected = in_range(d, &name);
            cell.tone = if d.bold.contains(&name) { Tone::Accent } else { Tone::Normal };
            cell.font = 13;
            cell.click(format!("select:{name}")).submit(format!("enter:{name}")).drag(format!("cell:{name}")).drop_target(format!("cell:{name}"));
        }
    }
}

pub(crate) fn update(w: &mut World, msg: &str) {
    let (verb, arg) = msg.split_once(':').unwrap_or((msg, ""));
    match verb {
        "select" => {
            w.data.sheet.selected = Some(arg.to_string());
            w.data.sheet.range = None;
            // Typing into a freshly selected cell replaces its content, as in every spreadsheet.
            w.focus_field(&format!("cell.{arg}"), true);
        }
        "enter" => {
            if let Some((col, row)) = parse_cell(arg) {
                let next = cell_name(col, (row + 1).min(ROWS));
                w.data.sheet.selected = Some(next.clone());
                w.data.sheet.range = None;
                w.focus_field(&format!("cell.{next}"), true);
            }
        }
        "bold" => {
            let d = &mut w.data.sheet;
            let targets = match (&d.range, &d.selected) {
                (Some((a, b)), _) => cells_in(a, b),
                (None, Some(s)) => vec![s.clone()],
                _ => vec![],
            };
            let all_bold = targets.iter().all(|t| d.bold.contains(t));
            for t in targets {
                if all_bold {
                    d.bold.remove(&t);
                } else {
                    d.bold.insert(t);
                }
            }
        }
        "save" => {
            let snapshot = SavedSheet { cells: cells(w), bold: w.data.sheet.bold.clone() };
            w.data.sheet.saved = Some(snapshot);
            w.toast("Saved");
        }
        _ => {}
    }
}

pub(crate) fn key(w: &mut World, keys: &[String]) {
    let combo: Vec<&str> = keys.iter().map(String::as_str).collect();
    match combo.as_slice() {
        ["ctrl", "s"] => update(w, "save"),
        ["ctrl", "b"] => update(w, "bold"),
        ["delete"] => {
            if let Some(s) = w.data.sheet.selected.clone() {
                w.set_field(&format!("cell.{s}"), "");
            }
        }
        _ => {}
    }
}

pub(crate) fn dropped(w: &mut World, source: &str, target: Option<&str>) {
    let (Some(a), Some(b)) = (source.strip_prefix("cell:"), target.and_then(|t| t.strip_prefix("cell:"))) else { return };
    w.data.sheet.selected = Some(a.to_string());
    w.data.sheet.range = Some((a.to_string(), b.to_string()));
    w.focus = None;
}

// ---------------------------------------------------------------------------------------------
// Tasks

fn populate(w: &mut World, rng: &mut Rng) {
    w.data.sheet.file = ["budget.xlsx", "inventory.xlsx", "grades.xlsx", "expenses.xlsx"][rng.below(4)].to_string();
    let headers = ["Item", "Qty", "Price", "Total"];
    for (i, h) in headers.iter().enumerate() {
        w.set_field(&format!("cell.{}", cell_name(i as u8, 1)), h);
    }
    let items = ["Pens", "Paper", "Stapler", "Folders", "Tape", "Markers", "Ink", "Clips"];
    for row in 2..=6u32 {
        w.set_field(&format!("cell.A{row}"), items[rng.below(items.len())]);
        w.set_field(&format!("cell.B{row}"), &rng.range(1, 40).to_string());
        w.set_field(&format!("cell.C{row}"), &rng.range(2, 90).to_string());
    }
    w.data.sheet.saved = Some(SavedSheet { cells: cells(w), bold: BTreeSet::new() });
}

fn saved_value(w: &World, cell: &str) -> String {
    w.data.sheet.saved.as_ref().and_then(|s| s.cells.get(cell).cloned()).unwrap_or_default()
}

fn in_sheet(w: &World) -> Option<Move> {
    if w.screen().app() == Some(AppId::Sheet) {
        w.dialog.as_ref().map(|_| back(w, "close the dialog"))
    } else {
        Some(crate::sim::expert::open(w, AppId::Sheet).recovery())
    }
}

/// Put `value` into `cell`: select it (which readies it for typing), then type.
fn put(w: &World, cell: &str, value: &str) -> Option<Move> {
    let id = format!("cell.{cell}");
    if w.field(&id) == value {
        return None;
    }
    if w.focus.as_deref() == Some(id.as_str()) {
        return fill(w, &id, value);
    }
    let mut m = tap(w, &id, &format!("select cell {cell}"));
    m.pending_text = Some(value.to_string());
    Some(m)
}

fn save(w: &World) -> Move {
    tap(w, "sheet.save", "save the file").also(Accept::Keys(vec!["ctrl".into(), "s".into()]))
}

fn setup_enter(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let cell = cell_name(rng.below(4) as u8 + 2, rng.range(3, 12) as u32);
    let value = rng.range(10, 999).to_string();
    let mut p = Params::default();
    p.set("cell", cell.clone()).set("value", value.clone());
    (format!("In the spreadsheet, enter {value} in cell {cell}, then save the file."), p)
}

fn check_enter(w: &World, p: &Params) -> bool {
    saved_value(w, p.get("cell")) == p.get("value")
}

fn plan_enter(w: &World, p: &Params) -> Move {
    in_sheet(w).or_else(|| put(w, p.get("cell"), p.get("value"))).unwrap_or_else(|| save(w))
}

fn setup_fill(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let col = char::from(b'E' + rng.below(3) as u8);
    let start = rng.range(2, 8) as u32;
    let values: Vec<String> = (0..3).map(|_| rng.range(1, 99).to_string()).collect();
    let mut p = Params::default();
    p.set("col", col.to_string()).set("start", start.to_string()).set("values", values.join(","));
    (format!("Enter {}, {} and {} in cells {col}{start}, {col}{} and {col}{}, then save the file.", values[0], values[1], values[2], start + 1, start + 2), p)
}

fn fill_targets(p: &Params) -> Vec<(String, String)> {
    let start = p.num("start") as u32;
    p.get("values").split(',').enumerate().map(|(i, v)| (format!("{}{}", p.get("col"), start + i as u32), v.to_string())).collect()
}

fn check_fill(w: &World, p: &Params) -> bool {
    fill_targets(p).iter().all(|(c, v)| saved_value(w, c) == *v)
}

fn plan_fill(w: &World, p: &Params) -> Move {
    if let Some(m) = in_sheet(w) {
        return m;
    }
    for (cell, value) in fill_targets(p) {
        let id = format!("cell.{cell}");
        if w.field(&id) == value {
            continue;
        }
        // After Enter the next cell is already focused and ready: just type.
        if w.focus.as_deref() == Some(id.as_str()) {
            return fill(w, &id, &value).unwrap_or_else(|| save(w));
        }
        return put(w, &cell, &value).unwrap_or_else(|| save(w));
    }
    save(w)
}

/// After typing into a cell, press Enter before moving on (so the next cell is readied).
fn plan_fill_with_enter(w: &World, p: &Params) -> Move {
    let targets = fill_targets(p);
    if let Some(focus) = w.focus.clone() {
        let done_here = targets.iter().position(|(c, v)| format!("cell.{c}") == focus && w.field(&focus) == *v);
        if let Some(i) = done_here {
            if i + 1 < targets.len() && w.field(&format!("cell.{}", targets[i + 1].0)) != targets[i + 1].1 {
                return keys(w, &["enter"], "press Enter to move to the next cell")
                    .also(Accept::Enter)
                    .also(Accept::Press { widget: format!("cell.{}", targets[i + 1].0), kind: PressKind::Click });
            }
        }
    }
    plan_fill(w, p)
}

fn setup_sum(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let col = ["B", "C"][rng.below(2)];
    let mut p = Params::default();
    p.set("col", col);
    (format!("Put the total of {col}2:{col}6 in cell {col}7 using a SUM formula, then save the file."), p)
}

fn check_sum(w: &World, p: &Params) -> bool {
    let Some(saved) = &w.data.sheet.saved else { return false };
    let col = p.get("col");
    let raw = saved.cells.get(&format!("{col}7")).cloned().unwrap_or_default();
    let want: f64 = (2..=6).filter_map(|r| saved.cells.get(&format!("{col}{r}")).and_then(|v| v.parse::<f64>().ok())).sum();
    raw.starts_with('=') && evaluate(&saved.cells, &raw, 0).is_some_and(|v| (v - want).abs() < 1e-9)
}

fn plan_sum(w: &World, p: &Params) -> Move {
    let col = p.get("col");
    let formula = format!("=SUM({col}2:{col}6)");
    in_sheet(w).or_else(|| put(w, &format!("{col}7"), &formula)).unwrap_or_else(|| save(w))
}

fn setup_bold(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let last = ["C", "D"][rng.below(2)];
    let mut p = Params::default();
    p.set("last", last);
    (format!("Make the header cells A1 to {last}1 bold, then save the file."), p)
}

fn bold_targets(p: &Params) -> BTreeSet<String> {
    cells_in("A1", &format!("{}1", p.get("last"))).into_iter().collect()
}

fn check_bold(w: &World, p: &Params) -> bool {
    w.data.sheet.saved.as_ref().is_some_and(|s| s.bold == bold_targets(p))
}

fn plan_bold(w: &World, p: &Params) -> Move {
    if let Some(m) = in_sheet(w) {
        return m;
    }
    let want = bold_targets(p);
    if w.data.sheet.bold == want {
        return save(w);
    }
    let end = format!("{}1", p.get("last"));
    let d = &w.data.sheet;
    if d.range == Some(("A1".into(), end.clone())) {
        return tap(w, "sheet.bold", "click Bold").also(Accept::Keys(vec!["ctrl".into(), "b".into()]));
    }
    if !w.data.sheet.bold.is_empty() && w.data.sheet.bold.is_subset(&want) && d.range.is_none() {
        // Some header cells are bold already (clicked one by one): bold the rest singly.
        if let Some(cell) = want.iter().find(|c| !w.data.sheet.bold.contains(*c)) {
            if d.selected.as_deref() == Some(cell.as_str()) {
                return tap(w, "sheet.bold", "click Bold");
            }
            return tap(w, &format!("cell.{cell}"), "select the next header cell");
        }
    }
    if !w.data.sheet.bold.is_subset(&want) {
        let wrong = w.data.sheet.bold.difference(&want).next().cloned().unwrap_or_default();
        if d.selected.as_deref() == Some(wrong.as_str()) && d.range.is_none() {
            return tap(w, "sheet.bold", "un-bold the cell made bold by mistake");
        }
        return tap(w, &format!("cell.{wrong}"), "select the cell made bold by mistake");
    }
    drag(w, "cell.A1", &format!("cell.{end}"), "drag across the header cells to select them").unwrap_or_else(|| back(w, "grid not shown"))
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "sheet.enter_value",
            app: AppId::Sheet,
            title: "In the spreadsheet, enter {value} in cell {cell}, then save the file.",
            budget: 8,
            setup: setup_enter,
            plan: plan_enter,
            check: check_enter,
        },
        TaskTemplate {
            id: "sheet.fill_column",
            app: AppId::Sheet,
            title: "Enter {a}, {b} and {c} in three cells of a column, then save the file.",
            budget: 13,
            setup: setup_fill,
            plan: plan_fill_with_enter,
            check: check_fill,
        },
        TaskTemplate {
            id: "sheet.sum",
            app: AppId::Sheet,
            title: "Put the total of {col}2:{col}6 in cell {col}7 using a SUM formula, then save the file.",
            budget: 8,
            setup: setup_sum,
            plan: plan_sum,
            check: check_sum,
        },
        TaskTemplate {
            id: "sheet.bold_header",
            app: AppId::Sheet,
            title: "Make the header cells A1 to {last}1 bold, then save the file.",
            budget: 10,
            setup: setup_bold,
            plan: plan_bold,
            check: check_bold,
        },
    ]
}
