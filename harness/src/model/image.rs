//! Preparing screenshots for a request: smart-resize (Lanczos), then JPEG or PNG.
//!
//! OS-Oracle's API path (`inferencer.OaiInferencer._convert_messages_openai`) resizes every
//! image with its critic `smart_resize` bounds using PIL's LANCZOS filter and re-encodes it as a
//! JPEG at quality 95. This does the same with `fast_image_resize` (SIMD convolution on the scheme
//! Pillow uses: a Lanczos-3 kernel widened by the scale, 8-bit passes; on CPUs with AVX-512 the
//! RGBX passes run on `convolve`'s kernels instead, which give its bytes exactly) and [`jpeg`]
//! (our own encoder, which writes the bytes Pillow writes for the same pixels). Sizes match exactly;
//! resized pixels differ from Pillow's by at most a few levels (the tolerance is measured in
//! `harness/tests/image_parity.rs` against goldens that `scripts/golden_lanczos.py` makes with
//! Pillow itself); the JPEG of given pixels is Pillow's to the byte (`scripts/golden_jpeg.py`).
//!
//! Pixels travel as RGBX (four bytes, the fourth ignored) from the PNG decoder through the
//! resizer to the encoder: both SIMD kernels are fastest on four channels, and no pass converts.
//!
//! Each screenshot is prepared once per policy and shared ([`prepare_screenshot`]): the agent,
//! the critic, every attempt of a step and the history of later steps ask for the same thing.

use std::sync::Arc;

use ::image::codecs::png::PngEncoder;
use ::image::{DynamicImage, ImageEncoder, RgbImage};
use fast_image_resize as fr;

use super::{ImageData, ImagePolicy};
use crate::cpu_stages::{measure, Stage};
use crate::geometry::{smart_resize, Size};
use crate::observation::{hex_sha256, Screenshot};
use crate::resample::PassOrder;

/// Why an image could not be prepared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("preparing an image: {0}")]
pub struct ImageError(pub String);

impl From<String> for ImageError {
    fn from(s: String) -> Self {
        ImageError(s)
    }
}

/// Decode `bytes` (PNG or JPEG), composite transparency onto white.
pub fn decode_rgb(bytes: &[u8]) -> Result<RgbImage, ImageError> {
    let img = ::image::load_from_memory(bytes).map_err(|e| ImageError(e.to_string()))?;
    Ok(match img {
        DynamicImage::ImageRgb8(rgb) => rgb,
        other => {
            let rgba = other.to_rgba8();
            let (w, h) = rgba.dimensions();
            let mut out = RgbImage::new(w, h);
            for (x, y, p) in rgba.enumerate_pixels() {
                let a = u16::from(p[3]);
                let mix = |c: u8| ((u16::from(c) * a + 255 * (255 - a)) / 255) as u8;
                out.put_pixel(x, y, ::image::Rgb([mix(p[0]), mix(p[1]), mix(p[2])]));
            }
            out
        }
    })
}

/// Encode RGB pixels as PNG.
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>, ImageError> {
    let mut out = Vec::new();
    PngEncoder::new(&mut out).write_image(img.as_raw(), img.width(), img.height(), ::image::ExtendedColorType::Rgb8).map_err(|e| ImageError(e.to_string()))?;
    Ok(out)
}

/// Resample RGB pixels to `target` with a Lanczos-3 convolution, on one thread, as Pillow does:
/// one axis at a time, each pass rounded and clipped to 8 bits (the clipping of the ringing
/// between the passes is visible at sharp edges: text), in Pillow 13's order (the vertical pass
/// first when the height shrinks by more than twice what the width does).
pub fn resize_lanczos(img: RgbImage, target: Size) -> Result<RgbImage, ImageError> {
    let (w, h) = img.dimensions();
    let out = resize_pixels(img.into_raw(), Size::new(w, h), target, fr::PixelType::U8x3, Kernels::Fastest)?;
    RgbImage::from_raw(target.width, target.height, out).ok_or_else(|| ImageError("resized buffer of the wrong size".into()))
}

/// [`resize_lanczos`] on RGBX pixels (4 bytes a pixel, the fourth ignored), what [`prepare`] uses.
///
/// Each pass runs on the AVX-512 kernels of `convolve` where the CPU has them (the same bytes
/// as `fast_image_resize`, which runs elsewhere).
pub fn resize_rgbx(px: Vec<u8>, size: Size, target: Size) -> Result<Vec<u8>, ImageError> {
    resize_pixels(px, size, target, fr::PixelType::U8x4, Kernels::Fastest)
}

/// [`resize_rgbx`] on `fast_image_resize`'s kernels only: the baseline the AVX-512 passes are
/// compared with, byte for byte in the tests and for speed in the `screenshot_prep` bench.
pub fn resize_rgbx_fast_image_resize(px: Vec<u8>, size: Size, target: Size) -> Result<Vec<u8>, ImageError> {
    resize_pixels(px, size, target, fr::PixelType::U8x4, Kernels::FastImageResize)
}

/// Which convolution kernels a resize runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernels {
    /// `convolve`'s where they apply, else `fast_image_resize`'s.
    Fastest,
    /// `fast_image_resize`'s.
    FastImageResize,
}

/// [`resize_lanczos`] on packed pixels of `kind` (RGB, or RGBX whose fourth byte is ignored).
fn resize_pixels(px: Vec<u8>, size: Size, target: Size, kind: fr::PixelType, kernels: Kernels) -> Result<Vec<u8>, ImageError> {
    let vertical_first = PassOrder::Pillow13.vertical_first(size.width as usize, size.height as usize, target.width as usize, target.height as usize);
    let first = if vertical_first { Size::new(size.width, target.height) } else { Size::new(target.width, size.height) };
    let mut resizer = fr::Resizer::new();
    let once = resize_pass(&mut resizer, px, size, first, kind, kernels)?;
    resize_pass(&mut resizer, once, first, target, kind, kernels)
}

/// One resize, on `convolve`'s AVX-512 kernels when `kernels` and the CPU allow (RGBX only),
/// else with `fast_image_resize`; a size that keeps one side resamples only the other.
/// `px` goes back to the [`scratch`] buffers once read.
fn resize_pass(resizer: &mut fr::Resizer, px: Vec<u8>, size: Size, target: Size, kind: fr::PixelType, kernels: Kernels) -> Result<Vec<u8>, ImageError> {
    if size == target {
        return Ok(px);
    }
    let len = target.width as usize * target.height as usize * kind.size();
    let mut out = scratch::take(len);
    if kind == fr::PixelType::U8x4 && kernels == Kernels::Fastest && convolve::resample(&px, size, target, &mut out) {
        scratch::give(px);
        return Ok(out);
    }
    let src = fr::images::Image::from_vec_u8(size.width, size.height, px, kind).map_err(|e| ImageError(e.to_string()))?;
    let mut dst = fr::images::Image::from_vec_u8(target.width, target.height, out, kind).map_err(|e| ImageError(e.to_string()))?;
    let lanczos = fr::Filter::new("Lanczos3, one sine a tap", lanczos3, 3.0).map_err(|e| ImageError(e.to_string()))?;
    let options = fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Custom(lanczos))).use_alpha(false);
    resizer.resize(&src, &mut dst, &options).map_err(|e| ImageError(e.to_string()))?;
    scratch::give(src.into_vec());
    Ok(dst.into_vec())
}

/// Lanczos-3, `sinc(x) * sinc(x / 3)` (Pillow's and `fast_image_resize`'s), from one sine: with
/// `t = sin(πx/3)`, `sin(πx) = 3t - 4t³`. The weights are computed afresh for every resize (two
/// sines a tap cost half a millisecond a 1920x1080 screenshot); this halves that.
fn lanczos3(x: f64) -> f64 {
    if x == 0.0 {
        return 1.0;
    }
    if !(-3.0..3.0).contains(&x) {
        return 0.0;
    }
    let third = std::f64::consts::PI * x / 3.0;
    let t = third.sin();
    t * (3.0 - 4.0 * t * t) * t / (3.0 * third * third)
}

mod convolve;
pub mod jpeg;
pub mod png_rows;

/// Pixel buffers handed from one preparation to the next.
///
/// A 1920x1080 preparation goes through four buffers of 6–8 MB (the decoded rows, their RGBX,
/// each resize pass). Allocated afresh, each is new pages the kernel zeroes and faults in on
/// first touch (the allocator returns freed blocks this large to the system); reused, they stay
/// mapped and warm. What a buffer held before is never read: every user overwrites all of it.
pub mod scratch {
    use std::sync::{Mutex, PoisonError};

    /// A bounded free list of byte buffers.
    #[derive(Debug)]
    pub struct Scratch {
        free: Mutex<Vec<Vec<u8>>>,
        kept: usize,
    }

    /// The buffers screenshot preparation shares: the few preparations in flight at once on a
    /// two-core coordinator hold two or three each; eight kept are some 65–85 MB at desktop and
    /// phone sizes.
    pub static SCRATCH: Scratch = Scratch::new(8);

    /// [`Scratch::take`] on [`SCRATCH`].
    pub fn take(len: usize) -> Vec<u8> {
        SCRATCH.take(len)
    }

    /// [`Scratch::give`] on [`SCRATCH`].
    pub fn give(buf: Vec<u8>) {
        SCRATCH.give(buf)
    }

    impl Scratch {
        /// A free list keeping at most `kept` buffers.
        pub const fn new(kept: usize) -> Scratch {
            Scratch { free: Mutex::new(Vec::new()), kept }
        }

        /// A buffer of `len` bytes whose contents are unspecified: the smallest kept one large
        /// enough, or a new one.
        pub fn take(&self, len: usize) -> Vec<u8> {
            let reused = {
                let mut free = self.free.lock().unwrap_or_else(PoisonError::into_inner);
                let fit = free.iter().enumerate().filter(|(_, b)| b.capacity() >= len).min_by_key(|(_, b)| b.capacity()).map(|(i, _)| i);
                fit.map(|i| free.swap_remove(i))
            };
            match reused {
                Some(mut buf) => {
                    if buf.len() >= len {
                        buf.truncate(len);
                    } else {
                        buf.resize(len, 0);
                    }
                    buf
                }
                None => vec![0; len],
            }
        }

        /// Keep `buf` for a later [`Scratch::take`]; past the bound, the smallest kept goes.
        pub fn give(&self, buf: Vec<u8>) {
            if buf.capacity() == 0 || self.kept == 0 {
                return;
            }
            let mut free = self.free.lock().unwrap_or_else(PoisonError::into_inner);
            free.push(buf);
            if free.len() > self.kept {
                if let Some(smallest) = free.iter().enumerate().min_by_key(|(_, b)| b.capacity()).map(|(i, _)| i) {
                    free.swap_remove(smallest);
                }
            }
        }

        /// How many buffers are kept now, and their capacity in bytes.
        pub fn kept(&self) -> (usize, usize) {
            let free = self.free.lock().unwrap_or_else(PoisonError::into_inner);
            (free.len(), free.iter().map(Vec::capacity).sum())
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn buffers_are_reused_smallest_fit_first_and_bounded() {
            let pool = Scratch::new(2);
            let big = pool.take(1000);
            assert_eq!(big.len(), 1000);
            let big_at = big.as_ptr();
            let small = vec![7u8; 100];
            let small_at = small.as_ptr();
            pool.give(big);
            pool.give(small);
            let again = pool.take(50);
            assert_eq!((again.as_ptr(), again.len()), (small_at, 50), "the smallest buffer that fits");
            let grown = pool.take(900);
            assert_eq!((grown.as_ptr(), grown.len()), (big_at, 900));
            assert_eq!(pool.kept(), (0, 0));
            pool.give(grown);
            pool.give(again);
            let grows_in_place = pool.take(950);
            assert_eq!((grows_in_place.as_ptr(), grows_in_place.len()), (big_at, 950), "lengthened within its capacity");
            let fresh = pool.take(5000);
            assert_eq!(fresh.len(), 5000, "none fits: a new one");
            pool.give(fresh);
            pool.give(grows_in_place);
            assert_eq!(pool.kept().0, 2, "bounded: the smallest went");
            assert!(pool.kept().1 >= 6000);
        }
    }
}

/// Decode `bytes` to RGBX (4 bytes a pixel, the fourth 255): PNGs straight from the `png` crate,
/// palettes and grey expanded, transparency pasted on white; other formats through `image`.
/// Four-byte pixels are what the SIMD resizer and JPEG encoder are fastest on.
///
/// An opaque 8-bit RGB PNG (what screenshots are) is decoded a row at a time and each row widened
/// here by a byte shuffle (`widen_rgb`): the `png` crate's own `ALPHA` transform widens at a
/// third of the speed (at 1920x1080 it cost 7 of the 10 ms a decode took).
pub fn decode_rgbx(bytes: &[u8]) -> Result<(Vec<u8>, Size), ImageError> {
    if bytes.starts_with(b"\x89PNG") {
        let mut d = png::Decoder::new(std::io::Cursor::new(bytes));
        d.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = d.read_info().map_err(|e| ImageError(e.to_string()))?;
        if reader.output_color_type() == (png::ColorType::Rgb, png::BitDepth::Eight) && !reader.info().interlaced {
            return decode_rgb_png_rows(reader);
        }
        let len = reader.output_buffer_size().ok_or_else(|| ImageError("a PNG too large to decode".into()))?;
        let mut buf = scratch::take(len);
        let info = reader.next_frame(&mut buf).map_err(|e| ImageError(e.to_string()))?;
        buf.truncate(info.buffer_size());
        let size = Size::new(info.width, info.height);
        let over_white = |c: u8, a: u8| ((u16::from(c) * u16::from(a) + 255 * (255 - u16::from(a))) / 255) as u8;
        let pixels = buf.len() / info.color_type.samples().max(1);
        let rgbx = match info.color_type {
            png::ColorType::Rgb => {
                let mut out = scratch::take(pixels * 4);
                widen_rgb(&buf, &mut out);
                scratch::give(buf);
                out
            }
            png::ColorType::Rgba => {
                for p in buf.chunks_exact_mut(4) {
                    if p[3] != 255 {
                        let a = p[3];
                        for c in &mut p[..3] {
                            *c = over_white(*c, a);
                        }
                        p[3] = 255;
                    }
                }
                buf
            }
            png::ColorType::Grayscale => {
                let mut out = vec![255u8; pixels * 4];
                for (o, &v) in out.chunks_exact_mut(4).zip(buf.iter()) {
                    o[..3].fill(v);
                }
                scratch::give(buf);
                out
            }
            png::ColorType::GrayscaleAlpha => {
                let mut out = vec![255u8; pixels * 4];
                for (o, p) in out.chunks_exact_mut(4).zip(buf.chunks_exact(2)) {
                    o[..3].fill(over_white(p[0], p[1]));
                }
                scratch::give(buf);
                out
            }
            other => return Err(ImageError(format!("unexpected PNG layout after expansion: {other:?}"))),
        };
        return Ok((rgbx, size));
    }
    let rgb = decode_rgb(bytes)?;
    let size = Size::new(rgb.width(), rgb.height());
    let mut out = scratch::take(rgb.as_raw().len() / 3 * 4);
    widen_rgb(rgb.as_raw(), &mut out);
    Ok((out, size))
}

/// An opaque 8-bit RGB PNG (what screenshots are), a row at a time: each row is widened while it
/// is still in cache, and no whole-image RGB buffer is written and read back.
fn decode_rgb_png_rows<R: std::io::BufRead + std::io::Seek>(mut reader: png::Reader<R>) -> Result<(Vec<u8>, Size), ImageError> {
    let (width, height) = (reader.info().width, reader.info().height);
    let size = Size::new(width, height);
    let row_len = width as usize * 3;
    let len = (row_len / 3).checked_mul(4).and_then(|w| w.checked_mul(height as usize)).ok_or_else(|| ImageError("a PNG too large to decode".into()))?;
    let mut out = scratch::take(len);
    let mut row = vec![0u8; row_len];
    for (y, out_row) in out.chunks_exact_mut(width as usize * 4).enumerate() {
        reader.read_row(&mut row).map_err(|e| ImageError(e.to_string()))?.ok_or_else(|| ImageError(format!("the PNG ends after {y} of its {height} rows")))?;
        widen_rgb(&row, out_row);
    }
    // The end of the image data (its checksum, trailing chunks).
    if reader.read_row(&mut row).map_err(|e| ImageError(e.to_string()))?.is_some() {
        return Err(ImageError("a PNG with more rows than its header says".into()));
    }
    Ok((out, size))
}

/// `rgb`'s pixels into `rgbx` with the fourth byte 255, as many as both hold. A byte shuffle of
/// four pixels at a time where the CPU has one (SSSE3: every x86-64 of the last 15 years); the
/// plain loop costs four times as much (1.2 against 0.3 ms at 1920x1080).
fn widen_rgb(rgb: &[u8], rgbx: &mut [u8]) {
    let pixels = (rgb.len() / 3).min(rgbx.len() / 4);
    let (rgb, rgbx) = (&rgb[..pixels * 3], &mut rgbx[..pixels * 4]);
    // Four pixels a step read 16 bytes of which 12 are theirs, so the steps stop where 16 remain.
    let shuffled = widen_rgb_shuffled(rgb, rgbx);
    for (o, p) in rgbx[shuffled * 4..].chunks_exact_mut(4).zip(rgb[shuffled * 3..].chunks_exact(3)) {
        o.copy_from_slice(&[p[0], p[1], p[2], 255]);
    }
}

/// The pixels [`widen_rgb`]'s shuffle did (0 without SSSE3).
#[cfg(target_arch = "x86_64")]
fn widen_rgb_shuffled(rgb: &[u8], rgbx: &mut [u8]) -> usize {
    use pulp::bytemuck::cast;
    use std::arch::x86_64::__m128i;
    struct Steps<'a> {
        simd: pulp::x86::V2,
        rgb: &'a [u8],
        rgbx: &'a mut [u8],
        count: usize,
    }
    impl pulp::NullaryFnOnce for Steps<'_> {
        type Output = usize;
        #[inline(always)]
        fn call(self) -> usize {
            let Steps { simd, rgb, rgbx, count } = self;
            const SPREAD: [u8; 16] = [0, 1, 2, 0x80, 3, 4, 5, 0x80, 6, 7, 8, 0x80, 9, 10, 11, 0x80];
            const OPAQUE: [u8; 16] = [0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0, 255];
            let (spread, opaque): (__m128i, __m128i) = (cast(SPREAD), cast(OPAQUE));
            for (step, out) in rgbx.chunks_exact_mut(16).take(count).enumerate() {
                let Some(Ok(four)) = rgb.get(step * 12..step * 12 + 16).map(<[u8; 16]>::try_from) else { return step * 4 };
                let wide = simd.sse2._mm_or_si128(simd.ssse3._mm_shuffle_epi8(cast(four), spread), opaque);
                out.copy_from_slice(&cast::<__m128i, [u8; 16]>(wide));
            }
            count.min(rgbx.len() / 16) * 4
        }
    }
    let wide = widen_rgb_shuffled_wide(rgb, rgbx);
    let (rgb, rgbx) = (&rgb[wide * 3..], &mut rgbx[wide * 4..]);
    let Some(simd) = pulp::x86::V2::try_new() else { return wide };
    let count = if rgb.len() >= 16 { (rgb.len() - 16) / 12 + 1 } else { 0 };
    wide + simd.vectorize(Steps { simd, rgb, rgbx, count })
}

/// [`widen_rgb_shuffled`]'s steps sixteen pixels at a time on AVX-512 (0 without it): a dword
/// permute moves each group of four pixels' 12 bytes to the start of its own 128-bit lane, then
/// the same shuffle spreads them in every lane. A 1 920-pixel row then takes 30 steps for the 480
/// of the four-pixel ones.
#[cfg(target_arch = "x86_64")]
fn widen_rgb_shuffled_wide(rgb: &[u8], rgbx: &mut [u8]) -> usize {
    use pulp::bytemuck::cast;
    use std::arch::x86_64::__m512i;
    struct Steps<'a> {
        simd: pulp::x86::V4,
        rgb: &'a [u8],
        rgbx: &'a mut [u8],
        count: usize,
    }
    impl pulp::NullaryFnOnce for Steps<'_> {
        type Output = usize;
        #[inline(always)]
        fn call(self) -> usize {
            let Steps { simd, rgb, rgbx, count } = self;
            const GROUPS: [i32; 16] = [0, 1, 2, 3, 3, 4, 5, 6, 6, 7, 8, 9, 9, 10, 11, 12];
            const SPREAD: [u8; 16] = [0, 1, 2, 0x80, 3, 4, 5, 0x80, 6, 7, 8, 0x80, 9, 10, 11, 0x80];
            const OPAQUE: [u8; 16] = [0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0, 255];
            let (groups, spread, opaque): (__m512i, __m512i, __m512i) = (cast(GROUPS), cast([SPREAD; 4]), cast([OPAQUE; 4]));
            let (f, bw) = (simd.avx512f, simd.avx512bw);
            for (step, out) in rgbx.chunks_exact_mut(64).take(count).enumerate() {
                let Some(Ok(sixteen)) = rgb.get(step * 48..step * 48 + 64).map(<[u8; 64]>::try_from) else { return step * 16 };
                let lanes = f._mm512_permutexvar_epi32(groups, cast(sixteen));
                let wide = f._mm512_or_si512(bw._mm512_shuffle_epi8(lanes, spread), opaque);
                out.copy_from_slice(&cast::<__m512i, [u8; 64]>(wide));
            }
            count.min(rgbx.len() / 64) * 16
        }
    }
    let Some(simd) = pulp::x86::V4::try_new() else { return 0 };
    let count = if rgb.len() >= 64 { (rgb.len() - 64) / 48 + 1 } else { 0 };
    simd.vectorize(Steps { simd, rgb, rgbx, count })
}

#[cfg(not(target_arch = "x86_64"))]
fn widen_rgb_shuffled(_rgb: &[u8], _rgbx: &mut [u8]) -> usize {
    0
}

#[cfg(not(target_arch = "x86_64"))]
fn widen_rgb_shuffled_wide(_rgb: &[u8], _rgbx: &mut [u8]) -> usize {
    0
}

/// Encode RGB pixels as a baseline JPEG of `quality` (1–100), the bytes Pillow writes ([`jpeg`]).
pub fn encode_jpeg(img: &RgbImage, quality: u8) -> Result<Vec<u8>, ImageError> {
    encode_jpeg_pixels(img.as_raw(), Size::new(img.width(), img.height()), 3, quality)
}

/// Encode RGBX pixels (the fourth byte ignored) as a baseline JPEG of `quality`.
pub fn encode_jpeg_rgbx(px: &[u8], size: Size, quality: u8) -> Result<Vec<u8>, ImageError> {
    encode_jpeg_pixels(px, size, 4, quality)
}

/// With the `turbojpeg` feature: libjpeg-turbo itself (the encoder Pillow links), 4:2:0 as
/// Pillow's default.
#[cfg(feature = "turbojpeg")]
fn encode_jpeg_pixels(px: &[u8], size: Size, bytes_per_pixel: usize, quality: u8) -> Result<Vec<u8>, ImageError> {
    let format = if bytes_per_pixel == 3 { turbojpeg::PixelFormat::RGB } else { turbojpeg::PixelFormat::RGBX };
    let (w, h) = (size.width as usize, size.height as usize);
    let image = turbojpeg::Image { pixels: px, width: w, pitch: w * bytes_per_pixel, height: h, format };
    let out = turbojpeg::compress(image, i32::from(quality.clamp(1, 100)), turbojpeg::Subsamp::Sub2x2).map_err(|e| ImageError(e.to_string()))?;
    Ok(out.to_vec())
}

#[cfg(not(feature = "turbojpeg"))]
fn encode_jpeg_pixels(px: &[u8], size: Size, bytes_per_pixel: usize, quality: u8) -> Result<Vec<u8>, ImageError> {
    jpeg::encode(px, size, bytes_per_pixel, quality)
}

/// `shot` prepared under `policy`, once per screenshot and policy (see the module docs).
pub fn prepare_screenshot(shot: &Screenshot, policy: ImagePolicy) -> Result<ImageData, ImageError> {
    if shot.is_stored() && passes_through(shot.size(), policy)? {
        // The file's bytes, read for this use and let go after it.
        return Ok(ImageData::new("image/png", shot.png()?, shot.png_sha256()?, shot.size()));
    }
    shot.prepared(policy, |png| {
        if passes_through(shot.size(), policy)? {
            return Ok(ImageData::new("image/png", shot.png()?, shot.png_sha256()?, shot.size()));
        }
        prepare(png, shot.size(), policy)
    })
}

/// The size a model should get under `policy` is the screenshot's and no re-encoding is asked for:
/// the PNG goes as it came.
fn passes_through(original: Size, policy: ImagePolicy) -> Result<bool, ImageError> {
    Ok(target_size(original, policy)? == original && policy.jpeg_quality.is_none())
}

fn target_size(original: Size, policy: ImagePolicy) -> Result<Size, ImageError> {
    match policy.resize {
        Some(params) => smart_resize(original, params).map_err(|e| ImageError(e.to_string())),
        None => Ok(original),
    }
}

/// Prepare a PNG screenshot for sending under `policy`, from scratch. Returns the bytes and the
/// size the model sees (coordinates in prompts refer to it).
pub fn prepare(png: &[u8], original: Size, policy: ImagePolicy) -> Result<ImageData, ImageError> {
    let target = target_size(original, policy)?;
    if passes_through(original, policy)? {
        // Already what the model should get: send the bytes untouched.
        return Ok(ImageData::new("image/png", Arc::from(png), hex_sha256(png), original));
    }
    let (rgbx, size) = measure(Stage::ScreenshotDecode, || decode_rgbx(png))?;
    let px = measure(Stage::ScreenshotResize, || resize_rgbx(rgbx, size, target))?;
    let (mime, bytes) = measure(Stage::ScreenshotEncode, || -> Result<_, ImageError> {
        Ok(match policy.jpeg_quality {
            Some(q) => ("image/jpeg", encode_jpeg_rgbx(&px, target, q)?),
            None => {
                let rgb: Vec<u8> = px.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
                let img = RgbImage::from_raw(target.width, target.height, rgb).ok_or_else(|| ImageError("resized buffer of the wrong size".into()))?;
                ("image/png", encode_png(&img)?)
            }
        })
    })?;
    scratch::give(px);
    Ok(ImageData::hashed_on_demand(mime, Arc::from(bytes), target))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ResizeParams;

    fn png(w: u32, h: u32) -> Vec<u8> {
        let img = RgbImage::from_fn(w, h, |x, y| ::image::Rgb([(x % 256) as u8, (y % 256) as u8, 128]));
        encode_png(&img).unwrap()
    }

    #[test]
    fn resizes_to_the_smart_resize_size_and_reencodes() {
        let src = png(1080, 2400);
        let d = prepare(&src, Size::new(1080, 2400), ImagePolicy::OS_ORACLE_API).unwrap();
        assert_eq!(d.size, Size::new(924, 2100));
        assert_eq!(d.mime, "image/jpeg");
        let back = decode_rgb(&d.bytes).unwrap();
        assert_eq!(back.dimensions(), (924, 2100));
        // Hashed when asked, once for all its clones.
        let copy = d.clone();
        assert!(format!("{d:?}").ends_with(", -)"), "not hashed before it is asked: {d:?}");
        assert_eq!(d.sha256(), hex_sha256(&d.bytes));
        assert!(format!("{copy:?}").ends_with(&format!(", {})", &d.sha256()[..12])), "the clone shares it: {copy:?}");
    }

    #[test]
    fn native_png_passes_through_untouched() {
        let src = png(64, 32);
        let d = prepare(&src, Size::new(64, 32), ImagePolicy::NATIVE_PNG).unwrap();
        assert_eq!(&*d.bytes, &src[..]);
        let policy = ImagePolicy { resize: Some(ResizeParams::QWEN_DEFAULT), jpeg_quality: None };
        let d = prepare(&src, Size::new(64, 32), policy).unwrap();
        assert_eq!(d.size, Size::new(84, 56), "grown to min_pixels");
        assert_eq!(d.mime, "image/png");
        assert!(prepare(b"not an image", Size::new(2, 2), ImagePolicy::OS_ORACLE_API).is_err());
    }

    #[test]
    fn a_screenshot_is_prepared_once_per_policy_and_shared_by_its_clones() {
        let shot = Screenshot::from_png(png(300, 200), Size::new(300, 200));
        let copy = shot.clone();
        let mut calls = 0;
        let mut count = |png: &[u8]| {
            calls += 1;
            prepare(png, Size::new(300, 200), ImagePolicy::OS_ORACLE_API)
        };
        let a = shot.prepared(ImagePolicy::OS_ORACLE_API, &mut count).unwrap();
        let b = copy.prepared(ImagePolicy::OS_ORACLE_API, &mut count).unwrap();
        assert_eq!(a, b);
        let c = copy.prepared(ImagePolicy::NATIVE_PNG, |png| prepare(png, Size::new(300, 200), ImagePolicy::NATIVE_PNG)).unwrap();
        assert_ne!(a.mime, c.mime, "another policy is another preparation");
        assert_eq!(calls, 1);
    }

    #[test]
    fn a_png_sent_as_it_came_shares_the_screenshots_bytes_and_id() {
        let shot = Screenshot::from_png(png(64, 32), Size::new(64, 32));
        let d = prepare_screenshot(&shot, ImagePolicy::NATIVE_PNG).unwrap();
        assert!(Arc::ptr_eq(&d.bytes, &shot.png().unwrap()), "no second copy of the bytes");
        assert_eq!(d.sha256(), shot.id());
        assert_eq!(d.sha256(), hex_sha256(&shot.png().unwrap()));
        let renamed = Screenshot::from_png(png(64, 32), Size::new(64, 32)).with_recorded_id(&"0".repeat(64));
        assert_eq!(prepare_screenshot(&renamed, ImagePolicy::NATIVE_PNG).unwrap().sha256(), shot.id(), "a recorded id is not the bytes' hash");
    }

    #[test]
    fn reused_buffers_are_overwritten_whole() {
        let (w, h) = (300u32, 200u32);
        let src = png(w, h);
        let before = prepare(&src, Size::new(w, h), ImagePolicy::OS_ORACLE_API).unwrap();
        let target = smart_resize(Size::new(w, h), ResizeParams::OS_ORACLE).unwrap();
        // Garbage in buffers of exactly the lengths decoding and each resize pass ask for, so
        // that they are the ones handed out.
        let (w, h, tw, th) = (w as usize, h as usize, target.width as usize, target.height as usize);
        let lengths = [w * h * 3, w * h * 4, tw * h * 4, tw * th * 4, w * th * 4];
        for len in lengths {
            scratch::give(vec![0xAB; len]);
        }
        let (rgbx, _) = decode_rgbx(&src).unwrap();
        let expected: Vec<u8> = decode_rgb(&src).unwrap().as_raw().chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
        assert!(rgbx == expected, "decoded pixels carry what a reused buffer held");
        scratch::give(rgbx);
        for len in lengths {
            scratch::give(vec![0x5C; len]);
        }
        let after = prepare(&src, Size::new(w as u32, h as u32), ImagePolicy::OS_ORACLE_API).unwrap();
        assert!(after == before, "a preparation from reused buffers differs from one from fresh ones");
    }

    /// A PNG of `color` (8 bits a sample unless `sixteen`), with `samples` per pixel given in order,
    /// and a palette and its transparency for indexed images.
    fn png_of(color: png::ColorType, sixteen: bool, w: u32, h: u32, data: &[u8], palette: Option<(&[u8], &[u8])>) -> Vec<u8> {
        let mut out = Vec::new();
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(color);
        e.set_depth(if sixteen { png::BitDepth::Sixteen } else { png::BitDepth::Eight });
        if let Some((plte, trns)) = palette {
            e.set_palette(plte.to_vec());
            e.set_trns(trns.to_vec());
        }
        e.write_header().unwrap().write_image_data(data).unwrap();
        out
    }

    #[test]
    fn every_png_layout_decodes_to_the_rgbx_the_image_crate_gives_on_white() {
        let (w, h) = (5u32, 3u32);
        let n = (w * h) as usize;
        let ramp = |k: usize| -> Vec<u8> { (0..n * k).map(|i| (i * 37 % 256) as u8).collect() };
        let cases = [
            ("rgb", png_of(png::ColorType::Rgb, false, w, h, &ramp(3), None)),
            ("rgba, partly transparent", png_of(png::ColorType::Rgba, false, w, h, &ramp(4), None)),
            ("grey", png_of(png::ColorType::Grayscale, false, w, h, &ramp(1), None)),
            ("grey and alpha", png_of(png::ColorType::GrayscaleAlpha, false, w, h, &ramp(2), None)),
            (
                "palette with transparency",
                png_of(
                    png::ColorType::Indexed,
                    false,
                    w,
                    h,
                    &(0..n).map(|i| (i % 3) as u8).collect::<Vec<_>>(),
                    Some((&[255, 0, 0, 0, 255, 0, 10, 20, 30], &[255, 128, 0])),
                ),
            ),
        ];
        for (name, bytes) in cases {
            let (rgbx, size) = decode_rgbx(&bytes).unwrap();
            assert_eq!(size, Size::new(w, h), "{name}");
            let expected: Vec<u8> = decode_rgb(&bytes).unwrap().as_raw().chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
            assert_eq!(rgbx, expected, "{name}");
        }
        // Sixteen bits keep their high byte, as Pillow's `RGB;16B` unpacker does (the image
        // crate rounds instead).
        let wide = ramp(6);
        let (rgbx, _) = decode_rgbx(&png_of(png::ColorType::Rgb, true, w, h, &wide, None)).unwrap();
        let high: Vec<u8> = wide.chunks_exact(6).flat_map(|p| [p[0], p[2], p[4], 255]).collect();
        assert_eq!(rgbx, high, "16-bit rgb");
    }

    #[test]
    fn one_sine_lanczos_is_the_two_sine_one_and_resizes_to_the_same_bytes() {
        let sinc = |x: f64| if x == 0.0 { 1.0 } else { (std::f64::consts::PI * x).sin() / (std::f64::consts::PI * x) };
        for i in -3100..=3100 {
            let x = f64::from(i) / 1000.0;
            let two_sines = if (-3.0..3.0).contains(&x) { sinc(x) * sinc(x / 3.0) } else { 0.0 };
            assert!((lanczos3(x) - two_sines).abs() < 1e-14, "x = {x}: {} against {two_sines}", lanczos3(x));
        }
        let (w, h) = (97u32, 61u32);
        let px: Vec<u8> = (0..w * h * 4).map(|i| (u64::from(i).wrapping_mul(2654435761) >> 13) as u8).collect();
        for target in [Size::new(80, 50), Size::new(97, 40), Size::new(130, 61), Size::new(31, 77)] {
            let ours = resize_rgbx(px.clone(), Size::new(w, h), target).unwrap();
            let src = fr::images::Image::from_vec_u8(w, h, px.clone(), fr::PixelType::U8x4).unwrap();
            let mut dst = fr::images::Image::new(target.width, target.height, fr::PixelType::U8x4);
            // The same passes in the same order, through the crate's own Lanczos-3.
            let vertical_first = PassOrder::Pillow13.vertical_first(w as usize, h as usize, target.width as usize, target.height as usize);
            let mid = if vertical_first { (w, target.height) } else { (target.width, h) };
            let mut mid = fr::images::Image::new(mid.0, mid.1, fr::PixelType::U8x4);
            let options = fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Lanczos3)).use_alpha(false);
            let mut resizer = fr::Resizer::new();
            resizer.resize(&src, &mut mid, &options).unwrap();
            resizer.resize(&mid, &mut dst, &options).unwrap();
            assert_eq!(ours, dst.into_vec(), "{target}");
        }
    }

    fn plain(rgb: &[u8]) -> Vec<u8> {
        rgb.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect()
    }

    #[test]
    fn widening_gives_the_plain_loops_bytes_at_every_length() {
        let rgb: Vec<u8> = (0..3 * 80).map(|i| (i * 73 % 251) as u8).collect();
        for pixels in 0..=80 {
            // A stale buffer, as the scratch buffers are: every byte must be written.
            let mut out = vec![7u8; pixels * 4];
            widen_rgb(&rgb[..pixels * 3], &mut out);
            assert_eq!(out, plain(&rgb[..pixels * 3]), "{pixels} pixels");
        }
        assert!(widen_rgb_shuffled(&rgb[..120], &mut [0; 40 * 4]) >= 36 || !cfg!(target_arch = "x86_64"), "the shuffle ran");
        let wide_cpu = cfg!(target_arch = "x86_64") && pulp::x86::V4::try_new().is_some();
        assert!(widen_rgb_shuffled_wide(&rgb, &mut [0; 80 * 4]) >= 64 || !wide_cpu, "the AVX-512 steps ran");
    }

    #[test]
    fn rgb_pngs_decode_row_by_row_at_any_width_and_refuse_a_cut_one() {
        for (w, h) in [(1, 1), (3, 2), (5, 7), (13, 4), (64, 3)] {
            let data: Vec<u8> = (0..w * h * 3).map(|i| (i * 31 % 256) as u8).collect();
            let bytes = png_of(png::ColorType::Rgb, false, w, h, &data, None);
            let (rgbx, size) = decode_rgbx(&bytes).unwrap();
            assert_eq!((size, rgbx), (Size::new(w, h), plain(&data)), "{w}x{h}");
        }
        let data: Vec<u8> = (0..64 * 64 * 3).map(|i| (i * 7 % 253) as u8).collect();
        let bytes = png_of(png::ColorType::Rgb, false, 64, 64, &data, None);
        let err = decode_rgbx(&bytes[..bytes.len() / 2]).unwrap_err();
        assert!(!err.0.is_empty(), "{err}");
    }
}
