//! Messages (phone): conversations, a chat screen with an input box, a new-conversation screen with
//! recipient suggestions, long-press selection to delete, and an overflow menu.

use harness::rng::Rng;
use harness::Rect;

use super::{app_bar, bar_action, clear_field, form_field, pools};
use crate::sim::expert::{back, fill, open, press, tap, Move, PressKind};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, Dialog, DialogEffect, DialogKind, Screen, World};

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Message {
    pub from_me: bool,
    pub text: String,
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Thread {
    pub id: u32,
    pub contact: String,
    pub messages: Vec<Message>,
    pub unread: bool,
}

#[derive(Debug, Clone, Default)]
pub(crate) struct MessagesData {
    pub threads: Vec<Thread>,
    /// People one can start a conversation with.
    pub people: Vec<String>,
    /// The thread selected by a long press.
    pub selected: Option<u32>,
    /// The recipient chosen on the new-conversation screen.
    pub recipient: Option<String>,
    pub next_id: u32,
}

impl MessagesData {
    pub(crate) fn fingerprint(&self) -> String {
        let t: Vec<String> = self.threads.iter().map(|t| format!("{}:{}:{}:{}", t.id, t.contact, t.messages.len(), t.unread)).collect();
        format!("{}|{:?}|{:?}", t.join(";"), self.selected, self.recipient)
    }

    pub(crate) fn thread_with(&self, contact: &str) -> Option<&Thread> {
        self.threads.iter().find(|t| t.contact == contact)
    }
}

fn suggestions(w: &World) -> Vec<String> {
    let typed = w.field("new.to").trim().to_lowercase();
    if typed.is_empty() || w.data.messages.recipient.is_some() {
        return vec![];
    }
    w.data.messages.people.iter().filter(|p| p.to_lowercase().contains(&typed)).take(5).cloned().collect()
}

pub(crate) fn view(w: &World, v: &mut ViewBuilder, s: &Screen) {
    let c = w.layout().content;
    let width = v.width();
    let d = &w.data.messages;
    match s {
        Screen::Threads => {
            match d.selected {
                Some(_) => {
                    let right = app_bar(w, v, "1 selected", false);
                    bar_action(w, v, right, "threads.delete", "Delete conversation", "✖", "delete_selected");
                }
                None => {
                    let right = app_bar(w, v, "Messages", false);
                    bar_action(w, v, right, "threads.menu", "More options", "⋮", "menu");
                }
            }
            let row_h = v.u(76.0);
            v.begin_scroll("threads.list", c, d.threads.len() as i32 * row_h + v.u(96.0), w.scroll_of("threads.list"));
            for (i, t) in d.threads.iter().enumerate() {
                let last = t.messages.last().map(|m| if m.from_me { format!("You: {}", m.text) } else { m.text.clone() }).unwrap_or_default();
                v.widget(format!("thread.{}", t.id), Role::ListItem, t.contact.clone(), Rect::from_xywh(0, i as i32 * row_h, width, row_h))
                    .detail(last)
                    .tone(if t.unread { Tone::Accent } else { Tone::Normal })
                    .selected(d.selected == Some(t.id))
                    .click(format!("open:{}", t.id))
                    .long_press(format!("select:{}", t.id));
            }
            v.end_scroll();
            let s = v.u(56.0);
            v.widget("threads.new", Role::Fab, "Start chat", Rect::from_xywh(width - v.u(16.0) - s, c.bottom - v.u(16.0) - s, s, s)).detail("✎").click("new");
        }
        Screen::Thread(id) => {
            let Some(t) = d.threads.iter().find(|t| t.id == *id) else { return };
            app_bar(w, v, &t.contact, true);
            let input_h = v.u(56.0);
            let msgs = Rect { bottom: c.bottom - input_h - v.u(16.0), ..c };
            let bubble_h = v.u(48.0);
            let gap = v.u(10.0);
            let shown: Vec<&Message> = t.messages.iter().rev().take(((msgs.height()) / (bubble_h + gap)) as usize).collect();
            let mut y = msgs.bottom - bubble_h - gap;
            for (i, m) in shown.iter().enumerate() {
                let bw = ((m.text.chars().count() as i32 + 4) * v.u(9.0)).min(width - v.u(96.0));
                let x = if m.from_me { width - bw - v.u(16.0) } else { v.u(16.0) };
                v.widget(format!("bubble.{i}"), Role::Bubble, m.text.clone(), Rect::from_xywh(x, y, bw, bubble_h)).tone(if m.from_me {
                    Tone::Primary
                } else {
                    Tone::Normal
                });
                y -= bubble_h + gap;
            }
            let send = v.u(56.0);
            form_field(w, v, "thread.input", "Text message", Rect::from_xywh(v.u(12.0), c.bottom - input_h - v.u(8.0), width - send - v.u(32.0), input_h));
            v.widget("thread.send", Role::IconButton, "Send", Rect::from_xywh(width - send - v.u(12.0), c.bottom - input_h - v.u(8.0), send, input_h))
                .detail("➤")
                .click("send")
                .tone(Tone::Accent)
                .enabled(!w.field("thread.input").trim().is_empty());
        }
        Screen::NewMessage => {
            app_bar(w, v, "New conversation", true);
            let pad = v.u(16.0);
            let fh = v.u(56.0);
            let mut y = c.top + v.u(16.0);
            match &d.recipient {
                None => {
                    form_field(w, v, "new.to", "Type a name", Rect::from_xywh(pad, y, width - 2 * pad, fh));
                    y += fh + v.u(8.0);
                    let row_h = v.u(64.0);
                    for (i, person) in suggestions(w).iter().enumerate() {
                        v.widget(format!("suggest.{i}"), Role::ListItem, person.clone(), Rect::from_xywh(0, y + i as i32 * row_h, width, row_h))
                            .detail("Mobile")
                            .click(format!("to:{person}"));
                    }
                }
                Some(person) => {
                    v.widget("new.recipient", Role::Chip, format!("To: {person}"), Rect::from_xywh(pad, y, v.u(220.0), v.u(40.0))).selected(true).click("noop");
                    let send = v.u(56.0);
                    form_field(w, v, "new.body", "Text message", Rect::from_xywh(pad, c.bottom - fh - v.u(8.0), width - send - 3 * pad, fh));
                    v.widget("new.send", Role::IconButton, "Send", Rect::from_xywh(width - send - pad, c.bottom - fh - v.u(8.0), send, fh))
                        .detail("➤")
                        .click("send_new")
                        .tone(Tone::Accent)
                        .enabled(!w.field("new.body").trim().is_empty());
                }
            }
        }
        _ => {}
    }
}

pub(crate) fn input_changed(_w: &mut World, _field: &str) {}

pub(crate) fn update(w: &mut World, msg: &str) {
    if clear_field(w, msg) {
        return;
    }
    if let Some(id) = msg.strip_prefix("open:").and_then(|x| x.parse::<u32>().ok()) {
        if w.data.messages.selected.is_some() {
            // In selection mode a tap changes the selection.
            w.data.messages.selected = Some(id);
            return;
        }
        if let Some(t) = w.data.messages.threads.iter_mut().find(|t| t.id == id) {
            t.unread = false;
        }
        w.set_field("thread.input", "");
        w.navigate(Screen::Thread(id));
        return;
    }
    if let Some(id) = msg.strip_prefix("select:").and_then(|x| x.parse::<u32>().ok()) {
        w.data.messages.selected = Some(id);
        return;
    }
    if let Some(person) = msg.strip_prefix("to:") {
        w.data.messages.recipient = Some(person.to_string());
        w.set_field("new.body", "");
        w.focus = None;
        return;
    }
    match msg {
        "new" => {
            w.data.messages.recipient = None;
            w.set_field("new.to", "");
            w.navigate(Screen::NewMessage);
        }
        "menu" => {
            let at = (w.size.width as i32 - 600, w.layout().bar.top + 40);
            w.open_dialog(Dialog {
                kind: DialogKind::Menu { at },
                ..Dialog::app("menu", "", "")
                    .button("read", "Mark all as read", Tone::Normal, DialogEffect::Msg("mark_all_read".into()))
                    .button("archived", "Archived", Tone::Normal, DialogEffect::Close)
                    .button("settings", "Settings", Tone::Normal, DialogEffect::Close)
            });
        }
        "mark_all_read" => {
            for t in &mut w.data.messages.threads {
                t.unread = false;
            }
            w.toast("All conversations marked as read");
        }
        "delete_selected" => {
            w.open_dialog(Dialog::app("confirm_delete", "Delete 1 conversation?", "").button("cancel", "Cancel", Tone::Accent, DialogEffect::Close).button(
                "delete",
                "Delete",
                Tone::Danger,
                DialogEffect::Msg("delete_confirm".into()),
            ));
        }
        "delete_confirm" => {
            if let Some(id) = w.data.messages.selected.take() {
                w.data.messages.threads.retain(|t| t.id != id);
                w.toast("Conversation deleted");
            }
        }
        "send" => {
            let text = w.field("thread.input").trim().to_string();
            if let (Screen::Thread(id), false) = (w.screen().clone(), text.is_empty()) {
                if let Some(t) = w.data.messages.threads.iter_mut().find(|t| t.id == id) {
                    t.messages.push(Message { from_me: true, text });
                }
                w.set_field("thread.input", "");
            }
        }
        "send_new" => {
            let text = w.field("new.body").trim().to_string();
            let Some(person) = w.data.messages.recipient.clone() else { return };
            if text.is_empty() {
                return;
            }
            let d = &mut w.data.messages;
            let id = match d.threads.iter_mut().find(|t| t.contact == person) {
                Some(t) => {
                    t.messages.push(Message { from_me: true, text });
                    t.id
                }
                None => {
                    d.next_id += 1;
                    let id = d.next_id;
                    d.threads.insert(0, Thread { id, contact: person, messages: vec![Message { from_me: true, text }], unread: false });
                    id
                }
            };
            w.set_field("new.body", "");
            w.replace_screen(Screen::Thread(id));
        }
        _ => {}
    }
}

// ---------------------------------------------------------------------------------------------
// Tasks

fn populate(w: &mut World, rng: &mut Rng) {
    let d = &mut w.data.messages;
    let mut people: Vec<String> = Vec::new();
    while people.len() < 14 {
        let name = format!("{} {}", rng.pick(pools::FIRST).copied().unwrap_or("Alex"), rng.pick(pools::LAST).copied().unwrap_or("Smith"));
        if !people.iter().any(|p| p.split(' ').next() == name.split(' ').next()) {
            people.push(name);
        }
    }
    let n_threads = rng.range(8, 11) as usize;
    for person in people.iter().take(n_threads) {
        d.next_id += 1;
        let mut messages = vec![];
        for k in 0..rng.range(1, 4) {
            let word = rng.pick(pools::WORDS).copied().unwrap_or("hi");
            messages.push(Message { from_me: k % 2 == 1, text: format!("About the {word}?") });
        }
        d.threads.push(Thread { id: d.next_id, contact: person.clone(), messages, unread: rng.chance(0.4) });
    }
    d.people = people;
}

fn to_thread(w: &World, contact: &str) -> Move {
    match w.screen() {
        Screen::Home => open(w, AppId::Messages),
        Screen::Threads => match w.data.messages.thread_with(contact) {
            Some(t) => tap(w, &format!("thread.{}", t.id), "open the conversation"),
            None => back(w, "the conversation is missing"),
        },
        _ => back(w, "not the conversation the task is about; go back"),
    }
}

fn reply_text(rng: &mut Rng) -> String {
    let options = ["On my way", "See you at 7", "Sounds good", "Running late", "Call me later", "Thanks!"];
    rng.pick(&options).copied().unwrap_or("OK").to_string()
}

fn setup_reply(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let d = &w.data.messages;
    let t = &d.threads[rng.below(d.threads.len())];
    let text = reply_text(rng);
    let mut p = Params::default();
    p.set("contact", t.contact.clone()).set("text", text.clone());
    (format!("Reply \"{text}\" to {}.", t.contact), p)
}

fn last_sent_is(w: &World, contact: &str, text: &str) -> bool {
    w.data.messages.thread_with(contact).and_then(|t| t.messages.last()).is_some_and(|m| m.from_me && m.text == text)
}

fn check_reply(w: &World, p: &Params) -> bool {
    last_sent_is(w, p.get("contact"), p.get("text"))
}

fn plan_reply(w: &World, p: &Params) -> Move {
    match w.screen() {
        Screen::Thread(id) if w.data.messages.thread_with(p.get("contact")).is_some_and(|t| t.id == *id) => {
            fill(w, "thread.input", p.get("text")).unwrap_or_else(|| tap(w, "thread.send", "send the reply"))
        }
        _ => to_thread(w, p.get("contact")),
    }
}

fn setup_new(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let d = &w.data.messages;
    let without: Vec<&String> = d.people.iter().filter(|p| d.thread_with(p).is_none()).collect();
    let person = without.get(rng.below(without.len())).map(|s| s.to_string()).unwrap_or_default();
    let text = reply_text(rng);
    let mut p = Params::default();
    p.set("contact", person.clone()).set("text", text.clone());
    (format!("Send a new message to {person} saying \"{text}\"."), p)
}

fn plan_new(w: &World, p: &Params) -> Move {
    let person = p.get("contact");
    match w.screen() {
        Screen::Home => open(w, AppId::Messages),
        Screen::Threads => tap(w, "threads.new", "start a new conversation"),
        Screen::NewMessage => match &w.data.messages.recipient {
            None => {
                let first = person.split(' ').next().unwrap_or(person);
                if let Some(m) = fill(w, "new.to", first) {
                    return m;
                }
                match suggestions(w).iter().position(|s| s == person) {
                    Some(i) => tap(w, &format!("suggest.{i}"), "pick the recipient from the suggestions"),
                    None => back(w, "the recipient is not suggested"),
                }
            }
            Some(r) if r == person => fill(w, "new.body", p.get("text")).unwrap_or_else(|| tap(w, "new.send", "send the message")),
            Some(_) => back(w, "wrong recipient; start over"),
        },
        _ => back(w, "not the new-conversation screen; go back"),
    }
}

fn setup_delete(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let d = &w.data.messages;
    let t = &d.threads[rng.below(d.threads.len())];
    let mut p = Params::default();
    p.set("contact", t.contact.clone()).set("count", d.threads.len().to_string());
    (format!("Delete the conversation with {}.", t.contact), p)
}

fn check_delete(w: &World, p: &Params) -> bool {
    w.data.messages.thread_with(p.get("contact")).is_none() && w.data.messages.threads.len() as i64 == p.num("count") - 1
}

fn plan_delete(w: &World, p: &Params) -> Move {
    let d = &w.data.messages;
    let target = d.thread_with(p.get("contact")).map(|t| t.id);
    if let Some(dlg) = &w.dialog {
        if dlg.id == "confirm_delete" {
            return if d.selected == target {
                tap(w, "confirm_delete.delete", "confirm the deletion")
            } else {
                tap(w, "confirm_delete.cancel", "the wrong conversation is selected: cancel")
            };
        }
    }
    match w.screen() {
        Screen::Home => open(w, AppId::Messages),
        Screen::Threads => match (d.selected, target) {
            (Some(s), Some(t)) if s == t => tap(w, "threads.delete", "delete the selected conversation"),
            (Some(_), Some(t)) => tap(w, &format!("thread.{t}"), "select the right conversation instead"),
            (None, Some(t)) => press(w, &format!("thread.{t}"), PressKind::Long, "long-press the conversation to select it")
                .unwrap_or_else(|| back(w, "conversation not shown")),
            _ => back(w, "the conversation is missing"),
        },
        _ => back(w, "not the conversation list; go back"),
    }
}

fn setup_mark_read(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    if let Some(t) = w.data.messages.threads.first_mut() {
        t.unread = true;
    }
    ("Mark all conversations in Messages as read.".into(), Params::default())
}

fn check_mark_read(w: &World, _p: &Params) -> bool {
    w.data.messages.threads.iter().all(|t| !t.unread)
}

fn plan_mark_read(w: &World, _p: &Params) -> Move {
    if let Some(dlg) = &w.dialog {
        if dlg.id == "menu" {
            return tap(w, "menu.read", "choose Mark all as read");
        }
    }
    match w.screen() {
        Screen::Home => open(w, AppId::Messages),
        Screen::Threads if w.data.messages.selected.is_some() => back(w, "leave selection mode"),
        Screen::Threads => tap(w, "threads.menu", "open the overflow menu"),
        _ => back(w, "not the conversation list; go back"),
    }
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "messages.reply",
            app: AppId::Messages,
            title: "Reply \"{text}\" to {contact}.",
            budget: 11,
            setup: setup_reply,
            plan: plan_reply,
            check: check_reply,
        },
        TaskTemplate {
            id: "messages.new",
            app: AppId::Messages,
            title: "Send a new message to {contact} saying \"{text}\".",
            budget: 15,
            setup: setup_new,
            plan: plan_new,
            check: check_reply,
        },
        TaskTemplate {
            id: "messages.delete_thread",
            app: AppId::Messages,
            title: "Delete the conversation with {contact}.",
            budget: 10,
            setup: setup_delete,
            plan: plan_delete,
            check: check_delete,
        },
        TaskTemplate {
            id: "messages.mark_all_read",
            app: AppId::Messages,
            title: "Mark all conversations in Messages as read.",
            budget: 8,
            setup: setup_mark_read,
            plan: plan_mark_read,
            check: check_mark_read,
        },
    ]
}
