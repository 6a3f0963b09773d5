//! Preparing screenshots for a request: smart-resize (Lanczos), then JPEG or PNG.
//!
//! OS-Oracle's API path (`inferencer.OaiInferencer._convert_messages_openai`) resizes every
//! image with its critic `smart_resize` bounds using PIL's LANCZOS filter and re-encodes it as a
//! JPEG at quality 95. This does the same with the `image` crate's Lanczos3 filter: sizes match
//! exactly, pixels match closely but not bit for bit (two implementations of the same filter).

use std::sync::Arc;

use ::image::codecs::jpeg::JpegEncoder;
use ::image::codecs::png::PngEncoder;
use ::image::imageops::FilterType;
use ::image::{DynamicImage, ImageEncoder, RgbImage};

use super::{ImageData, ImagePolicy};
use crate::geometry::{smart_resize, Size};
use crate::observation::hex_sha256;

/// Why an image could not be prepared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("preparing an image: {0}")]
pub struct ImageError(pub String);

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

/// Prepare a PNG screenshot for sending under `policy`. Returns the bytes and the size the model
/// sees (coordinates in prompts refer to it).
///
/// The last few results are remembered (keyed by the input's hash and the policy): building a
/// prompt for inspection and then judging with it prepares the same screenshot twice, and the
/// resize and encode cost far more than hashing.
pub fn prepare(png: &[u8], original: Size, policy: ImagePolicy) -> Result<ImageData, ImageError> {
    static RECENT: std::sync::Mutex<Vec<(String, ImageData)>> = std::sync::Mutex::new(Vec::new());
    const REMEMBERED: usize = 16;
    let key = format!("{}|{original}|{policy:?}", hex_sha256(png));
    if let Ok(recent) = RECENT.lock() {
        if let Some((_, hit)) = recent.iter().find(|(k, _)| *k == key) {
            return Ok(hit.clone());
        }
    }
    let prepared = prepare_uncached(png, original, policy)?;
    if let Ok(mut recent) = RECENT.lock() {
        if recent.len() >= REMEMBERED {
            recent.remove(0);
        }
        recent.push((key, prepared.clone()));
    }
    Ok(prepared)
}

fn prepare_uncached(png: &[u8], original: Size, policy: ImagePolicy) -> Result<ImageData, ImageError> {
    let target = match policy.resize {
        Some(params) => smart_resize(original, params).map_err(|e| ImageError(e.to_string()))?,
        None => original,
    };
    if target == original && policy.jpeg_quality.is_none() {
        // Already what the model should get: send the bytes untouched.
        return Ok(ImageData { mime: "image/png", bytes: Arc::from(png), sha256: hex_sha256(png), size: original });
    }
    let mut rgb = decode_rgb(png)?;
    if (rgb.width(), rgb.height()) != (target.width, target.height) {
        rgb = ::image::imageops::resize(&rgb, target.width, target.height, FilterType::Lanczos3);
    }
    let (mime, bytes) = match policy.jpeg_quality {
        Some(q) => {
            let mut out = Vec::new();
            JpegEncoder::new_with_quality(&mut out, q.clamp(1, 100))
                .write_image(rgb.as_raw(), rgb.width(), rgb.height(), ::image::ExtendedColorType::Rgb8)
                .map_err(|e| ImageError(e.to_string()))?;
            ("image/jpeg", out)
        }
        None => ("image/png", encode_png(&rgb)?),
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
}
