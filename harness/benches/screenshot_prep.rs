//! Screenshots for model calls against Pillow, side by side in one command: PNG bytes in, the
//! JPEG a critic sends out (OS-Oracle's API path: smart-resize with its critic bounds, LANCZOS,
//! JPEG quality 95), cold (every preparation from scratch: no reuse counts), on one thread, over
//! the shipped simulator screenshots of all three platforms.
//!
//! ```sh
//! PRECRITIC_PIL_PYTHON=/tmp/pil/bin/python cargo bench -p precritic-harness --bench screenshot_prep
//! ```
//! Pillow runs in `PRECRITIC_PIL_PYTHON` (default `python3`), the same images, the same output
//! sizes and quality, timed with `perf_counter` around decode + resize + encode, as precritic is.

#![allow(clippy::unwrap_used, missing_docs)]

use std::path::{Path, PathBuf};
use std::time::Instant;

use harness::geometry::{smart_resize, ResizeParams};
use harness::model::image::{decode_rgbx, encode_jpeg_rgbx, jpeg, prepare, resize_rgbx, resize_rgbx_fast_image_resize, scratch};
use harness::model::ImagePolicy;
use harness::Size;

const PILLOW: &str = r#"
import io, json, sys, time
from PIL import Image
cases = json.load(sys.stdin)
rounds = cases["rounds"]
out = {"decode": 0.0, "resize": 0.0, "encode": 0.0, "total": 0.0, "bytes": 0}
for _ in range(rounds):
    for c in cases["images"]:
        data = open(c["path"], "rb").read()
        t0 = time.perf_counter()
        img = Image.open(io.BytesIO(data)); img = img.convert("RGB")
        t1 = time.perf_counter()
        img = img.resize((c["w"], c["h"]), Image.LANCZOS)
        t2 = time.perf_counter()
        buf = io.BytesIO(); img.save(buf, "JPEG", quality=95)
        t3 = time.perf_counter()
        out["decode"] += t1 - t0; out["resize"] += t2 - t1; out["encode"] += t3 - t2; out["total"] += t3 - t0
        out["bytes"] += len(buf.getvalue())
print(json.dumps(out))
"#;

fn images() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/sim/images");
    let mut out = vec![];
    for app in ["clock", "contacts", "messages", "settings", "files", "mail", "sheets", "shop", "travel"] {
        let mut files: Vec<PathBuf> = std::fs::read_dir(root.join(app)).unwrap().map(|e| e.unwrap().path()).collect();
        files.sort();
        out.extend(files.into_iter().take(4));
    }
    out
}

fn main() {
    let paths = images();
    let rounds = 3;
    let policy = ImagePolicy::OS_ORACLE_API;
    let cases: Vec<(PathBuf, Vec<u8>, Size, Size)> = paths
        .iter()
        .map(|p| {
            let png = std::fs::read(p).unwrap();
            let (w, h) = image::image_dimensions(p).unwrap();
            let size = Size::new(w, h);
            (p.clone(), png, size, smart_resize(size, ResizeParams::OS_ORACLE).unwrap())
        })
        .collect();
    let n = (cases.len() * rounds) as f64;

    // precritic: the whole path, then its parts.
    let mut bytes = 0;
    let t = Instant::now();
    for _ in 0..rounds {
        for (_, png, size, _) in &cases {
            bytes += prepare(png, *size, policy).unwrap().bytes.len();
        }
    }
    let total = t.elapsed().as_secs_f64();
    let (mut decode, mut resize, mut encode, mut baseline, mut own) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (_, png, _, target) in &cases {
        let t0 = Instant::now();
        let (px, size) = decode_rgbx(png).unwrap();
        let t1 = Instant::now();
        let small = resize_rgbx(px, size, *target).unwrap();
        let t2 = Instant::now();
        let _ = encode_jpeg_rgbx(&small, *target, 95).unwrap();
        let t3 = Instant::now();
        // The encoder precritic used before its own: `jpeg-encoder`, at Pillow's settings.
        let mut out = Vec::with_capacity(small.len() / 16);
        let mut other = jpeg_encoder::Encoder::new(&mut out, 95);
        other.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_0);
        other.encode(&small, target.width as u16, target.height as u16, jpeg_encoder::ColorType::Rgba).unwrap();
        let t4 = Instant::now();
        // precritic's own encoder whichever the build's is (with `turbojpeg`, the one above is
        // libjpeg-turbo).
        let _ = jpeg::encode(&small, *target, 4, 95).unwrap();
        let t5 = Instant::now();
        decode += (t1 - t0).as_secs_f64();
        resize += (t2 - t1).as_secs_f64();
        encode += (t3 - t2).as_secs_f64();
        baseline += (t4 - t3).as_secs_f64();
        own += (t5 - t4).as_secs_f64();
    }
    let per = |x: f64, k: f64| x / k * 1000.0;
    println!("{} screenshots x {rounds} rounds, one thread, PNG -> smart-resize (LANCZOS) -> JPEG q95", cases.len());
    println!(
        "precritic  {:>7.2} ms/image   (decode {:.2}, resize {:.2}, encode {:.2})   {:.0} kB/image",
        per(total, n),
        per(decode, cases.len() as f64),
        per(resize, cases.len() as f64),
        per(encode, cases.len() as f64),
        bytes as f64 / n / 1000.0
    );
    let images = cases.len() as f64;
    println!(
        "the same pixels to JPEG: `model::image::jpeg` {:.2} ms/image, `jpeg-encoder` {:.2} ({:.2}x)",
        per(own, images),
        per(baseline, images),
        baseline / own
    );
    if cfg!(feature = "turbojpeg") {
        println!("  libjpeg-turbo (this build's encoder) {:.2} ms/image: `model::image::jpeg` is {:.2}x its speed", per(encode, images), encode / own);
    }

    resize_at_screen_sizes();

    let python = std::env::var("PRECRITIC_PIL_PYTHON").unwrap_or_else(|_| "python3".into());
    let input = serde_json::json!({
        "rounds": rounds,
        "images": cases.iter().map(|(p, _, _, t)| serde_json::json!({"path": p, "w": t.width, "h": t.height})).collect::<Vec<_>>(),
    });
    let child = std::process::Command::new(&python)
        .args(["-c", PILLOW])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn();
    let Ok(mut child) = child else {
        println!("Pillow: {python} not found (set PRECRITIC_PIL_PYTHON to a Python with Pillow)");
        return;
    };
    use std::io::Write;
    child.stdin.take().unwrap().write_all(input.to_string().as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    if !out.status.success() {
        println!("Pillow: {} failed: {}", python, String::from_utf8_lossy(&out.stderr));
        return;
    }
    let pil: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let f = |k: &str| pil[k].as_f64().unwrap();
    println!(
        "Pillow     {:>7.2} ms/image   (decode {:.2}, resize {:.2}, encode {:.2})   {:.0} kB/image",
        per(f("total"), n),
        per(f("decode"), n),
        per(f("resize"), n),
        per(f("encode"), n),
        f("bytes") / n / 1000.0
    );
    println!(
        "precritic is {:.2}x Pillow's speed (resize alone {:.2}x, encode alone {:.2}x)",
        f("total") / total,
        f("resize") / rounds as f64 / resize,
        f("encode") / rounds as f64 / encode
    );
}

/// The coordinator's resize, a 1920x1080 screenshot to OS-Oracle's 1876x1036 (and the sim's
/// phone and laptop sizes to theirs), and each pass alone,
/// on the kernels `resize_rgbx` picks (AVX-512 where the CPU has it) and on `fast_image_resize`'s,
/// interleaved in one process, then our JPEG against `jpeg-encoder` on the resized frame.
fn resize_at_screen_sizes() {
    for size in [Size::new(1920, 1080), Size::new(1080, 2400), Size::new(1280, 800)] {
        resize_at(size);
    }
}

/// [`resize_at_screen_sizes`] at one screen size.
fn resize_at(size: Size) {
    let target = smart_resize(size, ResizeParams::OS_ORACLE).unwrap();
    let width = u64::from(size.width);
    // As the fleet's loopback VMs draw them: flat panels, and a band of noise every 270 rows.
    let px: Vec<u8> = (0..width * u64::from(size.height) * 4)
        .map(|i| {
            let (x, y) = (i / 4 % width, i / 4 / width);
            if y % 270 < 24 {
                (i.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as u8
            } else if x > 240 && x < 1420 && y > 120 && y < 900 {
                246
            } else {
                [60, 90, 160, 255][(i % 4) as usize]
            }
        })
        .collect();
    let rounds = 20;
    let mut copy = vec![0u8; px.len()];
    let t = Instant::now();
    for _ in 0..rounds {
        copy.copy_from_slice(&px);
        std::hint::black_box(&mut copy);
    }
    let copy_ms = t.elapsed().as_secs_f64() / f64::from(rounds) * 1000.0;
    println!("{size} -> {target}, {rounds} rounds each, interleaved (one copy of the frame: {copy_ms:.2} ms):");
    for (name, to) in [("both passes", target), ("horizontal", Size::new(target.width, size.height)), ("vertical", Size::new(size.width, target.height))] {
        let (mut ours, mut theirs) = (0.0, 0.0);
        for _ in 0..rounds {
            // Inputs copied into reused buffers before the clock starts, outputs handed back, as
            // the coordinator's preparations do (`model::image::scratch`).
            let input = || {
                let mut buf = scratch::take(px.len());
                buf.copy_from_slice(&px);
                buf
            };
            let (a_in, b_in) = (input(), input());
            let t = Instant::now();
            let a = resize_rgbx(a_in, size, to).unwrap();
            ours += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let b = resize_rgbx_fast_image_resize(b_in, size, to).unwrap();
            theirs += t.elapsed().as_secs_f64();
            assert!(a == b, "the kernels disagree");
            scratch::give(a);
            scratch::give(b);
        }
        let ms = |x: f64| x / f64::from(rounds) * 1000.0;
        println!("  {name:<12} precritic {:.2} ms, fast_image_resize {:.2} ms: {:.2}x", ms(ours), ms(theirs), theirs / ours);
    }
    let small = resize_rgbx(px, size, target).unwrap();
    let (mut ours, mut theirs) = (0.0, 0.0);
    for _ in 0..rounds {
        let t = Instant::now();
        std::hint::black_box(jpeg::encode(&small, target, 4, 95).unwrap());
        ours += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut out = Vec::with_capacity(small.len() / 16);
        let mut other = jpeg_encoder::Encoder::new(&mut out, 95);
        other.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_0);
        other.encode(&small, target.width as u16, target.height as u16, jpeg_encoder::ColorType::Rgba).unwrap();
        theirs += t.elapsed().as_secs_f64();
    }
    let ms = |x: f64| x / f64::from(rounds) * 1000.0;
    println!("  JPEG q95 of the resized frame: `model::image::jpeg` {:.2} ms, `jpeg-encoder` {:.2} ms ({:.2}x)", ms(ours), ms(theirs), theirs / ours);
}
