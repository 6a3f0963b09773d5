//! Image preprocessing as OS-Oracle's evaluation runs it: qwen-vl-utils' `to_rgb` (RGBA pasted on
//! white with the alpha as mask, PIL's integer arithmetic), then transformers'
//! `Qwen2VLImageProcessor` (the slow, PIL-based processor): smart_resize
//! (half-to-even), PIL's BICUBIC resampling on 8-bit data (separable, antialiased, fixed-point),
//! rescale by 1/255, CLIP mean/std, two identical frames, and the patch flattening order
//! (t, merge row, merge col, row in block, col in block) × (C, T, py, px).
//!
//! PIL resamples in two separable passes, each rounded to 8 bits, so their order changes pixels
//! by ±1 here and there. Pillow ≤ 12.3 always runs the horizontal pass first; Pillow 13 runs the
//! vertical pass first when the height shrinks by more than twice what the width does (a resize
//! that grows the width and shrinks the height: 1366x768 → 1372x756, 720x1600 → 728x1596).
//! [`PassOrder`] picks which Pillow to match; the default is Pillow 13's, the fixture's
//! (`scripts/qwen25vl_fixture.py` records the Pillow it ran).

use harness::geometry::{smart_resize, ResizeParams};
pub use harness::resample::PassOrder;
use harness::resample::{clip8, taps, Kernel, ROUNDING};
use harness::Size;

use super::LocalError;

/// CLIP's mean and standard deviation.
pub const IMAGE_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
/// CLIP's standard deviation.
pub const IMAGE_STD: [f32; 3] = [0.268_629_54, 0.261_302_6, 0.275_777_1];

/// The processor's output for one image.
#[derive(Debug, Clone)]
pub struct Processed {
    /// Row-major `[grid_t · grid_h · grid_w, C · T · P · P]`.
    pub pixel_values: Vec<f32>,
    /// `(grid_t, grid_h, grid_w)` in patches.
    pub grid_thw: [usize; 3],
    /// The size the image was resized to.
    pub resized: Size,
}

impl Processed {
    /// Image tokens after merging (`<|image_pad|>` copies).
    pub fn tokens(&self, merge: usize) -> usize {
        image_tokens(self.grid_thw, merge)
    }
}

/// `<|image_pad|>` tokens of an image whose patch grid is `(t, h, w)`, after `merge x merge`
/// patches become one token.
pub fn image_tokens(grid_thw: [usize; 3], merge: usize) -> usize {
    grid_thw[0] * grid_thw[1] * grid_thw[2] / (merge * merge)
}

/// Decode `png` (any format the `image` crate reads) to 8-bit RGB, compositing alpha on white.
pub fn decode_rgb(bytes: &[u8]) -> Result<(Vec<u8>, usize, usize), LocalError> {
    let img = image::load_from_memory(bytes).map_err(|e| LocalError::Image(e.to_string()))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    if img.color().has_alpha() {
        let rgba = img.to_rgba8();
        let mut out = Vec::with_capacity(w * h * 3);
        for px in rgba.pixels() {
            let a = u32::from(px[3]);
            for c in 0..3 {
                out.push(composite_on_white(u32::from(px[c]), a));
            }
        }
        Ok((out, w, h))
    } else {
        Ok((img.to_rgb8().into_raw(), w, h))
    }
}

/// qwen-vl-utils' `to_rgb` for one channel: `white.paste(rgba, mask=alpha)`, which is PIL's
/// `BLEND(mask, white, src)` = `DIV255(255 · (255 − a) + src · a)` with PIL's rounding division.
fn composite_on_white(src: u32, a: u32) -> u8 {
    let tmp = 255 * (255 - a) + src * a + 128;
    (((tmp >> 8) + tmp) >> 8).min(255) as u8
}

/// PIL's taps for BICUBIC along one axis, as `(first input index, fixed-point weights)`.
fn coeffs(in_size: usize, out_size: usize) -> Vec<(usize, Vec<i32>)> {
    taps(in_size, out_size, Kernel::Bicubic).into_iter().map(|t| (t.start, t.weights)).collect()
}

/// One horizontal pass: `w x h` RGB to `out_w x h`.
///
/// Sums in `i32`, as PIL's `ImagingResampleHorizontal_8bpc` does: 255 times the taps' absolute
/// sum (at most ~1.25 · 2^22 for BICUBIC's negative lobes) stays far below `i32::MAX`, and integer
/// sums do not depend on their order, so the three channels of a pixel accumulate side by side.
fn horizontal_pass(rgb: &[u8], w: usize, h: usize, out_w: usize) -> Vec<u8> {
    let cs = coeffs(w, out_w);
    let mut out = vec![0u8; out_w * h * 3];
    for (src, dst) in rgb.chunks_exact(w * 3).zip(out.chunks_exact_mut(out_w * 3)).take(h) {
        for ((xmin, k), px) in cs.iter().zip(dst.chunks_exact_mut(3)) {
            let mut ss = [ROUNDING; 3];
            for (p, &kv) in src[xmin * 3..].chunks_exact(3).zip(k) {
                ss[0] += i32::from(p[0]) * kv;
                ss[1] += i32::from(p[1]) * kv;
                ss[2] += i32::from(p[2]) * kv;
            }
            for (d, s) in px.iter_mut().zip(ss) {
                *d = clip8(i64::from(s));
            }
        }
    }
    out
}

/// One vertical pass: `w x h` RGB to `w x out_h`.
///
/// Each output row is a weighted sum of whole input rows, accumulated a row at a time in `i32`
/// (see [`horizontal_pass`] for why that is PIL's exact arithmetic): contiguous, so it runs at the
/// vector width instead of striding down a column per byte.
fn vertical_pass(rgb: &[u8], w: usize, h: usize, out_h: usize) -> Vec<u8> {
    let row = w * 3;
    let mut out = vec![0u8; row * out_h];
    let mut acc = vec![ROUNDING; row];
    for ((ymin, k), dst) in coeffs(h, out_h).iter().zip(out.chunks_exact_mut(row)) {
        acc.fill(ROUNDING);
        for (src, &kv) in rgb[ymin * row..].chunks_exact(row).zip(k) {
            for (a, &v) in acc.iter_mut().zip(src) {
                *a += i32::from(v) * kv;
            }
        }
        for (d, &a) in dst.iter_mut().zip(&acc) {
            *d = clip8(i64::from(a));
        }
    }
    out
}

/// PIL's `Image.resize((w, h), BICUBIC)` on RGB bytes: the two passes in `order`'s order; a side
/// that keeps its size is not resampled.
pub fn resize_bicubic(rgb: &[u8], w: usize, h: usize, out_w: usize, out_h: usize, order: PassOrder) -> Vec<u8> {
    let (needs_h, needs_v) = (out_w != w, out_h != h);
    match (needs_h, needs_v) {
        (false, false) => rgb.to_vec(),
        (true, false) => horizontal_pass(rgb, w, h, out_w),
        (false, true) => vertical_pass(rgb, w, h, out_h),
        (true, true) if order.vertical_first(w, h, out_w, out_h) => horizontal_pass(&vertical_pass(rgb, w, h, out_h), w, out_h, out_w),
        (true, true) => vertical_pass(&horizontal_pass(rgb, w, h, out_w), out_w, h, out_h),
    }
}

/// The 8-bit RGB image the processor resamples to: decoded, alpha pasted on white, smart-resized
/// with `factor` and the pixel bounds, resampled as PIL does. Row-major, 3 bytes a pixel.
pub fn resized_rgb(bytes: &[u8], min_pixels: u64, max_pixels: u64, factor: u32, order: PassOrder) -> Result<(Vec<u8>, Size), LocalError> {
    let (rgb, w, h) = decode_rgb(bytes)?;
    let params = ResizeParams { factor, min_pixels, max_pixels };
    let resized = smart_resize(Size { width: w as u32, height: h as u32 }, params).map_err(|e| LocalError::Image(e.to_string()))?;
    let (rw, rh) = (resized.width as usize, resized.height as usize);
    let px = if (rw, rh) == (w, h) { rgb } else { resize_bicubic(&rgb, w, h, rw, rh, order) };
    Ok((px, resized))
}

/// Preprocess one image (any encoded format) for a model with `patch`, `merge` and `temporal`,
/// resampling in `order`.
pub fn preprocess(
    bytes: &[u8],
    min_pixels: u64,
    max_pixels: u64,
    patch: usize,
    merge: usize,
    temporal: usize,
    order: PassOrder,
) -> Result<Processed, LocalError> {
    let (px, resized) = resized_rgb(bytes, min_pixels, max_pixels, (patch * merge) as u32, order)?;
    let rw = resized.width as usize;
    let rh = resized.height as usize;
    // Rescale and normalise in f32, as the processor does on float32 arrays.
    let norm = |v: u8, c: usize| ((f32::from(v) * (1.0 / 255.0) as f32) - IMAGE_MEAN[c]) / IMAGE_STD[c];
    let (gh, gw) = (rh / patch, rw / patch);
    let grid_t = 1; // one image: `temporal` identical frames make one temporal patch
    let row_len = 3 * temporal * patch * patch;
    let mut out = vec![0f32; grid_t * gh * gw * row_len];
    let mut row = 0;
    for bh in 0..gh / merge {
        for bw in 0..gw / merge {
            for ih in 0..merge {
                for iw in 0..merge {
                    let (py0, px0) = ((bh * merge + ih) * patch, (bw * merge + iw) * patch);
                    let base = row * row_len;
                    let mut col = 0;
                    for c in 0..3 {
                        for _t in 0..temporal {
                            for py in 0..patch {
                                for pxx in 0..patch {
                                    out[base + col] = norm(px[((py0 + py) * rw + px0 + pxx) * 3 + c], c);
                                    col += 1;
                                }
                            }
                        }
                    }
                    row += 1;
                }
            }
        }
    }
    Ok(Processed { pixel_values: out, grid_thw: [grid_t, gh, gw], resized })
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness::resample::PRECISION_BITS;

    #[test]
    fn alpha_paste_matches_pils_integer_rounding() {
        // PIL: white.paste(Image((r, 0, 0, a)), mask=alpha)
        assert_eq!(composite_on_white(0, 0), 255);
        assert_eq!(composite_on_white(200, 255), 200);
        assert_eq!(composite_on_white(0, 128), 127);
        assert_eq!(composite_on_white(100, 64), 216);
    }

    #[test]
    fn bicubic_weights_sum_to_one_in_fixed_point() {
        for (i, o) in [(300, 308), (220, 224), (1920, 1876), (390, 392)] {
            for (_, k) in coeffs(i, o) {
                let s: i64 = k.iter().map(|&v| i64::from(v)).sum();
                assert!((s - (1 << PRECISION_BITS)).abs() <= k.len() as i64, "{i}->{o}: {s}");
            }
        }
    }
}
