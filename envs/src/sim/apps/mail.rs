//! Mail (desktop): folders, a message list with small star toggles beside each row, a reading pane
//! with adjacent action buttons, and a compose window whose fields need a click before typing.

use harness::rng::Rng;
use harness::Rect;

use super::{pools, title_bar};
use crate::sim::expert::{back, fill, tap, Move};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, Screen, World};

pub(crate) const FOLDERS: &[&str] = &["Inbox", "Starred", "Sent", "Archive", "Trash"];

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Mail {
    pub id: u32,
    pub from: String,
    pub from_addr: String,
    pub to: String,
    pub subject: String,
    pub body: String,
    pub folder: String,
    pub starred: bool,
    pub read: bool,
}

#[derive(Debug, Clone)]
pub(crate) struct MailData {
    pub mails: Vec<Mail>,
    pub folder: String,
    pub selected: Option<u32>,
    pub next_id: u32,
}

impl Default for MailData {
    fn default() -> Self {
        MailData { mails: vec![], folder: "Inbox".into(), selected: None, next_id: 0 }
    }
}

impl MailData {
    pub(crate) fn fingerprint(&self) -> String {
        let m: Vec<String> = self.mails.iter().map(|m| format!("{}:{}:{}:{}", m.id, m.folder, m.starred, m.read)).collect();
        format!("{}|{}|{:?}", m.join(";"), self.folder, self.selected)
    }

    pub(crate) fn get(&self, id: u32) -> Option<&Mail> {
        self.mails.iter().find(|m| m.id == id)
    }

    fn listing(&self) -> Vec<&Mail> {
        self.mails
            .iter()
            .filter(|m| match self.folder.as_str() {
                "Starred" => m.starred && m.folder != "Trash",
                f => m.folder == f,
            })
            .collect()
    }
}

const ROW_H: i32 = 56;

pub(crate) fn view(w: &World, v: &mut ViewBuilder, s: &Screen) {
    let c = w.layout().content;
    let d = &w.data.mail;
    if s == &Screen::MailCompose {
        title_bar(w, v, "New Message – Mail");
        let pad = 24;
        let mut y = c.top + 20;
        for (id, label) in [("compose.to", "To"), ("compose.subject", "Subject")] {
            v.widget(format!("{id}.label"), Role::Text, label, Rect::from_xywh(c.left + pad, y, 80, 36)).tone(Tone::Muted);
            let focused = w.focus.as_deref() == Some(id);
            v.field(id, w.field(id), label, Rect::from_xywh(c.left + pad + 90, y, c.width() - 2 * pad - 90, 36), focused);
            y += 48;
        }
        let focused = w.focus.as_deref() == Some("compose.body");
        v.field("compose.body", w.field("compose.body"), "Write your message", Rect::from_xywh(c.left + pad, y, c.width() - 2 * pad, 420), focused);
        y += 440;
        v.widget("compose.send", Role::Button, "Send", Rect::from_xywh(c.left + pad, y, 100, 36)).tone(Tone::Primary).click("send");
        v.widget("compose.discard", Role::Button, "Discard", Rect::from_xywh(c.left + pad + 112, y, 100, 36)).click("discard");
        return;
    }
    title_bar(w, v, &format!("{} – Mail", d.folder));
    let side = Rect { right: c.left + 200, ..c };
    v.widget("mail.sidebar", Role::Panel, "", side).tone(Tone::Muted);
    v.widget("mail.compose", Role::Button, "Compose", Rect::from_xywh(side.left + 16, side.top + 16, 168, 40)).tone(Tone::Primary).click("compose");
    for (i, f) in FOLDERS.iter().enumerate() {
        let unread = d.mails.iter().filter(|m| m.folder == *f && !m.read).count();
        let label = if unread > 0 && *f == "Inbox" { format!("{f} ({unread})") } else { f.to_string() };
        v.widget(format!("mail.folder.{f}"), Role::ListItem, label, Rect::from_xywh(side.left, side.top + 72 + i as i32 * 36, 200, 34))
            .selected(d.folder == *f)
            .click(format!("folder:{f}"))
            .font(14);
    }
    let list = Rect { left: side.right, right: side.right + 560, ..c };
    let rows = d.listing();
    v.begin_scroll("mail.list", list, rows.len() as i32 * ROW_H + 4, w.scroll_of("mail.list"));
    for (i, m) in rows.iter().enumerate() {
        let y = i as i32 * ROW_H;
        v.widget(format!("mail.{}", m.id), Role::ListItem, m.from.clone(), Rect::from_xywh(list.left + 36, y, list.width() - 36, ROW_H))
            .detail(m.subject.clone())
            .tone(if m.read { Tone::Normal } else { Tone::Accent })
            .selected(d.selected == Some(m.id))
            .click(format!("select:{}", m.id))
            .font(14);
        v.widget(format!("mail.{}.star", m.id), Role::IconButton, if m.starred { "Unstar" } else { "Star" }, Rect::from_xywh(list.left + 6, y + 16, 24, 24))
            .detail(if m.starred { "★" } else { "☆" })
            .tone(if m.starred { Tone::Accent } else { Tone::Muted })
            .click(format!("star:{}", m.id))
            .font(16);
    }
    if rows.is_empty() {
        v.widget("mail.empty", Role::Text, "No messages", Rect::from_xywh(list.left + 20, 20, 300, 30)).tone(Tone::Muted);
    }
    v.end_scroll();
    let pane = Rect { left: list.right + 1, ..c };
    v.widget("mail.pane", Role::Panel, "", pane);
    if let Some(m) = d.selected.and_then(|id| d.get(id)) {
        let mut x = pane.left + 20;
        let last = if m.folder == "Inbox" { ("mail.unread", "Mark unread", "unread") } else { ("mail.to_inbox", "Move to Inbox", "to_inbox") };
        for (id, label, msg) in [("mail.reply", "Reply", "reply"), ("mail.archive", "Archive", "archive"), ("mail.delete", "Delete", "delete"), last] {
            let bw = if id == "mail.unread" || id == "mail.to_inbox" { 112 } else { 72 };
            v.widget(id, Role::Button, label, Rect::from_xywh(x, pane.top + 12, bw, 28)).click(msg).font(13);
            x += bw + 4;
        }
        v.widget("mail.subject", Role::Title, m.subject.clone(), Rect::from_xywh(pane.left + 20, pane.top + 56, pane.width() - 40, 32)).font(20);
        v.widget("mail.from", Role::Text, format!("{} <{}>", m.from, m.from_addr), Rect::from_xywh(pane.left + 20, pane.top + 92, pane.width() - 40, 24))
            .tone(Tone::Muted)
            .font(13);
        for (i, line) in m.body.split('\n').enumerate() {
            v.widget(format!("mail.body{i}"), Role::Text, line, Rect::from_xywh(pane.left + 20, pane.top + 132 + i as i32 * 24, pane.width() - 40, 24))
                .font(14);
        }
    } else {
        v.widget("mail.hint", Role::Text, "Select a message to read it", Rect::from_xywh(pane.left + 20, pane.top + 20, 400, 30)).tone(Tone::Muted);
    }
}

pub(crate) fn update(w: &mut World, msg: &str) {
    let (verb, arg) = msg.split_once(':').unwrap_or((msg, ""));
    let id: u32 = arg.parse().unwrap_or(u32::MAX);
    let selected = w.data.mail.selected;
    match verb {
        "folder" => {
            w.data.mail.folder = arg.to_string();
            w.data.mail.selected = None;
            w.scroll.insert("mail.list".into(), 0);
        }
        "select" => {
            w.data.mail.selected = Some(id);
            if let Some(m) = w.data.mail.mails.iter_mut().find(|m| m.id == id) {
                m.read = true;
            }
        }
        "star" => {
            if let Some(m) = w.data.mail.mails.iter_mut().find(|m| m.id == id) {
                m.starred = !m.starred;
            }
        }
        "archive" | "delete" => {
            if let Some(m) = selected.and_then(|s| w.data.mail.mails.iter_mut().find(|m| m.id == s)) {
                m.folder = if verb == "archive" { "Archive".into() } else { "Trash".into() };
                w.data.mail.selected = None;
                w.toast(if verb == "archive" { "Conversation archived" } else { "Conversation moved to Trash" });
            }
        }
        "to_inbox" => {
            if let Some(m) = selected.and_then(|s| w.data.mail.mails.iter_mut().find(|m| m.id == s)) {
                m.folder = "Inbox".into();
                w.data.mail.selected = None;
                w.toast("Moved to Inbox");
            }
        }
        "unread" => {
            if let Some(m) = selected.and_then(|s| w.data.mail.mails.iter_mut().find(|m| m.id == s)) {
                m.read = false;
            }
        }
        "compose" => {
            for f in ["compose.to", "compose.subject", "compose.body"] {
                w.set_field(f, "");
            }
            w.navigate(Screen::MailCompose);
        }
        "reply" => {
            if let Some(m) = selected.and_then(|s| w.data.mail.get(s)).cloned() {
                w.set_field("compose.to", &m.from_addr);
                w.set_field("compose.subject", &format!("Re: {}", m.subject));
                w.set_field("compose.body", "");
                w.navigate(Screen::MailCompose);
            }
        }
        "send" => {
            let to = w.field("compose.to").trim().to_string();
            if !to.contains('@') {
                w.toast("Enter a valid recipient");
                return;
            }
            let d = &mut w.data.mail;
            d.next_id += 1;
            let mail = Mail {
                id: d.next_id,
                from: "Me".into(),
                from_addr: "me@example.com".into(),
                to,
                subject: w.fields.get("compose.subject").cloned().unwrap_or_default().trim().to_string(),
                body: w.fields.get("compose.body").cloned().unwrap_or_default().trim().to_string(),
                folder: "Sent".into(),
                starred: false,
                read: true,
            };
            w.data.mail.mails.push(mail);
            w.stack.pop();
            w.focus = None;
            w.toast("Message sent");
        }
        "discard" => {
            w.stack.pop();
            w.focus = None;
        }
        _ => {}
    }
}

pub(crate) fn key(w: &mut World, keys: &[String]) {
    let combo: Vec<&str> = keys.iter().map(String::as_str).collect();
    match combo.as_slice() {
        ["delete"] | ["del"] => update(w, "delete"),
        ["e"] => update(w, "archive"),
        ["escape"] if w.screen() == &Screen::MailCompose => update(w, "discard"),
        _ => {}
    }
}

// ---------------------------------------------------------------------------------------------
// Tasks

const SUBJECTS: &[&str] = &[
    "Quarterly numbers",
    "Lunch on Friday?",
    "Your invoice",
    "Team offsite",
    "Flight confirmation",
    "Password reset",
    "Weekly update",
    "Contract draft",
    "Welcome aboard",
    "Re: budget",
    "Photos from the trip",
    "Meeting notes",
    "Shipping notice",
    "Book club",
    "Conference talk",
    "Library reminder",
    "Job application",
    "Rent receipt",
];

fn person(rng: &mut Rng) -> (String, String) {
    let f = rng.pick(pools::FIRST).copied().unwrap_or("Alex");
    let l = rng.pick(pools::LAST).copied().unwrap_or("Smith");
    (format!("{f} {l}"), format!("{}.{}@example.com", f.to_lowercase(), l.to_lowercase()))
}

fn populate(w: &mut World, rng: &mut Rng, n: usize) {
    let d = &mut w.data.mail;
    let mut used: Vec<String> = vec![];
    while d.mails.len() < n {
        let (from, addr) = person(rng);
        let subject = rng.pick(SUBJECTS).copied().unwrap_or("Hello").to_string();
        if used.contains(&format!("{from}{subject}")) || used.iter().filter(|u| u.starts_with(&from)).count() > 0 && rng.chance(0.7) {
            continue;
        }
        used.push(format!("{from}{subject}"));
        d.next_id += 1;
        let body = format!("Hi,\n\nA quick note about {}.\n\nBest,\n{}", subject.to_lowercase(), from.split(' ').next().unwrap_or(""));
        d.mails.push(Mail {
            id: d.next_id,
            from,
            from_addr: addr,
            to: "me@example.com".into(),
            subject,
            body,
            folder: if rng.chance(0.85) { "Inbox".into() } else { "Archive".into() },
            starred: rng.chance(0.2),
            read: rng.chance(0.6),
        });
    }
}

fn in_mail(w: &World) -> Option<Move> {
    match w.screen() {
        Screen::Mail => None,
        Screen::MailCompose => Some(tap(w, "compose.discard", "this compose window is not needed: discard it").recovery()),
        _ => Some(crate::sim::expert::open(w, AppId::Mail).recovery()),
    }
}

fn to_folder(w: &World, folder: &str) -> Option<Move> {
    (w.data.mail.folder != folder).then(|| tap(w, &format!("mail.folder.{folder}"), &format!("open {folder}")))
}

fn inbox_target(w: &World, rng: &mut Rng, lower_half: bool) -> Mail {
    let inbox: Vec<&Mail> = w.data.mail.mails.iter().filter(|m| m.folder == "Inbox").collect();
    // Rows past the 18th are below the fold of the 1008-pixel list: the task needs a scroll.
    let from = if lower_half { 19.min(inbox.len().saturating_sub(1)) } else { 0 };
    inbox[from + rng.below(inbox.len() - from)].clone()
}

fn setup_compose(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng, 14);
    let (_, addr) = person(rng);
    let subj = ["Dinner plans", "Meeting tomorrow", "Your order", "Holiday photos", "Project update"][rng.below(5)];
    let body = ["See you at 7.", "Please review the attached draft.", "Thanks for your help!", "Can we move it to Monday?"][rng.below(4)];
    let mut p = Params::default();
    p.set("to", addr.clone()).set("subject", subj).set("body", body);
    (format!("Send an email to {addr} with the subject \"{subj}\" and the text \"{body}\"."), p)
}

fn sent(w: &World, to: &str, subject: &str, body: &str) -> bool {
    w.data.mail.mails.iter().any(|m| m.folder == "Sent" && m.to.eq_ignore_ascii_case(to) && m.subject == subject && m.body == body)
}

fn check_compose(w: &World, p: &Params) -> bool {
    sent(w, p.get("to"), p.get("subject"), p.get("body"))
}

fn plan_compose(w: &World, p: &Params) -> Move {
    match w.screen() {
        Screen::Mail => tap(w, "mail.compose", "open a new message"),
        Screen::MailCompose => fill(w, "compose.to", p.get("to"))
            .or_else(|| fill(w, "compose.subject", p.get("subject")))
            .or_else(|| fill(w, "compose.body", p.get("body")))
            .unwrap_or_else(|| tap(w, "compose.send", "send the message")),
        _ => crate::sim::expert::open(w, AppId::Mail).recovery(),
    }
}

fn stars(w: &World) -> String {
    w.data.mail.mails.iter().map(|m| format!("{}={}", m.id, u8::from(m.starred))).collect::<Vec<_>>().join(",")
}

fn star_diff(w: &World, p: &Params) -> Option<u32> {
    let t = p.id("target");
    for kv in p.get("stars").split(',') {
        let Some((id, s)) = kv.split_once('=') else { continue };
        let id: u32 = id.parse().unwrap_or(0);
        let want = if id == t { true } else { s == "1" };
        if w.data.mail.get(id).is_some_and(|m| m.starred != want) {
            return Some(id);
        }
    }
    None
}

fn setup_star(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng, 34);
    let m = inbox_target(w, rng, true);
    if let Some(x) = w.data.mail.mails.iter_mut().find(|x| x.id == m.id) {
        x.starred = false;
    }
    let mut p = Params::default();
    p.set("target", m.id.to_string()).set("stars", stars(w));
    (format!("Star the email from {} with the subject \"{}\".", m.from, m.subject), p)
}

fn check_star(w: &World, p: &Params) -> bool {
    star_diff(w, p).is_none()
}

fn plan_star(w: &World, p: &Params) -> Move {
    if let Some(m) = in_mail(w).or_else(|| to_folder(w, "Inbox")) {
        return m;
    }
    match star_diff(w, p) {
        Some(id) if id == p.id("target") => tap(w, &format!("mail.{id}.star"), "click the star beside the email"),
        Some(id) => tap(w, &format!("mail.{id}.star"), "undo the star changed by mistake"),
        None => back(w, "nothing to do"),
    }
}

fn folders(w: &World) -> String {
    w.data.mail.mails.iter().map(|m| format!("{}={}", m.id, m.folder)).collect::<Vec<_>>().join(",")
}

/// The first mail whose folder differs from what the task wants.
fn folder_diff(w: &World, p: &Params, want: &dyn Fn(&Mail, &str) -> String) -> Option<(u32, String)> {
    for kv in p.get("folders").split(',') {
        let Some((id, f)) = kv.split_once('=') else { continue };
        let id: u32 = id.parse().unwrap_or(0);
        if let Some(m) = w.data.mail.get(id) {
            let target = want(m, f);
            if m.folder != target {
                return Some((id, target));
            }
        }
    }
    None
}

/// Move mail `id` (currently misplaced) to where it belongs.
fn fix_folder(w: &World, id: u32, target: &str) -> Move {
    let Some(m) = w.data.mail.get(id) else { return back(w, "missing") };
    let shown_in = m.folder.clone();
    if let Some(mv) = to_folder(w, &shown_in) {
        return mv;
    }
    if w.data.mail.selected != Some(id) {
        return tap(w, &format!("mail.{id}"), "open the email");
    }
    match target {
        "Archive" => tap(w, "mail.archive", "archive it"),
        "Trash" => tap(w, "mail.delete", "delete it"),
        _ => tap(w, "mail.to_inbox", "move the email filed by mistake back to the Inbox"),
    }
}

fn setup_archive(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng, 16);
    let m = inbox_target(w, rng, false);
    let mut p = Params::default();
    p.set("target", m.id.to_string()).set("folders", folders(w));
    (format!("Archive the email from {} about \"{}\".", m.from, m.subject), p)
}

fn archive_want(p: &Params) -> impl Fn(&Mail, &str) -> String + '_ {
    move |m: &Mail, f: &str| if m.id == p.id("target") { "Archive".to_string() } else { f.to_string() }
}

fn check_archive(w: &World, p: &Params) -> bool {
    folder_diff(w, p, &archive_want(p)).is_none()
}

fn plan_archive(w: &World, p: &Params) -> Move {
    if let Some(m) = in_mail(w) {
        return m;
    }
    match folder_diff(w, p, &archive_want(p)) {
        Some((id, target)) => fix_folder(w, id, &target),
        None => back(w, "nothing to do"),
    }
}

fn setup_reply(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng, 14);
    let m = inbox_target(w, rng, false);
    let text = ["Thanks, sounds good.", "I will be there.", "Got it, thank you!", "Let me check and get back to you."][rng.below(4)];
    let mut p = Params::default();
    p.set("target", m.id.to_string()).set("to", m.from_addr.clone()).set("subject", format!("Re: {}", m.subject)).set("body", text);
    (format!("Reply to {}'s email \"{}\" with \"{text}\".", m.from, m.subject), p)
}

fn plan_reply(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    match w.screen() {
        Screen::MailCompose => {
            if w.field("compose.subject") != p.get("subject") {
                return tap(w, "compose.discard", "this is not the reply: discard it").recovery();
            }
            fill(w, "compose.body", p.get("body")).unwrap_or_else(|| tap(w, "compose.send", "send the reply"))
        }
        Screen::Mail => {
            if let Some(m) = to_folder(w, "Inbox") {
                return m;
            }
            if w.data.mail.selected == Some(t) {
                tap(w, "mail.reply", "click Reply")
            } else {
                tap(w, &format!("mail.{t}"), "open the email")
            }
        }
        _ => crate::sim::expert::open(w, AppId::Mail).recovery(),
    }
}

fn check_reply(w: &World, p: &Params) -> bool {
    sent(w, p.get("to"), p.get("subject"), p.get("body"))
}

fn setup_delete_from(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng, 14);
    let (from, addr) = loop {
        let c = person(rng);
        if !w.data.mail.mails.iter().any(|m| m.from == c.0) {
            break c;
        }
    };
    for _ in 0..2 {
        let d = &mut w.data.mail;
        d.next_id += 1;
        let pos = rng.below(d.mails.len() + 1);
        let subject = rng.pick(SUBJECTS).copied().unwrap_or("Hello").to_string();
        d.mails.insert(
            pos,
            Mail {
                id: d.next_id,
                from: from.clone(),
                from_addr: addr.clone(),
                to: "me@example.com".into(),
                subject,
                body: "Limited offer!".into(),
                folder: "Inbox".into(),
                starred: false,
                read: false,
            },
        );
    }
    let mut p = Params::default();
    p.set("from", from.clone()).set("folders", folders(w));
    (format!("Delete every email from {from} in the Inbox."), p)
}

fn delete_want(p: &Params) -> impl Fn(&Mail, &str) -> String + '_ {
    move |m: &Mail, f: &str| if m.from == p.get("from") && f == "Inbox" { "Trash".to_string() } else { f.to_string() }
}

fn check_delete_from(w: &World, p: &Params) -> bool {
    folder_diff(w, p, &delete_want(p)).is_none()
}

fn plan_delete_from(w: &World, p: &Params) -> Move {
    if let Some(m) = in_mail(w) {
        return m;
    }
    match folder_diff(w, p, &delete_want(p)) {
        Some((id, target)) => fix_folder(w, id, &target),
        None => back(w, "nothing to do"),
    }
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "mail.compose",
            app: AppId::Mail,
            title: "Send an email to {address} with the subject \"{subject}\" and the text \"{body}\".",
            budget: 14,
            setup: setup_compose,
            plan: plan_compose,
            check: check_compose,
        },
        TaskTemplate {
            id: "mail.star",
            app: AppId::Mail,
            title: "Star the email from {sender} with the subject \"{subject}\".",
            budget: 8,
            setup: setup_star,
            plan: plan_star,
            check: check_star,
        },
        TaskTemplate {
            id: "mail.archive",
            app: AppId::Mail,
            title: "Archive the email from {sender} about \"{subject}\".",
            budget: 8,
            setup: setup_archive,
            plan: plan_archive,
            check: check_archive,
        },
        TaskTemplate {
            id: "mail.reply",
            app: AppId::Mail,
            title: "Reply to {sender}'s email \"{subject}\" with \"{text}\".",
            budget: 11,
            setup: setup_reply,
            plan: plan_reply,
            check: check_reply,
        },
        TaskTemplate {
            id: "mail.delete_from",
            app: AppId::Mail,
            title: "Delete every email from {sender} in the Inbox.",
            budget: 11,
            setup: setup_delete_from,
            plan: plan_delete_from,
            check: check_delete_from,
        },
    ]
}
