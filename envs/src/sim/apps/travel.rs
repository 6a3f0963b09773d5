//! Fly (web): a flight search form with autocompleting city fields (a typed name counts only once
//! a suggestion is picked), a calendar of small adjacent day cells, passenger steppers, a results
//! list and a booking form.

use harness::rng::Rng;
use harness::Rect;

use crate::sim::expert::{back, fill, tap, Move};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, Screen, World};

pub(crate) const CITIES: &[&str] = &[
    "Amsterdam",
    "Athens",
    "Barcelona",
    "Berlin",
    "Boston",
    "Chicago",
    "Dublin",
    "Lisbon",
    "London",
    "Madrid",
    "Milan",
    "Munich",
    "Oslo",
    "Paris",
    "Prague",
    "Rome",
    "Seattle",
    "Stockholm",
    "Toronto",
    "Vienna",
    "Warsaw",
    "Zurich",
];
const AIRLINES: &[&str] = &["SkyWays", "Northwind", "BlueJet", "AeroLux", "Polar Air"];
/// June 2026 starts on a Monday.
const MONTH: &str = "June 2026";
const DAYS: u32 = 30;

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Flight {
    pub id: u32,
    pub airline: String,
    pub depart: String,
    pub arrive: String,
    pub cents: u32,
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Query {
    pub from: String,
    pub to: String,
    pub day: u32,
    pub passengers: u32,
}

#[derive(Debug, Clone)]
pub(crate) struct TravelData {
    pub from: Option<String>,
    pub to: Option<String>,
    pub day: Option<u32>,
    pub passengers: u32,
    pub picker_open: bool,
    pub searched: Option<Query>,
    pub flights: Vec<Flight>,
    pub booking: Option<(u32, String)>,
}

impl Default for TravelData {
    fn default() -> Self {
        TravelData { from: None, to: None, day: None, passengers: 1, picker_open: false, searched: None, flights: vec![], booking: None }
    }
}

impl TravelData {
    pub(crate) fn fingerprint(&self) -> String {
        format!("{:?}|{:?}|{:?}|{}|{}|{:?}|{:?}", self.from, self.to, self.day, self.passengers, self.picker_open, self.searched, self.booking)
    }
}

fn suggestions(w: &World, field: &str) -> Vec<&'static str> {
    if w.focus.as_deref() != Some(field) {
        return vec![];
    }
    let typed = w.field(field).trim().to_lowercase();
    if typed.is_empty() {
        return vec![];
    }
    let chosen = if field == "travel.from" { &w.data.travel.from } else { &w.data.travel.to };
    if chosen.as_deref().is_some_and(|c| c.eq_ignore_ascii_case(&typed)) {
        return vec![];
    }
    CITIES.iter().copied().filter(|c| c.to_lowercase().starts_with(&typed)).take(5).collect()
}

fn weekday(day: u32) -> &'static str {
    ["Mon", "Tue", "Wed", "Thu", "Fri", "Sat", "Sun"][((day - 1) % 7) as usize]
}

fn flights_for(q: &Query) -> Vec<Flight> {
    let mut rng = Rng::from_parts(&["flights", &q.from, &q.to, &q.day.to_string()]);
    let n = rng.range(7, 12);
    let mut v = Vec::new();
    for i in 0..n {
        let h = rng.range(6, 21);
        let m = [0, 15, 30, 45][rng.below(4)];
        let dur = rng.range(1, 9);
        v.push(Flight {
            id: 500 + i as u32,
            airline: rng.pick(AIRLINES).copied().unwrap_or("SkyWays").to_string(),
            depart: format!("{h:02}:{m:02}"),
            arrive: format!("{:02}:{m:02}", (h + dur) % 24),
            cents: rng.range(59, 480) as u32 * 100 + 99,
        });
    }
    v.sort_by(|a, b| a.depart.cmp(&b.depart));
    v
}

pub(crate) fn view(w: &World, v: &mut ViewBuilder, s: &Screen) {
    let c = w.layout().content;
    let d = &w.data.travel;
    v.widget("fly.header", Role::Bar, "Fly — cheap flights", Rect { bottom: c.top + 56, ..c }).tone(Tone::Primary).font(18);
    let top = c.top + 72;
    match s {
        Screen::TravelSearch => {
            let x = c.left + 48;
            let fw = 360;
            for (i, (id, label)) in [("travel.from", "From"), ("travel.to", "To")].iter().enumerate() {
                let fx = x + i as i32 * (fw + 24);
                v.widget(format!("{id}.label"), Role::Text, *label, Rect::from_xywh(fx, top, fw, 22)).tone(Tone::Muted).font(13);
                let focused = w.focus.as_deref() == Some(*id);
                v.field(id, w.field(id), "City or airport", Rect::from_xywh(fx, top + 24, fw, 38), focused);
            }
            let date_text = match d.day {
                Some(day) => format!("{}, June {day}", weekday(day)),
                None => "Select date".into(),
            };
            let dx = x + 2 * (fw + 24);
            v.widget("travel.date.label", Role::Text, "Departure", Rect::from_xywh(dx, top, 200, 22)).tone(Tone::Muted).font(13);
            v.widget("travel.date", Role::Button, date_text, Rect::from_xywh(dx, top + 24, 200, 38)).click("picker").selected(d.picker_open);
            let py = top + 84;
            v.widget("travel.pax.label", Role::Text, "Passengers", Rect::from_xywh(x, py, 120, 30)).tone(Tone::Muted);
            v.widget("pax.minus", Role::IconButton, "Fewer passengers", Rect::from_xywh(x + 124, py, 28, 30)).detail("−").click("pax_minus").font(16);
            v.widget("travel.pax", Role::Text, d.passengers.to_string(), Rect::from_xywh(x + 162, py, 24, 30)).font(16);
            v.widget("pax.plus", Role::IconButton, "More passengers", Rect::from_xywh(x + 190, py, 28, 30)).detail("+").click("pax_plus").font(16);
            let ready = d.from.is_some() && d.to.is_some() && d.day.is_some();
            v.widget("travel.search", Role::Button, "Search flights", Rect::from_xywh(x, py + 50, 180, 40)).tone(Tone::Primary).enabled(ready).click("search");
            // Suggestions float over the form below their field.
            for (i, field) in ["travel.from", "travel.to"].iter().enumerate() {
                let fx = x + i as i32 * (fw + 24);
                for (k, city) in suggestions(w, field).iter().enumerate() {
                    let which = if i == 0 { "from" } else { "to" };
                    v.widget(format!("suggest.{which}.{k}"), Role::ListItem, *city, Rect::from_xywh(fx, top + 64 + k as i32 * 34, fw, 34))
                        .detail("")
                        .click(format!("pick:{which}:{city}"))
                        .font(14);
                }
            }
            if d.picker_open {
                let (px, py) = (dx - 100, top + 66);
                let cw = 40;
                let ch = 32;
                v.widget("calendar", Role::Menu, "", Rect::from_xywh(px, py, 7 * cw + 16, 44 + 6 * ch + 8));
                v.widget("calendar.month", Role::Title, MONTH, Rect::from_xywh(px + 8, py + 6, 200, 28)).font(15);
                for (i, wd) in ["M", "T", "W", "T", "F", "S", "S"].iter().enumerate() {
                    v.widget(format!("calendar.wd{i}"), Role::Text, *wd, Rect::from_xywh(px + 8 + i as i32 * cw + 14, py + 36, cw, 20))
                        .tone(Tone::Muted)
                        .font(12);
                }
                for day in 1..=DAYS {
                    let idx = day as i32 - 1;
                    let (col, row) = (idx % 7, idx / 7);
                    v.widget(format!("day.{day}"), Role::Cell, day.to_string(), Rect::from_xywh(px + 8 + col * cw, py + 58 + row * ch, cw, ch))
                        .selected(d.day == Some(day))
                        .click(format!("day:{day}"))
                        .font(13);
                }
            }
        }
        Screen::TravelResults => {
            let Some(q) = &d.searched else { return };
            let summary =
                format!("{} → {} · {}, June {} · {} passenger{}", q.from, q.to, weekday(q.day), q.day, q.passengers, if q.passengers == 1 { "" } else { "s" });
            v.widget("results.summary", Role::Title, summary, Rect::from_xywh(c.left + 48, top, 900, 30)).font(17);
            let list = Rect { top: top + 44, ..c };
            v.begin_scroll("travel.results", list, d.flights.len() as i32 * 60 + 8, w.scroll_of("travel.results"));
            for (i, f) in d.flights.iter().enumerate() {
                let y = i as i32 * 60;
                v.widget(
                    format!("flight.{}", f.id),
                    Role::ListItem,
                    format!("{}  {} – {}", f.airline, f.depart, f.arrive),
                    Rect::from_xywh(c.left + 48, y, 760, 56),
                )
                .detail("Nonstop")
                .font(15);
                v.widget(format!("flight.{}.price", f.id), Role::Title, format!("${}", f.cents / 100), Rect::from_xywh(c.left + 830, y + 14, 100, 28)).font(16);
                v.widget(format!("flight.{}.select", f.id), Role::Button, "Select", Rect::from_xywh(c.left + 950, y + 12, 90, 32))
                    .tone(Tone::Primary)
                    .click(format!("select:{}", f.id));
            }
            v.end_scroll();
        }
        Screen::TravelPassenger(id) => {
            let Some(f) = d.flights.iter().find(|f| f.id == *id) else { return };
            v.widget(
                "book.flight",
                Role::Title,
                format!("{} {} – {} · ${}", f.airline, f.depart, f.arrive, f.cents / 100),
                Rect::from_xywh(c.left + 48, top, 800, 30),
            )
            .font(17);
            v.widget("pax.name.label", Role::Text, "Passenger full name", Rect::from_xywh(c.left + 48, top + 50, 300, 22)).tone(Tone::Muted).font(13);
            let focused = w.focus.as_deref() == Some("pax.name");
            v.field("pax.name", w.field("pax.name"), "As on your passport", Rect::from_xywh(c.left + 48, top + 74, 420, 38), focused);
            v.widget("travel.book", Role::Button, "Book flight", Rect::from_xywh(c.left + 48, top + 132, 160, 40)).tone(Tone::Primary).click("book");
        }
        Screen::TravelDone => {
            v.widget("done.title", Role::Title, "Your flight is booked!", Rect::from_xywh(c.left + 48, top + 20, 600, 36)).font(22);
            if let Some((_, name)) = &d.booking {
                v.widget("done.name", Role::Text, format!("Passenger: {name}"), Rect::from_xywh(c.left + 48, top + 70, 600, 28)).tone(Tone::Muted);
            }
        }
        _ => {}
    }
}

pub(crate) fn input_changed(w: &mut World, field: &str) {
    // Editing a city field clears the choice made from its suggestions.
    let typed = w.field(field).to_string();
    let d = &mut w.data.travel;
    let slot = match field {
        "travel.from" => &mut d.from,
        "travel.to" => &mut d.to,
        _ => return,
    };
    if slot.as_deref() != Some(typed.as_str()) {
        *slot = None;
    }
}

pub(crate) fn update(w: &mut World, msg: &str) {
    let mut parts = msg.splitn(3, ':');
    let verb = parts.next().unwrap_or("");
    let a = parts.next().unwrap_or("");
    let b = parts.next().unwrap_or("");
    let d = &mut w.data.travel;
    match verb {
        "pick" => {
            let field = if a == "from" { "travel.from" } else { "travel.to" };
            if a == "from" {
                d.from = Some(b.to_string());
            } else {
                d.to = Some(b.to_string());
            }
            w.set_field(field, b);
            w.focus = None;
        }
        "picker" => d.picker_open = !d.picker_open,
        "day" => {
            d.day = a.parse().ok();
            d.picker_open = false;
        }
        "pax_plus" => d.passengers = (d.passengers + 1).min(9),
        "pax_minus" => d.passengers = d.passengers.max(2) - 1,
        "search" => {
            if let (Some(from), Some(to), Some(day)) = (d.from.clone(), d.to.clone(), d.day) {
                let q = Query { from, to, day, passengers: d.passengers };
                d.flights = flights_for(&q);
                d.searched = Some(q);
                w.scroll.insert("travel.results".into(), 0);
                w.navigate(Screen::TravelResults);
            }
        }
        "select" => {
            if let Ok(id) = a.parse() {
                w.set_field("pax.name", "");
                w.navigate(Screen::TravelPassenger(id));
            }
        }
        "book" => {
            let name = w.field("pax.name").trim().to_string();
            if let (Screen::TravelPassenger(id), false) = (w.screen().clone(), name.is_empty()) {
                w.data.travel.booking = Some((id, name));
                w.navigate(Screen::TravelDone);
            } else {
                w.toast("Enter the passenger's name");
            }
        }
        _ => {}
    }
}

// ---------------------------------------------------------------------------------------------
// Tasks

fn two_cities(rng: &mut Rng) -> (&'static str, &'static str) {
    let a = CITIES[rng.below(CITIES.len())];
    loop {
        let b = CITIES[rng.below(CITIES.len())];
        if b != a && b.chars().next() != a.chars().next() {
            return (a, b);
        }
    }
}

fn setup_search(w: &mut World, rng: &mut Rng) -> (String, Params) {
    let (a, b) = two_cities(rng);
    let day = rng.range(2, 29) as u32;
    let mut p = Params::default();
    p.set("from", a).set("to", b).set("day", day.to_string()).set("pax", "1");
    let _ = w;
    (format!("Search for flights from {a} to {b} on June {day}."), p)
}

fn setup_pax(w: &mut World, rng: &mut Rng) -> (String, Params) {
    let (_, mut p) = setup_search(w, rng);
    let n = rng.range(2, 4);
    p.set("pax", n.to_string());
    (format!("Search for flights from {} to {} on June {} for {n} passengers.", p.get("from"), p.get("to"), p.get("day")), p)
}

fn wanted(p: &Params) -> Query {
    Query { from: p.get("from").into(), to: p.get("to").into(), day: p.num("day") as u32, passengers: p.num("pax") as u32 }
}

fn check_search(w: &World, p: &Params) -> bool {
    w.screen() == &Screen::TravelResults && w.data.travel.searched.as_ref() == Some(&wanted(p))
}

/// Pick a city in an autocompleting field: type a prefix, then click the suggestion.
fn city(w: &World, field: &str, which: &str, want: &str) -> Option<Move> {
    let chosen = if which == "from" { &w.data.travel.from } else { &w.data.travel.to };
    if chosen.as_deref() == Some(want) {
        return None;
    }
    if w.focus.as_deref() == Some(field) {
        if let Some(k) = suggestions(w, field).iter().position(|c| *c == want) {
            return Some(tap(w, &format!("suggest.{which}.{k}"), "pick the city from the suggestions"));
        }
    }
    let prefix: String = want.chars().take(4).collect();
    if w.field(field) == prefix && w.focus.as_deref() != Some(field) {
        // Typed but not picked (the suggestions closed): focus again to reopen them.
        return Some(tap(w, field, "click the field to show the suggestions again"));
    }
    fill(w, field, &prefix)
}

fn plan_search(w: &World, p: &Params) -> Move {
    let d = &w.data.travel;
    let q = wanted(p);
    match w.screen() {
        Screen::TravelSearch => {
            if let Some(m) = city(w, "travel.from", "from", &q.from).or_else(|| city(w, "travel.to", "to", &q.to)) {
                return m;
            }
            if d.day != Some(q.day) {
                return if d.picker_open {
                    tap(w, &format!("day.{}", q.day), "pick the day in the calendar")
                } else {
                    tap(w, "travel.date", "open the calendar")
                };
            }
            if d.passengers < q.passengers {
                return tap(w, "pax.plus", "add a passenger");
            }
            if d.passengers > q.passengers {
                return tap(w, "pax.minus", "remove a passenger");
            }
            tap(w, "travel.search", "search")
        }
        _ => back(w, "wrong search; go back to the form"),
    }
}

fn setup_book(w: &mut World, rng: &mut Rng) -> (String, Params) {
    let (a, b) = two_cities(rng);
    let day = rng.range(2, 29) as u32;
    let q = Query { from: a.into(), to: b.into(), day, passengers: 1 };
    let d = &mut w.data.travel;
    d.from = Some(a.into());
    d.to = Some(b.into());
    d.day = Some(day);
    d.flights = flights_for(&q);
    d.searched = Some(q);
    w.set_field("travel.from", a);
    w.set_field("travel.to", b);
    w.navigate(Screen::TravelResults);
    let cheapest = w.data.travel.flights.iter().min_by_key(|f| f.cents).map(|f| f.id).unwrap_or(0);
    let name = format!("{} {}", rng.pick(super::pools::FIRST).copied().unwrap_or("Alex"), rng.pick(super::pools::LAST).copied().unwrap_or("Smith"));
    let mut p = Params::default();
    p.set("flight", cheapest.to_string()).set("name", name.clone());
    (format!("These are the flights from {a} to {b} on June {day}. Book the cheapest one for {name}."), p)
}

fn check_book(w: &World, p: &Params) -> bool {
    w.data.travel.booking.as_ref().is_some_and(|(id, n)| *id == p.id("flight") && n == p.get("name"))
}

fn plan_book(w: &World, p: &Params) -> Move {
    let t = p.id("flight");
    match w.screen() {
        Screen::TravelResults => tap(w, &format!("flight.{t}.select"), "select the cheapest flight"),
        Screen::TravelPassenger(id) if *id == t => fill(w, "pax.name", p.get("name")).unwrap_or_else(|| tap(w, "travel.book", "book the flight")),
        _ => back(w, "wrong flight; go back to the results"),
    }
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "travel.search",
            app: AppId::Travel,
            title: "Search for flights from {from} to {to} on June {day}.",
            budget: 15,
            setup: setup_search,
            plan: plan_search,
            check: check_search,
        },
        TaskTemplate {
            id: "travel.passengers",
            app: AppId::Travel,
            title: "Search for flights from {from} to {to} on June {day} for {n} passengers.",
            budget: 17,
            setup: setup_pax,
            plan: plan_search,
            check: check_search,
        },
        TaskTemplate {
            id: "travel.book_cheapest",
            app: AppId::Travel,
            title: "Book the cheapest flight on the results page for {name}.",
            budget: 10,
            setup: setup_book,
            plan: plan_book,
            check: check_book,
        },
    ]
}
