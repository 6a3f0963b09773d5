//! Settings (phone): a long list of switches that need scrolling, a Display page with a dark theme
//! (which really darkens every screen) and choice dialogs, a Sound page.

use std::collections::BTreeMap;

use harness::rng::Rng;
use harness::Rect;

use super::app_bar;
use crate::sim::expert::{back, open, press, tap, Move, PressKind};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, Dialog, DialogEffect, Screen, World};

/// Switches on the main page, in order: (key, label, subtitle).
const MAIN_SWITCHES: &[(&str, &str, &str)] = &[
    ("wifi", "Wi-Fi", "Network & internet"),
    ("mobile_data", "Mobile data", "Network & internet"),
    ("hotspot", "Hotspot", "Network & internet"),
    ("airplane", "Airplane mode", "Network & internet"),
    ("bluetooth", "Bluetooth", "Connected devices"),
    ("nfc", "NFC", "Connected devices"),
];

const LOWER_SWITCHES: &[(&str, &str, &str)] =
    &[("location", "Location", "Use location"), ("battery_saver", "Battery saver", "Battery"), ("auto_rotate", "Auto-rotate screen", "Accessibility")];

/// Rows linking to sub-pages: (id, label, subtitle, message).
const LINKS: &[(&str, &str, &str, &str)] = &[
    ("settings.display", "Display", "Dark theme, font size, screen timeout", "display"),
    ("settings.sound", "Sound & vibration", "Do not disturb, vibrate on tap", "sound"),
];

pub(crate) const FONT_SIZES: &[&str] = &["Small", "Default", "Large", "Largest"];
pub(crate) const TIMEOUTS: &[&str] = &["15 seconds", "30 seconds", "1 minute", "2 minutes", "5 minutes", "10 minutes"];

#[derive(Debug, Clone)]
pub(crate) struct SettingsData {
    pub switches: BTreeMap<String, bool>,
    pub dark_theme: bool,
    pub font_size: String,
    pub screen_timeout: String,
    /// The choice made in an open screen-timeout dialog, before OK.
    pub pending_timeout: Option<String>,
}

impl Default for SettingsData {
    fn default() -> Self {
        let mut switches = BTreeMap::new();
        for (k, _, _) in MAIN_SWITCHES.iter().chain(LOWER_SWITCHES) {
            switches.insert(k.to_string(), false);
        }
        for k in ["dnd", "vibrate_on_tap"] {
            switches.insert(k.to_string(), false);
        }
        SettingsData { switches, dark_theme: false, font_size: "Default".into(), screen_timeout: "30 seconds".into(), pending_timeout: None }
    }
}

impl SettingsData {
    pub(crate) fn fingerprint(&self) -> String {
        format!("{:?}|{}|{}|{}|{:?}", self.switches, self.dark_theme, self.font_size, self.screen_timeout, self.pending_timeout)
    }

    pub(crate) fn get(&self, key: &str) -> bool {
        if key == "dark_theme" {
            return self.dark_theme;
        }
        self.switches.get(key).copied().unwrap_or(false)
    }

    fn label(key: &str) -> &'static str {
        MAIN_SWITCHES.iter().chain(LOWER_SWITCHES).find(|(k, _, _)| *k == key).map(|(_, l, _)| *l).unwrap_or(match key {
            "dnd" => "Do not disturb",
            "vibrate_on_tap" => "Vibrate on tap",
            "dark_theme" => "Dark theme",
            _ => "?",
        })
    }
}

/// A row with a label, a subtitle and a switch on the right; only the switch toggles.
fn switch_row(v: &mut ViewBuilder, width: i32, y: i32, key: &str, label: &str, sub: &str, on: bool) {
    let row_h = v.u(72.0);
    v.widget(format!("row.{key}"), Role::ListItem, label, Rect::from_xywh(0, y, width, row_h)).detail(sub);
    let sw = v.u(64.0);
    v.widget(format!("switch.{key}"), Role::Switch, label, Rect::from_xywh(width - sw - v.u(16.0), y + (row_h - v.u(40.0)) / 2, sw, v.u(40.0)))
        .checked(on)
        .click(format!("toggle:{key}"));
}

pub(crate) fn view(w: &World, v: &mut ViewBuilder, s: &Screen) {
    let c = w.layout().content;
    let width = v.width();
    let d = &w.data.settings;
    let row_h = v.u(72.0);
    match s {
        Screen::SettingsMain => {
            app_bar(w, v, "Settings", false);
            let n = MAIN_SWITCHES.len() + LINKS.len() + LOWER_SWITCHES.len() + 2;
            v.begin_scroll("settings.list", c, n as i32 * row_h, w.scroll_of("settings.list"));
            let mut y = 0;
            for (k, l, sub) in MAIN_SWITCHES {
                switch_row(v, width, y, k, l, sub, d.get(k));
                y += row_h;
            }
            for (id, l, sub, msg) in LINKS {
                v.widget(*id, Role::ListItem, *l, Rect::from_xywh(0, y, width, row_h)).detail(*sub).click(*msg);
                y += row_h;
            }
            for (k, l, sub) in LOWER_SWITCHES {
                switch_row(v, width, y, k, l, sub, d.get(k));
                y += row_h;
            }
            v.widget("settings.about", Role::ListItem, "About phone", Rect::from_xywh(0, y, width, row_h)).detail("Pixel 6 · Android 14").click("noop");
            y += row_h;
            v.widget("settings.storage", Role::ListItem, "Storage", Rect::from_xywh(0, y, width, row_h)).detail("43% used").click("noop");
            v.end_scroll();
        }
        Screen::SettingsDisplay => {
            app_bar(w, v, "Display", true);
            let mut y = c.top;
            switch_row(v, width, y, "dark_theme", "Dark theme", "Use a dark background", d.dark_theme);
            y += row_h;
            v.widget("display.font_size", Role::ListItem, "Font size", Rect::from_xywh(0, y, width, row_h)).detail(d.font_size.clone()).click("font_size");
            y += row_h;
            v.widget("display.timeout", Role::ListItem, "Screen timeout", Rect::from_xywh(0, y, width, row_h))
                .detail(format!("After {} of inactivity", d.screen_timeout))
                .click("timeout");
        }
        Screen::SettingsSound => {
            app_bar(w, v, "Sound & vibration", true);
            let mut y = c.top;
            switch_row(v, width, y, "dnd", "Do not disturb", "Silence notifications", d.get("dnd"));
            y += row_h;
            switch_row(v, width, y, "vibrate_on_tap", "Vibrate on tap", "Haptic feedback", d.get("vibrate_on_tap"));
            y += row_h;
            v.widget("sound.ringtone", Role::ListItem, "Phone ringtone", Rect::from_xywh(0, y, width, row_h)).detail("Pixel Sounds").click("noop");
        }
        _ => {}
    }
}

pub(crate) fn update(w: &mut World, msg: &str) {
    if let Some(key) = msg.strip_prefix("toggle:") {
        let d = &mut w.data.settings;
        if key == "dark_theme" {
            d.dark_theme = !d.dark_theme;
        } else if let Some(v) = d.switches.get_mut(key) {
            *v = !*v;
        }
        return;
    }
    if let Some(size) = msg.strip_prefix("font:") {
        w.data.settings.font_size = size.to_string();
        return;
    }
    if let Some(t) = msg.strip_prefix("pick_timeout:") {
        w.data.settings.pending_timeout = Some(t.to_string());
        timeout_dialog(w);
        return;
    }
    match msg {
        "display" => w.navigate(Screen::SettingsDisplay),
        "sound" => w.navigate(Screen::SettingsSound),
        "font_size" => {
            let mut d = Dialog::app("font", "Font size", "");
            for (i, f) in FONT_SIZES.iter().enumerate() {
                d = d.option(&format!("opt{i}"), f, *f == w.data.settings.font_size, &format!("font:{f}"));
            }
            w.open_dialog(d.button("cancel", "Cancel", Tone::Accent, DialogEffect::Close));
        }
        "timeout" => {
            w.data.settings.pending_timeout = None;
            timeout_dialog(w);
        }
        "timeout_ok" => {
            if let Some(t) = w.data.settings.pending_timeout.take() {
                w.data.settings.screen_timeout = t;
            }
        }
        _ => {}
    }
}

/// The screen-timeout dialog keeps the choice pending until OK.
fn timeout_dialog(w: &mut World) {
    let current = w.data.settings.pending_timeout.clone().unwrap_or_else(|| w.data.settings.screen_timeout.clone());
    let mut d = Dialog::app("timeout", "Screen timeout", "");
    for (i, t) in TIMEOUTS.iter().enumerate() {
        d = d.option(&format!("opt{i}"), t, *t == current, &format!("pick_timeout:{t}"));
    }
    w.open_dialog(d.button("cancel", "Cancel", Tone::Accent, DialogEffect::Close).button("ok", "OK", Tone::Accent, DialogEffect::Msg("timeout_ok".into())));
}

// ---------------------------------------------------------------------------------------------
// Tasks

fn randomise(w: &mut World, rng: &mut Rng) {
    for v in w.data.settings.switches.values_mut() {
        *v = rng.chance(0.5);
    }
}

/// Where a switch lives.
fn page_of(key: &str) -> Screen {
    match key {
        "dnd" | "vibrate_on_tap" => Screen::SettingsSound,
        "dark_theme" => Screen::SettingsDisplay,
        _ => Screen::SettingsMain,
    }
}

/// Reach the page of switch `key` and flip it.
fn flip(w: &World, key: &str) -> Move {
    let page = page_of(key);
    if w.screen() == &page {
        return tap(w, &format!("switch.{key}"), &format!("turn {} {}", if w.data.settings.get(key) { "off" } else { "on" }, SettingsData::label(key)));
    }
    match (w.screen(), &page) {
        (Screen::Home, _) => open(w, AppId::Settings),
        (Screen::SettingsMain, Screen::SettingsSound) => tap(w, "settings.sound", "open Sound & vibration"),
        (Screen::SettingsMain, Screen::SettingsDisplay) => tap(w, "settings.display", "open Display"),
        _ => back(w, "wrong settings page; go back"),
    }
}

/// Desired values of the switches the task cares about, as "key=1,key=0"; every other switch must
/// keep its initial value.
fn wanted(p: &Params) -> Vec<(String, bool)> {
    p.get("want").split(',').filter(|s| !s.is_empty()).filter_map(|kv| kv.split_once('=').map(|(k, v)| (k.to_string(), v == "1"))).collect()
}

fn initial(p: &Params) -> Vec<(String, bool)> {
    p.get("initial").split(',').filter(|s| !s.is_empty()).filter_map(|kv| kv.split_once('=').map(|(k, v)| (k.to_string(), v == "1"))).collect()
}

fn diff(w: &World, p: &Params) -> Option<String> {
    let want = wanted(p);
    for (k, v) in initial(p) {
        let target = want.iter().find(|(wk, _)| *wk == k).map(|(_, wv)| *wv).unwrap_or(v);
        if w.data.settings.get(&k) != target {
            return Some(k);
        }
    }
    None
}

fn check_switches(w: &World, p: &Params) -> bool {
    diff(w, p).is_none()
}

fn plan_switches(w: &World, p: &Params) -> Move {
    if w.dialog.is_some() {
        return back(w, "close the dialog");
    }
    match diff(w, p) {
        Some(k) => flip(w, &k),
        None => back(w, "nothing left to change"),
    }
}

fn snapshot(w: &World) -> String {
    let mut parts: Vec<String> = w.data.settings.switches.iter().map(|(k, v)| format!("{k}={}", u8::from(*v))).collect();
    parts.push(format!("dark_theme={}", u8::from(w.data.settings.dark_theme)));
    parts.join(",")
}

fn setup_toggle(w: &mut World, rng: &mut Rng) -> (String, Params) {
    randomise(w, rng);
    let keys: Vec<&str> = MAIN_SWITCHES.iter().chain(LOWER_SWITCHES).map(|(k, _, _)| *k).collect();
    let key = keys[rng.below(keys.len())];
    let on = !w.data.settings.get(key);
    let mut p = Params::default();
    p.set("want", format!("{key}={}", u8::from(on))).set("initial", snapshot(w));
    (format!("Turn {} {}.", if on { "on" } else { "off" }, SettingsData::label(key)), p)
}

fn setup_two(w: &mut World, rng: &mut Rng) -> (String, Params) {
    randomise(w, rng);
    let keys: Vec<&str> = MAIN_SWITCHES.iter().chain(LOWER_SWITCHES).map(|(k, _, _)| *k).collect();
    let a = keys[rng.below(keys.len())];
    let b = loop {
        let b = keys[rng.below(keys.len())];
        if b != a {
            break b;
        }
    };
    let (va, vb) = (!w.data.settings.get(a), !w.data.settings.get(b));
    let mut p = Params::default();
    p.set("want", format!("{a}={},{b}={}", u8::from(va), u8::from(vb))).set("initial", snapshot(w));
    let word = |on: bool| if on { "on" } else { "off" };
    (format!("Turn {} {} and turn {} {}.", word(va), SettingsData::label(a), word(vb), SettingsData::label(b)), p)
}

fn setup_dark(w: &mut World, rng: &mut Rng) -> (String, Params) {
    randomise(w, rng);
    let mut p = Params::default();
    p.set("want", "dark_theme=1").set("initial", snapshot(w));
    ("Turn on the dark theme.".into(), p)
}

fn setup_dnd(w: &mut World, rng: &mut Rng) -> (String, Params) {
    randomise(w, rng);
    w.data.settings.switches.insert("dnd".into(), false);
    let mut p = Params::default();
    p.set("want", "dnd=1").set("initial", snapshot(w));
    ("Turn on Do not disturb.".into(), p)
}

fn setup_font(w: &mut World, rng: &mut Rng) -> (String, Params) {
    randomise(w, rng);
    let choices: Vec<&str> = FONT_SIZES.iter().copied().filter(|f| *f != "Default").collect();
    let f = choices[rng.below(choices.len())];
    let mut p = Params::default();
    p.set("font", f);
    (format!("Set the font size to {f}."), p)
}

fn check_font(w: &World, p: &Params) -> bool {
    w.data.settings.font_size == p.get("font") && w.dialog.is_none()
}

fn to_display(w: &World) -> Option<Move> {
    match w.screen() {
        Screen::SettingsDisplay => None,
        Screen::Home => Some(open(w, AppId::Settings)),
        Screen::SettingsMain => Some(tap(w, "settings.display", "open Display")),
        _ => Some(back(w, "wrong settings page; go back")),
    }
}

fn plan_font(w: &World, p: &Params) -> Move {
    if let Some(d) = &w.dialog {
        if d.id == "font" {
            let i = FONT_SIZES.iter().position(|f| *f == p.get("font")).unwrap_or(0);
            return press(w, &format!("font.opt{i}.label"), PressKind::Click, "choose the font size")
                .unwrap_or_else(|| tap(w, &format!("font.opt{i}"), "choose the font size"))
                .also(crate::sim::expert::Accept::Press { widget: format!("font.opt{i}"), kind: PressKind::Click });
        }
        return back(w, "wrong dialog; close it");
    }
    to_display(w).unwrap_or_else(|| tap(w, "display.font_size", "open Font size"))
}

fn setup_timeout(w: &mut World, rng: &mut Rng) -> (String, Params) {
    randomise(w, rng);
    let choices: Vec<&str> = TIMEOUTS.iter().copied().filter(|t| *t != "30 seconds").collect();
    let t = choices[rng.below(choices.len())];
    let mut p = Params::default();
    p.set("timeout", t);
    (format!("Set the screen timeout to {t}."), p)
}

fn check_timeout(w: &World, p: &Params) -> bool {
    w.data.settings.screen_timeout == p.get("timeout") && w.dialog.is_none()
}

fn plan_timeout(w: &World, p: &Params) -> Move {
    if let Some(d) = &w.dialog {
        if d.id == "timeout" {
            let want = p.get("timeout");
            if w.data.settings.pending_timeout.as_deref() == Some(want) {
                return tap(w, "timeout.ok", "confirm with OK");
            }
            let i = TIMEOUTS.iter().position(|t| *t == want).unwrap_or(0);
            return press(w, &format!("timeout.opt{i}.label"), PressKind::Click, "choose the timeout")
                .unwrap_or_else(|| tap(w, &format!("timeout.opt{i}"), "choose the timeout"))
                .also(crate::sim::expert::Accept::Press { widget: format!("timeout.opt{i}"), kind: PressKind::Click });
        }
        return back(w, "wrong dialog; close it");
    }
    to_display(w).unwrap_or_else(|| tap(w, "display.timeout", "open Screen timeout"))
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "settings.toggle",
            app: AppId::Settings,
            title: "Turn {on|off} {setting}.",
            budget: 9,
            setup: setup_toggle,
            plan: plan_switches,
            check: check_switches,
        },
        TaskTemplate {
            id: "settings.two_toggles",
            app: AppId::Settings,
            title: "Turn {on|off} {setting} and turn {on|off} {other}.",
            budget: 12,
            setup: setup_two,
            plan: plan_switches,
            check: check_switches,
        },
        TaskTemplate {
            id: "settings.dark_theme",
            app: AppId::Settings,
            title: "Turn on the dark theme.",
            budget: 9,
            setup: setup_dark,
            plan: plan_switches,
            check: check_switches,
        },
        TaskTemplate {
            id: "settings.do_not_disturb",
            app: AppId::Settings,
            title: "Turn on Do not disturb.",
            budget: 10,
            setup: setup_dnd,
            plan: plan_switches,
            check: check_switches,
        },
        TaskTemplate {
            id: "settings.font_size",
            app: AppId::Settings,
            title: "Set the font size to {size}.",
            budget: 10,
            setup: setup_font,
            plan: plan_font,
            check: check_font,
        },
        TaskTemplate {
            id: "settings.screen_timeout",
            app: AppId::Settings,
            title: "Set the screen timeout to {duration}.",
            budget: 11,
            setup: setup_timeout,
            plan: plan_timeout,
            check: check_timeout,
        },
    ]
}
