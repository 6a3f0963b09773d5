//! What every action does: presses, typing and keys, scrolling, drags, Back and Home, and the
//! interruptions that fire after a step.

use super::*;

impl World {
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
