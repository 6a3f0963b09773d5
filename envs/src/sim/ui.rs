//! The simulator's widget toolkit: widgets, a view builder with scroll containers, scenes.
//!
//! Apps describe their current screen as a flat list of [`Widget`]s in paint order (an Elm-style
//! `view` function of the world). The same list serves three purposes: it is rendered to pixels
//! (`render.rs`), exported as the accessibility-style element list agents and critics may read,
//! and hit-tested when actions arrive. Widgets scrolled out of view stay in the list, marked
//! `hidden`, so the expert policy knows where they are; they are neither drawn, exported nor hit.

use harness::{Platform, Point, Rect, ScrollState, Size, UiElement};
use serde::{Deserialize, Serialize};

/// What a widget is. Serialised in snake_case into scenes and element lists.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Role {
    /// A background surface.
    Panel,
    /// A top or bottom bar (status bar, app bar, title bar, toolbar).
    Bar,
    /// Plain text.
    Text,
    /// A heading.
    Title,
    /// A push button with a label.
    Button,
    /// A small button with a glyph.
    IconButton,
    /// A floating action button.
    Fab,
    /// A text input.
    TextField,
    /// An on/off switch.
    Switch,
    /// A checkbox.
    Checkbox,
    /// A radio button.
    Radio,
    /// A row of a list.
    ListItem,
    /// A tab.
    Tab,
    /// A filter chip.
    Chip,
    /// A hyperlink.
    Link,
    /// A coloured picture placeholder with a caption.
    Image,
    /// A launcher icon.
    AppIcon,
    /// A chat bubble.
    Bubble,
    /// A spreadsheet cell.
    Cell,
    /// A spreadsheet row/column header.
    HeaderCell,
    /// A keypad key.
    Key,
    /// A scroll container.
    ScrollArea,
    /// A darkening layer behind a modal.
    Scrim,
    /// A modal dialog surface.
    Dialog,
    /// A popup menu surface.
    Menu,
    /// An entry of a popup menu.
    MenuItem,
    /// A thin separator.
    Divider,
    /// A transient message.
    Toast,
}

impl Role {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Role::Panel => "panel",
            Role::Bar => "bar",
            Role::Text => "text",
            Role::Title => "title",
            Role::Button => "button",
            Role::IconButton => "icon_button",
            Role::Fab => "fab",
            Role::TextField => "text_field",
            Role::Switch => "switch",
            Role::Checkbox => "checkbox",
            Role::Radio => "radio",
            Role::ListItem => "list_item",
            Role::Tab => "tab",
            Role::Chip => "chip",
            Role::Link => "link",
            Role::Image => "image",
            Role::AppIcon => "app_icon",
            Role::Bubble => "bubble",
            Role::Cell => "cell",
            Role::HeaderCell => "header_cell",
            Role::Key => "key",
            Role::ScrollArea => "scroll_area",
            Role::Scrim => "scrim",
            Role::Dialog => "dialog",
            Role::Menu => "menu",
            Role::MenuItem => "menu_item",
            Role::Divider => "divider",
            Role::Toast => "toast",
        }
    }

    /// Decoration that accessibility trees leave out.
    fn is_decoration(self) -> bool {
        matches!(self, Role::Panel | Role::Scrim | Role::Divider)
    }
}

/// Colour scheme hint for the renderer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Tone {
    /// Default.
    #[default]
    Normal,
    /// Filled with the accent colour.
    Primary,
    /// Destructive.
    Danger,
    /// Secondary, greyed.
    Muted,
    /// Accent-coloured text or outline.
    Accent,
    /// Dark surface (dark theme, headers).
    Dark,
}

/// What a widget does with input. Messages are app-defined strings (`"open:3"`).
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Handlers {
    pub click: Option<String>,
    pub long_press: Option<String>,
    pub right_click: Option<String>,
    pub double_click: Option<String>,
    /// Submitting a text field (Enter).
    pub submit: Option<String>,
    /// The widget can be dragged; the string identifies it to the app.
    pub drag: Option<String>,
    /// The widget accepts drops.
    pub drop: Option<String>,
}

/// Scroll bookkeeping of a scroll container.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ScrollInfo {
    pub offset: i32,
    pub max: i32,
    pub viewport: Rect,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn is_true(b: &bool) -> bool {
    *b
}

fn yes() -> bool {
    true
}

/// One widget on screen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Widget {
    pub id: String,
    pub role: Role,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub text: String,
    /// Secondary text: a list item's subtitle, a field's placeholder, a glyph.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub detail: String,
    pub rect: Rect,
    /// The visible part of `rect` when a scroll container clips it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip: Option<Rect>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checked: Option<bool>,
    #[serde(default, skip_serializing_if = "is_false")]
    pub focused: bool,
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub enabled: bool,
    #[serde(default, skip_serializing_if = "is_false")]
    pub selected: bool,
    #[serde(default, skip_serializing_if = "is_false")]
    pub modal: bool,
    #[serde(default)]
    pub tone: Tone,
    /// Font size in pixels (0 = the role's default).
    #[serde(default)]
    pub font: u16,
    #[serde(skip)]
    pub hidden: bool,
    #[serde(skip)]
    pub on: Handlers,
    #[serde(skip)]
    pub scroll: Option<ScrollInfo>,
    #[serde(skip)]
    pub layer: u8,
    /// The scroll container this widget scrolls in, if any.
    #[serde(skip)]
    pub container: Option<String>,
    #[serde(skip)]
    pub editable: bool,
    /// Pixels per layout unit of the view that made it (for [`Widget::sp`]).
    #[serde(skip)]
    pub scale: f32,
}

impl Widget {
    pub(crate) fn new(id: impl Into<String>, role: Role, text: impl Into<String>, rect: Rect) -> Self {
        Widget {
            id: id.into(),
            role,
            text: text.into(),
            detail: String::new(),
            rect,
            clip: None,
            checked: None,
            focused: false,
            enabled: true,
            selected: false,
            modal: false,
            tone: Tone::Normal,
            font: 0,
            hidden: false,
            on: Handlers::default(),
            scroll: None,
            layer: 0,
            container: None,
            editable: role == Role::TextField,
            scale: 1.0,
        }
    }

    /// The part of the widget a pointer can reach.
    pub(crate) fn visible_rect(&self) -> Rect {
        match self.clip {
            Some(c) => self.rect.intersect(&c),
            None => self.rect,
        }
    }

    pub(crate) fn is_interactive(&self) -> bool {
        self.enabled
            && !self.hidden
            && (self.editable
                || self.on.click.is_some()
                || self.on.long_press.is_some()
                || self.on.right_click.is_some()
                || self.on.double_click.is_some()
                || self.on.drag.is_some()
                || self.on.drop.is_some())
    }

    /// Share of the widget's height that is visible.
    pub(crate) fn visible_fraction(&self) -> f64 {
        if self.hidden || self.rect.height() == 0 {
            return 0.0;
        }
        f64::from(self.visible_rect().height()) / f64::from(self.rect.height())
    }

    // Builder-style setters used by apps.
    pub(crate) fn click(&mut self, msg: impl Into<String>) -> &mut Self {
        self.on.click = Some(msg.into());
        self
    }
    pub(crate) fn long_press(&mut self, msg: impl Into<String>) -> &mut Self {
        self.on.long_press = Some(msg.into());
        self
    }
    pub(crate) fn right_click(&mut self, msg: impl Into<String>) -> &mut Self {
        self.on.right_click = Some(msg.into());
        self
    }
    pub(crate) fn double_click(&mut self, msg: impl Into<String>) -> &mut Self {
        self.on.double_click = Some(msg.into());
        self
    }
    pub(crate) fn submit(&mut self, msg: impl Into<String>) -> &mut Self {
        self.on.submit = Some(msg.into());
        self
    }
    pub(crate) fn drag(&mut self, what: impl Into<String>) -> &mut Self {
        self.on.drag = Some(what.into());
        self
    }
    pub(crate) fn drop_target(&mut self, what: impl Into<String>) -> &mut Self {
        self.on.drop = Some(what.into());
        self
    }
    pub(crate) fn detail(&mut self, d: impl Into<String>) -> &mut Self {
        self.detail = d.into();
        self
    }
    pub(crate) fn tone(&mut self, t: Tone) -> &mut Self {
        self.tone = t;
        self
    }
    pub(crate) fn checked(&mut self, c: bool) -> &mut Self {
        self.checked = Some(c);
        self
    }
    pub(crate) fn selected(&mut self, s: bool) -> &mut Self {
        self.selected = s;
        self
    }
    pub(crate) fn enabled(&mut self, e: bool) -> &mut Self {
        self.enabled = e;
        self
    }
    pub(crate) fn font(&mut self, px: u16) -> &mut Self {
        self.font = px;
        self
    }
    /// Font size in layout units (scaled like every other dimension).
    pub(crate) fn sp(&mut self, size: f32) -> &mut Self {
        self.font = (size * self.scale).round() as u16;
        self
    }
}

/// The screen as built for one state of the world.
#[derive(Debug, Clone, Default)]
pub(crate) struct View {
    pub widgets: Vec<Widget>,
}

impl View {
    pub(crate) fn get(&self, id: &str) -> Option<&Widget> {
        self.widgets.iter().find(|w| w.id == id)
    }

    /// The topmost layer that takes input (a modal dialog's layer when one is open).
    fn input_layer(&self) -> u8 {
        self.widgets.iter().filter(|w| w.modal && !w.hidden).map(|w| w.layer).max().unwrap_or(0)
    }

    /// The interactive widget under `p`, respecting modality and clipping.
    pub(crate) fn hit(&self, p: Point) -> Option<&Widget> {
        let layer = self.input_layer();
        self.widgets.iter().rev().filter(|w| w.layer >= layer && w.is_interactive()).find(|w| w.visible_rect().contains(p))
    }

    /// The scroll container under `p` (topmost, input layer only).
    pub(crate) fn scroll_area_at(&self, p: Point) -> Option<&Widget> {
        let layer = self.input_layer();
        self.widgets.iter().rev().filter(|w| w.layer >= layer && w.scroll.is_some() && !w.hidden).find(|w| w.rect.contains(p))
    }

    /// The focused text field, when it is on screen.
    pub(crate) fn focused_field(&self) -> Option<&Widget> {
        self.widgets.iter().find(|w| w.focused && w.editable && !w.hidden)
    }

    /// The accessibility-style export.
    pub(crate) fn elements(&self) -> Vec<UiElement> {
        self.widgets
            .iter()
            .filter(|w| !w.hidden && !w.role.is_decoration() && !w.visible_rect().is_empty())
            .map(|w| UiElement {
                id: w.id.clone(),
                role: w.role.name().to_string(),
                text: match w.role {
                    Role::TextField if w.text.is_empty() => w.detail.clone(),
                    _ => w.text.clone(),
                },
                bounds: w.visible_rect(),
                clickable: w.on.click.is_some() || w.on.long_press.is_some() || w.on.right_click.is_some() || w.on.double_click.is_some(),
                editable: w.editable,
                focused: w.focused,
                enabled: w.enabled,
                checked: w.checked,
                scrollable: w.scroll.is_some(),
                scroll: w.scroll.map(|s| ScrollState { can_scroll_up: s.offset > 0, can_scroll_down: s.offset < s.max }),
                modal: w.modal,
            })
            .collect()
    }
}

/// Everything the renderer needs, and nothing more: this is what a scene file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Scene {
    pub platform: Platform,
    pub width: u32,
    pub height: u32,
    /// Dark theme (Settings > Display > Dark theme on the phone).
    #[serde(default, skip_serializing_if = "is_false")]
    pub dark: bool,
    pub widgets: Vec<Widget>,
}

impl Scene {
    pub(crate) fn from_view(view: &View, platform: Platform, size: Size, dark: bool) -> Scene {
        Scene {
            platform,
            width: size.width,
            height: size.height,
            dark,
            widgets: view.widgets.iter().filter(|w| !w.hidden && !w.visible_rect().is_empty()).cloned().collect(),
        }
    }
}

/// Builds a [`View`]: assigns layers, applies scroll offsets and clipping.
#[derive(Debug)]
pub(crate) struct ViewBuilder {
    pub size: Size,
    /// Pixels per layout unit (dp on the phone, px elsewhere).
    pub scale: f32,
    widgets: Vec<Widget>,
    layer: u8,
    scroll: Vec<(String, Rect, i32)>,
}

impl ViewBuilder {
    pub(crate) fn new(platform: Platform, size: Size) -> Self {
        let scale = match platform {
            Platform::Mobile => 2.625,
            Platform::Desktop | Platform::Web => 1.0,
        };
        ViewBuilder { size, scale, widgets: Vec::new(), layer: 0, scroll: Vec::new() }
    }

    /// Layout units to pixels.
    pub(crate) fn u(&self, x: f32) -> i32 {
        (x * self.scale).round() as i32
    }

    /// Font size for a role in pixels.
    pub(crate) fn font_px(&self, sp: f32) -> u16 {
        (sp * self.scale).round() as u16
    }

    pub(crate) fn width(&self) -> i32 {
        self.size.width as i32
    }

    pub(crate) fn height(&self) -> i32 {
        self.size.height as i32
    }

    /// Add a widget (rect in content coordinates when inside a scroll area).
    pub(crate) fn add(&mut self, mut w: Widget) -> &mut Widget {
        w.layer = self.layer;
        w.scale = self.scale;
        if let Some((id, viewport, offset)) = self.scroll.last() {
            w.rect = w.rect.translate(0, viewport.top - offset);
            w.clip = Some(*viewport);
            w.container = Some(id.clone());
            w.hidden = w.rect.intersect(viewport).is_empty();
        }
        self.widgets.push(w);
        let n = self.widgets.len() - 1;
        &mut self.widgets[n]
    }

    pub(crate) fn widget(&mut self, id: impl Into<String>, role: Role, text: impl Into<String>, rect: Rect) -> &mut Widget {
        self.add(Widget::new(id, role, text, rect))
    }

    /// A text field showing `value` (or `placeholder` when empty).
    pub(crate) fn field(&mut self, id: &str, value: &str, placeholder: &str, rect: Rect, focused: bool) -> &mut Widget {
        let w = self.add(Widget::new(id, Role::TextField, value, rect));
        w.detail = placeholder.to_string();
        w.focused = focused;
        w
    }

    /// Start a vertical scroll container over `viewport` with `content_height` of content. Returns
    /// the clamped offset; widgets added until [`ViewBuilder::end_scroll`] are positioned relative
    /// to the content's top and clipped to the viewport.
    pub(crate) fn begin_scroll(&mut self, id: &str, viewport: Rect, content_height: i32, offset: i32) -> i32 {
        let max = (content_height - viewport.height()).max(0);
        let offset = offset.clamp(0, max);
        let mut w = Widget::new(id, Role::ScrollArea, "", viewport);
        w.scroll = Some(ScrollInfo { offset, max, viewport });
        w.layer = self.layer;
        self.widgets.push(w);
        self.scroll.push((id.to_string(), viewport, offset));
        offset
    }

    pub(crate) fn end_scroll(&mut self) {
        self.scroll.pop();
    }

    /// Start a modal layer: a scrim over everything, then a dialog surface.
    pub(crate) fn begin_modal(&mut self, id: &str, surface: Rect, role: Role) -> &mut Widget {
        self.layer += 1;
        if role == Role::Dialog {
            let full = Rect::from_xywh(0, 0, self.width(), self.height());
            let mut scrim = Widget::new(format!("{id}.scrim"), Role::Scrim, "", full);
            scrim.layer = self.layer;
            self.widgets.push(scrim);
        }
        let mut w = Widget::new(id, role, "", surface);
        w.layer = self.layer;
        w.modal = role == Role::Dialog;
        self.widgets.push(w);
        let n = self.widgets.len() - 1;
        &mut self.widgets[n]
    }

    pub(crate) fn finish(self) -> View {
        View { widgets: self.widgets }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scroll_areas_clip_and_hide() {
        let mut v = ViewBuilder::new(Platform::Desktop, Size::new(400, 400));
        let off = v.begin_scroll("list", Rect::from_xywh(0, 100, 400, 200), 1000, 150);
        assert_eq!(off, 150);
        for i in 0..10 {
            v.widget(format!("row{i}"), Role::ListItem, format!("Row {i}"), Rect::from_xywh(0, i * 100, 400, 100)).click(format!("open:{i}"));
        }
        v.end_scroll();
        let view = v.finish();
        // Row 1 spans content 100..200, i.e. screen 50..150, clipped to 100..150.
        assert_eq!(view.get("row1").unwrap().visible_rect(), Rect::from_xywh(0, 100, 400, 50));
        assert!(view.get("row5").unwrap().hidden);
        assert_eq!(view.hit(Point::new(10.0, 120.0)).unwrap().id, "row1");
        assert!(view.hit(Point::new(10.0, 90.0)).is_none(), "clipped part is not hittable");
        let els = view.elements();
        assert!(els.iter().all(|e| e.id != "row5"));
        let list = els.iter().find(|e| e.id == "list").unwrap();
        assert_eq!(list.scroll, Some(ScrollState { can_scroll_up: true, can_scroll_down: true }));
    }

    #[test]
    fn modal_layers_block_input_below() {
        let mut v = ViewBuilder::new(Platform::Mobile, Size::new(1080, 2400));
        v.widget("behind", Role::Button, "Behind", Rect::from_xywh(0, 0, 1080, 2400)).click("x");
        v.begin_modal("dlg", Rect::from_xywh(100, 900, 880, 600), Role::Dialog);
        v.widget("ok", Role::Button, "OK", Rect::from_xywh(700, 1350, 200, 100)).click("ok");
        let view = v.finish();
        assert_eq!(view.hit(Point::new(750.0, 1400.0)).unwrap().id, "ok");
        assert!(view.hit(Point::new(10.0, 10.0)).is_none());
    }
}
