//! The Lanczos passes of [`super::resize_rgbx`] on AVX-512, giving `fast_image_resize`'s bytes.
//!
//! `fast_image_resize` 6 has AVX2 kernels and no AVX-512 ones; on the fleet's coordinator the two
//! passes of a 1920x1080 screenshot were a quarter of its CPU per step (`perf fleet`). This computes the same thing —
//! the same taps and weights (`fast_image_resize`'s `precompute_coefficients`: a kernel widened
//! by the scale, normalised in `f64`, zero weights trimmed from both ends) rounded to the same
//! 16-bit fixed point (its `Normalizer16`: as many fraction bits as the largest weight allows,
//! up to 21), summed exactly in 32 bits from half a unit, shifted and clamped to 8 bits — so
//! the output is `fast_image_resize`'s to the byte, whichever of its kernels runs (the tests
//! compare them). What differs is how the sums are laid out:
//!
//! - **Vertical**: each output row is a weighted sum of a few input rows with one weight per row,
//!   64 bytes at a time (16-bit multiply-adds of two rows' bytes interleaved).
//! - **Horizontal**: the weights change along the row, which would make every output pixel a
//!   gather. Instead 16 rows at a time are transposed (16x16 blocks of 4-byte pixels) so that
//!   input column `x` of the 16 rows is one 64-byte vector; the horizontal pass is then the
//!   vertical pass's sum over those vectors, and the result is transposed back.
//!
//! The weights of the last few pairs of sizes are kept ([`KEPT_WEIGHTS`]); `fast_image_resize`
//! computes them afresh for every resize.
//!
//! Images under 16 pixels on a side, CPUs without AVX-512 (`pulp`'s x86-v4 level: F, BW, CD, DQ
//! and VL) and other architectures are left to `fast_image_resize` ([`resample`] answers
//! `false`). No `unsafe`: loads and stores are slices cast to vectors, bounds-checked.

use std::sync::{Arc, Mutex, PoisonError};

use crate::geometry::Size;

/// The weights of one output pixel: the first input it reads, how many, and their 16-bit
/// weights two by two (tap `2j`'s in the low half of `pairs[j]`, `2j + 1`'s in the high half;
/// 0 past an odd last tap), as the kernels' multiply-adds take them.
#[derive(Debug, Clone, PartialEq)]
struct Taps {
    start: usize,
    count: usize,
    pairs: Vec<i32>,
}

impl Taps {
    fn new(start: usize, weights: &[i16]) -> Taps {
        let pairs = weights.chunks(2).map(|two| i32::from(two[0] as u16) | (i32::from(two.get(1).copied().unwrap_or(0)) << 16)).collect();
        Taps { start, count: weights.len(), pairs }
    }
}

/// The 16-bit fixed-point weights of one axis' resampling.
#[derive(Debug, Clone, PartialEq)]
struct Weights {
    /// Fraction bits of every weight.
    precision: u32,
    /// One entry per output pixel (column or row).
    taps: Vec<Taps>,
}

/// Fraction bits an 8-bit pass's sums may use at most: `32 - 8 - 2`, room for the samples and
/// for kernels whose magnitudes sum past one.
const SUM_BITS: u32 = 32 - 8 - 2;

impl Weights {
    /// `filter` (support `support`) resampling `in_size` inputs to `out_size` outputs, widened by
    /// the scale when shrinking — in the order of `fast_image_resize`'s operations, because the
    /// `f64` rounding of each step decides the fixed-point weights.
    fn new(in_size: usize, out_size: usize, filter: fn(f64) -> f64, support: f64) -> Weights {
        let scale = in_size as f64 / out_size as f64;
        let filter_scale = scale.max(1.0);
        let radius = support * filter_scale;
        let recip = 1.0 / filter_scale;
        let mut all: Vec<Vec<f64>> = Vec::with_capacity(out_size);
        let mut starts = Vec::with_capacity(out_size);
        for out in 0..out_size {
            let in_center = (out as f64 + 0.5) * scale;
            let first = (in_center - radius).floor().max(0.0) as usize;
            let end = ((in_center + radius).ceil().min(in_size as f64) as usize).max(first);
            let center = in_center - 0.5;
            let mut start = first;
            let mut values = Vec::with_capacity(end - first);
            for x in first..end {
                let w = filter((x as f64 - center) * recip);
                if x == start && w == 0.0 {
                    start += 1;
                } else {
                    values.push(w);
                }
            }
            let sum: f64 = values.iter().sum();
            while values.last() == Some(&0.0) {
                values.pop();
            }
            if sum != 0.0 {
                values.iter_mut().for_each(|w| *w /= sum);
            }
            all.push(values);
            starts.push(start);
        }
        // The largest weight sets the fraction bits: the most for which twice it still fits 15
        // bits (a weight of 0 or less leaves the loop's last value, as there).
        let max = all.iter().flatten().copied().fold(0.0f64, f64::max);
        let mut precision = 0;
        for bits in 0..SUM_BITS {
            precision = bits;
            if (max * f64::from(1u32 << (bits + 1))).round() as i64 >= 1 << 15 {
                break;
            }
        }
        let unit = f64::from(1u32 << precision);
        let taps = all
            .into_iter()
            .zip(starts)
            .map(|(values, start)| Taps::new(start, &values.iter().map(|&w| (w * unit).round() as i16).collect::<Vec<_>>()))
            .collect();
        Weights { precision, taps }
    }
}

/// Resample RGBX `src` (`size`) along one axis to `target` into `dst` with Lanczos-3
/// ([`super::lanczos3`]), if this CPU and these sizes allow the AVX-512 kernels; `false`
/// (nothing written) otherwise. Exactly one of the width and the height changes.
pub(super) fn resample(src: &[u8], size: Size, target: Size, dst: &mut [u8]) -> bool {
    let (w, h, tw, th) = (size.width as usize, size.height as usize, target.width as usize, target.height as usize);
    if src.len() != w * h * 4 || dst.len() != tw * th * 4 || w.min(h).min(tw).min(th) < 16 {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    if let Some(simd) = pulp::x86::V4::try_new() {
        if h == th && w != tw {
            let weights = KEPT_WEIGHTS.get(w, tw);
            simd.vectorize(Horizontal { simd, src, w, h, dst, tw, weights: &weights });
            return true;
        }
        if w == tw && h != th {
            let weights = KEPT_WEIGHTS.get(h, th);
            simd.vectorize(Vertical { simd, src, row_bytes: w * 4, dst, weights: &weights });
            return true;
        }
    }
    false
}

/// The weights of the last few pairs of sizes resized. A coordinator resizes every screenshot
/// of a fleet between the same two or three pairs, and computing them (a sine a tap, some
/// 13 000 taps for a 1920-pixel axis) took 0.4–0.8 ms an axis, a sixth of a pass.
static KEPT_WEIGHTS: WeightsKept = WeightsKept::new(8);

/// An axis' input and output sizes.
type SizePair = (usize, usize);

/// A bounded list of Lanczos-3 [`Weights`] by input and output size, the oldest dropped first.
struct WeightsKept {
    kept: Mutex<Vec<(SizePair, Arc<Weights>)>>,
    keep: usize,
}

impl WeightsKept {
    const fn new(keep: usize) -> WeightsKept {
        WeightsKept { kept: Mutex::new(Vec::new()), keep }
    }

    /// Lanczos-3 from `in_size` to `out_size`.
    fn get(&self, in_size: usize, out_size: usize) -> Arc<Weights> {
        let key = (in_size, out_size);
        if let Some((_, weights)) = self.kept.lock().unwrap_or_else(PoisonError::into_inner).iter().find(|(k, _)| *k == key) {
            return Arc::clone(weights);
        }
        // Computed outside the lock; two threads may both compute a new pair once.
        let weights = Arc::new(Weights::new(in_size, out_size, super::lanczos3, 3.0));
        let mut kept = self.kept.lock().unwrap_or_else(PoisonError::into_inner);
        if kept.len() >= self.keep {
            kept.remove(0);
        }
        kept.push((key, Arc::clone(&weights)));
        weights
    }
}

#[cfg(target_arch = "x86_64")]
use kernels::{Horizontal, Vertical};

#[cfg(target_arch = "x86_64")]
mod kernels {
    use std::arch::x86_64::{__m128i, __m512i};

    use pulp::bytemuck::cast;
    use pulp::x86::V4;

    use super::{Taps, Weights};

    /// 64 bytes as one vector.
    #[inline(always)]
    fn load(bytes: &[u8]) -> __m512i {
        let Ok(array) = <[u8; 64]>::try_from(&bytes[..64]) else { unreachable!("64 bytes were sliced") };
        cast(array)
    }

    /// `len` bytes of `buf` (of `len + 64`) that start on a 64-byte boundary, so that no vector
    /// load from them straddles two cache lines.
    fn aligned(buf: &mut [u8], len: usize) -> &mut [u8] {
        let skip = buf.as_ptr().align_offset(64).min(buf.len() - len);
        &mut buf[skip..skip + len]
    }

    /// One output vector: `Σ weight × input` over the taps, each byte its own sum, from half a
    /// unit, shifted by `precision` and clamped to 8 bits. Tap `k`'s 64 bytes start at
    /// `k × stride` of `inputs`. Two taps a step: their bytes interleaved and widened to 16 bits,
    /// one multiply-add by the two weights ([`Taps::pairs`]) gives four 32-bit partial sums per
    /// 16 bytes.
    #[inline(always)]
    fn weighted_sum(simd: V4, taps: &Taps, precision: u32, inputs: &[u8], stride: usize) -> __m512i {
        let (f, bw) = (simd.avx512f, simd.avx512bw);
        let zero = f._mm512_setzero_si512();
        let mut sums = [f._mm512_set1_epi32((1 << precision) >> 1); 4];
        for (j, &pair) in taps.pairs.iter().enumerate() {
            let a = load(&inputs[2 * j * stride..]);
            // An odd last tap pairs with itself, at weight 0.
            let b = if 2 * j + 1 < taps.count { load(&inputs[(2 * j + 1) * stride..]) } else { a };
            let pair = f._mm512_set1_epi32(pair);
            let (lo, hi) = (bw._mm512_unpacklo_epi8(a, b), bw._mm512_unpackhi_epi8(a, b));
            let quads =
                [bw._mm512_unpacklo_epi8(lo, zero), bw._mm512_unpackhi_epi8(lo, zero), bw._mm512_unpacklo_epi8(hi, zero), bw._mm512_unpackhi_epi8(hi, zero)];
            for (sum, quad) in sums.iter_mut().zip(quads) {
                *sum = f._mm512_add_epi32(*sum, bw._mm512_madd_epi16(quad, pair));
            }
        }
        let shift: __m128i = cast([i64::from(precision), 0]);
        let sums = sums.map(|s| f._mm512_sra_epi32(s, shift));
        // Within each 128-bit lane the four sums hold bytes 0-3, 4-7, 8-11 and 12-15 (the
        // unpacks and the packs both work lane by lane), so the packs put them back in order.
        bw._mm512_packus_epi16(bw._mm512_packs_epi32(sums[0], sums[1]), bw._mm512_packs_epi32(sums[2], sums[3]))
    }

    /// A 16x16 transpose of 4-byte elements: row `i`'s element `j` becomes row `j`'s element `i`.
    #[inline(always)]
    fn transpose(simd: V4, rows: [__m512i; 16]) -> [__m512i; 16] {
        let f = simd.avx512f;
        // Pairs of rows interleaved, then pairs of pairs: `quads[4g + e]` holds, in its 128-bit
        // lane `l`, element `4l + e` of rows `4g .. 4g + 4`.
        let mut pairs = rows;
        for g in 0..8 {
            pairs[2 * g] = f._mm512_unpacklo_epi32(rows[2 * g], rows[2 * g + 1]);
            pairs[2 * g + 1] = f._mm512_unpackhi_epi32(rows[2 * g], rows[2 * g + 1]);
        }
        let mut quads = rows;
        for g in 0..4 {
            let (lo, hi, lo2, hi2) = (pairs[4 * g], pairs[4 * g + 1], pairs[4 * g + 2], pairs[4 * g + 3]);
            quads[4 * g] = f._mm512_unpacklo_epi64(lo, lo2);
            quads[4 * g + 1] = f._mm512_unpackhi_epi64(lo, lo2);
            quads[4 * g + 2] = f._mm512_unpacklo_epi64(hi, hi2);
            quads[4 * g + 3] = f._mm512_unpackhi_epi64(hi, hi2);
        }
        // Then, for each `e`, a 4x4 transpose of 128-bit lanes across the four groups: column
        // `4l + e` is lane `l` of each group's `quads[4g + e]`.
        let mut out = rows;
        for e in 0..4 {
            let (a, b, c, d) = (quads[e], quads[4 + e], quads[8 + e], quads[12 + e]);
            let (ab_lo, ab_hi) = (f._mm512_shuffle_i32x4::<0x44>(a, b), f._mm512_shuffle_i32x4::<0xEE>(a, b));
            let (cd_lo, cd_hi) = (f._mm512_shuffle_i32x4::<0x44>(c, d), f._mm512_shuffle_i32x4::<0xEE>(c, d));
            out[e] = f._mm512_shuffle_i32x4::<0x88>(ab_lo, cd_lo);
            out[4 + e] = f._mm512_shuffle_i32x4::<0xDD>(ab_lo, cd_lo);
            out[8 + e] = f._mm512_shuffle_i32x4::<0x88>(ab_hi, cd_hi);
            out[12 + e] = f._mm512_shuffle_i32x4::<0xDD>(ab_hi, cd_hi);
        }
        out
    }

    /// The vertical pass: output row `y` is the weighted sum of input rows `taps[y]`.
    pub(super) struct Vertical<'a> {
        pub simd: V4,
        pub src: &'a [u8],
        pub row_bytes: usize,
        pub dst: &'a mut [u8],
        pub weights: &'a Weights,
    }

    impl pulp::NullaryFnOnce for Vertical<'_> {
        type Output = ();

        #[inline(always)]
        fn call(self) {
            let Vertical { simd, src, row_bytes, dst, weights } = self;
            for (row, taps) in dst.chunks_exact_mut(row_bytes).zip(&weights.taps) {
                // Chunks on 64-byte boundaries of the first input row (of every input row when
                // rows are a multiple of 64 bytes, as a 1920-pixel one is): a 64-byte load that
                // straddles two cache lines costs two. A first and a last chunk overlap their
                // neighbours where the row does not divide evenly: the same bytes, computed again.
                let lead = src[taps.start * row_bytes..].as_ptr().align_offset(64).min(row_bytes - 64);
                let last = row_bytes - 64;
                let mut at = 0;
                // (A loop, not a closure called per chunk: that was compiled without the AVX-512
                // target features, 25x slower.)
                loop {
                    let out = weighted_sum(simd, taps, weights.precision, &src[taps.start * row_bytes + at..], row_bytes);
                    row[at..at + 64].copy_from_slice(&cast::<__m512i, [u8; 64]>(out));
                    if at == last {
                        break;
                    }
                    at = if at < lead { lead } else { (at + 64).min(last) };
                }
            }
        }
    }

    /// The horizontal pass, 16 rows at a time through their transpose.
    pub(super) struct Horizontal<'a> {
        pub simd: V4,
        pub src: &'a [u8],
        pub w: usize,
        pub h: usize,
        pub dst: &'a mut [u8],
        pub tw: usize,
        pub weights: &'a Weights,
    }

    impl pulp::NullaryFnOnce for Horizontal<'_> {
        type Output = ();

        #[inline(always)]
        fn call(self) {
            let Horizontal { simd, src, w, h, dst, tw, weights } = self;
            let (row_in, row_out) = (w * 4, tw * 4);
            // Column `x` of the 16 rows, and each output column of them.
            let (mut columns, mut out_columns) = (vec![0u8; w * 64 + 64], vec![0u8; tw * 64 + 64]);
            let (columns, out_columns) = (aligned(&mut columns, w * 64), aligned(&mut out_columns, tw * 64));
            let mut y = 0;
            while y < h {
                // The last strip overlaps the one before, as the vertical pass's last chunk does.
                let y0 = y.min(h - 16);
                let mut x = 0;
                while x < w {
                    let x0 = x.min(w - 16);
                    let rows: [__m512i; 16] = std::array::from_fn(|r| load(&src[(y0 + r) * row_in + x0 * 4..]));
                    for (c, column) in transpose(simd, rows).into_iter().enumerate() {
                        columns[(x0 + c) * 64..(x0 + c + 1) * 64].copy_from_slice(&cast::<__m512i, [u8; 64]>(column));
                    }
                    x += 16;
                }
                for (out, taps) in out_columns.chunks_exact_mut(64).zip(&weights.taps) {
                    let sum = weighted_sum(simd, taps, weights.precision, &columns[taps.start * 64..], 64);
                    out.copy_from_slice(&cast::<__m512i, [u8; 64]>(sum));
                }
                let mut x = 0;
                while x < tw {
                    let x0 = x.min(tw - 16);
                    let cols: [__m512i; 16] = std::array::from_fn(|c| load(&out_columns[(x0 + c) * 64..]));
                    for (r, row) in transpose(simd, cols).into_iter().enumerate() {
                        let at = (y0 + r) * row_out + x0 * 4;
                        dst[at..at + 64].copy_from_slice(&cast::<__m512i, [u8; 64]>(row));
                    }
                    x += 16;
                }
                y += 16;
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn the_transpose_swaps_rows_and_columns_of_four_byte_elements() {
            let Some(simd) = V4::try_new() else {
                eprintln!("SKIPPED: no AVX-512 on this CPU");
                return;
            };
            struct Run(V4);
            impl pulp::NullaryFnOnce for Run {
                type Output = ();
                #[inline(always)]
                fn call(self) {
                    let rows: [__m512i; 16] = std::array::from_fn(|r| cast(std::array::from_fn::<u32, 16, _>(|c| (r * 100 + c) as u32)));
                    let out = transpose(self.0, rows);
                    for (c, column) in out.iter().enumerate() {
                        let got: [u32; 16] = cast(*column);
                        assert_eq!(got, std::array::from_fn::<u32, 16, _>(|r| (r * 100 + c) as u32), "column {c}");
                    }
                }
            }
            simd.vectorize(Run(simd));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fast_image_resize as fr;

    /// `fast_image_resize`'s one pass of `src` to `target`, as [`super::super::resize_rgbx`] ran
    /// it before these kernels.
    fn theirs(src: &[u8], size: Size, target: Size) -> Vec<u8> {
        let src = fr::images::Image::from_vec_u8(size.width, size.height, src.to_vec(), fr::PixelType::U8x4).unwrap();
        let mut dst = fr::images::Image::new(target.width, target.height, fr::PixelType::U8x4);
        let lanczos = fr::Filter::new("Lanczos3, one sine a tap", super::super::lanczos3, 3.0).unwrap();
        let options = fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Custom(lanczos))).use_alpha(false);
        fr::Resizer::new().resize(&src, &mut dst, &options).unwrap();
        dst.into_vec()
    }

    /// Noise with hard edges (flat runs of black and white), so the sums overshoot both ways
    /// and the clamping is exercised.
    fn pixels(size: Size, seed: u64) -> Vec<u8> {
        (0..u64::from(size.width) * u64::from(size.height) * 4)
            .map(|i| {
                let h = (i + seed).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
                match (i / 4 / 7 + seed) % 5 {
                    0 => 0,
                    1 => 255,
                    _ => h as u8,
                }
            })
            .collect()
    }

    #[test]
    fn both_passes_give_fast_image_resizes_bytes() {
        #[cfg(target_arch = "x86_64")]
        let avx512 = std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512cd")
            && std::is_x86_feature_detected!("avx512dq")
            && std::is_x86_feature_detected!("avx512vl");
        #[cfg(not(target_arch = "x86_64"))]
        let avx512 = false;
        if !avx512 {
            eprintln!("SKIPPED: no AVX-512 on this CPU, so `resample` always declines (fast_image_resize runs)");
        }
        let cases = [
            // The coordinator's: a 1920x1080 screenshot to OS-Oracle's 1876x1036, a strip of it.
            (Size::new(1920, 21), Size::new(1876, 21)),
            (Size::new(301, 1080), Size::new(301, 1036)),
            // Edges: exactly 16, one more than a tile, strips and chunks that overlap the last.
            (Size::new(16, 16), Size::new(17, 16)),
            (Size::new(17, 16), Size::new(16, 16)),
            (Size::new(16, 17), Size::new(16, 16)),
            (Size::new(33, 37), Size::new(33, 100)),
            (Size::new(32, 40), Size::new(32, 29)),
            // Upscaling, and shrinking by more than twice (windows of 25 and more taps).
            (Size::new(40, 19), Size::new(111, 19)),
            (Size::new(700, 23), Size::new(97, 23)),
            (Size::new(23, 500), Size::new(23, 61)),
        ];
        for (seed, (size, target)) in cases.into_iter().enumerate() {
            let src = pixels(size, seed as u64);
            let expected = theirs(&src, size, target);
            // At every alignment of the pixels to the cache lines (the chunks follow it).
            for shift in [0, 4, 20, 60] {
                let mut backing = vec![0u8; src.len() + 128];
                let at = backing.as_ptr().align_offset(64) + shift;
                backing[at..at + src.len()].copy_from_slice(&src);
                let mut ours = vec![7u8; expected.len()];
                let ran = resample(&backing[at..at + src.len()], size, target, &mut ours);
                assert_eq!(ran, avx512, "{size} -> {target}: the kernels ran where AVX-512 is");
                if ran {
                    assert!(ours == expected, "{size} -> {target}, {shift} bytes past a cache line: bytes differ from fast_image_resize's");
                }
            }
        }
    }

    #[test]
    fn weights_are_computed_once_for_each_pair_of_sizes_and_a_few_kept() {
        let kept = WeightsKept::new(3);
        let first = kept.get(1920, 1876);
        assert_eq!(*first, Weights::new(1920, 1876, super::super::lanczos3, 3.0));
        assert!(Arc::ptr_eq(&first, &kept.get(1920, 1876)), "kept, not computed again");
        let other = kept.get(1080, 1036);
        assert!(!Arc::ptr_eq(&other, &first) && other.taps.len() == 1036);
        kept.get(1, 2);
        kept.get(3, 4);
        assert_eq!(kept.kept.lock().unwrap().len(), 3, "bounded");
        assert!(!Arc::ptr_eq(&first, &kept.get(1920, 1876)), "the oldest went first");
    }

    #[test]
    fn small_or_unchanged_or_two_axis_resizes_are_declined() {
        let src = pixels(Size::new(15, 40), 1);
        let mut dst = vec![0u8; 15 * 20 * 4];
        assert!(!resample(&src, Size::new(15, 40), Size::new(15, 20), &mut dst), "under 16 wide");
        let src = pixels(Size::new(40, 40), 1);
        let mut dst = vec![0u8; 30 * 30 * 4];
        assert!(!resample(&src, Size::new(40, 40), Size::new(30, 30), &mut dst), "both axes at once");
        let mut dst = vec![0u8; 40 * 40 * 4];
        assert!(!resample(&src, Size::new(40, 40), Size::new(40, 40), &mut dst), "nothing to do");
        assert!(!resample(&src[1..], Size::new(40, 40), Size::new(40, 41), &mut dst), "a buffer of the wrong size");
    }
}
