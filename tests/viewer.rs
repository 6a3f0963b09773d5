//! End-to-end: the HTML viewer in a real browser. A simulator run, `report --html`, then headless
//! Chromium renders the overview and an episode page; the test checks that the comparison table
//! and the episodes list are there, and that the marker drawn over the screenshot sits on the
//! clicked pixel (read back from Chromium's own screenshot of the page). Page screenshots are kept
//! in `target/test-artifacts/`.
//!
//! Needs Debian's `chromium` (`.ci/run` installs it). Without it the test prints a loud warning
//! and passes — except under CI (`CI` set), where it fails.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod util;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use util::Sandbox;

fn chromium() -> Option<PathBuf> {
    let candidates = [std::env::var("PRECRITIC_CHROMIUM").ok(), Some("/usr/bin/chromium".into()), Some("/usr/bin/chromium-browser".into())];
    candidates.into_iter().flatten().map(PathBuf::from).find(|p| p.exists())
}

fn browser(exe: &Path, profile: &Path, size: (u32, u32), extra: &[&str], url: &str) -> std::process::Output {
    let out = Command::new(exe)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--force-device-scale-factor=1",
            "--virtual-time-budget=5000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--window-size={},{}", size.0, size.1))
        .args(extra)
        .arg(url)
        .output()
        .expect("start chromium");
    assert!(out.status.success(), "chromium failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

fn artifacts() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/test-artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The JSON an episode data file hands to its callback.
fn cell_data(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap();
    let start = text.find('(').unwrap();
    let end = text.rfind(')').unwrap();
    serde_json::from_str(&text[start + 1..end]).unwrap()
}

#[test]
fn the_viewer_renders_in_a_browser_with_the_marker_on_the_clicked_pixel() {
    let Some(exe) = chromium() else {
        let msg = "\n\n!!!!!!!! tests/viewer.rs: Chromium is not installed (apt-get install chromium), so the viewer was NOT checked in a browser !!!!!!!!\n\n";
        assert!(std::env::var_os("CI").is_none(), "{msg}");
        eprintln!("{msg}");
        return;
    };
    let sb = Sandbox::new();
    sb.run(&["run", "--tasks", "contacts.add,files.trash", "--seeds", "1", "--critics", "none,rules", "--run-dir", "r", "-q"]).expect_code(0);
    let rep = sb.run(&["report", "r", "--html"]).expect_code(0);
    assert!(rep.stdout.contains("rendered"), "{}", rep.stdout);
    let viewer = sb.path("r/viewer");
    for f in ["index.html", "episode.html", "viewer.js", "viewer.css", "data/index.js"] {
        assert!(viewer.join(f).exists(), "{f} written");
    }
    assert!(sb.path("r/plots/success.png").exists() && sb.path("r/plots/task_flips.png").exists());
    let profile = sb.path("chrome-profile");

    // The overview: the comparison table and the episode list (built by the script).
    let index_url = format!("file://{}", viewer.join("index.html").display());
    let dom = String::from_utf8(browser(&exe, &profile, (1280, 1600), &["--dump-dom"], &index_url).stdout).unwrap();
    assert!(dom.contains("Critics compared") && dom.contains("<td>rules</td>"), "the comparison table is on the page");
    let linked = dom.matches("href=\"episode.html#").count();
    assert_eq!(linked, 4, "one link per finished episode (2 tasks x 2 critics)");
    browser(&exe, &profile, (1280, 1600), &[&format!("--screenshot={}", artifacts().join("viewer-overview.png").display())], &index_url);

    // An episode step whose executed action is a click: find it in the data.
    let mut target = None;
    'cells: for n in 0..4 {
        let cell = cell_data(&viewer.join(format!("data/cells/{n}.js")));
        for (s, step) in cell["steps"].as_array().unwrap().iter().enumerate() {
            let executed = step["executed"].as_u64();
            for a in step["attempts"].as_array().unwrap() {
                let mark = &a["marks"][0];
                if Some(a["attempt"].as_u64().unwrap()) == executed && mark["shape"] == "target" && step["rendered"] == true {
                    let (w, h) = (step["width"].as_f64().unwrap(), step["height"].as_f64().unwrap());
                    target = Some((n, s, mark["x"].as_f64().unwrap() / w, mark["y"].as_f64().unwrap() / h));
                    break 'cells;
                }
            }
        }
    }
    let (n, s, fx, fy) = target.expect("some executed click");
    let url = format!("file://{}#{n}/{s}", viewer.join("episode.html").display());
    let dom = String::from_utf8(browser(&exe, &profile, (1280, 1400), &["--dump-dom"], &url).stdout).unwrap();
    assert!(dom.contains("attempt 1") && dom.contains("critique"), "attempts are listed");
    let rect = dom.split("data-shot-rect=\"").nth(1).and_then(|r| r.split('"').next()).expect("the page reports where the screenshot is");
    let r: Vec<f64> = rect.split(',').map(|v| v.parse().unwrap()).collect();
    let shot = artifacts().join("viewer-episode.png");
    browser(&exe, &profile, (1280, 1400), &[&format!("--screenshot={}", shot.display())], &url);
    let img = image::open(&shot).unwrap().to_rgb8();
    let (px, py) = ((r[0] + r[2] * fx).round() as u32, (r[1] + r[3] * fy).round() as u32);
    // The marker's centre dot is a few CSS pixels wide: look within 2 pixels of the click.
    let magenta = |p: &image::Rgb<u8>| p[0] > 200 && p[1] < 80 && p[2] > 200;
    let hit =
        (px.saturating_sub(2)..=px + 2).any(|x| (py.saturating_sub(2)..=py + 2).any(|y| x < img.width() && y < img.height() && magenta(img.get_pixel(x, y))));
    assert!(hit, "no marker at the clicked pixel ({px}, {py}) of {}; rect {rect}", shot.display());
    // And the screenshot itself is there: most of the shot area is not blank page background.
    let inside = img.get_pixel((r[0] + r[2] * 0.5) as u32, (r[1] + r[3] * 0.03) as u32);
    assert_ne!(inside.0, [246, 247, 249], "the screenshot fills its frame");
}

#[test]
fn the_benchmark_viewer_lists_rows_with_screenshots_and_scores() {
    let sb = Sandbox::new();
    sb.run(&["bench", "run", "--critics", "rules,oracle", "--out", "o", "-q"]).expect_code(0);
    let rep = sb.run(&["bench", "report", "o"]).expect_code(0);
    assert!(rep.stdout.contains("600 rows"), "{}", rep.stdout);
    let page = sb.path("o/viewer/bench.html");
    let data = std::fs::read_to_string(sb.path("o/viewer/data/bench.js")).unwrap();
    let start = data.find('{').unwrap();
    let v: Value = serde_json::from_str(data[start..].trim_end().trim_end_matches(';')).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 600);
    // Every image link resolves from the page's folder.
    for r in rows.iter().take(20) {
        let img = sb.path("o/viewer").join(r["image"].as_str().unwrap());
        assert!(img.exists(), "{} missing", img.display());
    }
    assert!(rows.iter().any(|r| r["marks"][0]["shape"] == "target"));
    let Some(exe) = chromium() else {
        let msg = "\n\n!!!!!!!! tests/viewer.rs: Chromium is not installed, so the benchmark viewer was NOT checked in a browser !!!!!!!!\n\n";
        assert!(std::env::var_os("CI").is_none(), "{msg}");
        eprintln!("{msg}");
        return;
    };
    let url = format!("file://{}", page.display());
    let dom = String::from_utf8(browser(&exe, &sb.path("profile"), (1280, 1400), &["--dump-dom"], &url).stdout).unwrap();
    assert!(dom.contains("600 of 600"), "the filter line counts the rows");
    assert!(dom.contains("<code>oracle</code>") && dom.contains("100.00%"), "the scores table");
    assert!(dom.contains("data-shot-rect="), "the first row's screenshot is shown");
    browser(&exe, &sb.path("profile"), (1280, 1400), &[&format!("--screenshot={}", artifacts().join("viewer-bench.png").display())], &url);
}

#[test]
fn serve_renders_screenshots_on_request_and_stays_inside_the_run_directory() {
    use std::io::{BufRead, Read, Write};
    let sb = Sandbox::new();
    sb.run(&["run", "--tasks", "settings.dark_theme", "--seeds", "1", "--critics", "none", "--run-dir", "r", "-q"]).expect_code(0);
    let cell = cell_data(&sb.path("r/viewer/data/cells/0.js"));
    let image = cell["steps"][0]["image"].as_str().unwrap().trim_start_matches("../").to_string();
    assert!(!sb.path("r").join(&image).exists(), "runs store scenes; the PNG does not exist yet");
    let mut child =
        sb.command(&["report", "r", "--serve", "--port", "0"]).stderr(std::process::Stdio::piped()).stdout(std::process::Stdio::null()).spawn().unwrap();
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    let addr = loop {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "the server printed its address");
        if let Some(rest) = line.split("http://").nth(1) {
            break rest.split('/').next().unwrap().to_string();
        }
    };
    let request = |method: &str, path: &str, host: &str, body: &str| -> (String, Vec<u8>) {
        let mut s = std::net::TcpStream::connect(&addr).unwrap();
        write!(s, "{method} {path} HTTP/1.1\r\nhost: {host}\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}", body.len()).unwrap();
        let mut buf = Vec::new();
        let _ = s.read_to_end(&mut buf);
        let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap_or(buf.len());
        (String::from_utf8_lossy(&buf[..split]).into_owned(), buf.get(split + 4..).unwrap_or_default().to_vec())
    };
    let get = |path: &str| request("GET", path, &addr, "");
    let (head, body) = get("/viewer/index.html");
    assert!(head.starts_with("HTTP/1.1 200") && head.contains("text/html"), "{head}");
    assert!(String::from_utf8_lossy(&body).contains("Critics compared"));
    let (head, body) = get(&format!("/{image}"));
    assert!(head.starts_with("HTTP/1.1 200") && head.contains("image/png"), "{head}");
    assert_eq!(&body[..8], b"\x89PNG\r\n\x1a\n", "a rendered PNG");
    assert!(sb.path("r").join(&image).exists(), "and stored for the static viewer");
    assert!(get("/../manifest.json").0.starts_with("HTTP/1.1 403"));
    assert!(get("/nothing.html").0.starts_with("HTTP/1.1 404"));
    // A symlink inside the run directory that points outside it hands out nothing.
    let secret = sb.path("secret.txt");
    std::fs::write(&secret, "precritic-test-secret").unwrap();
    std::os::unix::fs::symlink(&secret, sb.path("r/leak.txt")).unwrap();
    std::os::unix::fs::symlink("/etc", sb.path("r/etc")).unwrap();
    let (head, body) = get("/leak.txt");
    assert!(head.starts_with("HTTP/1.1 403") && !String::from_utf8_lossy(&body).contains("precritic-test-secret"), "{head}");
    assert!(get("/etc/passwd").0.starts_with("HTTP/1.1 403"));
    // Only the names this server is answer (DNS rebinding): loopback names and its address.
    let port = addr.rsplit(':').next().unwrap();
    assert!(request("GET", "/viewer/index.html", &format!("localhost:{port}"), "").0.starts_with("HTTP/1.1 200"));
    let (head, body) = request("GET", "/viewer/index.html", &format!("rebind.evil.example:{port}"), "");
    assert!(head.starts_with("HTTP/1.1 421") && !String::from_utf8_lossy(&body).contains("Critics compared"), "{head}");
    // GET and HEAD only; bodies are bounded.
    assert!(request("POST", "/viewer/index.html", &addr, "x").0.starts_with("HTTP/1.1 405"));
    let (head, body) = request("HEAD", "/viewer/index.html", &addr, "");
    assert!(head.starts_with("HTTP/1.1 200") && body.is_empty(), "{head}");
    assert!(request("GET", "/viewer/index.html", &addr, &"x".repeat(64 * 1024)).0.starts_with("HTTP/1.1 413"));
    child.kill().unwrap();
    child.wait().unwrap();
}

#[test]
fn the_training_loop_runs_end_to_end_resumes_and_its_report_renders_in_a_browser() {
    // `train loop --quick`: every stage at a few steps (the pipeline, not a measurement).
    let sb = Sandbox::new();
    let first = sb.run(&["-q", "train", "loop", "--quick", "--out", "L", "--json"]).expect_code(0);
    let report: Value = serde_json::from_str(&first.stdout).unwrap();
    let read: Value = serde_json::from_str(&std::fs::read_to_string(sb.path("L/loop.json")).unwrap()).unwrap();
    assert_eq!(report, read, "loop.json is what --json printed");
    let benches = read["benches"].as_array().unwrap();
    assert_eq!(benches.len(), 2, "the held-out-seeds and the held-out-templates benches");
    for b in benches {
        let names: Vec<&str> = b[1]["critics"].as_array().unwrap().iter().map(|c| c[0].as_str().unwrap()).collect();
        assert_eq!(names[..3], ["untrained", "sft", "grpo"], "{names:?}");
        assert!(b[1]["action_type_baseline"]["overall"]["rows"].as_u64().unwrap() > 0);
    }
    let online: Vec<&str> = read["online"].as_array().unwrap().iter().map(|o| o["critic"].as_str().unwrap()).collect();
    assert_eq!(online.len(), 4, "none, rules, SFT and GRPO online: {online:?}");
    assert!(online[0] == "none" && online[1] == "rules");
    for f in [
        "L/sft/merged/config.json",
        "L/sft/model.safetensors",
        "L/grpo/adapter_model.safetensors",
        "L/grpo/merged/model.safetensors",
        "L/loop/online-run/report.json",
    ] {
        assert!(sb.path(f).is_file(), "{f}");
    }
    assert!(read["stages"].as_array().unwrap().iter().any(|s| s["stage"] == "online"));

    // Run again: every stage finds its outputs and the report is the same, bar the timings.
    let again = sb.run(&["-q", "train", "loop", "--quick", "--out", "L", "--json"]).expect_code(0);
    let again: Value = serde_json::from_str(&again.stdout).unwrap();
    for key in ["benches", "online", "grpo_vs_sft", "reward_rise"] {
        assert_eq!(again[key], read[key], "{key} changed on resuming");
    }
    assert_eq!(again["sft"]["resumed_from"], again["sft"]["steps"], "SFT was not trained again");

    // The page in a browser: every plot decoded.
    let Some(exe) = chromium() else {
        let msg = "\n\n!!!!!!!! tests/viewer.rs: Chromium is not installed (apt-get install chromium), so the training report was NOT checked in a browser !!!!!!!!\n\n";
        assert!(std::env::var_os("CI").is_none(), "{msg}");
        eprintln!("{msg}");
        return;
    };
    let url = format!("file://{}", sb.path("L/index.html").display());
    let profile = sb.path("chrome-profile");
    let dom = String::from_utf8(browser(&exe, &profile, (1200, 3000), &["--dump-dom"], &url).stdout).unwrap();
    let plots: Vec<&str> = dom.split("<img class=\"plot\"").skip(1).collect();
    assert!(plots.len() >= 8, "the accuracy-per-checkpoint, SFT and GRPO plots: {} on the page", plots.len());
    for p in &plots {
        let loaded = p.split("data-loaded=\"").nth(1).and_then(|r| r.split('"').next()).unwrap_or("");
        assert!(loaded.parse::<u32>().is_ok_and(|w| w > 0), "a plot did not decode: {}", &p[..p.len().min(160)]);
    }
    assert!(dom.contains("held-out templates") && dom.contains("Online"), "the tables are on the page");
    browser(&exe, &profile, (1200, 3000), &[&format!("--screenshot={}", artifacts().join("train-loop-report.png").display())], &url);
}
