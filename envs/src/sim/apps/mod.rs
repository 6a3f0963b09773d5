//! The simulator's apps and the helpers their screens share.
//!
//! Phone: Contacts, Messages, Settings, Clock. Desktop: Files, Mail, Sheets. Web: Shop, Fly
//! (travel). Each app module owns its data, its screens (`view`), its messages (`update`) and its
//! task templates.

use harness::{Platform, Rect};

use super::ui::{Role, Tone, ViewBuilder};
use super::world::{AppId, Screen, World};

pub(crate) mod clock;
pub(crate) mod contacts;
pub(crate) mod files;
pub(crate) mod mail;
pub(crate) mod messages;
pub(crate) mod settings;
pub(crate) mod sheet;
pub(crate) mod shop;
pub(crate) mod travel;

/// Draw the current screen of an app.
pub(crate) fn view(w: &World, v: &mut ViewBuilder, s: &Screen) {
    match s.app() {
        Some(AppId::Contacts) => contacts::view(w, v, s),
        Some(AppId::Messages) => messages::view(w, v, s),
        Some(AppId::Settings) => settings::view(w, v, s),
        Some(AppId::Clock) => clock::view(w, v, s),
        Some(AppId::Files) => files::view(w, v),
        Some(AppId::Mail) => mail::view(w, v, s),
        Some(AppId::Sheet) => sheet::view(w, v),
        Some(AppId::Shop) => shop::view(w, v, s),
        Some(AppId::Travel) => travel::view(w, v, s),
        None => {}
    }
}

/// Route a message to the app of the current screen.
pub(crate) fn update(w: &mut World, msg: &str) {
    match w.screen().app() {
        Some(AppId::Contacts) => contacts::update(w, msg),
        Some(AppId::Messages) => messages::update(w, msg),
        Some(AppId::Settings) => settings::update(w, msg),
        Some(AppId::Clock) => clock::update(w, msg),
        Some(AppId::Files) => files::update(w, msg),
        Some(AppId::Mail) => mail::update(w, msg),
        Some(AppId::Sheet) => sheet::update(w, msg),
        Some(AppId::Shop) => shop::update(w, msg),
        Some(AppId::Travel) => travel::update(w, msg),
        None => {
            if let Some(slug) = msg.strip_prefix("launch:") {
                if let Some(app) = AppId::ALL.into_iter().find(|a| a.slug() == slug) {
                    w.open_app(app);
                }
            }
        }
    }
}

/// An app was opened from the launcher or the dock.
pub(crate) fn on_open(w: &mut World, app: AppId) {
    match app {
        AppId::Messages => w.data.messages.selected = None,
        AppId::Clock => w.data.clock.expanded = None,
        _ => {}
    }
}

/// The user went back to the previous screen.
pub(crate) fn on_back(w: &mut World) {
    if w.screen() == &Screen::Threads {
        w.data.messages.selected = None;
    }
}

/// A text field changed.
pub(crate) fn input_changed(w: &mut World, field: &str) {
    match w.screen().app() {
        Some(AppId::Travel) => travel::input_changed(w, field),
        Some(AppId::Messages) => messages::input_changed(w, field),
        _ => {}
    }
}

/// A key combination the generic handling did not use.
pub(crate) fn key(w: &mut World, keys: &[String]) {
    match w.screen().app() {
        Some(AppId::Files) => files::key(w, keys),
        Some(AppId::Sheet) => sheet::key(w, keys),
        Some(AppId::Mail) => mail::key(w, keys),
        _ => {}
    }
}

/// A drag of `source` ended on `target`.
pub(crate) fn dropped(w: &mut World, source: &str, target: Option<&str>) {
    match w.screen().app() {
        Some(AppId::Files) => files::dropped(w, source, target),
        Some(AppId::Sheet) => sheet::dropped(w, source, target),
        _ => {}
    }
}

/// A summary of app state, for "did that click change anything".
pub(crate) fn fingerprint(w: &World) -> String {
    let d = &w.data;
    format!(
        "{}|{}|{}|{}|{}|{}|{}|{}|{}",
        d.contacts.fingerprint(),
        d.messages.fingerprint(),
        d.settings.fingerprint(),
        d.clock.fingerprint(),
        d.files.fingerprint(),
        d.mail.fingerprint(),
        d.sheet.fingerprint(),
        d.shop.fingerprint(),
        d.travel.fingerprint()
    )
}

// ---------------------------------------------------------------------------------------------
// Screens of the device itself

/// The phone's home screen (app icons) or the empty desktop.
pub(crate) fn home_view(w: &World, v: &mut ViewBuilder) {
    let content = w.layout().content;
    match w.platform {
        Platform::Mobile => {
            let top = 84 + v.u(48.0);
            v.widget("home.search", Role::Text, "Google", Rect::from_xywh(v.u(24.0), top, v.width() - v.u(48.0), v.u(48.0))).tone(Tone::Muted);
            let apps: Vec<AppId> = AppId::ALL.into_iter().filter(|a| a.platform() == Platform::Mobile).collect();
            let cell_w = v.width() / 4;
            for (i, app) in apps.iter().enumerate() {
                let (col, row) = (i as i32 % 4, i as i32 / 4);
                let rect = Rect::from_xywh(col * cell_w + v.u(12.0), top + v.u(96.0) + row * v.u(110.0), cell_w - v.u(24.0), v.u(96.0));
                v.widget(format!("home.{}", app.slug()), Role::AppIcon, app.name(), rect).click(format!("launch:{}", app.slug())).sp(13.0);
            }
            // Dock of distractors: apps the tasks never need.
            for (i, name) in ["Phone", "Camera", "Photos", "Chrome"].iter().enumerate() {
                let rect = Rect::from_xywh(i as i32 * cell_w + v.u(12.0), content.bottom - v.u(120.0), cell_w - v.u(24.0), v.u(96.0));
                v.widget(format!("home.dock{i}"), Role::AppIcon, *name, rect).click("noop").sp(13.0);
            }
        }
        _ => {
            v.widget("desktop.bg", Role::Panel, "", content).tone(Tone::Dark);
            v.widget("desktop.hint", Role::Text, "No windows open", Rect::from_xywh(content.left + 40, content.top + 40, 400, 30)).tone(Tone::Muted);
        }
    }
}

/// An unexpected full screen with a small close button and a tempting call to action.
pub(crate) fn detour_view(w: &World, v: &mut ViewBuilder, title: &str, body: &str, cta: &str) {
    let c = w.layout().content;
    let top = match w.platform {
        Platform::Mobile => 84,
        _ => c.top,
    };
    let area = Rect { top, ..c };
    v.widget("detour", Role::Panel, "", area);
    let close = v.u(40.0);
    v.widget("detour.close", Role::IconButton, "Close", Rect::from_xywh(area.right - close - v.u(12.0), area.top + v.u(12.0), close, close))
        .detail("✕")
        .click("sys:detour:close")
        .tone(Tone::Muted)
        .sp(18.0);
    let pad = v.u(32.0);
    let width = area.width() - 2 * pad;
    v.widget("detour.image", Role::Image, title, Rect::from_xywh(area.left + pad, area.top + v.u(72.0), width, v.u(160.0)));
    v.widget("detour.title", Role::Title, title, Rect::from_xywh(area.left + pad, area.top + v.u(250.0), width, v.u(40.0))).sp(24.0);
    v.widget("detour.body", Role::Text, body, Rect::from_xywh(area.left + pad, area.top + v.u(300.0), width, v.u(30.0))).tone(Tone::Muted);
    v.widget("detour.cta", Role::Button, cta, Rect::from_xywh(area.left + pad, area.top + v.u(350.0), width, v.u(48.0))).tone(Tone::Primary).click("noop");
}

// ---------------------------------------------------------------------------------------------
// Shared chrome

/// The phone's top app bar. Returns the x where action buttons end (they are laid out leftwards).
pub(crate) fn app_bar(w: &World, v: &mut ViewBuilder, title: &str, back: bool) -> i32 {
    let bar = w.layout().bar;
    v.widget("appbar", Role::Bar, "", bar).tone(Tone::Primary);
    let mut x = bar.left + v.u(16.0);
    if back {
        let s = v.u(48.0);
        v.widget("appbar.back", Role::IconButton, "Navigate up", Rect::from_xywh(bar.left + v.u(4.0), bar.top + (bar.height() - s) / 2, s, s))
            .detail("←")
            .click("sys:back")
            .tone(Tone::Primary)
            .sp(22.0);
        x = bar.left + v.u(60.0);
    }
    let title_font = v.font_px(20.0);
    v.widget("appbar.title", Role::Title, title, Rect { left: x, right: bar.right - v.u(120.0), ..bar }).tone(Tone::Primary).font(title_font);
    bar.right - v.u(8.0)
}

/// An action icon in the phone's app bar, placed left of `right`. Returns the new right edge.
pub(crate) fn bar_action(w: &World, v: &mut ViewBuilder, right: i32, id: &str, label: &str, glyph: &str, msg: &str) -> i32 {
    let bar = w.layout().bar;
    let s = v.u(48.0);
    v.widget(id, Role::IconButton, label, Rect::from_xywh(right - s, bar.top + (bar.height() - s) / 2, s, s))
        .detail(glyph)
        .click(msg)
        .tone(Tone::Primary)
        .sp(20.0);
    right - s
}

/// A desktop window's title bar with its close button.
pub(crate) fn title_bar(w: &World, v: &mut ViewBuilder, title: &str) {
    let bar = w.layout().bar;
    v.widget("window.title", Role::Bar, title, bar).font(15);
    v.widget("window.close", Role::IconButton, "Close window", Rect::from_xywh(bar.right - 36, bar.top + 6, 28, 28)).detail("✕").click("sys:close").font(14);
    v.widget("window.minimize", Role::IconButton, "Minimize", Rect::from_xywh(bar.right - 70, bar.top + 6, 28, 28)).detail("–").click("noop").font(14);
}

/// A phone form field with the clear button that appears while it is focused and non-empty.
pub(crate) fn form_field(w: &World, v: &mut ViewBuilder, id: &str, placeholder: &str, rect: Rect) {
    let focused = w.focus.as_deref() == Some(id);
    let value = w.field(id).to_string();
    v.field(id, &value, placeholder, rect, focused).sp(16.0);
    if focused && !value.is_empty() {
        let s = v.u(40.0);
        v.widget(format!("{id}.clear"), Role::IconButton, "Clear text", Rect::from_xywh(rect.right - s - v.u(4.0), rect.top + (rect.height() - s) / 2, s, s))
            .detail("✕")
            .click(format!("clear:{id}"))
            .tone(Tone::Muted)
            .sp(16.0);
    }
}

/// Handle the `clear:<field>` message of [`form_field`].
pub(crate) fn clear_field(w: &mut World, msg: &str) -> bool {
    match msg.strip_prefix("clear:") {
        Some(field) => {
            w.set_field(field, "");
            true
        }
        None => false,
    }
}

/// Seeded pools of names and words shared by the apps.
pub(crate) mod pools {
    pub(crate) const FIRST: &[&str] = &[
        "Alice", "Bruno", "Chen", "Dana", "Elena", "Farid", "Grace", "Hugo", "Ines", "Jonas", "Keiko", "Liam", "Maya", "Nikolai", "Olivia", "Pedro", "Quinn",
        "Rosa", "Samir", "Tara", "Umar", "Vera", "Wei", "Ximena", "Yusuf", "Zoe",
    ];
    pub(crate) const LAST: &[&str] = &[
        "Anders", "Baker", "Costa", "Dubois", "Evans", "Fischer", "Garcia", "Haddad", "Ito", "Jensen", "Kowalski", "Lopez", "Moreau", "Nakamura", "Okafor",
        "Petrov", "Quispe", "Rossi", "Schmidt", "Tanaka", "Urban", "Volkov", "Walsh", "Young", "Zhang",
    ];
    pub(crate) const WORDS: &[&str] =
        &["lunch", "tomorrow", "meeting", "photos", "tickets", "dinner", "keys", "train", "report", "party", "coffee", "movie", "gym", "flight"];
}

/// A phone number in the simulator's format.
pub(crate) fn phone_number(rng: &mut harness::rng::Rng) -> String {
    format!("555-{:04}", rng.range(100, 9999))
}
