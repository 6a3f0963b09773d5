//! Rasterises a [`Scene`] into an RGB PNG: flat shapes and anti-aliased text in DejaVu Sans.
//!
//! Deterministic by construction (integer geometry, one bundled font, no system state), so a
//! scene's content id names its pixels. The fonts are bundled (`envs/assets/`, Bitstream Vera
//! licence) so screenshots are the same on every machine.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use harness::{Platform, Rect};

use super::ui::{Role, Scene, Tone, Widget};

pub(crate) static REGULAR: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static BOLD: &[u8] = include_bytes!("../../assets/DejaVuSans-Bold.ttf");

fn fonts() -> Option<&'static (FontRef<'static>, FontRef<'static>)> {
    static FONTS: OnceLock<Option<(FontRef<'static>, FontRef<'static>)>> = OnceLock::new();
    FONTS.get_or_init(|| Some((FontRef::try_from_slice(REGULAR).ok()?, FontRef::try_from_slice(BOLD).ok()?))).as_ref()
}

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rgb(pub u8, pub u8, pub u8);

struct Palette {
    background: Rgb,
    surface: Rgb,
    text: Rgb,
    muted: Rgb,
    accent: Rgb,
    accent_soft: Rgb,
    danger: Rgb,
    divider: Rgb,
    bar: Rgb,
    field: Rgb,
    dark: Rgb,
}

const LIGHT: Palette = Palette {
    background: Rgb(246, 246, 250),
    surface: Rgb(255, 255, 255),
    text: Rgb(28, 27, 31),
    muted: Rgb(108, 108, 116),
    accent: Rgb(63, 81, 181),
    accent_soft: Rgb(220, 225, 250),
    danger: Rgb(198, 40, 40),
    divider: Rgb(221, 221, 227),
    bar: Rgb(236, 239, 241),
    field: Rgb(255, 255, 255),
    dark: Rgb(38, 50, 56),
};

const DARK: Palette = Palette {
    background: Rgb(18, 18, 18),
    surface: Rgb(32, 32, 34),
    text: Rgb(236, 236, 236),
    muted: Rgb(160, 160, 168),
    accent: Rgb(140, 158, 255),
    accent_soft: Rgb(48, 56, 96),
    danger: Rgb(239, 83, 80),
    divider: Rgb(60, 60, 66),
    bar: Rgb(40, 40, 44),
    field: Rgb(40, 40, 44),
    dark: Rgb(12, 12, 12),
};

const WHITE: Rgb = Rgb(255, 255, 255);

/// An RGB pixel buffer with clipped drawing primitives.
pub(crate) struct Canvas {
    pub width: i32,
    pub height: i32,
    pub pixels: Vec<u8>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Align {
    Left,
    Center,
}

impl Canvas {
    pub(crate) fn new(width: u32, height: u32, fill: Rgb) -> Canvas {
        let n = width as usize * height as usize;
        let mut pixels = Vec::with_capacity(n * 3);
        for _ in 0..n {
            pixels.extend_from_slice(&[fill.0, fill.1, fill.2]);
        }
        Canvas { width: width as i32, height: height as i32, pixels }
    }

    fn bounds(&self) -> Rect {
        Rect::from_xywh(0, 0, self.width, self.height)
    }

    #[cfg(test)]
    pub(crate) fn pixel(&self, x: i32, y: i32) -> Option<Rgb> {
        if x < 0 || y < 0 || x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        Some(Rgb(self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]))
    }

    fn blend(&mut self, x: i32, y: i32, c: Rgb, alpha: f32, clip: &Rect) {
        if x < clip.left || y < clip.top || x >= clip.right || y >= clip.bottom {
            return;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        let a = alpha.clamp(0.0, 1.0);
        let mix = |dst: u8, src: u8| -> u8 { (f32::from(dst) * (1.0 - a) + f32::from(src) * a).round() as u8 };
        self.pixels[i] = mix(self.pixels[i], c.0);
        self.pixels[i + 1] = mix(self.pixels[i + 1], c.1);
        self.pixels[i + 2] = mix(self.pixels[i + 2], c.2);
    }

    pub(crate) fn fill_rect(&mut self, r: Rect, c: Rgb, clip: &Rect) {
        let r = r.intersect(clip).intersect(&self.bounds());
        if r.is_empty() {
            return;
        }
        let row: Vec<u8> = (0..r.width()).flat_map(|_| [c.0, c.1, c.2]).collect();
        for y in r.top..r.bottom {
            let start = (y as usize * self.width as usize + r.left as usize) * 3;
            self.pixels[start..start + row.len()].copy_from_slice(&row);
        }
    }

    fn blend_rect(&mut self, r: Rect, c: Rgb, alpha: f32, clip: &Rect) {
        let r = r.intersect(clip).intersect(&self.bounds());
        for y in r.top..r.bottom {
            for x in r.left..r.right {
                self.blend(x, y, c, alpha, clip);
            }
        }
    }

    /// A rectangle with rounded corners of radius `rad` (no anti-aliasing at the corners).
    fn fill_round(&mut self, r: Rect, rad: i32, c: Rgb, clip: &Rect) {
        let rad = rad.min(r.width() / 2).min(r.height() / 2).max(0);
        if rad == 0 {
            return self.fill_rect(r, c, clip);
        }
        for dy in 0..r.height() {
            let y = r.top + dy;
            let edge = if dy < rad {
                rad - dy
            } else if dy >= r.height() - rad {
                dy - (r.height() - rad) + 1
            } else {
                0
            };
            let inset = if edge > 0 {
                let d = f64::from(edge) - 0.5;
                let rr = f64::from(rad);
                (rr - (rr * rr - d * d).max(0.0).sqrt()).round() as i32
            } else {
                0
            };
            self.fill_rect(Rect { left: r.left + inset, top: y, right: r.right - inset, bottom: y + 1 }, c, clip);
        }
    }

    fn stroke_round(&mut self, r: Rect, rad: i32, w: i32, c: Rgb, inner: Rgb, clip: &Rect) {
        self.fill_round(r, rad, c, clip);
        self.fill_round(r.inflate(-w), (rad - w).max(0), inner, clip);
    }

    fn fill_circle(&mut self, cx: i32, cy: i32, rad: i32, c: Rgb, clip: &Rect) {
        for dy in -rad..=rad {
            for dx in -rad..=rad {
                let d = f64::from(dx * dx + dy * dy).sqrt();
                let cover = (f64::from(rad) + 0.5 - d).clamp(0.0, 1.0) as f32;
                if cover > 0.0 {
                    self.blend(cx + dx, cy + dy, c, cover, clip);
                }
            }
        }
    }

    fn text_width(&self, text: &str, px: f32, bold: bool) -> f32 {
        let Some((regular, heavy)) = fonts() else { return 0.0 };
        let font = if bold { heavy } else { regular };
        let sf = font.as_scaled(PxScale::from(px));
        text.chars().map(|ch| sf.h_advance(font.glyph_id(ch))).sum()
    }

    /// Draw one line of text with its baseline at `baseline`, starting at `x`.
    #[allow(clippy::too_many_arguments)]
    fn draw_text(&mut self, x: f32, baseline: f32, text: &str, px: f32, c: Rgb, bold: bool, clip: &Rect) {
        let Some((regular, heavy)) = fonts() else { return };
        let font = if bold { heavy } else { regular };
        let scale = PxScale::from(px);
        let sf = font.as_scaled(scale);
        let mut pen = x;
        let mut prev = None;
        for ch in text.chars() {
            let id = font.glyph_id(ch);
            if let Some(p) = prev {
                pen += sf.kern(p, id);
            }
            let glyph = id.with_scale_and_position(scale, ab_glyph::point(pen, baseline));
            if let Some(outline) = font.outline_glyph(glyph) {
                let b = outline.px_bounds();
                let (ox, oy) = (b.min.x as i32, b.min.y as i32);
                outline.draw(|gx, gy, cover| {
                    if cover > 0.01 {
                        self.blend(ox + gx as i32, oy + gy as i32, c, cover, clip);
                    }
                });
            }
            pen += sf.h_advance(id);
            prev = Some(id);
        }
    }

    /// Text fitted into `r`: vertically centred, left-aligned with `pad` or centred, with an
    /// ellipsis when it does not fit.
    #[allow(clippy::too_many_arguments)]
    fn text_in(&mut self, r: Rect, text: &str, px: f32, c: Rgb, bold: bool, align: Align, pad: i32, clip: &Rect) {
        if text.is_empty() || r.is_empty() {
            return;
        }
        let avail = (r.width() - 2 * pad) as f32;
        let mut shown = text.to_string();
        if self.text_width(&shown, px, bold) > avail {
            let mut chars: Vec<char> = text.chars().collect();
            while !chars.is_empty() {
                chars.pop();
                let candidate: String = chars.iter().collect::<String>() + "…";
                if self.text_width(&candidate, px, bold) <= avail {
                    shown = candidate;
                    break;
                }
            }
            if chars.is_empty() {
                shown = "…".into();
            }
        }
        let w = self.text_width(&shown, px, bold);
        let x = match align {
            Align::Left => (r.left + pad) as f32,
            Align::Center => r.left as f32 + (r.width() as f32 - w) / 2.0,
        };
        // Centre the cap height (about 0.72 em for DejaVu Sans) in the box.
        let baseline = r.top as f32 + r.height() as f32 / 2.0 + px * 0.36;
        let cl = clip.intersect(&r.inflate(2));
        self.draw_text(x, baseline, &shown, px, c, bold, &cl);
    }

    fn to_png(&self) -> Result<Vec<u8>, String> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::Fast);
            let mut w = enc.write_header().map_err(|e| e.to_string())?;
            w.write_image_data(&self.pixels).map_err(|e| e.to_string())?;
        }
        Ok(out)
    }
}

fn default_font(role: Role, platform: Platform) -> f32 {
    let s = match platform {
        Platform::Mobile => 2.625,
        _ => 1.0,
    };
    let base = match platform {
        Platform::Mobile => 16.0,
        _ => 15.0,
    };
    s * match role {
        Role::Title => base * 1.35,
        Role::Bar => base * 1.2,
        Role::Key => base * 1.5,
        Role::Fab | Role::IconButton => base * 1.4,
        Role::HeaderCell | Role::Cell => base * 0.95,
        _ => base,
    }
}

fn hash_colour(id: &str) -> Rgb {
    let mut h: u32 = 2_166_136_261;
    for b in id.bytes() {
        h = (h ^ u32::from(b)).wrapping_mul(16_777_619);
    }
    let hues = [
        Rgb(239, 83, 80),
        Rgb(66, 165, 245),
        Rgb(102, 187, 106),
        Rgb(255, 167, 38),
        Rgb(171, 71, 188),
        Rgb(38, 166, 154),
        Rgb(141, 110, 99),
        Rgb(92, 107, 192),
    ];
    hues[(h as usize) % hues.len()]
}

fn draw_widget(cv: &mut Canvas, w: &Widget, pal: &Palette, platform: Platform) {
    let full = cv.bounds();
    let clip = w.clip.map(|c| c.intersect(&full)).unwrap_or(full);
    let r = w.rect;
    let px = if w.font > 0 { f32::from(w.font) } else { default_font(w.role, platform) };
    let u = |x: f32| -> i32 {
        (x * match platform {
            Platform::Mobile => 2.625,
            _ => 1.0,
        })
        .round() as i32
    };
    let text_c = if !w.enabled { pal.muted } else { pal.text };
    match w.role {
        Role::Panel => {
            let c = match w.tone {
                Tone::Dark => pal.dark,
                Tone::Muted => pal.background,
                Tone::Primary => pal.accent,
                _ => pal.surface,
            };
            cv.fill_rect(r, c, &clip);
        }
        Role::Bar => {
            let (bg, fg) = match w.tone {
                Tone::Primary => (pal.accent, WHITE),
                Tone::Dark => (pal.dark, WHITE),
                Tone::Muted => (pal.background, pal.muted),
                _ => (pal.bar, pal.text),
            };
            cv.fill_rect(r, bg, &clip);
            cv.text_in(r, &w.text, px, fg, w.tone == Tone::Primary, Align::Left, u(16.0), &clip);
            if !w.detail.is_empty() {
                let tw = cv.text_width(&w.detail, px * 0.9, false) as i32;
                let dr = Rect { left: r.right - tw - u(16.0) * 2 - 8, ..r };
                cv.text_in(dr, &w.detail, px * 0.9, fg, false, Align::Left, u(16.0), &clip);
            }
        }
        Role::Text | Role::Title => {
            let c = match w.tone {
                Tone::Muted => pal.muted,
                Tone::Accent => pal.accent,
                Tone::Danger => pal.danger,
                Tone::Primary => WHITE,
                _ => text_c,
            };
            cv.text_in(r, &w.text, px, c, w.role == Role::Title, Align::Left, 0, &clip);
        }
        Role::Button => {
            let rad = u(8.0);
            match w.tone {
                Tone::Primary => {
                    cv.fill_round(r, rad, if w.enabled { pal.accent } else { pal.divider }, &clip);
                    cv.text_in(r, &w.text, px, WHITE, true, Align::Center, 0, &clip);
                }
                Tone::Danger => {
                    cv.fill_round(r, rad, pal.danger, &clip);
                    cv.text_in(r, &w.text, px, WHITE, true, Align::Center, 0, &clip);
                }
                Tone::Accent => cv.text_in(r, &w.text, px, pal.accent, true, Align::Center, 0, &clip),
                _ => {
                    cv.stroke_round(r, rad, u(1.0).max(1), pal.divider, if w.selected { pal.accent_soft } else { pal.surface }, &clip);
                    cv.text_in(r, &w.text, px, text_c, false, Align::Center, 0, &clip);
                }
            }
        }
        Role::IconButton => {
            if w.selected {
                cv.fill_round(r, r.height() / 2, pal.accent_soft, &clip);
            }
            let glyph = if w.detail.is_empty() { &w.text } else { &w.detail };
            let c = match w.tone {
                Tone::Accent | Tone::Primary => pal.accent,
                Tone::Danger => pal.danger,
                Tone::Muted => pal.muted,
                _ => text_c,
            };
            cv.text_in(r, glyph, px, c, false, Align::Center, 0, &clip);
        }
        Role::Fab => {
            cv.fill_round(r, u(16.0), pal.accent, &clip);
            cv.text_in(r, if w.detail.is_empty() { "+" } else { &w.detail }, px, WHITE, true, Align::Center, 0, &clip);
        }
        Role::TextField => {
            let border = if w.focused { pal.accent } else { pal.divider };
            let bw = if w.focused { u(2.0).max(2) } else { u(1.0).max(1) };
            cv.stroke_round(r, u(4.0), bw, border, pal.field, &clip);
            let pad = u(12.0);
            if w.selected && !w.text.is_empty() {
                // Selected text (a field that replaces its content on the next keystroke).
                let tw = cv.text_width(&w.text, px, false).min((r.width() - 2 * pad) as f32) as i32;
                cv.fill_rect(
                    Rect { left: r.left + pad - 2, right: r.left + pad + tw + 2, top: r.top + r.height() / 5, bottom: r.bottom - r.height() / 5 },
                    pal.accent_soft,
                    &clip,
                );
            }
            if w.text.is_empty() {
                cv.text_in(r, &w.detail, px, pal.muted, false, Align::Left, pad, &clip);
            } else {
                cv.text_in(r, &w.text, px, text_c, false, Align::Left, pad, &clip);
            }
            if w.focused {
                let tw = cv.text_width(&w.text, px, false).min((r.width() - 2 * pad) as f32) as i32;
                let x = r.left + pad + tw + 2;
                cv.fill_rect(Rect { left: x, top: r.top + r.height() / 4, right: x + u(1.5).max(2), bottom: r.bottom - r.height() / 4 }, pal.accent, &clip);
            }
        }
        Role::Switch => {
            let on = w.checked.unwrap_or(false);
            let tw = u(36.0);
            let th = u(20.0);
            let track = Rect::from_xywh(r.left + (r.width() - tw) / 2, r.top + (r.height() - th) / 2, tw, th);
            cv.fill_round(track, th / 2, if on { pal.accent } else { pal.divider }, &clip);
            let kr = th / 2 - u(2.0);
            let kx = if on { track.right - th / 2 } else { track.left + th / 2 };
            cv.fill_circle(kx, track.top + th / 2, kr, WHITE, &clip);
        }
        Role::Checkbox => {
            let s = r.height().min(r.width()).min(u(20.0));
            let b = Rect::from_xywh(r.left + (r.width() - s) / 2, r.top + (r.height() - s) / 2, s, s);
            if w.checked.unwrap_or(false) {
                cv.fill_round(b, u(3.0), pal.accent, &clip);
                cv.text_in(b, "✓", s as f32 * 0.9, WHITE, true, Align::Center, 0, &clip);
            } else {
                cv.stroke_round(b, u(3.0), u(2.0).max(2), pal.muted, pal.surface, &clip);
            }
        }
        Role::Radio => {
            let rad = r.height().min(r.width()).min(u(20.0)) / 2;
            let (cx, cy) = (r.left + r.width() / 2, r.top + r.height() / 2);
            let on = w.checked.unwrap_or(false);
            cv.fill_circle(cx, cy, rad, if on { pal.accent } else { pal.muted }, &clip);
            cv.fill_circle(cx, cy, rad - u(2.0).max(2), pal.surface, &clip);
            if on {
                cv.fill_circle(cx, cy, rad / 2, pal.accent, &clip);
            }
        }
        Role::ListItem => {
            cv.fill_rect(r, if w.selected { pal.accent_soft } else { pal.surface }, &clip);
            let pad = u(16.0);
            if w.detail.is_empty() {
                cv.text_in(r, &w.text, px, text_c, w.tone == Tone::Accent, Align::Left, pad, &clip);
            } else {
                let top = Rect { bottom: r.top + r.height() * 55 / 100, ..r };
                let bottom = Rect { top: r.top + r.height() * 50 / 100, bottom: r.bottom - r.height() / 10, ..r };
                cv.text_in(top, &w.text, px, text_c, w.tone == Tone::Accent, Align::Left, pad, &clip);
                cv.text_in(bottom, &w.detail, px * 0.85, pal.muted, false, Align::Left, pad, &clip);
            }
            cv.fill_rect(Rect { top: r.bottom - 1, ..r }, pal.divider, &clip);
        }
        Role::Tab => {
            let c = if w.selected { pal.accent } else { pal.muted };
            cv.text_in(r, &w.text, px, c, w.selected, Align::Center, 0, &clip);
            if w.selected {
                cv.fill_rect(Rect { top: r.bottom - u(3.0).max(2), ..r }, pal.accent, &clip);
            }
        }
        Role::Chip => {
            if w.selected {
                cv.fill_round(r, r.height() / 2, pal.accent_soft, &clip);
            } else {
                cv.stroke_round(r, r.height() / 2, u(1.0).max(1), pal.divider, pal.surface, &clip);
            }
            cv.text_in(r, &w.text, px * 0.9, if w.selected { pal.accent } else { text_c }, w.selected, Align::Center, 0, &clip);
        }
        Role::Link => {
            cv.text_in(r, &w.text, px, pal.accent, false, Align::Left, 0, &clip);
            let tw = cv.text_width(&w.text, px, false).min(r.width() as f32) as i32;
            let y = r.top + r.height() / 2 + (px * 0.5) as i32;
            cv.fill_rect(Rect { left: r.left, top: y, right: r.left + tw, bottom: y + 1 }, pal.accent, &clip);
        }
        Role::Image => {
            cv.fill_round(r, u(6.0), hash_colour(&w.text), &clip);
            cv.text_in(r, &w.text, px, WHITE, true, Align::Center, 0, &clip);
        }
        Role::AppIcon => {
            let s = r.width().min(r.height() - u(20.0)).max(1);
            let icon = Rect::from_xywh(r.left + (r.width() - s) / 2, r.top, s, s);
            cv.fill_round(icon, s / 4, hash_colour(&w.text), &clip);
            let initial: String = w.text.chars().take(1).collect();
            cv.text_in(icon, &initial, s as f32 * 0.5, WHITE, true, Align::Center, 0, &clip);
            let label = Rect { top: icon.bottom, ..r };
            cv.text_in(label, &w.text, px * 0.8, text_c, false, Align::Center, 0, &clip);
        }
        Role::Bubble => {
            let (bg, fg) = if w.tone == Tone::Primary { (pal.accent, WHITE) } else { (pal.bar, pal.text) };
            cv.fill_round(r, u(14.0), bg, &clip);
            cv.text_in(r, &w.text, px, fg, false, Align::Left, u(12.0), &clip);
        }
        Role::Cell | Role::HeaderCell => {
            let header = w.role == Role::HeaderCell;
            cv.fill_rect(r, if header { pal.bar } else { pal.surface }, &clip);
            cv.fill_rect(Rect { top: r.bottom - 1, ..r }, pal.divider, &clip);
            cv.fill_rect(Rect { left: r.right - 1, ..r }, pal.divider, &clip);
            let bold = header || w.tone == Tone::Accent;
            cv.text_in(r, &w.text, px, text_c, bold, if header { Align::Center } else { Align::Left }, u(4.0), &clip);
            if w.selected {
                let b = u(2.0).max(2);
                for edge in [Rect { bottom: r.top + b, ..r }, Rect { top: r.bottom - b, ..r }, Rect { right: r.left + b, ..r }, Rect { left: r.right - b, ..r }]
                {
                    cv.fill_rect(edge, pal.accent, &clip);
                }
            }
        }
        Role::Key => {
            cv.fill_round(r.inflate(-u(3.0)), u(8.0), pal.bar, &clip);
            cv.text_in(r, &w.text, px, text_c, false, Align::Center, 0, &clip);
        }
        Role::ScrollArea => {
            if let Some(s) = w.scroll {
                if s.max > 0 {
                    let vh = s.viewport.height();
                    let content = vh + s.max;
                    let thumb_h = (vh * vh / content).max(u(24.0));
                    let top = s.viewport.top + (vh - thumb_h) * s.offset / s.max.max(1);
                    let tw = u(3.0).max(3);
                    cv.fill_round(Rect::from_xywh(s.viewport.right - tw - 2, top, tw, thumb_h), tw / 2, pal.muted, &full);
                }
            }
        }
        Role::Scrim => cv.blend_rect(r, Rgb(0, 0, 0), 0.45, &clip),
        Role::Dialog => {
            cv.fill_round(r.inflate(u(1.0).max(1)), u(16.0), pal.divider, &clip);
            cv.fill_round(r, u(16.0), pal.surface, &clip);
        }
        Role::Menu => {
            cv.fill_rect(r.translate(2, 3), Rgb(170, 170, 178), &clip);
            cv.fill_rect(r, pal.surface, &clip);
            cv.fill_rect(Rect { bottom: r.top + 1, ..r }, pal.divider, &clip);
        }
        Role::MenuItem => {
            let c = if w.tone == Tone::Danger { pal.danger } else { text_c };
            cv.text_in(r, &w.text, px, c, false, Align::Left, u(12.0), &clip);
        }
        Role::Divider => cv.fill_rect(r, pal.divider, &clip),
        Role::Toast => {
            cv.fill_round(r, r.height() / 2, Rgb(50, 50, 54), &clip);
            cv.text_in(r, &w.text, px, WHITE, false, Align::Center, 0, &clip);
        }
    }
}

/// Render a scene to pixels.
pub(crate) fn rasterize(scene: &Scene) -> Canvas {
    let pal = if scene.dark { &DARK } else { &LIGHT };
    let mut cv = Canvas::new(scene.width, scene.height, pal.background);
    for w in &scene.widgets {
        draw_widget(&mut cv, w, pal, scene.platform);
    }
    cv
}

/// Render a scene description (the JSON of a [`Scene`]) to PNG bytes. This is the
/// [`harness::observation::SceneRenderer`] of simulator screenshots.
pub fn render_scene_png(scene_json: &[u8]) -> Result<Vec<u8>, String> {
    let scene: Scene = serde_json::from_slice(scene_json).map_err(|e| format!("not a simulator scene: {e}"))?;
    if fonts().is_none() {
        return Err("the bundled font could not be loaded".into());
    }
    rasterize(&scene).to_png()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::ui::{View, Widget};
    use harness::Size;

    #[test]
    fn draws_text_legibly_and_deterministically() {
        let mut w = Widget::new("t", Role::Title, "Contacts", Rect::from_xywh(10, 10, 600, 120));
        w.font = 60;
        let view = View { widgets: vec![w] };
        let scene = Scene::from_view(&view, Platform::Mobile, Size::new(640, 160), false);
        let cv = rasterize(&scene);
        let dark_pixels = cv.pixels.chunks(3).filter(|p| p[0] < 100 && p[1] < 100 && p[2] < 100).count();
        assert!(dark_pixels > 1000, "text was drawn ({dark_pixels} dark pixels)");
        let json = serde_json::to_vec(&scene).unwrap();
        let a = render_scene_png(&json).unwrap();
        let b = render_scene_png(&json).unwrap();
        assert_eq!(a, b, "same scene, same bytes");
        assert_eq!(&a[1..4], b"PNG");
    }

    #[test]
    fn switch_shows_its_state() {
        let mut on = Widget::new("s", Role::Switch, "", Rect::from_xywh(0, 0, 120, 60));
        on.checked = Some(true);
        let scene = Scene { platform: Platform::Desktop, width: 120, height: 60, dark: false, widgets: vec![on] };
        let cv = rasterize(&scene);
        // The left part of an "on" track is accent-coloured.
        assert_eq!(cv.pixel(51, 30), Some(LIGHT.accent));
    }
}
