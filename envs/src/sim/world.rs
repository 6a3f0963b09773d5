//! The simulated world: one device (phone, desktop or browser) with its apps, and what every
//! action does to it.
//!
//! Apps own their data and screens; this module owns what all GUIs share: navigation (a stack of
//! screens, Back, Home, app launching), modal dialogs and popup menus, keyboard focus and text
//! entry, scroll containers, drag and drop, the cursor, and the interruptions that make agents face
//! unexpected states (permission prompts, rating requests, cookie banners, promotional screens).
//!
//! The rules that create the paper's error situations live here and apply to every app:
//! - typing goes only into the focused field, and only a click focuses a field (OF);
//! - switches and checkboxes toggle on every click, so a repeated click undoes (OF);
//! - scrolling past a container's boundary does nothing (OF);
//! - while a modal dialog is open, input outside it is ignored (IESR);
//! - a click lands only inside an enabled element's bounds (IEL).

use std::collections::BTreeMap;

use harness::{Action, ComputerAction, MobileAction, Platform, Point, Rect, Size, SystemButton, TerminateStatus};

use super::apps;
use super::ui::{Role, Tone, View, ViewBuilder};

/// The apps of the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub(crate) enum AppId {
    Contacts,
    Messages,
    Settings,
    Clock,
    Files,
    Mail,
    Sheet,
    Shop,
    Travel,
}

impl AppId {
    pub(crate) const ALL: [AppId; 9] =
        [AppId::Contacts, AppId::Messages, AppId::Settings, AppId::Clock, AppId::Files, AppId::Mail, AppId::Sheet, AppId::Shop, AppId::Travel];

    pub(crate) fn name(self) -> &'static str {
        match self {
            AppId::Contacts => "Contacts",
            AppId::Messages => "Messages",
            AppId::Settings => "Settings",
            AppId::Clock => "Clock",
            AppId::Files => "Files",
            AppId::Mail => "Mail",
            AppId::Sheet => "Sheets",
            AppId::Shop => "Shop",
            AppId::Travel => "Travel",
        }
    }

    pub(crate) fn slug(self) -> &'static str {
        match self {
            AppId::Contacts => "contacts",
            AppId::Messages => "messages",
            AppId::Settings => "settings",
            AppId::Clock => "clock",
            AppId::Files => "files",
            AppId::Mail => "mail",
            AppId::Sheet => "sheet",
            AppId::Shop => "shop",
            AppId::Travel => "travel",
        }
    }

    pub(crate) fn platform(self) -> Platform {
        match self {
            AppId::Contacts | AppId::Messages | AppId::Settings | AppId::Clock => Platform::Mobile,
            AppId::Files | AppId::Mail | AppId::Sheet => Platform::Desktop,
            AppId::Shop | AppId::Travel => Platform::Web,
        }
    }

    pub(crate) fn root(self) -> Screen {
        match self {
            AppId::Contacts => Screen::ContactsList,
            AppId::Messages => Screen::Threads,
            AppId::Settings => Screen::SettingsMain,
            AppId::Clock => Screen::Alarms,
            AppId::Files => Screen::Files,
            AppId::Mail => Screen::Mail,
            AppId::Sheet => Screen::Sheet,
            AppId::Shop => Screen::ShopHome,
            AppId::Travel => Screen::TravelSearch,
        }
    }

    /// The URL a web app lives at.
    pub(crate) fn url(self) -> &'static str {
        match self {
            AppId::Shop => "https://shop.example.com",
            AppId::Travel => "https://fly.example.com",
            _ => "",
        }
    }
}

/// A screen of some app (or of the device itself).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Screen {
    /// The phone's home screen, or the desktop without windows.
    Home,
    /// An unexpected full screen: an ad, a "what's new" page, an updater window.
    Detour {
        title: String,
        body: String,
        cta: String,
    },
    ContactsList,
    ContactDetail(u32),
    ContactEdit(Option<u32>),
    Threads,
    Thread(u32),
    NewMessage,
    SettingsMain,
    SettingsDisplay,
    SettingsSound,
    Alarms,
    AlarmEdit,
    Timer,
    Files,
    Mail,
    MailCompose,
    Sheet,
    ShopHome,
    ShopResults,
    ShopProduct(u32),
    ShopCart,
    ShopCheckout,
    ShopDone,
    TravelSearch,
    TravelResults,
    TravelPassenger(u32),
    TravelDone,
}

impl Screen {
    pub(crate) fn app(&self) -> Option<AppId> {
        Some(match self {
            Screen::Home | Screen::Detour { .. } => return None,
            Screen::ContactsList | Screen::ContactDetail(_) | Screen::ContactEdit(_) => AppId::Contacts,
            Screen::Threads | Screen::Thread(_) | Screen::NewMessage => AppId::Messages,
            Screen::SettingsMain | Screen::SettingsDisplay | Screen::SettingsSound => AppId::Settings,
            Screen::Alarms | Screen::AlarmEdit | Screen::Timer => AppId::Clock,
            Screen::Files => AppId::Files,
            Screen::Mail | Screen::MailCompose => AppId::Mail,
            Screen::Sheet => AppId::Sheet,
            Screen::ShopHome | Screen::ShopResults | Screen::ShopProduct(_) | Screen::ShopCart | Screen::ShopCheckout | Screen::ShopDone => AppId::Shop,
            Screen::TravelSearch | Screen::TravelResults | Screen::TravelPassenger(_) | Screen::TravelDone => AppId::Travel,
        })
    }
}

/// What a dialog button does.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum DialogEffect {
    /// Close the dialog.
    Close,
    /// Close the dialog and send the app a message.
    Msg(String),
    /// Close the dialog and open an unexpected screen (a bad choice in an interruption).
    Detour(Screen),
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct DialogButton {
    pub id: String,
    pub label: String,
    pub tone: Tone,
    pub effect: DialogEffect,
    /// For interruptions: choosing this dismisses the interruption harmlessly.
    pub safe: bool,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct DialogOption {
    pub id: String,
    pub label: String,
    pub checked: bool,
    pub msg: String,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum DialogKind {
    /// An interruption the task did not ask for.
    Interrupt,
    /// A dialog an app opened (confirmations, choices).
    App,
    /// A popup menu at a point; clicking outside closes it.
    Menu { at: (i32, i32) },
}

/// A text field inside a dialog (rename, new folder).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct DialogField {
    pub id: String,
    pub placeholder: String,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Dialog {
    pub id: String,
    pub title: String,
    pub body: String,
    pub field: Option<DialogField>,
    pub options: Vec<DialogOption>,
    pub buttons: Vec<DialogButton>,
    /// Back / Escape close it.
    pub cancelable: bool,
    pub kind: DialogKind,
}

impl Dialog {
    pub(crate) fn app(id: &str, title: &str, body: &str) -> Dialog {
        Dialog {
            id: id.to_string(),
            title: title.to_string(),
            body: body.to_string(),
            field: None,
            options: vec![],
            buttons: vec![],
            cancelable: true,
            kind: DialogKind::App,
        }
    }

    pub(crate) fn with_field(mut self, id: &str, placeholder: &str) -> Dialog {
        self.field = Some(DialogField { id: id.to_string(), placeholder: placeholder.to_string() });
        self
    }

    pub(crate) fn button(mut self, id: &str, label: &str, tone: Tone, effect: DialogEffect) -> Dialog {
        self.buttons.push(DialogButton { id: id.to_string(), label: label.to_string(), tone, effect, safe: false });
        self
    }

    pub(crate) fn option(mut self, id: &str, label: &str, checked: bool, msg: &str) -> Dialog {
        self.options.push(DialogOption { id: id.to_string(), label: label.to_string(), checked, msg: msg.to_string() });
        self
    }
}

/// An interruption scheduled by the task's seed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Interruption {
    Dialog(Dialog),
    Detour(Screen),
}

/// The data of every app. A task fills in what its app needs.
#[derive(Debug, Clone, Default)]
pub(crate) struct Data {
    pub contacts: apps::contacts::ContactsData,
    pub messages: apps::messages::MessagesData,
    pub settings: apps::settings::SettingsData,
    pub clock: apps::clock::ClockData,
    pub files: apps::files::FilesData,
    pub mail: apps::mail::MailData,
    pub sheet: apps::sheet::SheetData,
    pub shop: apps::shop::ShopData,
    pub travel: apps::travel::TravelData,
}

/// The last executed pointer press, for the repeated-click rules.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LastPress {
    pub widget: Option<String>,
    pub toggle: bool,
    pub changed: bool,
    pub point: Point,
}

/// The whole simulated device.
#[derive(Debug, Clone)]
pub(crate) struct World {
    pub platform: Platform,
    pub size: Size,
    pub stack: Vec<Screen>,
    pub dialog: Option<Dialog>,
    pub focus: Option<String>,
    /// The next typed text replaces the focused field's value (a field that selects all on focus).
    pub select_all: bool,
    pub fields: BTreeMap<String, String>,
    pub scroll: BTreeMap<String, i32>,
    pub cursor: Point,
    pub steps: usize,
    pub terminated: Option<TerminateStatus>,
    pub toast: Option<String>,
    pub data: Data,
    pub interruptions: Vec<(usize, Interruption)>,
    pub last_press: Option<LastPress>,
    /// The app a desktop or web task runs in (the dock highlights it; the browser shows its URL).
    pub home_app: Option<AppId>,
    view: View,
}

/// Pixel rectangles of the platform chrome.
pub(crate) struct Layout {
    pub content: Rect,
    pub bar: Rect,
}

impl World {
    pub(crate) fn new(platform: Platform) -> World {
        let size = match platform {
            Platform::Mobile => Size::new(1080, 2400),
            Platform::Desktop => Size::new(1920, 1080),
            Platform::Web => Size::new(1280, 800),
        };
        World {
            platform,
            size,
            stack: vec![Screen::Home],
            dialog: None,
            focus: None,
            select_all: false,
            fields: BTreeMap::new(),
            scroll: BTreeMap::new(),
            cursor: Point::new(f64::from(size.width) / 2.0, f64::from(size.height) / 2.0),
            steps: 0,
            terminated: None,
            toast: None,
            data: Data::default(),
            interruptions: vec![],
            last_press: None,
            home_app: None,
            view: View::default(),
        }
    }

    /// The layout of the app area: where app bars and content go.
    pub(crate) fn layout(&self) -> Layout {
        let (w, h) = (self.size.width as i32, self.size.height as i32);
        match self.platform {
            Platform::Mobile => {
                let status = 84;
                let bar = 147;
                let nav = 126;
                Layout { bar: Rect::from_xywh(0, status, w, bar), content: Rect { left: 0, top: status + bar, right: w, bottom: h - nav } }
            }
            Platform::Desktop => Layout { bar: Rect::from_xywh(72, 32, w - 72, 40), content: Rect { left: 72, top: 72, right: w, bottom: h } },
            Platform::Web => Layout { bar: Rect::from_xywh(0, 36, w, 48), content: Rect { left: 0, top: 84, right: w, bottom: h } },
        }
    }

    pub(crate) fn screen(&self) -> &Screen {
        self.stack.last().unwrap_or(&Screen::Home)
    }

    pub(crate) fn view(&self) -> &View {
        &self.view
    }

    pub(crate) fn field(&self, id: &str) -> &str {
        self.fields.get(id).map(String::as_str).unwrap_or("")
    }

    pub(crate) fn set_field(&mut self, id: &str, value: &str) {
        self.fields.insert(id.to_string(), value.to_string());
    }

    pub(crate) fn scroll_of(&self, id: &str) -> i32 {
        self.scroll.get(id).copied().unwrap_or(0)
    }

    pub(crate) fn navigate(&mut self, s: Screen) {
        self.stack.push(s);
        self.focus = None;
        self.select_all = false;
    }

    pub(crate) fn replace_screen(&mut self, s: Screen) {
        self.stack.pop();
        self.navigate(s);
    }

    pub(crate) fn focus_field(&mut self, id: &str, select_all: bool) {
        self.focus = Some(id.to_string());
        self.select_all = select_all;
    }

    pub(crate) fn open_dialog(&mut self, d: Dialog) {
        self.dialog = Some(d);
    }

    pub(crate) fn toast(&mut self, text: &str) {
        self.toast = Some(text.to_string());
    }

    pub(crate) fn open_app(&mut self, app: AppId) {
        self.dialog = None;
        self.stack = vec![Screen::Home, app.root()];
        self.focus = None;
        self.select_all = false;
        apps::on_open(self, app);
    }

    /// Rebuild the view after a change.
    pub(crate) fn refresh(&mut self) {
        self.view = self.build_view();
    }

    fn build_view(&self) -> View {
        let mut v = ViewBuilder::new(self.platform, self.size);
        let (w, h) = (v.width(), v.height());
        let dark = self.is_dark();
        let bg = if dark { Tone::Dark } else { Tone::Muted };
        v.widget("screen", Role::Panel, "", Rect::from_xywh(0, 0, w, h)).tone(bg);
        match self.platform {
            Platform::Mobile => {
                v.widget("status_bar", Role::Bar, "9:41", Rect::from_xywh(0, 0, w, 84)).tone(Tone::Muted).detail("▾ ▮ 100%").font(34);
            }
            Platform::Desktop => {
                v.widget("top_panel", Role::Bar, "Activities", Rect::from_xywh(0, 0, w, 32)).tone(Tone::Dark).detail("Tue 10:24").font(14);
                v.widget("dock", Role::Panel, "", Rect::from_xywh(0, 32, 72, h - 32)).tone(Tone::Dark);
                for (i, app) in [AppId::Files, AppId::Mail, AppId::Sheet].iter().enumerate() {
                    let top = 44 + i as i32 * 72;
                    v.widget(format!("dock.{}", app.slug()), Role::AppIcon, app.name(), Rect::from_xywh(8, top, 56, 68))
                        .click(format!("sys:open:{}", app.slug()))
                        .selected(self.screen().app() == Some(*app))
                        .font(11);
                }
            }
            Platform::Web => {
                let title = match self.home_app {
                    Some(AppId::Shop) => "Shop – Home goods",
                    Some(AppId::Travel) => "Fly – Cheap flights",
                    _ => "New tab",
                };
                v.widget("browser.tab", Role::Bar, title, Rect::from_xywh(0, 0, w, 36)).tone(Tone::Dark).font(13);
                v.widget("browser.toolbar", Role::Panel, "", Rect::from_xywh(0, 36, w, 48));
                v.widget("browser.back", Role::IconButton, "Back", Rect::from_xywh(8, 44, 32, 32))
                    .detail("←")
                    .click("sys:back")
                    .enabled(self.stack.len() > 2)
                    .font(20);
                v.widget("browser.reload", Role::IconButton, "Reload", Rect::from_xywh(44, 44, 32, 32)).detail("↻").click("sys:reload").font(20);
                let url = self.url();
                let focused = self.focus.as_deref() == Some("browser.url");
                let shown = if focused { self.field("browser.url").to_string() } else { url };
                v.field("browser.url", &shown, "Search or enter address", Rect::from_xywh(84, 42, w - 100, 36), focused).submit("sys:go").font(14);
            }
        }
        match self.screen().clone() {
            Screen::Home => apps::home_view(self, &mut v),
            Screen::Detour { title, body, cta } => apps::detour_view(self, &mut v, &title, &body, &cta),
            s => apps::view(self, &mut v, &s),
        }
        if self.platform == Platform::Mobile {
            let top = h - 126;
            v.widget("nav_bar", Role::Panel, "", Rect::from_xywh(0, top, w, 126)).tone(if dark { Tone::Dark } else { Tone::Normal });
            v.widget("nav.back", Role::IconButton, "Back", Rect::from_xywh(w / 6 - 80, top + 13, 160, 100)).detail("◁").click("sys:back").font(52);
            v.widget("nav.home", Role::IconButton, "Home", Rect::from_xywh(w / 2 - 80, top + 13, 160, 100)).detail("○").click("sys:home").font(52);
            v.widget("nav.recents", Role::IconButton, "Recents", Rect::from_xywh(5 * w / 6 - 80, top + 13, 160, 100)).detail("□").click("sys:recents").font(48);
        }
        if let Some(d) = &self.dialog {
            dialog_view(self, &mut v, d);
        }
        if let Some(t) = &self.toast {
            let tw = (t.chars().count() as i32 * v.u(9.0)).min(w - v.u(48.0));
            let th = v.u(40.0);
            let bottom = match self.platform {
                Platform::Mobile => h - 126 - v.u(24.0),
                _ => h - v.u(32.0),
            };
            v.widget("toast", Role::Toast, t.clone(), Rect::from_xywh((w - tw) / 2, bottom - th, tw, th)).sp(14.0);
        }
        let mut view = v.finish();
        if self.select_all {
            if let Some(f) = view.widgets.iter_mut().find(|w| w.focused && w.editable) {
                f.selected = true;
            }
        }
        view
    }

    pub(crate) fn is_dark(&self) -> bool {
        self.platform == Platform::Mobile && self.data.settings.dark_theme
    }

    pub(crate) fn url(&self) -> String {
        let base = self.home_app.map(AppId::url).unwrap_or("about:blank");
        let path = match self.screen() {
            Screen::ShopResults => format!("/search?q={}", self.data.shop.query.replace(' ', "+")),
            Screen::ShopProduct(id) => format!("/product/{id}"),
            Screen::ShopCart => "/cart".into(),
            Screen::ShopCheckout => "/checkout".into(),
            Screen::ShopDone => "/order/confirmed".into(),
            Screen::TravelResults => "/flights".into(),
            Screen::TravelPassenger(id) => format!("/book/{id}"),
            Screen::TravelDone => "/booking/confirmed".into(),
            Screen::Detour { .. } => "/newsletter".into(),
            _ => "/".into(),
        };
        format!("{base}{path}")
    }

    // ------------------------------------------------------------------------------------------
    // Input

    /// Execute one action. Returns nothing: every effect is on the world.
    pub(crate) fn apply(&mut self, action: &Action) {
        self.toast = None;
        match action {
            Action::Mobile(m) => self.apply_mobile(m),
            Action::Computer(c) => self.apply_computer(c),
        }
        self.steps += 1;
        self.fire_pending();
        self.refresh();
    }

    fn apply_mobile(&mut self, m: &MobileAction) {
        match m {
            MobileAction::Click { coordinate } => self.press(*coordinate, Press::Click),
            MobileAction::LongPress { coordinate, .. } => self.press(*coordinate, Press::Long),
            MobileAction::Swipe { coordinate, coordinate2 } => {
                self.last_press = None;
                let dy = coordinate.y - coordinate2.y;
                self.scroll_at(*coordinate, dy.round() as i32);
            }
            MobileAction::Type { text } => self.type_text(text),
            MobileAction::SystemButton { button } => {
                self.last_press = None;
                match button {
                    SystemButton::Back => self.back(),
                    SystemButton::Home => self.home(),
                    SystemButton::Enter => self.enter(),
                    SystemButton::Menu => {}
                }
            }
            MobileAction::Key { text } => {
                self.last_press = None;
                match normalise_key(text).as_str() {
                    "back" => self.back(),
                    "home" => self.home(),
                    "enter" => self.enter(),
                    "backspace" | "del" => self.backspace(),
                    _ => {}
                }
            }
            MobileAction::Open { text } => {
                self.last_press = None;
                if let Some(app) = AppId::ALL.into_iter().find(|a| a.platform() == Platform::Mobile && a.name().eq_ignore_ascii_case(text.trim())) {
                    self.open_app(app);
                }
            }
            MobileAction::Wait { .. } => {}
            MobileAction::Terminate { status } => self.terminated = Some(*status),
        }
    }

    fn apply_computer(&mut self, c: &ComputerAction) {
        let at = |p: &Option<Point>, cursor: Point| p.unwrap_or(cursor);
        match c {
            ComputerAction::LeftClick { coordinate } => {
                let p = at(coordinate, self.cursor);
                self.cursor = p;
                self.press(p, Press::Click);
            }
            ComputerAction::DoubleClick { coordinate } => {
                let p = at(coordinate, self.cursor);
                self.cursor = p;
                self.press(p, Press::Double);
            }
            ComputerAction::RightClick { coordinate } => {
                let p = at(coordinate, self.cursor);
                self.cursor = p;
                self.press(p, Press::Right);
            }
            ComputerAction::MiddleClick { coordinate } => {
                self.cursor = at(coordinate, self.cursor);
                self.last_press = None;
            }
            ComputerAction::MouseMove { coordinate } => {
                self.cursor = *coordinate;
                self.last_press = None;
            }
            ComputerAction::LeftClickDrag { start, coordinate } => {
                let from = start.unwrap_or(self.cursor);
                self.cursor = *coordinate;
                self.last_press = None;
                self.drag(from, *coordinate);
            }
            ComputerAction::Scroll { pixels, coordinate } => {
                let p = at(coordinate, self.cursor);
                self.cursor = p;
                self.last_press = None;
                // Small magnitudes are wheel notches (pyautogui-style), large ones pixels.
                let px = if pixels.abs() <= 25.0 { pixels * 100.0 } else { *pixels };
                self.scroll_at(p, -(px.round() as i32));
            }
            ComputerAction::Type { text } => self.type_text(text),
            ComputerAction::Key { keys } => {
                self.last_press = None;
                let keys: Vec<String> = keys.iter().map(|k| normalise_key(k)).collect();
                self.key(&keys);
            }
            ComputerAction::Wait { .. } => {}
            ComputerAction::Terminate { status } => self.terminated = Some(*status),
        }
    }

    fn press(&mut self, p: Point, kind: Press) {
        let before = self.state_fingerprint();
        let hit = self.view.hit(p).cloned();
        // A popup menu closes on any click outside it, and that click does nothing else.
        if let Some(Dialog { kind: DialogKind::Menu { .. }, .. }) = &self.dialog {
            if hit.as_ref().is_none_or(|w| w.layer == 0) {
                self.dialog = None;
                self.last_press = Some(LastPress { widget: None, toggle: false, changed: true, point: p });
                return;
            }
        }
        let Some(w) = hit else {
            self.last_press = Some(LastPress { widget: None, toggle: false, changed: false, point: p });
            return;
        };
        let toggle = w.checked.is_some() && matches!(w.role, Role::Switch | Role::Checkbox);
        let msg = match kind {
            Press::Click => w.on.click.clone(),
            Press::Long => w.on.long_press.clone(),
            Press::Right => w.on.right_click.clone(),
            Press::Double => w.on.double_click.clone().or_else(|| w.on.click.clone()),
        };
        if w.editable && matches!(kind, Press::Click | Press::Double) {
            if self.focus.as_deref() != Some(w.id.as_str()) {
                self.focus_field(&w.id, false);
                if w.id == "browser.url" {
                    let url = self.url();
                    self.set_field("browser.url", &url);
                    self.select_all = true;
                }
            }
            if kind == Press::Double {
                self.select_all = true;
            }
        } else if msg.is_some() && kind == Press::Click {
            self.focus = None;
            self.select_all = false;
        }
        if let Some(msg) = msg {
            self.dispatch(&msg);
        }
        let changed = self.state_fingerprint() != before;
        self.last_press = Some(LastPress { widget: Some(w.id.clone()), toggle, changed, point: p });
    }

    /// A cheap summary of the state a click can change (for "that click changed nothing").
    fn state_fingerprint(&self) -> String {
        format!("{:?}|{:?}|{:?}|{}|{:?}", self.stack, self.dialog.as_ref().map(|d| &d.id), self.focus, apps::fingerprint(self), self.fields)
    }

    pub(crate) fn dispatch(&mut self, msg: &str) {
        if let Some(rest) = msg.strip_prefix("sys:") {
            match rest {
                "back" => self.back(),
                "home" => self.home(),
                "recents" => {}
                "reload" => {}
                "go" => self.go_to_url(),
                "close" => {
                    if self.platform == Platform::Desktop {
                        self.stack.truncate(1);
                        self.dialog = None;
                        self.focus = None;
                    }
                }
                other => {
                    if let Some(slug) = other.strip_prefix("open:") {
                        if let Some(app) = AppId::ALL.into_iter().find(|a| a.slug() == slug) {
                            self.open_app(app);
                        }
                    } else if let Some(id) = other.strip_prefix("dialog:") {
                        self.dialog_choice(id);
                    } else if other == "detour:close" {
                        self.stack.pop();
                    }
                }
            }
            return;
        }
        apps::update(self, msg);
    }

    fn dialog_choice(&mut self, id: &str) {
        let Some(d) = self.dialog.clone() else { return };
        if let Some(o) = d.options.iter().find(|o| o.id == id) {
            self.dialog = None;
            apps::update(self, &o.msg);
            return;
        }
        if let Some(b) = d.buttons.iter().find(|b| b.id == id) {
            self.dialog = None;
            match &b.effect {
                DialogEffect::Close => {}
                DialogEffect::Msg(m) => apps::update(self, m),
                DialogEffect::Detour(s) => self.navigate(s.clone()),
            }
        }
    }

    fn type_text(&mut self, text: &str) {
        self.last_press = None;
        let Some(field) = self.focus.clone() else { return };
        let on_screen = self.view.get(&field).is_some_and(|w| !w.hidden && w.enabled && w.editable);
        if !on_screen {
            return;
        }
        let (body, submit) = match text.strip_suffix('\n') {
            Some(b) => (b, true),
            None => (text, false),
        };
        let value = if self.select_all { body.to_string() } else { format!("{}{}", self.field(&field), body) };
        self.select_all = false;
        self.set_field(&field, &value);
        apps::input_changed(self, &field);
        if submit {
            self.refresh();
            self.enter();
        }
    }

    fn backspace(&mut self) {
        let Some(field) = self.focus.clone() else { return };
        if self.select_all {
            self.set_field(&field, "");
            self.select_all = false;
        } else {
            let mut v = self.field(&field).to_string();
            v.pop();
            self.set_field(&field, &v);
        }
        apps::input_changed(self, &field);
    }

    fn enter(&mut self) {
        let Some(field) = self.focus.clone() else { return };
        let submit = self.view.get(&field).and_then(|w| w.on.submit.clone());
        if let Some(msg) = submit {
            self.dispatch(&msg);
        }
    }

    fn key(&mut self, keys: &[String]) {
        let combo: Vec<&str> = keys.iter().map(String::as_str).collect();
        match combo.as_slice() {
            ["enter"] => self.enter(),
            ["escape"] => {
                if self.dialog.as_ref().is_some_and(|d| d.cancelable) {
                    self.dialog = None;
                } else if matches!(self.screen(), Screen::Detour { .. }) {
                    self.stack.pop();
                } else if self.focus.is_some() {
                    self.focus = None;
                } else {
                    apps::key(self, keys);
                }
            }
            ["backspace"] => self.backspace(),
            ["ctrl", "a"] if self.focus.is_some() => self.select_all = true,
            ["alt", "left"] if self.platform == Platform::Web => self.back(),
            ["tab"] => self.focus_next_field(),
            _ => {
                if self.dialog.is_none() {
                    apps::key(self, keys);
                }
            }
        }
    }

    fn focus_next_field(&mut self) {
        let layer = self.view.widgets.iter().filter(|w| w.modal).map(|w| w.layer).max().unwrap_or(0);
        let fields: Vec<String> = self
            .view
            .widgets
            .iter()
            .filter(|w| w.editable && !w.hidden && w.enabled && w.layer >= layer && w.id != "browser.url")
            .map(|w| w.id.clone())
            .collect();
        if fields.is_empty() {
            return;
        }
        let next = match &self.focus {
            Some(f) => fields.iter().position(|x| x == f).map(|i| (i + 1) % fields.len()).unwrap_or(0),
            None => 0,
        };
        self.focus_field(&fields[next].clone(), false);
    }

    fn scroll_at(&mut self, p: Point, delta: i32) {
        let Some(area) = self.view.scroll_area_at(p).cloned() else { return };
        let Some(info) = area.scroll else { return };
        let next = (info.offset + delta).clamp(0, info.max);
        self.scroll.insert(area.id.clone(), next);
    }

    fn drag(&mut self, from: Point, to: Point) {
        if from.distance(to) < 4.0 {
            return self.press(to, Press::Click);
        }
        let source = self.view.hit(from).and_then(|w| w.on.drag.clone());
        let target = self.view.hit(to).and_then(|w| w.on.drop.clone());
        if let Some(source) = source {
            apps::dropped(self, &source, target.as_deref());
        }
    }

    pub(crate) fn back(&mut self) {
        if let Some(d) = &self.dialog {
            if d.cancelable {
                self.dialog = None;
            }
            return;
        }
        if self.platform == Platform::Mobile && self.focus.is_some() {
            // Back first hides the keyboard.
            self.focus = None;
            self.select_all = false;
            return;
        }
        let floor = match self.platform {
            Platform::Mobile => 1,
            // The desktop and the browser never go back past their app's first screen.
            _ => 2,
        };
        if self.stack.len() > floor {
            self.stack.pop();
            self.focus = None;
            self.select_all = false;
            apps::on_back(self);
        }
    }

    fn home(&mut self) {
        if self.platform == Platform::Mobile {
            self.dialog = None;
            self.focus = None;
            self.stack = vec![Screen::Home];
        }
    }

    fn go_to_url(&mut self) {
        let typed = self.field("browser.url").trim().to_ascii_lowercase();
        self.focus = None;
        for app in [AppId::Shop, AppId::Travel] {
            let host = app.url().trim_start_matches("https://");
            if typed.contains(host) {
                if Some(app) == self.home_app {
                    self.stack.truncate(1);
                    self.stack.push(app.root());
                } else {
                    self.navigate(Screen::Detour {
                        title: "Page not available".into(),
                        body: format!("{host} cannot be reached from this browser profile."),
                        cta: "Try again".into(),
                    });
                }
                return;
            }
        }
        self.navigate(Screen::Detour { title: "No internet".into(), body: format!("Could not load “{typed}”."), cta: "Try again".into() });
    }

    pub(crate) fn fire_pending(&mut self) {
        if self.dialog.is_some() || self.terminated.is_some() {
            return;
        }
        let due: Vec<usize> = self.interruptions.iter().enumerate().filter(|(_, (at, _))| *at <= self.steps).map(|(i, _)| i).collect();
        if let Some(&i) = due.first() {
            let (_, intr) = self.interruptions.remove(i);
            match intr {
                Interruption::Dialog(d) => self.dialog = Some(d),
                Interruption::Detour(s) => self.navigate(s),
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Press {
    Click,
    Long,
    Right,
    Double,
}

/// Key names as models spell them, reduced to one spelling.
pub(crate) fn normalise_key(k: &str) -> String {
    let k = k.trim().to_ascii_lowercase();
    let k = k.strip_prefix("keycode_").unwrap_or(&k).to_string();
    match k.as_str() {
        "return" | "kp_enter" => "enter".into(),
        "esc" => "escape".into(),
        "control" | "ctl" | "command" | "cmd" | "meta" | "super" => "ctrl".into(),
        "del" => "del".into(),
        "delete" => "delete".into(),
        "back_space" => "backspace".into(),
        "arrowleft" => "left".into(),
        _ => k,
    }
}

fn dialog_view(world: &World, v: &mut ViewBuilder, d: &Dialog) {
    let (w, h) = (v.width(), v.height());
    match &d.kind {
        DialogKind::Menu { at } => {
            let item_h = v.u(if world.platform == Platform::Mobile { 48.0 } else { 30.0 });
            let mw = v.u(if world.platform == Platform::Mobile { 220.0 } else { 200.0 });
            let mh = item_h * d.buttons.len() as i32 + v.u(8.0);
            let x = at.0.min(w - mw - 4);
            let y = at.1.min(h - mh - 4);
            v.begin_modal(&d.id, Rect::from_xywh(x, y, mw, mh), Role::Menu);
            for (i, b) in d.buttons.iter().enumerate() {
                v.widget(format!("{}.{}", d.id, b.id), Role::MenuItem, b.label.clone(), Rect::from_xywh(x, y + v.u(4.0) + i as i32 * item_h, mw, item_h))
                    .click(format!("sys:dialog:{}", b.id))
                    .tone(b.tone);
            }
        }
        _ => {
            let mobile = world.platform == Platform::Mobile;
            let dw = if mobile { w - v.u(64.0) } else { v.u(460.0) };
            let pad = v.u(24.0);
            let title_h = v.u(32.0);
            let body_h = if d.body.is_empty() { 0 } else { v.u(24.0) * (1 + d.body.chars().count() as i32 / if mobile { 34 } else { 52 }) };
            let opt_h = v.u(48.0);
            let btn_h = v.u(40.0);
            let field_h = if d.field.is_some() { v.u(48.0) + v.u(8.0) } else { 0 };
            let dh = pad + title_h + v.u(8.0) + body_h + field_h + opt_h * d.options.len() as i32 + v.u(16.0) + btn_h + pad;
            let (x, y) = ((w - dw) / 2, (h - dh) / 2);
            v.begin_modal(&d.id, Rect::from_xywh(x, y, dw, dh), Role::Dialog).text = d.title.clone();
            let mut cy = y + pad;
            let title_font = v.font_px(19.0);
            v.widget(format!("{}.title", d.id), Role::Title, d.title.clone(), Rect::from_xywh(x + pad, cy, dw - 2 * pad, title_h)).font(title_font);
            cy += title_h + v.u(8.0);
            if !d.body.is_empty() {
                // Long bodies are split over lines by the renderer's ellipsis; keep them short.
                let per_line = if mobile { 34 } else { 52 };
                let words: Vec<&str> = d.body.split(' ').collect();
                let mut line = String::new();
                let mut n = 0;
                for word in words {
                    if line.chars().count() + word.chars().count() + 1 > per_line && !line.is_empty() {
                        v.widget(format!("{}.body{n}", d.id), Role::Text, line.clone(), Rect::from_xywh(x + pad, cy, dw - 2 * pad, v.u(24.0)))
                            .tone(Tone::Muted);
                        cy += v.u(24.0);
                        n += 1;
                        line.clear();
                    }
                    if !line.is_empty() {
                        line.push(' ');
                    }
                    line.push_str(word);
                }
                if !line.is_empty() {
                    v.widget(format!("{}.body{n}", d.id), Role::Text, line, Rect::from_xywh(x + pad, cy, dw - 2 * pad, v.u(24.0))).tone(Tone::Muted);
                }
                cy = y + pad + title_h + v.u(8.0) + body_h;
            }
            if let Some(f) = &d.field {
                let focused = world.focus.as_deref() == Some(f.id.as_str());
                v.field(&f.id, world.field(&f.id), &f.placeholder, Rect::from_xywh(x + pad, cy, dw - 2 * pad, v.u(44.0)), focused)
                    .submit(format!("sys:dialog:{}", d.buttons.last().map(|b| b.id.as_str()).unwrap_or("")));
                cy += field_h;
            }
            for o in &d.options {
                let row = Rect::from_xywh(x + pad / 2, cy, dw - pad, opt_h);
                v.widget(format!("{}.{}", d.id, o.id), Role::Radio, o.label.clone(), Rect::from_xywh(row.left, row.top, v.u(40.0), opt_h))
                    .checked(o.checked)
                    .click(format!("sys:dialog:{}", o.id));
                v.widget(format!("{}.{}.label", d.id, o.id), Role::Text, o.label.clone(), Rect { left: row.left + v.u(48.0), ..row })
                    .click(format!("sys:dialog:{}", o.id));
                cy += opt_h;
            }
            cy += v.u(16.0);
            // Buttons right-aligned, last one rightmost.
            let gap = v.u(8.0);
            let mut right = x + dw - pad;
            for b in d.buttons.iter().rev() {
                let bw = v.u(if mobile { 72.0 } else { 80.0 }).max(v.u(8.5) * b.label.chars().count() as i32 + v.u(24.0));
                v.widget(format!("{}.{}", d.id, b.id), Role::Button, b.label.clone(), Rect::from_xywh(right - bw, cy, bw, btn_h))
                    .click(format!("sys:dialog:{}", b.id))
                    .tone(b.tone);
                right -= bw + gap;
            }
        }
    }
}
