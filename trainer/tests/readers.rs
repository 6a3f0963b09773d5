//! Each reader on the real release samples in `../shared/reference/datasets/` (never copied into
//! the project). Screenshots the samples do not ship are written here as plain PNGs of the size
//! the record states, under a temporary directory, at the paths the release layout gives them.
//! Without `../shared` the tests skip loudly; under `CI` they fail.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use harness::{Action, ComputerAction, MobileAction, Point, SystemButton, TerminateStatus};
use trainer::synth::readers::{self, SourceSpec};
use trainer::synth::trajectory::{ImageLoader, Trajectory};

fn datasets() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/datasets");
    if dir.is_dir() {
        return Some(dir);
    }
    let msg = format!("SKIPPED: {} is absent, so the dataset readers are not checked on real samples", dir.display());
    assert!(std::env::var_os("CI").is_none(), "{msg}");
    eprintln!("{msg}");
    None
}

fn no_scenes(_: &str) -> Option<(&'static str, harness::observation::SceneRenderer)> {
    None
}

fn read_all(spec: &str) -> Vec<Trajectory> {
    let loader = ImageLoader::new(no_scenes);
    let spec = SourceSpec::parse(spec).unwrap();
    readers::open(&spec, &loader).unwrap().map(|r| r.unwrap().trajectory).collect()
}

fn write_png(path: &Path, w: u32, h: u32) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::RgbImage::from_pixel(w, h, image::Rgb([240, 240, 240])).save(path).unwrap();
}

fn close(p: Point, x: f64, y: f64) -> bool {
    (p.x - x).abs() < 1e-6 && (p.y - y).abs() < 1e-6
}

#[test]
fn aitz_reads_the_official_episode_with_its_coordinate_conventions() {
    let Some(d) = datasets() else { return };
    let ts = read_all(&format!("aitz:{}", d.join("aitz").display()));
    assert_eq!(ts.len(), 1);
    let t = &ts[0];
    assert_eq!(t.instruction, "open app \"Clock\" (install if not already installed)");
    assert_eq!(t.steps.len(), 4);
    assert_eq!(t.steps[0].size, harness::Size::new(270, 600), "sizes come from the PNGs");
    assert_eq!(t.steps[0].action, Action::Mobile(MobileAction::SystemButton { button: SystemButton::Home }));
    // Step 1: touch (y .541, x .507) → lift (y .001, x .579): a swipe up, y first in the file.
    let Action::Mobile(MobileAction::Swipe { coordinate, coordinate2 }) = t.steps[1].action else { panic!("{:?}", t.steps[1].action) };
    assert!(close(coordinate, 0.5073748230934143 * 270.0, 0.541063666343689 * 600.0), "{coordinate:?}");
    assert!(coordinate2.y < coordinate.y && coordinate2.y < 1.0);
    // Step 2: a tap (touch and lift 0.0017 apart) at the lift point, on the Clock icon, above its label.
    let Action::Mobile(MobileAction::Click { coordinate }) = t.steps[2].action else { panic!("{:?}", t.steps[2].action) };
    assert!(close(coordinate, 0.6069772839546204 * 270.0, 0.49669790267944336 * 600.0), "{coordinate:?}");
    let elements = t.steps[2].elements.as_ref().unwrap();
    let label = elements.iter().find(|e| e.text == "Cleck").unwrap();
    // [top 321, left 156, h 5, w 18] → left 156, top 321, right 174, bottom 326.
    assert_eq!((label.bounds.left, label.bounds.top, label.bounds.right, label.bounds.bottom), (156, 321, 174, 326));
    assert!(coordinate.x >= 156.0 && coordinate.x < 174.0 && coordinate.y < 321.0 && coordinate.y > 321.0 - 40.0);
    let hit = trainer::synth::transforms::target_element(elements, coordinate);
    assert!(hit.is_none() || hit.is_some_and(|e| e.bounds.center().y < 321.0), "{hit:?}");
    assert_eq!(t.steps[3].action, Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Success }));
    assert_eq!(t.outcome, Some(true));
    assert!(t.completed());
}

#[test]
fn agentnet_reads_the_release_record_and_the_raw_fifteen_step_trajectory() {
    let Some(d) = datasets() else { return };
    let tmp = tempfile::tempdir().unwrap();
    write_png(&tmp.path().join("30a6f01b-9daf-4107-a755-a4a602d0de8e.png"), 1920, 1080);
    let record = d.join("agentnet/agentnet_ubuntu_0030dc52_traj_truncated_to_step0.json");
    let ts = read_all(&format!("agentnet:{},images={}", record.display(), tmp.path().display()));
    let t = &ts[0];
    assert!(t.instruction.starts_with("Open the Pikachu picture on the desktop using GIMP"));
    assert_eq!(t.steps.len(), 1);
    assert_eq!(t.steps[0].action, Action::Computer(ComputerAction::LeftClick { coordinate: Some(Point::new(0.018 * 1920.0, 0.508 * 1080.0)) }));
    assert_eq!(t.outcome, Some(false), "task_completed: false");
    assert_eq!(t.steps[0].step_instruction.as_deref(), Some("Click on the GIMP application icon in the left taskbar to launch the image editing software."));

    for i in 0..15 {
        write_png(&tmp.path().join(format!("{i}.png")), 1280, 720);
    }
    let raw = d.join("agentnet/opencua_cot_generate_raw_example.jsonl");
    let ts = read_all(&format!("agentnet:{},images={}", raw.display(), tmp.path().display()));
    let t = &ts[0];
    assert_eq!(t.steps.len(), 15);
    assert_eq!(t.steps[1].action, Action::Computer(ComputerAction::RightClick { coordinate: Some(Point::new(0.9553 * 1280.0, 0.5117 * 720.0)) }));
    assert_eq!(
        t.steps[3].action,
        Action::Computer(ComputerAction::LeftClickDrag {
            start: Some(Point::new(0.4546 * 1280.0, 0.2682 * 720.0)),
            coordinate: Point::new(0.4107 * 1280.0, 0.2773 * 720.0)
        })
    );
    assert_eq!(t.steps[5].action, Action::Computer(ComputerAction::Scroll { pixels: -3.0, coordinate: Some(Point::new(0.396 * 1280.0, 0.7839 * 720.0)) }));
    assert_eq!(t.steps[14].action, Action::Computer(ComputerAction::Terminate { status: TerminateStatus::Success }));
}

#[test]
fn agentnet_names_the_record_and_field_of_a_missing_screenshot() {
    let Some(d) = datasets() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let raw = d.join("agentnet/opencua_cot_generate_raw_example.jsonl");
    let loader = ImageLoader::new(no_scenes);
    let spec = SourceSpec::parse(&format!("agentnet:{},images={}", raw.display(), tmp.path().display())).unwrap();
    let err = readers::open(&spec, &loader).unwrap().next().unwrap().unwrap_err().to_string();
    assert!(err.contains("opencua_cot_generate_raw_example.jsonl") && err.contains("line 1") && err.contains("traj[0].image"), "{err}");
}

#[test]
fn scalecua_reads_single_step_rows_with_their_text_history() {
    let Some(d) = datasets() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let file = d.join("scalecua/scalecua_readme_internvl_sample.jsonl");
    let text = std::fs::read_to_string(&file).unwrap();
    for line in text.lines().filter(|l| l.trim().starts_with('{')) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let (w, h) = (v["width"].as_u64().unwrap() as u32, v["height"].as_u64().unwrap() as u32);
        write_png(&tmp.path().join(v["image"].as_str().unwrap()), w / 8, h / 8);
    }
    let ts = read_all(&format!("scalecua:{},root={},platform=mobile", file.display(), tmp.path().display()));
    assert_eq!(ts.len(), 2);
    assert_eq!(ts[0].instruction, "Could you check my reading progress for War and Peace?");
    assert!(ts[0].prior_history.is_empty());
    assert_eq!(ts[0].steps[0].action, Action::Mobile(MobileAction::Open { text: "Cantook".into() }));
    assert_eq!(ts[1].prior_history.len(), 1);
    assert!(ts[1].prior_history[0].starts_with("Open the Cantook app"));
    // Coordinates are fractions of the row's width and height (1440x3120), not of the file.
    assert_eq!(ts[1].steps[0].action, Action::Mobile(MobileAction::Click { coordinate: Point::new(0.3674 * 1440.0, 0.9192 * 3120.0) }));
    assert_eq!(ts[0].provenance.group, ts[1].provenance.group, "rows of one episode folder share a split group");

    // The Windows navigation record, as the one JSONL line the release stores.
    let rec: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("scalecua/scalecua_windows_navigation_record.json")).unwrap()).unwrap();
    let jsonl = tmp.path().join("windows_navigation.jsonl");
    std::fs::write(&jsonl, format!("{rec}\n")).unwrap();
    write_png(&tmp.path().join(rec["image"].as_str().unwrap()), 192, 108);
    let ts = read_all(&format!("scalecua:{},root={}", jsonl.display(), tmp.path().display()));
    assert_eq!(ts[0].platform, harness::Platform::Desktop);
    assert_eq!(ts[0].instruction, "Turn on get notifications in system settings.");
    assert_eq!(ts[0].steps[0].action, Action::Computer(ComputerAction::LeftClick { coordinate: Some(Point::new(0.0099 * 1920.0, 0.9833 * 1080.0)) }));
}

#[test]
fn a_bad_record_names_file_record_and_field_and_the_next_record_still_reads() {
    let tmp = tempfile::tempdir().unwrap();
    write_png(&tmp.path().join("a.png"), 100, 50);
    let rows = [
        r#"{"image": "a.png", "width": 100, "height": 50, "conversations": [{"from": "human", "value": "<image>\nTask: t\n\nPrevious operations:\nNone"}, {"from": "gpt", "value": "<action>\nclick(x=1.5, y=0.5)\n</action>"}]}"#,
        r#"{"image": "a.png", "width": 100, "height": 50, "conversations": [{"from": "human", "value": "<image>\nTask: t\n\nPrevious operations:\nNone"}, {"from": "gpt", "value": "<action>\nclick(x=0.5, y=0.5)\n</action>"}]}"#,
    ];
    let file = tmp.path().join("web_rows.jsonl");
    std::fs::write(&file, rows.join("\n") + "\n").unwrap();
    let loader = ImageLoader::new(no_scenes);
    let spec = SourceSpec::parse(&format!("scalecua:{}", file.display())).unwrap();
    let mut reader = readers::open(&spec, &loader).unwrap();
    let err = reader.next().unwrap().unwrap_err().to_string();
    assert!(err.contains("web_rows.jsonl") && err.contains("line 1") && err.contains("<action>") && err.contains("outside 0–1"), "{err}");
    let ok = reader.next().unwrap().unwrap().trajectory;
    assert_eq!(ok.platform, harness::Platform::Web);
    assert_eq!(ok.steps[0].action, Action::Computer(ComputerAction::LeftClick { coordinate: Some(Point::new(50.0, 25.0)) }));
}

#[test]
fn gui_odyssey_reads_its_release_layout_in_thousandths_with_its_split() {
    // A fixture in the release layout (scripts/make_gui_odyssey_fixture.py; no verbatim file exists).
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/gui_odyssey");
    let ts = read_all(&format!("gui-odyssey:{}", root.display()));
    assert_eq!(ts.len(), 2);
    let t = &ts[0];
    assert_eq!((t.provenance.episode.as_str(), t.provenance.split.as_deref()), ("1000001", Some("train")));
    assert_eq!(ts[1].provenance.split.as_deref(), Some("test"));
    assert_eq!(t.instruction, "Set an alarm for 7:00 and search the weather in Chrome.");
    assert_eq!(t.steps.len(), 7);
    let (w, h) = (108.0, 240.0);
    let actions: Vec<Action> = t.steps.iter().map(|s| s.action.clone()).collect();
    assert_eq!(
        actions,
        vec![
            Action::Mobile(MobileAction::SystemButton { button: SystemButton::Home }),
            Action::Mobile(MobileAction::Click { coordinate: Point::new(0.25 * w, 0.5 * h) }),
            Action::Mobile(MobileAction::LongPress { coordinate: Point::new(0.5 * w, 0.3 * h), time: None }),
            Action::Mobile(MobileAction::Swipe { coordinate: Point::new(0.5 * w, 0.8 * h), coordinate2: Point::new(0.5 * w, 0.2 * h) }),
            Action::Mobile(MobileAction::Type { text: "weather".into() }),
            Action::Mobile(MobileAction::SystemButton { button: SystemButton::Back }),
            Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Success }),
        ]
    );
    assert!(t.completed());
    assert_eq!(ts[1].steps[1].action, Action::Mobile(MobileAction::Terminate { status: TerminateStatus::Failure }));
    assert_eq!(ts[1].outcome, None, "INCOMPLETE is not a success");
}
