//! Screenshot preparation against Pillow: the Lanczos resize of OS-Oracle's API path
//! (`Image.resize(size, Image.LANCZOS)`), on goldens made by Pillow itself
//! (`scripts/golden_lanczos.py`, `harness/tests/data/lanczos/`).
//!
//! The tolerance, per image: a mean absolute difference of at most 0.25 levels (of 255) over all
//! channels, and a maximum of at most 2 levels: two implementations of one filter with their own
//! fixed-point rounding, no more. On the screens (what precritic sends), the JPEG at quality 95
//! loses on average at most 10 % (plus 0.05 levels) more than Pillow's own JPEG at quality 95
//! loses on the same pixels, and weighs within 10 % of it. (The noise image is for the filter:
//! JPEG's 4:2:0 chroma has no right answer for random chroma, and both encoders lose ~35 levels.)

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use harness::geometry::ResizeParams;
use harness::model::image::{decode_rgb, encode_png, prepare, resize_lanczos};
use harness::model::ImagePolicy;
use harness::Size;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/lanczos")
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The formula image of `scripts/golden_lanczos.py` (`noise`).
fn noise(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        let (x, y) = (u64::from(x), u64::from(y));
        let v = |c: u64| (((x * (7 + 4 * c) + y * (13 + 2 * c) + ((x * y) >> (2 + c))) ^ (x >> 3) ^ (y << 1)) & 255) as u8;
        image::Rgb([v(0), v(1), v(2)])
    })
}

/// (mean, max) absolute difference over all channels.
fn difference(a: &image::RgbImage, b: &image::RgbImage) -> (f64, u8) {
    assert_eq!(a.dimensions(), b.dimensions());
    let (mut sum, mut max) = (0u64, 0u8);
    for (x, y) in a.as_raw().iter().zip(b.as_raw()) {
        let d = x.abs_diff(*y);
        sum += u64::from(d);
        max = max.max(d);
    }
    (sum as f64 / a.as_raw().len() as f64, max)
}

#[test]
fn lanczos_resizes_stay_within_the_tolerance_of_pillows() {
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir().join("cases.json")).unwrap()).unwrap();
    let cases = meta["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 4);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let source = c["source"].as_str().unwrap();
        let png = if source.starts_with("noise") {
            encode_png(&noise(c["width"].as_u64().unwrap() as u32, c["height"].as_u64().unwrap() as u32)).unwrap()
        } else {
            std::fs::read(root().join(source)).unwrap()
        };
        let size = Size::new(c["width"].as_u64().unwrap() as u32, c["height"].as_u64().unwrap() as u32);
        let target = Size::new(c["resized"][0].as_u64().unwrap() as u32, c["resized"][1].as_u64().unwrap() as u32);
        let golden = decode_rgb(&std::fs::read(dir().join(format!("{name}.png"))).unwrap()).unwrap();
        // The path model calls take (RGBX through the resizer), written losslessly.
        let resized = prepare(&png, size, ImagePolicy { resize: Some(ResizeParams::OS_ORACLE), jpeg_quality: None }).unwrap();
        assert_eq!(resized.size, target, "{name}: the smart-resized size");
        let ours = decode_rgb(&resized.bytes).unwrap();
        // The RGB helper gives the same pixels.
        assert_eq!(resize_lanczos(decode_rgb(&png).unwrap(), target).unwrap(), ours, "{name}: RGB and RGBX resizes agree");
        let (mean, max) = difference(&ours, &golden);
        eprintln!("{name}: {target}: mean {mean:.4}, max {max} against Pillow {}", meta["pillow"]);
        assert!(mean <= 0.25 && max <= 2, "{name}: mean {mean}, max {max} beyond the tolerance");
        if name == "noise" {
            continue;
        }
        let jpeg = prepare(&png, size, ImagePolicy::OS_ORACLE_API).unwrap();
        assert_eq!((jpeg.mime, jpeg.size), ("image/jpeg", target));
        let bytes = jpeg.bytes.to_vec();
        let (loss, _) = difference(&decode_rgb(&bytes).unwrap(), &golden);
        let (pil_loss, pil_bytes) = (c["pillow_jpeg95_mean_loss"].as_f64().unwrap(), c["pillow_jpeg95_bytes"].as_f64().unwrap());
        eprintln!("{name}: JPEG q95: mean loss {loss:.4} (Pillow {pil_loss:.4}), {} bytes (Pillow {pil_bytes})", bytes.len());
        assert!(loss <= pil_loss * 1.1 + 0.05, "{name}: the JPEG loses {loss} on average, Pillow's {pil_loss}");
        let ratio = bytes.len() as f64 / pil_bytes;
        assert!((0.9..=1.1).contains(&ratio), "{name}: {} bytes against Pillow's {pil_bytes}", bytes.len());
    }
}

/// The bytes Pillow writes for `img.save(buf, "JPEG", quality=Q)`, from the same pixels
/// (`scripts/golden_jpeg.py`, `harness/tests/data/jpeg/cases.json`): OS-Oracle's API client
/// sends each screenshot so at 95. Set `PRECRITIC_JPEG_DUMP=DIR` to write ours beside the
/// script's `--dump DIR` for a byte-by-byte comparison.
#[test]
fn jpegs_are_the_bytes_pillow_writes() {
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(root().join("harness/tests/data/jpeg/cases.json")).unwrap()).unwrap();
    let cases = meta["cases"].as_array().unwrap();
    assert!(cases.len() >= 20, "the screens, qualities and edge sizes");
    let dump = std::env::var_os("PRECRITIC_JPEG_DUMP").map(PathBuf::from);
    let mut wrong = Vec::new();
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let source = c["source"].as_str().unwrap();
        let (w, h) = (c["width"].as_u64().unwrap() as u32, c["height"].as_u64().unwrap() as u32);
        let rgb = if source.starts_with("noise") { noise(w, h) } else { decode_rgb(&std::fs::read(root().join(source)).unwrap()).unwrap() };
        assert_eq!(rgb.dimensions(), (w, h), "{name}");
        let quality = c["quality"].as_u64().unwrap() as u8;
        let ours = harness::model::image::encode_jpeg(&rgb, quality).unwrap();
        let rgbx: Vec<u8> = rgb.as_raw().chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 0]).collect();
        assert_eq!(harness::model::image::encode_jpeg_rgbx(&rgbx, Size::new(w, h), quality).unwrap(), ours, "{name}: RGB and RGBX encode alike");
        if let Some(dir) = &dump {
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(dir.join(format!("{name}.ours.jpg")), &ours).unwrap();
        }
        let sha = harness::observation::hex_sha256(&ours);
        if sha != c["sha256"].as_str().unwrap() {
            wrong.push(format!("{name}: {} bytes, Pillow's {}", ours.len(), c["bytes"]));
        }
    }
    assert!(wrong.is_empty(), "not Pillow's bytes (Pillow {}, libjpeg-turbo {}):\n{}", meta["pillow"], meta["libjpeg_turbo"], wrong.join("\n"));
}
