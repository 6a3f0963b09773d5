//! Pillow's separable resampling arithmetic, exactly: the per-output taps of `precompute_coeffs`
//! and `normalize_coeffs_8bpc` (a kernel widened by the scale, normalised in `f64`, then rounded
//! to fixed point with 22 fraction bits), the rounding and clipping of each 8-bit pass, and the
//! order of the two passes.
//!
//! Code that must reproduce `Image.resize` bit for bit builds on this: the local critic's
//! BICUBIC preprocessing (`critics::local::preprocess`) and the perceptual hash's LANCZOS
//! reduction to 32x32 (`trainer::synth::phash`). Production screenshot resizing goes through
//! `fast_image_resize` instead (SIMD, within a level of Pillow) and only shares [`PassOrder`].

/// Fraction bits of Pillow's 8-bit fixed-point weights: `32 - 8 - 2`, room for 8-bit samples
/// and kernels whose sum of magnitudes exceeds one.
pub const PRECISION_BITS: u32 = 32 - 8 - 2;

/// The resampling kernels reproduced here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// `Image.Resampling.BICUBIC` (a = -0.5, support 2).
    Bicubic,
    /// `Image.Resampling.LANCZOS` (sinc windowed by sinc, support 3).
    Lanczos,
}

impl Kernel {
    fn support(self) -> f64 {
        match self {
            Kernel::Bicubic => 2.0,
            Kernel::Lanczos => 3.0,
        }
    }

    fn weight(self, x: f64) -> f64 {
        match self {
            Kernel::Bicubic => {
                const A: f64 = -0.5;
                let x = x.abs();
                if x < 1.0 {
                    ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
                } else if x < 2.0 {
                    (((x - 5.0) * x + 8.0) * x - 4.0) * A
                } else {
                    0.0
                }
            }
            Kernel::Lanczos => {
                if (-3.0..3.0).contains(&x) {
                    sinc(x) * sinc(x / 3.0)
                } else {
                    0.0
                }
            }
        }
    }
}

fn sinc(x: f64) -> f64 {
    if x == 0.0 {
        1.0
    } else {
        let x = x * std::f64::consts::PI;
        x.sin() / x
    }
}

/// The input samples one output sample reads: `weights[i]` multiplies input `start + i`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Taps {
    /// The first input index read.
    pub start: usize,
    /// Fixed-point weights ([`PRECISION_BITS`] fraction bits).
    pub weights: Vec<i32>,
}

/// Pillow's taps for resampling `in_size` samples to `out_size` along one axis (the whole
/// image, no box).
pub fn taps(in_size: usize, out_size: usize, kernel: Kernel) -> Vec<Taps> {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = kernel.support() * filterscale;
    let ss = 1.0 / filterscale;
    let one = f64::from(1u32 << PRECISION_BITS);
    (0..out_size)
        .map(|xx| {
            let center = (xx as f64 + 0.5) * scale;
            let start = ((center - support + 0.5) as i64).max(0) as usize;
            let end = ((center + support + 0.5) as i64).min(in_size as i64).max(start as i64) as usize;
            let mut k: Vec<f64> = (start..end).map(|x| kernel.weight((x as f64 - center + 0.5) * ss)).collect();
            let ww: f64 = k.iter().sum();
            if ww != 0.0 {
                k.iter_mut().for_each(|v| *v /= ww);
            }
            let weights = k.iter().map(|&v| if v < 0.0 { (-0.5 + v * one) as i32 } else { (0.5 + v * one) as i32 }).collect();
            Taps { start, weights }
        })
        .collect()
}

/// The half that Pillow's accumulators start from, so the final shift rounds.
pub const ROUNDING: i32 = 1 << (PRECISION_BITS - 1);

/// An accumulated sum (started from [`ROUNDING`]) back to an 8-bit sample, clipped as Pillow's
/// `clip8` table clips.
#[inline]
pub fn clip8(sum: i64) -> u8 {
    (sum >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Which Pillow release's pass order to reproduce. The two passes are each rounded to 8 bits, so
/// their order changes pixels by a level here and there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PassOrder {
    /// Pillow 13 (`ImagingResampleInner`): the vertical pass first when the height shrinks by more
    /// than twice as many pixels as the width does, else the horizontal pass first.
    #[default]
    Pillow13,
    /// Pillow ≤ 12.3: always the horizontal pass first.
    Pillow12,
}

impl PassOrder {
    /// Whether to resample rows (the vertical pass) before columns for `w x h → out_w x out_h`.
    pub fn vertical_first(self, w: usize, h: usize, out_w: usize, out_h: usize) -> bool {
        let (dh, dw) = (h as i64 - out_h as i64, w as i64 - out_w as i64);
        self == PassOrder::Pillow13 && dh > 0 && dh > 2 * dw
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_in_fixed_point_and_cover_the_support() {
        for kernel in [Kernel::Bicubic, Kernel::Lanczos] {
            for (n, m) in [(1920, 32), (1080, 32), (100, 100), (10, 37)] {
                let t = taps(n, m, kernel);
                assert_eq!(t.len(), m);
                for tap in &t {
                    let sum: i64 = tap.weights.iter().map(|&w| i64::from(w)).sum();
                    assert!((sum - (1 << PRECISION_BITS)).abs() <= tap.weights.len() as i64, "{kernel:?} {n}->{m}: {sum}");
                    assert!(tap.start + tap.weights.len() <= n);
                }
            }
        }
        // Downscaling by 60 with Lanczos reads 3 * 60 samples either side of the centre:
        // inputs 810..1170 for output 16 (centre 990).
        let middle = &taps(1920, 32, Kernel::Lanczos)[16];
        assert_eq!((middle.start, middle.weights.len()), (810, 360));
    }

    #[test]
    fn pillow_13_runs_the_vertical_pass_first_only_when_the_height_shrinks_much_more() {
        assert!(PassOrder::Pillow13.vertical_first(1080, 2400, 32, 32));
        assert!(!PassOrder::Pillow13.vertical_first(1920, 1080, 32, 32));
        assert!(!PassOrder::Pillow12.vertical_first(1080, 2400, 32, 32));
        assert!(PassOrder::Pillow13.vertical_first(1366, 768, 1372, 756));
    }
}
