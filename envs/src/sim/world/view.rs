//! What the world looks like: the view (screens, chrome, dialogs, menus, the cursor) built from
//! the state after every change.

use super::*;

impl World {
    pub(super) fn build_view(&self) -> View {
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
