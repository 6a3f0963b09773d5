//! Preparing screenshots for a request: smart-resize (Lanczos), then JPEG or PNG.
//!
//! OS-Oracle's API path (`inferencer.OaiInferencer._convert_messages_openai`) resizes every
//! image with its critic `smart_resize` bounds using PIL's LANCZOS filter and re-encodes it as a
//! JPEG at quality 95. This does the same with `fast_image_resize` (SIMD convolution on the scheme
//! Pillow uses: a Lanczos-3 kernel widened by the scale, 8-bit passes) and `jpeg-encoder` (SIMD,
//! baseline, 4:2:0 like Pillow's default). Sizes match exactly; pixels differ from Pillow's by at
//! most a few levels (the tolerance is measured in `harness/tests/image_parity.rs` against
//! goldens that `scripts/golden_lanczos.py` makes with Pillow itself).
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
use crate::geometry::{smart_resize, Size};
use crate::observation::{hex_sha256, Screenshot};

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
    let out = resize_pixels(img.into_raw(), Size::new(w, h), target, fr::PixelType::U8x3)?;
    RgbImage::from_raw(target.width, target.height, out).ok_or_else(|| ImageError("resized buffer of the wrong size".into()))
}

/// [`resize_lanczos`] on RGBX pixels (4 bytes a pixel, the fourth ignored), what [`prepare`] uses.
pub fn resize_rgbx(px: Vec<u8>, size: Size, target: Size) -> Result<Vec<u8>, ImageError> {
    resize_pixels(px, size, target, fr::PixelType::U8x4)
}

/// [`resize_lanczos`] on one-channel (grey) pixels, as Pillow resizes an `L` image (perceptual
/// hashes of screenshots).
pub fn resize_gray(px: Vec<u8>, size: Size, target: Size) -> Result<Vec<u8>, ImageError> {
    resize_pixels(px, size, target, fr::PixelType::U8)
}

/// [`resize_lanczos`] on packed pixels of `kind` (RGB, or RGBX whose fourth byte is ignored).
fn resize_pixels(px: Vec<u8>, size: Size, target: Size, kind: fr::PixelType) -> Result<Vec<u8>, ImageError> {
    let (dh, dw) = (i64::from(size.height) - i64::from(target.height), i64::from(size.width) - i64::from(target.width));
    let vertical_first = dh > 0 && dh > 2 * dw;
    let first = if vertical_first { Size::new(size.width, target.height) } else { Size::new(target.width, size.height) };
    let mut resizer = fr::Resizer::new();
    let once = resize_pass(&mut resizer, px, size, first, kind)?;
    resize_pass(&mut resizer, once, first, target, kind)
}

/// One resize with `fast_image_resize`; a size that keeps one side resamples only the other.
fn resize_pass(resizer: &mut fr::Resizer, px: Vec<u8>, size: Size, target: Size, kind: fr::PixelType) -> Result<Vec<u8>, ImageError> {
    if size == target {
        return Ok(px);
    }
    let src = fr::images::Image::from_vec_u8(size.width, size.height, px, kind).map_err(|e| ImageError(e.to_string()))?;
    let mut dst = fr::images::Image::new(target.width, target.height, kind);
    let options = fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Lanczos3)).use_alpha(false);
    resizer.resize(&src, &mut dst, &options).map_err(|e| ImageError(e.to_string()))?;
    Ok(dst.into_vec())
}

/// Decode `bytes` to RGBX (4 bytes a pixel, the fourth 255): PNGs straight from the `png` crate,
/// palettes and grey expanded, transparency pasted on white; other formats through `image`.
/// Four-byte pixels are what the SIMD resizer and JPEG encoder are fastest on.
pub fn decode_rgbx(bytes: &[u8]) -> Result<(Vec<u8>, Size), ImageError> {
    if bytes.starts_with(b"\x89PNG") {
        let mut d = png::Decoder::new(std::io::Cursor::new(bytes));
        d.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16 | png::Transformations::ALPHA);
        let mut reader = d.read_info().map_err(|e| ImageError(e.to_string()))?;
        let len = reader.output_buffer_size().ok_or_else(|| ImageError("a PNG too large to decode".into()))?;
        let mut buf = vec![0u8; len];
        let info = reader.next_frame(&mut buf).map_err(|e| ImageError(e.to_string()))?;
        buf.truncate(info.buffer_size());
        let size = Size::new(info.width, info.height);
        let rgbx = match info.color_type {
            png::ColorType::Rgba => {
                for p in buf.chunks_exact_mut(4) {
                    if p[3] != 255 {
                        let a = u16::from(p[3]);
                        for c in &mut p[..3] {
                            *c = ((u16::from(*c) * a + 255 * (255 - a)) / 255) as u8;
                        }
                        p[3] = 255;
                    }
                }
                buf
            }
            png::ColorType::GrayscaleAlpha => {
                let mut out = Vec::with_capacity(buf.len() * 2);
                for p in buf.chunks_exact(2) {
                    let a = u16::from(p[1]);
                    let v = ((u16::from(p[0]) * a + 255 * (255 - a)) / 255) as u8;
                    out.extend_from_slice(&[v, v, v, 255]);
                }
                out
            }
            other => return Err(ImageError(format!("unexpected PNG layout after expansion: {other:?}"))),
        };
        return Ok((rgbx, size));
    }
    let rgb = decode_rgb(bytes)?;
    let size = Size::new(rgb.width(), rgb.height());
    let mut out = Vec::with_capacity(rgb.as_raw().len() / 3 * 4);
    for p in rgb.as_raw().chunks_exact(3) {
        out.extend_from_slice(&[p[0], p[1], p[2], 255]);
    }
    Ok((out, size))
}

/// Encode RGB pixels as a baseline JPEG of `quality` (1–100).
pub fn encode_jpeg(img: &RgbImage, quality: u8) -> Result<Vec<u8>, ImageError> {
    encode_jpeg_pixels(img.as_raw(), Size::new(img.width(), img.height()), jpeg_encoder::ColorType::Rgb, quality)
}

/// Encode RGBX pixels (the fourth byte ignored) as a baseline JPEG of `quality`.
pub fn encode_jpeg_rgbx(px: &[u8], size: Size, quality: u8) -> Result<Vec<u8>, ImageError> {
    encode_jpeg_pixels(px, size, jpeg_encoder::ColorType::Rgba, quality)
}

/// With the `turbojpeg` feature: libjpeg-turbo (the encoder Pillow links), 4:2:0 as Pillow's
/// default, about 3x faster than `jpeg-encoder` here.
#[cfg(feature = "turbojpeg")]
fn encode_jpeg_pixels(px: &[u8], size: Size, kind: jpeg_encoder::ColorType, quality: u8) -> Result<Vec<u8>, ImageError> {
    let (format, bpp) = match kind {
        jpeg_encoder::ColorType::Rgb => (turbojpeg::PixelFormat::RGB, 3),
        _ => (turbojpeg::PixelFormat::RGBX, 4),
    };
    let (w, h) = (size.width as usize, size.height as usize);
    let image = turbojpeg::Image { pixels: px, width: w, pitch: w * bpp, height: h, format };
    let out = turbojpeg::compress(image, i32::from(quality.clamp(1, 100)), turbojpeg::Subsamp::Sub2x2).map_err(|e| ImageError(e.to_string()))?;
    Ok(out.to_vec())
}

#[cfg(not(feature = "turbojpeg"))]
fn encode_jpeg_pixels(px: &[u8], size: Size, kind: jpeg_encoder::ColorType, quality: u8) -> Result<Vec<u8>, ImageError> {
    let (Ok(w16), Ok(h16)) = (u16::try_from(size.width), u16::try_from(size.height)) else {
        return Err(ImageError(format!("{size} is beyond JPEG's 65535-pixel sides")));
    };
    let mut out = Vec::with_capacity(px.len() / 16);
    let mut encoder = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
    // Pillow's defaults: 4:2:0 chroma subsampling, standard Huffman tables.
    encoder.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_0);
    encoder.set_optimized_huffman_tables(false);
    encoder.encode(px, w16, h16, kind).map_err(|e| ImageError(e.to_string()))?;
    Ok(out)
}

/// `shot` prepared under `policy`, once per screenshot and policy (see the module docs).
pub fn prepare_screenshot(shot: &Screenshot, policy: ImagePolicy) -> Result<ImageData, ImageError> {
    shot.prepared(policy, |png| prepare(png, shot.size(), policy))
}

/// Prepare a PNG screenshot for sending under `policy`, from scratch. Returns the bytes and the
/// size the model sees (coordinates in prompts refer to it).
pub fn prepare(png: &[u8], original: Size, policy: ImagePolicy) -> Result<ImageData, ImageError> {
    let target = match policy.resize {
        Some(params) => smart_resize(original, params).map_err(|e| ImageError(e.to_string()))?,
        None => original,
    };
    if target == original && policy.jpeg_quality.is_none() {
        // Already what the model should get: send the bytes untouched.
        return Ok(ImageData { mime: "image/png", bytes: Arc::from(png), sha256: hex_sha256(png), size: original });
    }
    let (rgbx, size) = decode_rgbx(png)?;
    let px = resize_rgbx(rgbx, size, target)?;
    let (mime, bytes) = match policy.jpeg_quality {
        Some(q) => ("image/jpeg", encode_jpeg_rgbx(&px, target, q)?),
        None => {
            let rgb: Vec<u8> = px.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
            let img = RgbImage::from_raw(target.width, target.height, rgb).ok_or_else(|| ImageError("resized buffer of the wrong size".into()))?;
            ("image/png", encode_png(&img)?)
        }
    };
    Ok(ImageData { mime, sha256: hex_sha256(&bytes), bytes: Arc::from(bytes), size: target })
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
}
