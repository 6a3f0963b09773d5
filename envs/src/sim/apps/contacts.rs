//! Contacts (phone): an alphabetical list, a detail page with a small favourite star, an edit form
//! whose fields need a tap before typing and a clear button to replace their text.

use harness::rng::Rng;
use harness::Rect;

use super::{app_bar, bar_action, clear_field, form_field, phone_number, pools};
use crate::sim::expert::{back, fill, open, tap, Move};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, Dialog, DialogEffect, Screen, World};

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Contact {
    pub id: u32,
    pub first: String,
    pub last: String,
    pub phone: String,
    pub email: String,
    pub favorite: bool,
}

impl Contact {
    pub(crate) fn name(&self) -> String {
        format!("{} {}", self.first, self.last).trim().to_string()
    }
}

#[derive(Debug, Clone, Default)]
pub(crate) struct ContactsData {
    pub contacts: Vec<Contact>,
    pub next_id: u32,
}

impl ContactsData {
    pub(crate) fn fingerprint(&self) -> String {
        self.contacts.iter().map(|c| format!("{}:{}:{}:{}:{}", c.id, c.name(), c.phone, c.email, c.favorite)).collect::<Vec<_>>().join(";")
    }

    fn sorted(&self) -> Vec<&Contact> {
        let mut v: Vec<&Contact> = self.contacts.iter().collect();
        v.sort_by_key(|c| c.name().to_lowercase());
        v
    }

    pub(crate) fn get(&self, id: u32) -> Option<&Contact> {
        self.contacts.iter().find(|c| c.id == id)
    }

    /// Fill the address book with `n` people of distinct names.
    pub(crate) fn populate(&mut self, rng: &mut Rng, n: usize) {
        let mut names = Vec::new();
        while names.len() < n {
            let f = rng.pick(pools::FIRST).copied().unwrap_or("Alex");
            let l = rng.pick(pools::LAST).copied().unwrap_or("Smith");
            if !names.iter().any(|(a, _): &(&str, &str)| *a == f) {
                names.push((f, l));
            }
        }
        for (f, l) in names {
            self.next_id += 1;
            let email = if rng.chance(0.5) { format!("{}.{}@example.com", f.to_lowercase(), l.to_lowercase()) } else { String::new() };
            self.contacts.push(Contact { id: self.next_id, first: f.into(), last: l.into(), phone: phone_number(rng), email, favorite: rng.chance(0.2) });
        }
    }
}

fn digits(s: &str) -> String {
    s.chars().filter(char::is_ascii_digit).collect()
}

pub(crate) fn view(w: &World, v: &mut ViewBuilder, s: &Screen) {
    let c = w.layout().content;
    let width = v.width();
    let d = &w.data.contacts;
    match s {
        Screen::ContactsList => {
            app_bar(w, v, "Contacts", false);
            let row_h = v.u(72.0);
            let rows = d.sorted();
            v.begin_scroll("contacts.list", c, rows.len() as i32 * row_h + v.u(96.0), w.scroll_of("contacts.list"));
            for (i, ct) in rows.iter().enumerate() {
                let detail = if ct.favorite { format!("★ {}", ct.phone) } else { ct.phone.clone() };
                v.widget(format!("contact.{}", ct.id), Role::ListItem, ct.name(), Rect::from_xywh(0, i as i32 * row_h, width, row_h))
                    .detail(detail)
                    .click(format!("open:{}", ct.id));
            }
            v.end_scroll();
            let s = v.u(56.0);
            v.widget("contacts.add", Role::Fab, "Create contact", Rect::from_xywh(width - v.u(16.0) - s, c.bottom - v.u(16.0) - s, s, s)).click("add");
        }
        Screen::ContactDetail(id) => {
            let right = app_bar(w, v, "", true);
            let Some(ct) = d.get(*id) else {
                v.widget("contact.missing", Role::Text, "This contact no longer exists", Rect::from_xywh(v.u(24.0), c.top + v.u(24.0), width, v.u(40.0)));
                return;
            };
            let right = bar_action(w, v, right, "contact.edit", "Edit contact", "✎", "edit");
            bar_action(
                w,
                v,
                right - v.u(4.0),
                "contact.favorite",
                if ct.favorite { "Remove from favorites" } else { "Add to favorites" },
                if ct.favorite { "★" } else { "☆" },
                "fav",
            );
            let av = v.u(112.0);
            v.widget("contact.avatar", Role::Image, ct.first.chars().take(1).collect::<String>(), Rect::from_xywh((width - av) / 2, c.top + v.u(24.0), av, av));
            let name_font = v.font_px(26.0);
            v.widget("contact.name", Role::Title, ct.name(), Rect::from_xywh(v.u(24.0), c.top + v.u(148.0), width - v.u(48.0), v.u(44.0))).font(name_font);
            let row_h = v.u(72.0);
            let top = c.top + v.u(208.0);
            v.widget("contact.phone", Role::ListItem, ct.phone.clone(), Rect::from_xywh(0, top, width, row_h)).detail("Mobile").click("noop");
            let email = if ct.email.is_empty() { "No email address".to_string() } else { ct.email.clone() };
            v.widget("contact.email", Role::ListItem, email, Rect::from_xywh(0, top + row_h, width, row_h)).detail("Email");
            v.widget("contact.delete", Role::Button, "Delete contact", Rect::from_xywh(v.u(24.0), top + 2 * row_h + v.u(32.0), width - v.u(48.0), v.u(48.0)))
                .tone(Tone::Danger)
                .click("delete");
        }
        Screen::ContactEdit(id) => {
            app_bar(w, v, if id.is_some() { "Edit contact" } else { "Create contact" }, true);
            let bar = w.layout().bar;
            let bw = v.u(88.0);
            v.widget("edit.save", Role::Button, "Save", Rect::from_xywh(bar.right - bw - v.u(12.0), bar.top + v.u(10.0), bw, bar.height() - v.u(20.0)))
                .click("save");
            let fh = v.u(56.0);
            let gap = v.u(20.0);
            let mut y = c.top + v.u(24.0);
            for (fid, label) in [("edit.first", "First name"), ("edit.last", "Last name"), ("edit.phone", "Phone"), ("edit.email", "Email")] {
                v.widget(format!("{fid}.label"), Role::Text, label, Rect::from_xywh(v.u(24.0), y, width - v.u(48.0), v.u(24.0))).tone(Tone::Muted).sp(13.0);
                y += v.u(26.0);
                form_field(w, v, fid, label, Rect::from_xywh(v.u(24.0), y, width - v.u(48.0), fh));
                y += fh + gap;
            }
        }
        _ => {}
    }
}

pub(crate) fn update(w: &mut World, msg: &str) {
    if clear_field(w, msg) {
        return;
    }
    let current = match w.screen() {
        Screen::ContactDetail(id) => Some(*id),
        Screen::ContactEdit(id) => *id,
        _ => None,
    };
    if let Some(id) = msg.strip_prefix("open:").and_then(|x| x.parse().ok()) {
        w.navigate(Screen::ContactDetail(id));
        return;
    }
    match msg {
        "add" => {
            for f in ["edit.first", "edit.last", "edit.phone", "edit.email"] {
                w.set_field(f, "");
            }
            w.navigate(Screen::ContactEdit(None));
        }
        "fav" => {
            if let Some(ct) = current.and_then(|id| w.data.contacts.contacts.iter_mut().find(|c| c.id == id)) {
                ct.favorite = !ct.favorite;
                let t = if ct.favorite { "Added to favorites" } else { "Removed from favorites" };
                w.toast(t);
            }
        }
        "edit" => {
            if let Some(ct) = current.and_then(|id| w.data.contacts.get(id)).cloned() {
                w.set_field("edit.first", &ct.first);
                w.set_field("edit.last", &ct.last);
                w.set_field("edit.phone", &ct.phone);
                w.set_field("edit.email", &ct.email);
                w.navigate(Screen::ContactEdit(Some(ct.id)));
            }
        }
        "delete" => {
            let name = current.and_then(|id| w.data.contacts.get(id)).map(Contact::name).unwrap_or_default();
            w.open_dialog(
                Dialog::app("confirm_delete", "Delete this contact?", &format!("{name} will be removed from this phone."))
                    .button("cancel", "Cancel", Tone::Accent, DialogEffect::Close)
                    .button("delete", "Delete", Tone::Danger, DialogEffect::Msg("delete_confirm".into())),
            );
        }
        "delete_confirm" => {
            if let Some(id) = current {
                w.data.contacts.contacts.retain(|c| c.id != id);
                w.stack.pop();
                w.toast("Contact deleted");
            }
        }
        "save" => {
            let (first, last) = (w.field("edit.first").trim().to_string(), w.field("edit.last").trim().to_string());
            if first.is_empty() && last.is_empty() {
                w.toast("Enter a name");
                return;
            }
            let (phone, email) = (w.field("edit.phone").trim().to_string(), w.field("edit.email").trim().to_string());
            let d = &mut w.data.contacts;
            match current {
                Some(id) => {
                    if let Some(ct) = d.contacts.iter_mut().find(|c| c.id == id) {
                        ct.first = first;
                        ct.last = last;
                        ct.phone = phone;
                        ct.email = email;
                    }
                    w.stack.pop();
                }
                None => {
                    d.next_id += 1;
                    let id = d.next_id;
                    d.contacts.push(Contact { id, first, last, phone, email, favorite: false });
                    w.replace_screen(Screen::ContactDetail(id));
                }
            }
            w.focus = None;
            w.toast("Contact saved");
        }
        _ => {}
    }
}

// ---------------------------------------------------------------------------------------------
// Tasks

/// Navigate to the detail page of contact `target` from wherever the expert is.
fn to_contact(w: &World, target: u32) -> Move {
    match w.screen() {
        Screen::Home => open(w, AppId::Contacts),
        Screen::ContactsList => tap(w, &format!("contact.{target}"), "open the contact"),
        _ => back(w, "this is not the contact the task is about; go back"),
    }
}

fn fresh_person(w: &World, rng: &mut Rng) -> (String, String) {
    loop {
        let f = rng.pick(pools::FIRST).copied().unwrap_or("Alex");
        let l = rng.pick(pools::LAST).copied().unwrap_or("Smith");
        if !w.data.contacts.contacts.iter().any(|c| c.first == f) {
            return (f.to_string(), l.to_string());
        }
    }
}

fn setup_book(w: &mut World, rng: &mut Rng) -> u32 {
    let n = rng.range(14, 20) as usize;
    w.data.contacts.populate(rng, n);
    let i = rng.below(w.data.contacts.contacts.len());
    w.data.contacts.contacts[i].id
}

fn setup_add(w: &mut World, rng: &mut Rng) -> (String, Params) {
    setup_book(w, rng);
    let (f, l) = fresh_person(w, rng);
    let phone = phone_number(rng);
    let mut p = Params::default();
    p.set("first", f.clone()).set("last", l.clone()).set("phone", phone.clone());
    (format!("Add a new contact named {f} {l} with the phone number {phone}."), p)
}

fn check_add(w: &World, p: &Params) -> bool {
    w.data.contacts.contacts.iter().any(|c| c.first == p.get("first") && c.last == p.get("last") && digits(&c.phone) == digits(p.get("phone")))
}

fn plan_add(w: &World, p: &Params) -> Move {
    match w.screen() {
        Screen::Home => open(w, AppId::Contacts),
        Screen::ContactsList => tap(w, "contacts.add", "create a new contact"),
        Screen::ContactEdit(None) => fill(w, "edit.first", p.get("first"))
            .or_else(|| fill(w, "edit.last", p.get("last")))
            .or_else(|| fill(w, "edit.phone", p.get("phone")))
            .unwrap_or_else(|| tap(w, "edit.save", "save the contact")),
        _ => back(w, "not the contact form; go back"),
    }
}

fn setup_target(w: &mut World, rng: &mut Rng) -> Params {
    let id = setup_book(w, rng);
    let mut p = Params::default();
    p.set("target", id.to_string());
    if let Some(c) = w.data.contacts.get(id) {
        p.set("name", c.name());
    }
    p
}

fn setup_favorite(w: &mut World, rng: &mut Rng) -> (String, Params) {
    let p = setup_target(w, rng);
    let id = p.id("target");
    if let Some(c) = w.data.contacts.contacts.iter_mut().find(|c| c.id == id) {
        c.favorite = false;
    }
    (format!("Add {} to your favorite contacts.", p.get("name")), p)
}

fn check_favorite(w: &World, p: &Params) -> bool {
    w.data.contacts.get(p.id("target")).is_some_and(|c| c.favorite)
}

fn plan_favorite(w: &World, p: &Params) -> Move {
    match w.screen() {
        Screen::ContactDetail(id) if *id == p.id("target") => tap(w, "contact.favorite", "tap the star to add the contact to favorites"),
        _ => to_contact(w, p.id("target")),
    }
}

fn setup_edit_phone(w: &mut World, rng: &mut Rng) -> (String, Params) {
    let mut p = setup_target(w, rng);
    let phone = phone_number(rng);
    p.set("phone", phone.clone());
    (format!("Change {}'s phone number to {phone}.", p.get("name")), p)
}

fn check_edit_phone(w: &World, p: &Params) -> bool {
    w.data.contacts.get(p.id("target")).is_some_and(|c| digits(&c.phone) == digits(p.get("phone")))
}

fn plan_edit_phone(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    match w.screen() {
        Screen::ContactDetail(id) if *id == t => tap(w, "contact.edit", "edit the contact"),
        Screen::ContactEdit(Some(id)) if *id == t => fill(w, "edit.phone", p.get("phone")).unwrap_or_else(|| tap(w, "edit.save", "save the new number")),
        _ => to_contact(w, t),
    }
}

fn setup_add_email(w: &mut World, rng: &mut Rng) -> (String, Params) {
    let mut p = setup_target(w, rng);
    let id = p.id("target");
    let c = w.data.contacts.contacts.iter_mut().find(|c| c.id == id);
    let email = match c {
        Some(c) => {
            c.email.clear();
            format!("{}{}@mail.example.org", c.first.to_lowercase(), rng.range(1, 99))
        }
        None => "someone@mail.example.org".into(),
    };
    p.set("email", email.clone());
    (format!("Add the email address {email} to {}'s contact.", p.get("name")), p)
}

fn check_add_email(w: &World, p: &Params) -> bool {
    w.data.contacts.get(p.id("target")).is_some_and(|c| c.email.eq_ignore_ascii_case(p.get("email")))
}

fn plan_add_email(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    match w.screen() {
        Screen::ContactDetail(id) if *id == t => tap(w, "contact.edit", "edit the contact"),
        Screen::ContactEdit(Some(id)) if *id == t => fill(w, "edit.email", p.get("email")).unwrap_or_else(|| tap(w, "edit.save", "save the email address")),
        _ => to_contact(w, t),
    }
}

fn setup_delete(w: &mut World, rng: &mut Rng) -> (String, Params) {
    let mut p = setup_target(w, rng);
    p.set("count", w.data.contacts.contacts.len().to_string());
    (format!("Delete the contact {}.", p.get("name")), p)
}

fn check_delete(w: &World, p: &Params) -> bool {
    w.data.contacts.get(p.id("target")).is_none() && w.data.contacts.contacts.len() as i64 == p.num("count") - 1
}

fn plan_delete(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    if let Some(d) = &w.dialog {
        if d.id == "confirm_delete" {
            return match w.screen() {
                Screen::ContactDetail(id) if *id == t => tap(w, "confirm_delete.delete", "confirm the deletion"),
                _ => tap(w, "confirm_delete.cancel", "this would delete the wrong contact: cancel"),
            };
        }
    }
    match w.screen() {
        Screen::ContactDetail(id) if *id == t => tap(w, "contact.delete", "delete the contact"),
        _ => to_contact(w, t),
    }
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "contacts.add",
            app: AppId::Contacts,
            title: "Add a new contact named {first} {last} with the phone number {phone}.",
            budget: 16,
            setup: setup_add,
            plan: plan_add,
            check: check_add,
        },
        TaskTemplate {
            id: "contacts.favorite",
            app: AppId::Contacts,
            title: "Add {name} to your favorite contacts.",
            budget: 10,
            setup: setup_favorite,
            plan: plan_favorite,
            check: check_favorite,
        },
        TaskTemplate {
            id: "contacts.edit_phone",
            app: AppId::Contacts,
            title: "Change {name}'s phone number to {phone}.",
            budget: 14,
            setup: setup_edit_phone,
            plan: plan_edit_phone,
            check: check_edit_phone,
        },
        TaskTemplate {
            id: "contacts.add_email",
            app: AppId::Contacts,
            title: "Add the email address {email} to {name}'s contact.",
            budget: 14,
            setup: setup_add_email,
            plan: plan_add_email,
            check: check_add_email,
        },
        TaskTemplate {
            id: "contacts.delete",
            app: AppId::Contacts,
            title: "Delete the contact {name}.",
            budget: 11,
            setup: setup_delete,
            plan: plan_delete,
            check: check_delete,
        },
    ]
}
