//! Clock (phone): alarms with adjacent switches, a new-alarm form, and a timer keypad of small,
//! adjacent keys.

use harness::rng::Rng;
use harness::Rect;

use super::{app_bar, clear_field, form_field};
use crate::sim::expert::{back, fill, open, tap, Move};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, Screen, World};

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Alarm {
    pub id: u32,
    /// 0..24.
    pub hour: u32,
    pub minute: u32,
    pub enabled: bool,
    pub label: String,
}

impl Alarm {
    pub(crate) fn time(&self) -> String {
        format_time(self.hour, self.minute)
    }
}

pub(crate) fn format_time(hour: u32, minute: u32) -> String {
    let (h12, ampm) = match hour {
        0 => (12, "AM"),
        1..=11 => (hour, "AM"),
        12 => (12, "PM"),
        _ => (hour - 12, "PM"),
    };
    format!("{h12}:{minute:02} {ampm}")
}

#[derive(Debug, Clone, Default)]
pub(crate) struct ClockData {
    pub alarms: Vec<Alarm>,
    pub next_id: u32,
    /// The alarm whose row is expanded (shows Delete).
    pub expanded: Option<u32>,
    /// Digits typed on the timer keypad (up to 6: hhmmss).
    pub timer_digits: String,
    /// Seconds of the running timer.
    pub timer_running: Option<u32>,
    /// PM chosen in the new-alarm form.
    pub pm: bool,
}

impl ClockData {
    pub(crate) fn fingerprint(&self) -> String {
        let a: Vec<String> = self.alarms.iter().map(|a| format!("{}:{}:{}:{}", a.id, a.hour, a.minute, a.enabled)).collect();
        format!("{}|{:?}|{}|{:?}|{}", a.join(";"), self.expanded, self.timer_digits, self.timer_running, self.pm)
    }

    fn sorted(&self) -> Vec<&Alarm> {
        let mut v: Vec<&Alarm> = self.alarms.iter().collect();
        v.sort_by_key(|a| (a.hour, a.minute, a.id));
        v
    }
}

/// Timer digits as "00h 05m 30s": the digits fill from the right, as on Android's keypad.
fn timer_display(digits: &str) -> String {
    let padded = format!("{digits:0>6}");
    let d: Vec<char> = padded.chars().collect();
    format!("{}{}h {}{}m {}{}s", d[0], d[1], d[2], d[3], d[4], d[5])
}

fn timer_seconds(digits: &str) -> u32 {
    let padded = format!("{digits:0>6}");
    let n = |s: &str| s.parse::<u32>().unwrap_or(0);
    n(&padded[0..2]) * 3600 + n(&padded[2..4]) * 60 + n(&padded[4..6])
}

fn tabs(w: &World, v: &mut ViewBuilder, alarm: bool) -> i32 {
    let c = w.layout().content;
    let width = v.width();
    let th = v.u(52.0);
    v.widget("clock.tab.alarm", Role::Tab, "Alarm", Rect::from_xywh(0, c.top, width / 2, th)).selected(alarm).click("tab:alarm");
    v.widget("clock.tab.timer", Role::Tab, "Timer", Rect::from_xywh(width / 2, c.top, width / 2, th)).selected(!alarm).click("tab:timer");
    c.top + th
}

pub(crate) fn view(w: &World, v: &mut ViewBuilder, s: &Screen) {
    let c = w.layout().content;
    let width = v.width();
    let d = &w.data.clock;
    match s {
        Screen::Alarms => {
            app_bar(w, v, "Clock", false);
            let top = tabs(w, v, true);
            let row_h = v.u(88.0);
            let extra = v.u(56.0);
            let list = Rect { top, ..c };
            let alarms = d.sorted();
            let content_h = alarms.len() as i32 * row_h + if d.expanded.is_some() { extra } else { 0 } + v.u(96.0);
            v.begin_scroll("alarms.list", list, content_h, w.scroll_of("alarms.list"));
            let mut y = 0;
            for a in alarms {
                let time_font = v.font_px(26.0);
                v.widget(format!("alarm.{}", a.id), Role::ListItem, a.time(), Rect::from_xywh(0, y, width, row_h))
                    .detail(if a.label.is_empty() { "Alarm".to_string() } else { a.label.clone() })
                    .font(time_font)
                    .click(format!("expand:{}", a.id));
                let sw = v.u(64.0);
                v.widget(
                    format!("alarm.{}.switch", a.id),
                    Role::Switch,
                    a.time(),
                    Rect::from_xywh(width - sw - v.u(16.0), y + (row_h - v.u(40.0)) / 2, sw, v.u(40.0)),
                )
                .checked(a.enabled)
                .click(format!("toggle:{}", a.id));
                y += row_h;
                if d.expanded == Some(a.id) {
                    v.widget(format!("alarm.{}.delete", a.id), Role::Button, "Delete", Rect::from_xywh(v.u(16.0), y + v.u(4.0), v.u(120.0), v.u(44.0)))
                        .tone(Tone::Danger)
                        .click(format!("delete:{}", a.id));
                    y += extra;
                }
            }
            v.end_scroll();
            let s = v.u(56.0);
            v.widget("alarms.add", Role::Fab, "Add alarm", Rect::from_xywh((width - s) / 2, c.bottom - v.u(16.0) - s, s, s)).click("add");
        }
        Screen::AlarmEdit => {
            app_bar(w, v, "New alarm", true);
            let bar = w.layout().bar;
            let bw = v.u(88.0);
            v.widget("alarm.save", Role::Button, "Save", Rect::from_xywh(bar.right - bw - v.u(12.0), bar.top + v.u(10.0), bw, bar.height() - v.u(20.0)))
                .click("save");
            let pad = v.u(24.0);
            let fw = (width - 3 * pad) / 2;
            let fh = v.u(64.0);
            let y = c.top + v.u(48.0);
            v.widget("alarm.hour.label", Role::Text, "Hour (1-12)", Rect::from_xywh(pad, y - v.u(28.0), fw, v.u(24.0))).tone(Tone::Muted);
            form_field(w, v, "alarm.hour", "Hour", Rect::from_xywh(pad, y, fw, fh));
            v.widget("alarm.minute.label", Role::Text, "Minute", Rect::from_xywh(2 * pad + fw, y - v.u(28.0), fw, v.u(24.0))).tone(Tone::Muted);
            form_field(w, v, "alarm.minute", "Minute", Rect::from_xywh(2 * pad + fw, y, fw, fh));
            let cy = y + fh + v.u(24.0);
            let cw = v.u(80.0);
            v.widget("alarm.am", Role::Chip, "AM", Rect::from_xywh(pad, cy, cw, v.u(44.0))).selected(!d.pm).click("am");
            v.widget("alarm.pm", Role::Chip, "PM", Rect::from_xywh(pad + cw + v.u(12.0), cy, cw, v.u(44.0))).selected(d.pm).click("pm");
            form_field(w, v, "alarm.label", "Label", Rect::from_xywh(pad, cy + v.u(68.0), width - 2 * pad, fh));
        }
        Screen::Timer => {
            app_bar(w, v, "Clock", false);
            let top = tabs(w, v, false);
            let display_font = v.font_px(40.0);
            match d.timer_running {
                Some(secs) => {
                    let text = format!("{:02}:{:02}:{:02}", secs / 3600, secs / 60 % 60, secs % 60);
                    v.widget("timer.running", Role::Title, text, Rect::from_xywh(v.u(24.0), top + v.u(80.0), width - v.u(48.0), v.u(80.0))).font(display_font);
                    v.widget("timer.status", Role::Text, "Timer running", Rect::from_xywh(v.u(24.0), top + v.u(170.0), width, v.u(30.0))).tone(Tone::Muted);
                    v.widget("timer.cancel", Role::Button, "Cancel", Rect::from_xywh(v.u(24.0), top + v.u(240.0), v.u(140.0), v.u(48.0))).click("timer_cancel");
                }
                None => {
                    v.widget(
                        "timer.display",
                        Role::Title,
                        timer_display(&d.timer_digits),
                        Rect::from_xywh(v.u(40.0), top + v.u(40.0), width - v.u(80.0), v.u(80.0)),
                    )
                    .font(display_font);
                    let kw = v.u(88.0);
                    let kh = v.u(64.0);
                    let gap = v.u(6.0);
                    let left = (width - 3 * kw - 2 * gap) / 2;
                    let ktop = top + v.u(150.0);
                    let keys = ["1", "2", "3", "4", "5", "6", "7", "8", "9", "00", "0", "⌫"];
                    for (i, k) in keys.iter().enumerate() {
                        let (col, row) = (i as i32 % 3, i as i32 / 3);
                        let id = if *k == "⌫" { "key.del".to_string() } else { format!("key.{k}") };
                        let msg = if *k == "⌫" { "digit:del".to_string() } else { format!("digit:{k}") };
                        v.widget(id, Role::Key, *k, Rect::from_xywh(left + col * (kw + gap), ktop + row * (kh + gap), kw, kh)).click(msg);
                    }
                    let sy = ktop + 4 * (kh + gap) + v.u(16.0);
                    v.widget("timer.start", Role::Fab, "Start", Rect::from_xywh((width - v.u(72.0)) / 2, sy, v.u(72.0), v.u(72.0)))
                        .detail("▶")
                        .click("timer_start")
                        .enabled(!d.timer_digits.is_empty());
                }
            }
        }
        _ => {}
    }
}

pub(crate) fn update(w: &mut World, msg: &str) {
    if clear_field(w, msg) {
        return;
    }
    let screen = w.screen().clone();
    let d = &mut w.data.clock;
    if let Some(id) = msg.strip_prefix("toggle:").and_then(|x| x.parse::<u32>().ok()) {
        if let Some(a) = d.alarms.iter_mut().find(|a| a.id == id) {
            a.enabled = !a.enabled;
            let t = if a.enabled { format!("Alarm set for {}", a.time()) } else { "Alarm off".to_string() };
            w.toast(&t);
        }
        return;
    }
    if let Some(id) = msg.strip_prefix("expand:").and_then(|x| x.parse::<u32>().ok()) {
        d.expanded = if d.expanded == Some(id) { None } else { Some(id) };
        return;
    }
    if let Some(id) = msg.strip_prefix("delete:").and_then(|x| x.parse::<u32>().ok()) {
        d.alarms.retain(|a| a.id != id);
        d.expanded = None;
        w.toast("Alarm deleted");
        return;
    }
    if let Some(k) = msg.strip_prefix("digit:") {
        if k == "del" {
            d.timer_digits.pop();
        } else if d.timer_digits.len() + k.len() <= 6 && !(d.timer_digits.is_empty() && k.starts_with('0')) {
            d.timer_digits.push_str(k);
        }
        return;
    }
    match msg {
        "tab:alarm" if screen != Screen::Alarms => w.replace_screen(Screen::Alarms),
        "tab:timer" if screen != Screen::Timer => w.replace_screen(Screen::Timer),
        "add" => {
            d.pm = false;
            for f in ["alarm.hour", "alarm.minute", "alarm.label"] {
                w.set_field(f, "");
            }
            w.navigate(Screen::AlarmEdit);
        }
        "am" => d.pm = false,
        "pm" => d.pm = true,
        "save" => {
            let hour: Option<u32> = w.field("alarm.hour").trim().parse().ok().filter(|h| (1..=12).contains(h));
            let minute: Option<u32> = w.field("alarm.minute").trim().parse().ok().filter(|m| *m < 60);
            let (Some(h), Some(m)) = (hour, minute) else {
                w.toast("Enter a valid time");
                return;
            };
            let d = &mut w.data.clock;
            let hour24 = match (h, d.pm) {
                (12, false) => 0,
                (12, true) => 12,
                (h, true) => h + 12,
                (h, false) => h,
            };
            d.next_id += 1;
            let label = w.field("alarm.label").trim().to_string();
            let d = &mut w.data.clock;
            d.alarms.push(Alarm { id: d.next_id, hour: hour24, minute: m, enabled: true, label });
            w.stack.pop();
            w.focus = None;
            let t = format!("Alarm set for {}", format_time(hour24, m));
            w.toast(&t);
        }
        "timer_start" if !d.timer_digits.is_empty() => d.timer_running = Some(timer_seconds(&d.timer_digits)),
        "timer_cancel" => {
            d.timer_running = None;
            d.timer_digits.clear();
        }
        _ => {}
    }
}

// ---------------------------------------------------------------------------------------------
// Tasks

fn populate(w: &mut World, rng: &mut Rng) {
    let d = &mut w.data.clock;
    let mut times: Vec<(u32, u32)> = Vec::new();
    let n = rng.range(5, 8) as usize;
    while times.len() < n {
        let t = (rng.range(5, 22) as u32, [0, 15, 30, 45][rng.below(4)]);
        if !times.contains(&t) {
            times.push(t);
        }
    }
    let labels = ["", "Gym", "Work", "Meds", "", "School run", "Wake up"];
    for (h, m) in times {
        d.next_id += 1;
        d.alarms.push(Alarm { id: d.next_id, hour: h, minute: m, enabled: rng.chance(0.4), label: rng.pick(&labels).copied().unwrap_or("").to_string() });
    }
}

fn to_alarms(w: &World) -> Option<Move> {
    match w.screen() {
        Screen::Alarms => None,
        Screen::Home => Some(open(w, AppId::Clock)),
        Screen::Timer => Some(tap(w, "clock.tab.alarm", "switch to the Alarm tab")),
        _ => Some(back(w, "not the alarm list; go back")),
    }
}

fn setup_enable(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let d = &mut w.data.clock;
    let i = rng.below(d.alarms.len());
    d.alarms[i].enabled = false;
    let a = d.alarms[i].clone();
    let mut p = Params::default();
    p.set("target", a.id.to_string()).set("others", others(&w.data.clock, a.id));
    (format!("Turn on the {} alarm.", a.time()), p)
}

fn others(d: &ClockData, except: u32) -> String {
    d.alarms.iter().filter(|a| a.id != except).map(|a| format!("{}={}", a.id, u8::from(a.enabled))).collect::<Vec<_>>().join(",")
}

fn others_unchanged(w: &World, p: &Params) -> Option<u32> {
    for kv in p.get("others").split(',').filter(|s| !s.is_empty()) {
        let Some((id, on)) = kv.split_once('=') else { continue };
        let id: u32 = id.parse().unwrap_or(0);
        if let Some(a) = w.data.clock.alarms.iter().find(|a| a.id == id) {
            if a.enabled != (on == "1") {
                return Some(id);
            }
        }
    }
    None
}

fn check_enable(w: &World, p: &Params) -> bool {
    w.data.clock.alarms.iter().any(|a| a.id == p.id("target") && a.enabled) && others_unchanged(w, p).is_none()
}

fn plan_enable(w: &World, p: &Params) -> Move {
    if let Some(m) = to_alarms(w) {
        return m;
    }
    let fix = others_unchanged(w, p);
    let id = match fix {
        Some(wrong) => wrong,
        None => p.id("target"),
    };
    tap(w, &format!("alarm.{id}.switch"), if fix.is_some() { "switch back the alarm changed by mistake" } else { "turn the alarm on" })
}

fn setup_new(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let hour = rng.range(1, 12) as u32;
    let minute = [5, 10, 20, 25, 35, 40, 50, 55][rng.below(8)];
    let pm = rng.chance(0.5);
    let h24 = match (hour, pm) {
        (12, false) => 0,
        (12, true) => 12,
        (h, true) => h + 12,
        (h, false) => h,
    };
    let mut p = Params::default();
    p.set("hour", hour.to_string()).set("minute", format!("{minute:02}")).set("pm", u8::from(pm).to_string()).set("h24", h24.to_string());
    p.set("count", w.data.clock.alarms.len().to_string());
    (format!("Set an alarm for {}.", format_time(h24, minute)), p)
}

fn check_new(w: &World, p: &Params) -> bool {
    let minute: u32 = p.get("minute").parse().unwrap_or(99);
    w.data.clock.alarms.iter().any(|a| i64::from(a.hour) == p.num("h24") && a.minute == minute && a.enabled)
}

fn plan_new(w: &World, p: &Params) -> Move {
    match w.screen() {
        Screen::AlarmEdit => {
            let pm = p.get("pm") == "1";
            fill(w, "alarm.hour", p.get("hour"))
                .or_else(|| fill(w, "alarm.minute", p.get("minute")))
                .or_else(|| (w.data.clock.pm != pm).then(|| tap(w, if pm { "alarm.pm" } else { "alarm.am" }, "choose AM or PM")))
                .unwrap_or_else(|| tap(w, "alarm.save", "save the alarm"))
        }
        _ => to_alarms(w).unwrap_or_else(|| tap(w, "alarms.add", "add an alarm")),
    }
}

fn setup_timer(_w: &mut World, rng: &mut Rng) -> (String, Params) {
    let minutes = rng.range(1, 9);
    let seconds = [0, 10, 15, 20, 30, 45][rng.below(6)];
    let digits = if seconds == 0 { format!("{minutes}00") } else { format!("{minutes}{seconds:02}") };
    let mut p = Params::default();
    p.set("digits", digits).set("seconds", (minutes * 60 + seconds).to_string());
    let text = if seconds == 0 { format!("{minutes} minutes") } else { format!("{minutes} minutes {seconds} seconds") };
    (format!("Start a timer for {text}."), p)
}

fn check_timer(w: &World, p: &Params) -> bool {
    w.data.clock.timer_running.is_some_and(|s| i64::from(s) == p.num("seconds"))
}

fn plan_timer(w: &World, p: &Params) -> Move {
    match w.screen() {
        Screen::Home => open(w, AppId::Clock),
        Screen::Alarms => tap(w, "clock.tab.timer", "switch to the Timer tab"),
        Screen::Timer => {
            let d = &w.data.clock;
            if d.timer_running.is_some() {
                return tap(w, "timer.cancel", "a wrong timer is running: cancel it");
            }
            let want = p.get("digits");
            if d.timer_digits == want {
                return tap(w, "timer.start", "start the timer");
            }
            if want.starts_with(d.timer_digits.as_str()) {
                let next = &want[d.timer_digits.len()..];
                let key = if next.starts_with("00") && d.timer_digits.len() + 2 <= want.len() { "00" } else { &next[..1] };
                return tap(w, &format!("key.{key}"), "type the next digit");
            }
            tap(w, "key.del", "delete the wrong digit")
        }
        _ => back(w, "not the timer; go back"),
    }
}

fn setup_delete(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let d = &w.data.clock;
    let a = d.alarms[rng.below(d.alarms.len())].clone();
    let mut p = Params::default();
    p.set("target", a.id.to_string()).set("count", d.alarms.len().to_string());
    (format!("Delete the {} alarm.", a.time()), p)
}

fn check_delete(w: &World, p: &Params) -> bool {
    let d = &w.data.clock;
    !d.alarms.iter().any(|a| a.id == p.id("target")) && d.alarms.len() as i64 == p.num("count") - 1
}

fn plan_delete(w: &World, p: &Params) -> Move {
    if let Some(m) = to_alarms(w) {
        return m;
    }
    let t = p.id("target");
    if w.data.clock.expanded == Some(t) {
        tap(w, &format!("alarm.{t}.delete"), "delete the alarm")
    } else {
        tap(w, &format!("alarm.{t}"), "open the alarm's options")
    }
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "clock.enable_alarm",
            app: AppId::Clock,
            title: "Turn on the {time} alarm.",
            budget: 8,
            setup: setup_enable,
            plan: plan_enable,
            check: check_enable,
        },
        TaskTemplate {
            id: "clock.new_alarm",
            app: AppId::Clock,
            title: "Set an alarm for {time}.",
            budget: 15,
            setup: setup_new,
            plan: plan_new,
            check: check_new,
        },
        TaskTemplate {
            id: "clock.timer",
            app: AppId::Clock,
            title: "Start a timer for {duration}.",
            budget: 12,
            setup: setup_timer,
            plan: plan_timer,
            check: check_timer,
        },
        TaskTemplate {
            id: "clock.delete_alarm",
            app: AppId::Clock,
            title: "Delete the {time} alarm.",
            budget: 9,
            setup: setup_delete,
            plan: plan_delete,
            check: check_delete,
        },
    ]
}
