//! Points, rectangles, sizes, and the coordinate spaces GUI models use.
//!
//! precritic stores every coordinate in *screen pixels of the original screenshot*. Models see other
//! spaces: Qwen2.5-VL and UI-TARS reason in pixels of the *smart-resized* image (the size the vision
//! tower actually receives), Qwen3-VL in a 0–1000 grid. This module converts between them.
//!
//! `smart_resize` follows `qwen-vl-utils` and OS-Oracle's `os-critic-bench/data_formatter.py`
//! exactly, including Python's `round()`, which rounds half to even: a 1078-pixel side is 38.5
//! factors and becomes 38 (1064), not 39.

use serde::{Deserialize, Serialize};

/// A point in some pixel space (screen pixels unless a function says otherwise).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Pixels from the left edge.
    pub x: f64,
    /// Pixels from the top edge.
    pub y: f64,
}

impl Point {
    /// A point at `(x, y)`.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// Euclidean distance to `other`.
    pub fn distance(self, other: Point) -> f64 {
        ((self.x - other.x).powi(2) + (self.y - other.y).powi(2)).sqrt()
    }
}

/// The size of an image or a screen, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Size {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl Size {
    /// A size of `width` x `height`.
    pub const fn new(width: u32, height: u32) -> Self {
        Self { width, height }
    }
}

impl std::fmt::Display for Size {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

/// An axis-aligned rectangle in screen pixels: `[left, right) x [top, bottom)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub struct Rect {
    /// Left edge (inclusive).
    pub left: i32,
    /// Top edge (inclusive).
    pub top: i32,
    /// Right edge (exclusive).
    pub right: i32,
    /// Bottom edge (exclusive).
    pub bottom: i32,
}

impl Rect {
    /// A rectangle from its left/top corner and its size.
    pub const fn from_xywh(x: i32, y: i32, w: i32, h: i32) -> Self {
        Self { left: x, top: y, right: x + w, bottom: y + h }
    }

    /// Width in pixels (0 for an empty rectangle).
    pub fn width(&self) -> i32 {
        (self.right - self.left).max(0)
    }

    /// Height in pixels (0 for an empty rectangle).
    pub fn height(&self) -> i32 {
        (self.bottom - self.top).max(0)
    }

    /// True when the rectangle covers no pixel.
    pub fn is_empty(&self) -> bool {
        self.width() == 0 || self.height() == 0
    }

    /// The centre, the point a careful agent clicks.
    pub fn center(&self) -> Point {
        Point::new(f64::from(self.left) + f64::from(self.width()) / 2.0, f64::from(self.top) + f64::from(self.height()) / 2.0)
    }

    /// True when `p` lies inside (left/top edges inclusive, right/bottom exclusive).
    pub fn contains(&self, p: Point) -> bool {
        p.x >= f64::from(self.left) && p.x < f64::from(self.right) && p.y >= f64::from(self.top) && p.y < f64::from(self.bottom)
    }

    /// The overlap of two rectangles (possibly empty).
    pub fn intersect(&self, other: &Rect) -> Rect {
        Rect { left: self.left.max(other.left), top: self.top.max(other.top), right: self.right.min(other.right), bottom: self.bottom.min(other.bottom) }
    }

    /// The rectangle moved by `(dx, dy)`.
    pub fn translate(&self, dx: i32, dy: i32) -> Rect {
        Rect { left: self.left + dx, top: self.top + dy, right: self.right + dx, bottom: self.bottom + dy }
    }

    /// The rectangle grown by `d` pixels on every side (shrunk when `d` is negative).
    pub fn inflate(&self, d: i32) -> Rect {
        Rect { left: self.left - d, top: self.top - d, right: self.right + d, bottom: self.bottom + d }
    }

    /// Intersection over union with `other`, in `[0, 1]`.
    pub fn iou(&self, other: &Rect) -> f64 {
        let inter = self.intersect(other);
        let i = f64::from(inter.width()) * f64::from(inter.height());
        let u = f64::from(self.width()) * f64::from(self.height()) + f64::from(other.width()) * f64::from(other.height()) - i;
        if u <= 0.0 {
            0.0
        } else {
            i / u
        }
    }
}

/// Parameters of `smart_resize`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ResizeParams {
    /// Both sides become multiples of this (patch size 14 x merge size 2 = 28 for Qwen2.5-VL).
    pub factor: u32,
    /// Lower bound on `width * height` after resizing.
    pub min_pixels: u64,
    /// Upper bound on `width * height` after resizing.
    pub max_pixels: u64,
}

impl ResizeParams {
    /// OS-Oracle's critic evaluation (`data_formatter.py`): `MIN_PIXELS = 4*28*28`,
    /// `MAX_PIXELS = 2560*28*28`.
    pub const OS_ORACLE: ResizeParams = ResizeParams { factor: 28, min_pixels: 4 * 28 * 28, max_pixels: 2560 * 28 * 28 };
    /// UI-TARS-1.5 as OSWorld's `uitars15_v1.py` runs it: `min_pixels = 100*28*28`,
    /// `max_pixels = 16384*28*28`.
    pub const UI_TARS: ResizeParams = ResizeParams { factor: 28, min_pixels: 100 * 28 * 28, max_pixels: 16384 * 28 * 28 };
    /// `qwen-vl-utils` defaults: `min_pixels = 4*28*28`, `max_pixels = 16384*28*28`.
    pub const QWEN_DEFAULT: ResizeParams = ResizeParams { factor: 28, min_pixels: 4 * 28 * 28, max_pixels: 16384 * 28 * 28 };
}

/// Why `smart_resize` refused an input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResizeError {
    /// A side of zero pixels.
    #[error("image size {width}x{height} has an empty side")]
    Empty {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// `qwen-vl-utils` rejects images whose long side is over 200 times the short side.
    #[error("aspect ratio of {width}x{height} is over 200 (qwen-vl-utils MAX_RATIO)")]
    AspectRatio {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// `factor` of zero.
    #[error("resize factor must be positive")]
    ZeroFactor,
}

/// Python's `round()` for the values smart_resize meets: half to even.
pub fn round_half_even(x: f64) -> f64 {
    x.round_ties_even()
}

/// Resize `size` so both sides are multiples of `params.factor` and the area lies within
/// `[min_pixels, max_pixels]`, keeping the aspect ratio as closely as the grid allows.
///
/// Mirrors `qwen_vl_utils.smart_resize(height, width, ...)` (which returns `(h, w)`); this function
/// takes and returns width-first [`Size`]s.
pub fn smart_resize(size: Size, params: ResizeParams) -> Result<Size, ResizeError> {
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    if size.width == 0 || size.height == 0 {
        return Err(ResizeError::Empty { width: size.width, height: size.height });
    }
    if params.factor == 0 {
        return Err(ResizeError::ZeroFactor);
    }
    if w.max(h) / w.min(h) > 200.0 {
        return Err(ResizeError::AspectRatio { width: size.width, height: size.height });
    }
    let f = f64::from(params.factor);
    let mut h_bar = f.max(round_half_even(h / f) * f);
    let mut w_bar = f.max(round_half_even(w / f) * f);
    // The products are below 2^53 for every realistic screen, so f64 is exact here.
    let (min_p, max_p) = (params.min_pixels as f64, params.max_pixels as f64);
    if h_bar * w_bar > max_p {
        let beta = ((h * w) / max_p).sqrt();
        h_bar = f.max((h / beta / f).floor() * f);
        w_bar = f.max((w / beta / f).floor() * f);
    } else if h_bar * w_bar < min_p {
        let beta = (min_p / (h * w)).sqrt();
        h_bar = (h * beta / f).ceil() * f;
        w_bar = (w * beta / f).ceil() * f;
    }
    Ok(Size::new(w_bar as u32, h_bar as u32))
}

/// The spaces coordinates are expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "space")]
pub enum CoordinateSpace {
    /// Pixels of the original screenshot (precritic's own space).
    Screen,
    /// Pixels of the smart-resized image of this size.
    Resized {
        /// The resized size (`w_bar`, `h_bar`).
        size: Size,
    },
    /// A 0–1000 grid over the image (Qwen3-VL).
    Normalized1000,
}

impl CoordinateSpace {
    /// Map a point from screen pixels of a `screen`-sized image into this space. Values are not
    /// rounded; [`round_half_even`] gives what Python's `round()` would print.
    pub fn from_screen(&self, p: Point, screen: Size) -> Point {
        let (sw, sh) = (f64::from(screen.width), f64::from(screen.height));
        match self {
            CoordinateSpace::Screen => p,
            CoordinateSpace::Resized { size } => Point::new(p.x * f64::from(size.width) / sw, p.y * f64::from(size.height) / sh),
            CoordinateSpace::Normalized1000 => Point::new(p.x / sw * 1000.0, p.y / sh * 1000.0),
        }
    }

    /// Map a point given in this space back to screen pixels of a `screen`-sized image.
    pub fn to_screen(&self, p: Point, screen: Size) -> Point {
        let (sw, sh) = (f64::from(screen.width), f64::from(screen.height));
        match self {
            CoordinateSpace::Screen => p,
            CoordinateSpace::Resized { size } => Point::new(p.x * sw / f64::from(size.width), p.y * sh / f64::from(size.height)),
            CoordinateSpace::Normalized1000 => Point::new(p.x / 1000.0 * sw, p.y / 1000.0 * sh),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_resize(w: u32, h: u32, params: ResizeParams, expect: (u32, u32)) {
        let got = smart_resize(Size::new(w, h), params).unwrap();
        assert_eq!((got.width, got.height), expect, "smart_resize({w}x{h}, {params:?})");
    }

    #[test]
    fn smart_resize_matches_python_half_to_even() {
        // 1078/28 = 38.5 rounds to 38 in Python (half to even), not 39.
        check_resize(1078, 1920, ResizeParams::QWEN_DEFAULT, (1064, 1932));
        check_resize(1080, 1920, ResizeParams::QWEN_DEFAULT, (1092, 1932));
        // 70/28 = 2.5 -> 2 (even); 98/28 = 3.5 -> 4 (even).
        check_resize(70, 98, ResizeParams::QWEN_DEFAULT, (56, 112));
    }

    #[test]
    fn smart_resize_os_oracle_fallback_sizes() {
        // data_formatter.py's fallbacks: a 1080x2400 phone maps to 924x2100, and 1176x784 is fixed.
        check_resize(1080, 2400, ResizeParams::OS_ORACLE, (924, 2100));
        check_resize(1176, 784, ResizeParams::OS_ORACLE, (1176, 784));
        check_resize(1920, 1080, ResizeParams::OS_ORACLE, (1876, 1036));
        check_resize(1280, 800, ResizeParams::OS_ORACLE, (1288, 812));
    }

    #[test]
    fn smart_resize_grows_small_images() {
        check_resize(10, 10, ResizeParams::OS_ORACLE, (56, 56));
        check_resize(1920, 1080, ResizeParams::UI_TARS, (1932, 1092));
    }

    #[test]
    fn smart_resize_rejects_degenerate_input() {
        assert!(matches!(smart_resize(Size::new(0, 5), ResizeParams::OS_ORACLE), Err(ResizeError::Empty { .. })));
        assert!(matches!(smart_resize(Size::new(1, 500), ResizeParams::OS_ORACLE), Err(ResizeError::AspectRatio { .. })));
    }

    #[test]
    fn coordinate_spaces_round_trip() {
        let screen = Size::new(1920, 1080);
        let resized = CoordinateSpace::Resized { size: Size::new(1932, 1092) };
        // UI-TARS on 1920x1080: click(start_box='(966,546)') lands on (960, 540).
        let p = resized.to_screen(Point::new(966.0, 546.0), screen);
        assert!((p.x - 960.0).abs() < 1e-9 && (p.y - 540.0).abs() < 1e-9, "{p:?}");
        let back = resized.from_screen(p, screen);
        assert!((back.x - 966.0).abs() < 1e-9 && (back.y - 546.0).abs() < 1e-9);
        let n = CoordinateSpace::Normalized1000.from_screen(Point::new(960.0, 540.0), screen);
        assert_eq!((n.x, n.y), (500.0, 500.0));
        assert_eq!(CoordinateSpace::Normalized1000.to_screen(n, screen), Point::new(960.0, 540.0));
    }

    #[test]
    fn rect_geometry() {
        let r = Rect::from_xywh(10, 20, 100, 50);
        assert!(r.contains(Point::new(10.0, 20.0)));
        assert!(!r.contains(Point::new(110.0, 20.0)));
        assert_eq!(r.center(), Point::new(60.0, 45.0));
        assert!((r.iou(&r) - 1.0).abs() < 1e-12);
        assert_eq!(r.iou(&Rect::from_xywh(500, 500, 1, 1)), 0.0);
    }
}
