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

mod input;
mod view;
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
