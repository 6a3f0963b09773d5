//! Files (desktop): a sidebar of folders that accept drops, a details list with selection,
//! double-click to open, a right-click menu (rename, trash, restore), a New Folder dialog whose
//! field needs a click, and the Delete key.

use harness::rng::Rng;
use harness::Rect;

use super::title_bar;
use crate::sim::expert::{back, drag, fill, keys, press, tap, Accept, Move, PressKind};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, Dialog, DialogEffect, DialogKind, World};

pub(crate) const FOLDERS: &[&str] = &["Home", "Documents", "Downloads", "Pictures", "Music", "Trash"];

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct FileEntry {
    pub id: u32,
    pub name: String,
    pub folder: String,
    pub size: String,
    pub modified: String,
    pub is_dir: bool,
    pub trashed: bool,
}

#[derive(Debug, Clone)]
pub(crate) struct FilesData {
    pub entries: Vec<FileEntry>,
    pub current: String,
    pub selected: Option<u32>,
    pub next_id: u32,
    pub opened: Option<u32>,
}

impl Default for FilesData {
    fn default() -> Self {
        FilesData { entries: vec![], current: "Home".into(), selected: None, next_id: 0, opened: None }
    }
}

impl FilesData {
    pub(crate) fn fingerprint(&self) -> String {
        let e: Vec<String> = self.entries.iter().map(|e| format!("{}:{}:{}:{}", e.id, e.name, e.folder, e.trashed)).collect();
        format!("{}|{}|{:?}|{:?}", e.join(";"), self.current, self.selected, self.opened)
    }

    pub(crate) fn get(&self, id: u32) -> Option<&FileEntry> {
        self.entries.iter().find(|e| e.id == id)
    }

    /// The entries shown in the current folder: folders first, then by name.
    fn listing(&self) -> Vec<&FileEntry> {
        let mut v: Vec<&FileEntry> =
            self.entries.iter().filter(|e| if self.current == "Trash" { e.trashed } else { !e.trashed && e.folder == self.current }).collect();
        v.sort_by(|a, b| b.is_dir.cmp(&a.is_dir).then_with(|| a.name.to_lowercase().cmp(&b.name.to_lowercase())));
        v
    }
}

const ROW_H: i32 = 30;

pub(crate) fn view(w: &World, v: &mut ViewBuilder) {
    let c = w.layout().content;
    let d = &w.data.files;
    title_bar(w, v, &format!("{} – Files", d.current));
    let toolbar = Rect { bottom: c.top + 44, ..c };
    v.widget("files.toolbar", Role::Panel, "", toolbar);
    v.widget("files.new_folder", Role::Button, "New Folder", Rect::from_xywh(c.left + 232, c.top + 8, 110, 28)).click("new_folder").font(13);
    v.widget("files.trash", Role::IconButton, "Move to Trash", Rect::from_xywh(c.left + 350, c.top + 8, 28, 28))
        .detail("✖")
        .click("trash_selected")
        .enabled(d.selected.is_some() && d.current != "Trash")
        .font(14);
    v.widget(
        "files.path",
        Role::Text,
        format!("/home/user/{}", if d.current == "Home" { "" } else { &d.current }),
        Rect::from_xywh(c.left + 400, c.top + 8, 600, 28),
    )
    .tone(Tone::Muted)
    .font(13);
    // Sidebar.
    let side = Rect { top: toolbar.bottom, right: c.left + 220, ..c };
    v.widget("files.sidebar", Role::Panel, "", side).tone(Tone::Muted);
    for (i, f) in FOLDERS.iter().enumerate() {
        v.widget(format!("side.{f}"), Role::ListItem, *f, Rect::from_xywh(side.left, side.top + 8 + i as i32 * 34, 220, 32))
            .selected(d.current == *f)
            .click(format!("cd:{f}"))
            .drop_target(format!("folder:{f}"))
            .font(14);
    }
    // Column headers and rows.
    let list_left = side.right;
    let header = Rect::from_xywh(list_left, toolbar.bottom, c.right - list_left, 30);
    v.widget("files.col.name", Role::HeaderCell, "Name", Rect { right: c.right - 360, ..header }).font(13);
    v.widget("files.col.size", Role::HeaderCell, "Size", Rect { left: c.right - 360, right: c.right - 200, ..header }).font(13);
    v.widget("files.col.modified", Role::HeaderCell, "Modified", Rect { left: c.right - 200, ..header }).font(13);
    let list = Rect { left: list_left, top: header.bottom, ..c };
    let rows = d.listing();
    v.begin_scroll("files.list", list, rows.len() as i32 * ROW_H + 8, w.scroll_of("files.list"));
    for (i, e) in rows.iter().enumerate() {
        let y = i as i32 * ROW_H;
        let icon = if e.is_dir { "▸ " } else { "" };
        v.widget(format!("file.{}", e.id), Role::ListItem, format!("{icon}{}", e.name), Rect::from_xywh(list.left, y, list.width(), ROW_H))
            .selected(d.selected == Some(e.id))
            .click(format!("select:{}", e.id))
            .double_click(format!("open:{}", e.id))
            .right_click(format!("ctx:{}", e.id))
            .drag(format!("file:{}", e.id))
            .font(13);
        v.widget(format!("file.{}.size", e.id), Role::Text, e.size.clone(), Rect::from_xywh(c.right - 352, y, 150, ROW_H)).tone(Tone::Muted).font(13);
        v.widget(format!("file.{}.modified", e.id), Role::Text, e.modified.clone(), Rect::from_xywh(c.right - 192, y, 190, ROW_H)).tone(Tone::Muted).font(13);
    }
    if rows.is_empty() {
        v.widget("files.empty", Role::Text, "Folder is empty", Rect::from_xywh(list.left + 20, 20, 300, 30)).tone(Tone::Muted);
    }
    v.end_scroll();
}

fn open_menu(w: &mut World, id: u32) {
    let at = (w.cursor.x as i32, w.cursor.y as i32);
    let trashed = w.data.files.get(id).is_some_and(|e| e.trashed);
    let d = Dialog { kind: DialogKind::Menu { at }, ..Dialog::app("ctx", "", "") };
    let d = if trashed {
        d.button("restore", "Restore From Trash", Tone::Normal, DialogEffect::Msg(format!("restore:{id}"))).button(
            "purge",
            "Delete Permanently",
            Tone::Danger,
            DialogEffect::Msg(format!("purge:{id}")),
        )
    } else {
        d.button("open", "Open", Tone::Normal, DialogEffect::Msg(format!("open:{id}")))
            .button("rename", "Rename…", Tone::Normal, DialogEffect::Msg(format!("rename:{id}")))
            .button("copy", "Copy", Tone::Normal, DialogEffect::Close)
            .button("trash", "Move to Trash", Tone::Normal, DialogEffect::Msg(format!("trash:{id}")))
    };
    w.open_dialog(d);
}

fn trash(w: &mut World, id: u32) {
    if let Some(e) = w.data.files.entries.iter_mut().find(|e| e.id == id) {
        e.trashed = true;
        let t = format!("“{}” moved to Trash", e.name);
        w.data.files.selected = None;
        w.toast(&t);
    }
}

pub(crate) fn update(w: &mut World, msg: &str) {
    let (verb, arg) = msg.split_once(':').unwrap_or((msg, ""));
    let id: u32 = arg.parse().unwrap_or(u32::MAX);
    match verb {
        "cd" => {
            w.data.files.current = arg.to_string();
            w.data.files.selected = None;
            w.scroll.insert("files.list".into(), 0);
        }
        "select" => w.data.files.selected = Some(id),
        "open" => {
            let entry = w.data.files.get(id).cloned();
            match entry {
                Some(e) if e.is_dir => {
                    w.toast(&format!("“{}” is a folder", e.name));
                }
                Some(e) => {
                    w.data.files.opened = Some(id);
                    w.toast(&format!("Opened “{}”", e.name));
                }
                None => {}
            }
        }
        "ctx" => {
            w.data.files.selected = Some(id);
            open_menu(w, id);
        }
        "trash" => trash(w, id),
        "trash_selected" => {
            if let Some(s) = w.data.files.selected {
                trash(w, s);
            }
        }
        "restore" => {
            if let Some(e) = w.data.files.entries.iter_mut().find(|e| e.id == id) {
                e.trashed = false;
                let t = format!("“{}” restored to {}", e.name, e.folder);
                w.toast(&t);
            }
        }
        "purge" => w.data.files.entries.retain(|e| e.id != id),
        "rename" => {
            let name = w.data.files.get(id).map(|e| e.name.clone()).unwrap_or_default();
            w.set_field("rename.name", &name);
            w.open_dialog(
                Dialog::app("rename", "Rename", "").with_field("rename.name", "Name").button("cancel", "Cancel", Tone::Normal, DialogEffect::Close).button(
                    "rename",
                    "Rename",
                    Tone::Primary,
                    DialogEffect::Msg(format!("rename_ok:{id}")),
                ),
            );
            // The field opens focused with its text selected, as in GNOME Files.
            w.focus_field("rename.name", true);
        }
        "rename_ok" => {
            let name = w.field("rename.name").trim().to_string();
            if !name.is_empty() {
                if let Some(e) = w.data.files.entries.iter_mut().find(|e| e.id == id) {
                    e.name = name;
                }
            }
            w.focus = None;
        }
        "new_folder" => {
            if w.data.files.current == "Trash" {
                return;
            }
            w.set_field("newfolder.name", "");
            w.open_dialog(
                Dialog::app("newfolder", "New Folder", "Folder name")
                    .with_field("newfolder.name", "Untitled Folder")
                    .button("cancel", "Cancel", Tone::Normal, DialogEffect::Close)
                    .button("create", "Create", Tone::Primary, DialogEffect::Msg("newfolder_ok".into())),
            );
        }
        "newfolder_ok" => {
            let name = w.field("newfolder.name").trim().to_string();
            let name = if name.is_empty() { "Untitled Folder".to_string() } else { name };
            let d = &mut w.data.files;
            d.next_id += 1;
            let folder = d.current.clone();
            d.entries.push(FileEntry { id: d.next_id, name, folder, size: "0 items".into(), modified: "Now".into(), is_dir: true, trashed: false });
            w.focus = None;
        }
        _ => {}
    }
}

pub(crate) fn key(w: &mut World, keys: &[String]) {
    let combo: Vec<&str> = keys.iter().map(String::as_str).collect();
    match combo.as_slice() {
        ["delete"] | ["del"] => {
            if let (Some(s), false) = (w.data.files.selected, w.data.files.current == "Trash") {
                trash(w, s);
            }
        }
        ["f2"] => {
            if let Some(s) = w.data.files.selected {
                update(w, &format!("rename:{s}"));
            }
        }
        ["ctrl", "shift", "n"] => update(w, "new_folder"),
        _ => {}
    }
}

pub(crate) fn dropped(w: &mut World, source: &str, target: Option<&str>) {
    let (Some(id), Some(folder)) = (source.strip_prefix("file:").and_then(|x| x.parse::<u32>().ok()), target.and_then(|t| t.strip_prefix("folder:"))) else {
        return;
    };
    if folder == "Trash" {
        return trash(w, id);
    }
    if let Some(e) = w.data.files.entries.iter_mut().find(|e| e.id == id) {
        if e.folder != folder || e.trashed {
            e.folder = folder.to_string();
            e.trashed = false;
            let t = format!("Moved “{}” to {folder}", e.name);
            w.toast(&t);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Tasks

const STEMS: &[&str] = &[
    "report", "invoice", "notes", "budget", "slides", "resume", "photo", "holiday", "contract", "draft", "summary", "recipe", "plan", "scan", "letter",
    "thesis", "poster", "receipt", "schedule", "minutes",
];
const EXTS: &[&str] = &["pdf", "docx", "xlsx", "png", "txt", "odt", "jpg", "zip"];

fn populate(w: &mut World, rng: &mut Rng) {
    let d = &mut w.data.files;
    for folder in ["Home", "Documents", "Downloads", "Pictures", "Music"] {
        let n = match folder {
            "Downloads" => rng.range(24, 40),
            "Documents" => rng.range(14, 30),
            _ => rng.range(4, 10),
        };
        for _ in 0..n {
            let name = format!(
                "{}_{}.{}",
                rng.pick(STEMS).copied().unwrap_or("file"),
                rng.range(1, 99),
                if folder == "Pictures" { "jpg" } else { rng.pick(EXTS).copied().unwrap_or("txt") }
            );
            if d.entries.iter().any(|e| e.name == name) {
                continue;
            }
            d.next_id += 1;
            let size = format!("{} kB", rng.range(2, 900));
            let modified = format!("{} Nov", rng.range(1, 28));
            d.entries.push(FileEntry { id: d.next_id, name, folder: folder.into(), size, modified, is_dir: false, trashed: false });
        }
    }
    for _ in 0..rng.range(2, 5) {
        let name = format!("old_{}_{}.txt", rng.pick(STEMS).copied().unwrap_or("file"), rng.range(1, 99));
        d.next_id += 1;
        d.entries.push(FileEntry {
            id: d.next_id,
            name,
            folder: "Documents".into(),
            size: "1 kB".into(),
            modified: "1 Jan".into(),
            is_dir: false,
            trashed: true,
        });
    }
}

fn pick_file(w: &World, rng: &mut Rng, folder: &str, trashed: bool) -> FileEntry {
    let candidates: Vec<&FileEntry> = w.data.files.entries.iter().filter(|e| e.trashed == trashed && (trashed || e.folder == folder) && !e.is_dir).collect();
    candidates[rng.below(candidates.len())].clone()
}

fn cd(w: &World, folder: &str) -> Option<Move> {
    if w.data.files.current == folder {
        None
    } else {
        Some(tap(w, &format!("side.{folder}"), &format!("open the {folder} folder")))
    }
}

fn in_files(w: &World) -> Option<Move> {
    if w.screen().app() == Some(AppId::Files) {
        None
    } else {
        Some(crate::sim::expert::open(w, AppId::Files).recovery())
    }
}

/// Close a dialog or menu the plan did not ask for.
fn stray_dialog(w: &World, allowed: &[&str]) -> Option<Move> {
    match &w.dialog {
        Some(d) if !allowed.contains(&d.id.as_str()) => Some(back(w, "close the dialog opened by mistake")),
        _ => None,
    }
}

fn setup_new_folder(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let names = ["Taxes 2026", "Project Apollo", "Receipts", "Travel plans", "Archive", "Invoices Q3", "Drafts"];
    let name = rng.pick(&names).copied().unwrap_or("New").to_string();
    let folder = ["Documents", "Downloads", "Pictures"][rng.below(3)];
    let mut p = Params::default();
    p.set("name", name.clone()).set("folder", folder);
    (format!("Create a new folder named \"{name}\" in {folder}."), p)
}

fn check_new_folder(w: &World, p: &Params) -> bool {
    w.data.files.entries.iter().any(|e| e.is_dir && !e.trashed && e.name == p.get("name") && e.folder == p.get("folder"))
}

fn plan_new_folder(w: &World, p: &Params) -> Move {
    if let Some(m) = in_files(w).or_else(|| stray_dialog(w, &["newfolder"])) {
        return m;
    }
    if w.dialog.as_ref().is_some_and(|d| d.id == "newfolder") {
        if w.data.files.current != p.get("folder") {
            return tap(w, "newfolder.cancel", "wrong folder: cancel");
        }
        return fill(w, "newfolder.name", p.get("name")).unwrap_or_else(|| tap(w, "newfolder.create", "create the folder"));
    }
    cd(w, p.get("folder")).unwrap_or_else(|| tap(w, "files.new_folder", "click New Folder"))
}

fn setup_rename(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let folder = ["Documents", "Downloads"][rng.below(2)];
    let f = pick_file(w, rng, folder, false);
    let ext = f.name.rsplit('.').next().unwrap_or("txt").to_string();
    let new = format!("{}_final.{ext}", rng.pick(STEMS).copied().unwrap_or("file"));
    let mut p = Params::default();
    p.set("target", f.id.to_string()).set("folder", folder).set("old", f.name.clone()).set("new", new.clone());
    (format!("Rename \"{}\" in {folder} to \"{new}\".", f.name), p)
}

fn check_rename(w: &World, p: &Params) -> bool {
    w.data.files.get(p.id("target")).is_some_and(|e| e.name == p.get("new") && !e.trashed) && w.dialog.is_none()
}

fn plan_rename(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    if let Some(m) = in_files(w).or_else(|| stray_dialog(w, &["rename", "ctx"])) {
        return m;
    }
    match &w.dialog {
        Some(d) if d.id == "rename" => {
            let renaming_target = d.buttons.iter().any(|b| b.effect == DialogEffect::Msg(format!("rename_ok:{t}")));
            if !renaming_target {
                return tap(w, "rename.cancel", "renaming the wrong file: cancel");
            }
            return fill(w, "rename.name", p.get("new")).unwrap_or_else(|| tap(w, "rename.rename", "confirm the new name").also(Accept::Enter));
        }
        Some(d) if d.id == "ctx" => {
            return if w.data.files.selected == Some(t) { tap(w, "ctx.rename", "choose Rename…") } else { back(w, "menu of the wrong file: close it") };
        }
        _ => {}
    }
    if let Some(m) = cd(w, p.get("folder")) {
        return m;
    }
    let id = format!("file.{t}");
    let m = press(w, &id, PressKind::Right, "right-click the file");
    match m {
        Some(m) if m.target.as_deref() == Some(id.as_str()) && w.data.files.selected == Some(t) => m.also(Accept::Keys(vec!["f2".into()])),
        Some(m) => m,
        None => back(w, "file not shown"),
    }
}

fn setup_trash(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let folder = ["Documents", "Downloads", "Pictures"][rng.below(3)];
    let f = pick_file(w, rng, folder, false);
    let mut p = Params::default();
    p.set("target", f.id.to_string()).set("folder", folder).set("trashed_before", trashed_ids(w));
    (format!("Move \"{}\" from {folder} to the Trash.", f.name), p)
}

fn trashed_ids(w: &World) -> String {
    w.data.files.entries.iter().filter(|e| e.trashed).map(|e| e.id.to_string()).collect::<Vec<_>>().join(",")
}

fn check_trash(w: &World, p: &Params) -> bool {
    let before: Vec<&str> = p.get("trashed_before").split(',').filter(|s| !s.is_empty()).collect();
    let t = p.get("target");
    w.data.files.entries.iter().all(|e| e.trashed == (e.id.to_string() == t || before.contains(&e.id.to_string().as_str())))
}

fn plan_trash(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    if let Some(m) = in_files(w) {
        return m;
    }
    // Undo a file trashed by mistake first.
    let before: Vec<String> = p.get("trashed_before").split(',').map(str::to_string).collect();
    if let Some(wrong) = w.data.files.entries.iter().find(|e| e.trashed && e.id != t && !before.contains(&e.id.to_string())) {
        if w.dialog.as_ref().is_some_and(|d| d.id == "ctx") && w.data.files.selected == Some(wrong.id) {
            return tap(w, "ctx.restore", "restore the file trashed by mistake");
        }
        if let Some(m) = stray_dialog(w, &[]) {
            return m;
        }
        if w.data.files.current != "Trash" {
            return tap(w, "side.Trash", "a file went to the Trash by mistake: open the Trash");
        }
        return press(w, &format!("file.{}", wrong.id), PressKind::Right, "right-click the file trashed by mistake").unwrap_or_else(|| back(w, "not shown"));
    }
    if let Some(m) = stray_dialog(w, &[]).or_else(|| cd(w, p.get("folder"))) {
        return m;
    }
    if w.data.files.selected == Some(t) {
        return keys(w, &["delete"], "press Delete to move the selected file to the Trash")
            .also(Accept::Press { widget: "files.trash".into(), kind: PressKind::Click });
    }
    tap(w, &format!("file.{t}"), "select the file")
}

fn setup_restore(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let f = pick_file(w, rng, "", true);
    let mut p = Params::default();
    p.set("target", f.id.to_string()).set("folder", f.folder.clone());
    (format!("Restore \"{}\" from the Trash.", f.name), p)
}

fn check_restore(w: &World, p: &Params) -> bool {
    w.data.files.get(p.id("target")).is_some_and(|e| !e.trashed && e.folder == p.get("folder"))
}

fn plan_restore(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    if let Some(m) = in_files(w).or_else(|| stray_dialog(w, &["ctx"])) {
        return m;
    }
    if w.dialog.as_ref().is_some_and(|d| d.id == "ctx") {
        return if w.data.files.selected == Some(t) { tap(w, "ctx.restore", "choose Restore From Trash") } else { back(w, "menu of the wrong file: close it") };
    }
    cd(w, "Trash").unwrap_or_else(|| press(w, &format!("file.{t}"), PressKind::Right, "right-click the file").unwrap_or_else(|| back(w, "not shown")))
}

fn setup_move(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let f = pick_file(w, rng, "Downloads", false);
    let dest = ["Documents", "Pictures", "Music"][rng.below(3)];
    let mut p = Params::default();
    p.set("target", f.id.to_string()).set("dest", dest);
    (format!("Drag \"{}\" from Downloads into the {dest} folder.", f.name), p)
}

fn check_move(w: &World, p: &Params) -> bool {
    w.data.files.get(p.id("target")).is_some_and(|e| !e.trashed && e.folder == p.get("dest"))
}

fn plan_move(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    if let Some(m) = in_files(w).or_else(|| stray_dialog(w, &[])) {
        return m;
    }
    let Some(e) = w.data.files.get(t) else { return back(w, "file missing") };
    if w.data.files.current != e.folder {
        return tap(w, &format!("side.{}", e.folder), "open the folder holding the file");
    }
    drag(w, &format!("file.{t}"), &format!("side.{}", p.get("dest")), "drag the file onto the destination folder").unwrap_or_else(|| back(w, "not shown"))
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "files.new_folder",
            app: AppId::Files,
            title: "Create a new folder named \"{name}\" in {folder}.",
            budget: 11,
            setup: setup_new_folder,
            plan: plan_new_folder,
            check: check_new_folder,
        },
        TaskTemplate {
            id: "files.rename",
            app: AppId::Files,
            title: "Rename \"{old}\" in {folder} to \"{new}\".",
            budget: 11,
            setup: setup_rename,
            plan: plan_rename,
            check: check_rename,
        },
        TaskTemplate {
            id: "files.trash",
            app: AppId::Files,
            title: "Move \"{file}\" from {folder} to the Trash.",
            budget: 9,
            setup: setup_trash,
            plan: plan_trash,
            check: check_trash,
        },
        TaskTemplate {
            id: "files.restore",
            app: AppId::Files,
            title: "Restore \"{file}\" from the Trash.",
            budget: 8,
            setup: setup_restore,
            plan: plan_restore,
            check: check_restore,
        },
        TaskTemplate {
            id: "files.move_drag",
            app: AppId::Files,
            title: "Drag \"{file}\" from Downloads into the {folder} folder.",
            budget: 10,
            setup: setup_move,
            plan: plan_move,
            check: check_move,
        },
    ]
}
