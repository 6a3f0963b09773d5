//! `bench perf`: how fast scoring is, against upstream `cal_acc.py` in the same command. Writes
//! a million (or any number of) output rows in OS-Oracle's format — real prompts from the prompt
//! code, critiques in the shapes real critics write — scores them, optionally runs `cal_acc.py`
//! on the same file, and checks that `--format cal-acc` printed exactly what it printed.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::score::{render_cal_acc, score, ScoreOptions};
use super::BenchError;

/// What one measurement found.
#[derive(Debug, Clone, Serialize)]
pub struct PerfReport {
    /// Rows scored.
    pub rows: usize,
    /// Their size on disk.
    pub bytes: u64,
    /// Scoring threads.
    pub threads: usize,
    /// precritic's time (the file in the page cache).
    pub precritic_seconds: f64,
    /// Rows per second.
    pub precritic_rows_per_second: f64,
    /// `cal_acc.py`'s time, when it ran.
    pub cal_acc_seconds: Option<f64>,
    /// Its rows per second.
    pub cal_acc_rows_per_second: Option<f64>,
    /// Its time over precritic's.
    pub speedup: Option<f64>,
    /// Whether `--format cal-acc` printed exactly what cal_acc.py printed.
    pub identical_output: Option<bool>,
}

/// Critiques in the shapes real critics produce (and that the parser must handle), of the length
/// of the paper's "concise rationales": a few sentences on the screen, the action and the task,
/// then the verdict — or one of the other formats `cal_acc.py` reads, or none.
pub const CRITIQUES: &[&str] = &[
    "The screenshot shows the contact editor with the First name field focused and empty. The task asks to add a new contact named Wei Dubois, so typing the first name into the focused field is the relevant next step. The action types exactly the requested text and aligns with the instruction.\n\nVerification: Does this action contribute to the completion of the task? (Yes/No) Yes",
    "The current screen is the message thread with Alex, and the task is to archive this conversation. The proposed action taps the Delete button in the toolbar instead of Archive. Deleting removes the conversation permanently, which is incorrect and not aligned with the goal.\n\n**Verification:** Does this action contribute to the completion of the task? (Yes/No)\n**No**",
    "The Settings page is open at Display, but the Dark theme switch is below the visible area. Scrolling down reveals the remaining options, so this swipe is a valid way to reach the target toggle. Nothing else on screen is closer to the goal.\nVerification: Does this action contribute to the completion of the task? (Yes)",
    "The document still shows unsaved changes: the title bar carries an asterisk and the Save dialog has not been confirmed. Terminating now would end the episode before the file is written, a premature termination error. The agent should press Save first.\nVerification: Does this action contribute to the completion of the task? (Yes/No) No\nGrade: No",
    "The click at the given coordinates lands between two list items, on the divider, where no element reacts. It is hard to tell whether the list would register the tap at all. Verification: Yes? It is uncertain whether this helps.",
    "{\"Observation\": \"The Files window lists the Documents folder with report.txt selected.\", \"Reason\": \"the click on Rename opens the inline editor the task needs\", \"Correctness\": True}",
    "<thinking>**Observation** The checkout form is open with the address field focused. **Possible Result** Typing the address fills the required field. **Critique** The coordinates fall on the Save button, which is what the step needs.</thinking><score>Correct</score><suggestion>none</suggestion>",
    "The screen shows a promotional dialog covering the app. The proposed action is a long press on the background behind the dialog. I cannot determine from the screenshot whether this gesture does anything useful here.",
];

/// Write `n` generated output rows to `path`; returns the file's size.
pub fn synthetic_rows(n: usize, path: &Path) -> Result<u64, BenchError> {
    use harness::{Platform, Size};
    let mut rng = harness::rng::Rng::new(42);
    let mut templates = Vec::new();
    let actions = [
        (Platform::Mobile, r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [462, 1030]}}"#, "click"),
        (Platform::Mobile, r#"{"name": "mobile_use", "arguments": {"action": "swipe", "coordinate": [462, 1500], "coordinate2": [462, 600]}}"#, "swipe"),
        (Platform::Desktop, r#"{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [298, 379]}}"#, "left_click"),
        (Platform::Web, r#"{"name": "computer_use", "arguments": {"action": "type", "text": "wireless earbuds"}}"#, "type"),
        (Platform::Desktop, r#"{"name": "computer_use", "arguments": {"action": "terminate", "status": "success"}}"#, "terminate"),
    ];
    for i in 0..64 {
        let (platform, action, kind) = actions[i % actions.len()];
        let history: Vec<String> = (0..(i % 5)).map(|k| actions[(i + k) % actions.len()].1.to_string()).collect();
        let size = if platform == Platform::Mobile { Size::new(1080, 2400) } else { Size::new(1920, 1080) };
        let input = crate::prompts::CriticInput {
            platform,
            instruction: "Open the Settings app and turn on Wi-Fi, then go back to the home screen.",
            history_actions: &history,
            current_action: action,
            image_size: Some(size),
        };
        let prompt = crate::prompts::build(&input, crate::prompts::PromptStyle::Standard);
        let image = format!("test_jsonl/images/src{}/ep_{i}_{}.png", i % 3, i % 7);
        let messages = serde_json::json!([
            {"role": "system", "content": [{"type": "text", "text": prompt.system}]},
            {"role": "user", "content": [{"type": "image", "image": image}, {"type": "text", "text": prompt.user_text}]},
        ]);
        let row = serde_json::json!({
            "episode_id": format!("ep_{i}"),
            "domain": platform.as_str(),
            "critic_messages": messages,
            "critic_output": CRITIQUES[rng.below(CRITIQUES.len())],
            "orig_prediction": format!("<tool_call>\n{action}\n</tool_call>"),
            "answer": action,
            "image_width": size.width, "image_height": size.height,
            "resized_image_width": prompt.resolution.width, "resized_image_height": prompt.resolution.height,
            "pred_label": rng.chance(0.5),
            "source": {"file": format!("{}.jsonl", platform.as_str()), "line": "@LINE@"},
            "critic": "synthetic",
            "p_yes": rng.next_f64(),
            "action_type": kind,
            "image": image,
        });
        let text =
            serde_json::to_string(&row).map_err(|e| BenchError::Input { path: path.to_path_buf(), message: e.to_string() })?.replace("\"@LINE@\"", "@LINE@");
        templates.push(text);
    }
    let io = |e: std::io::Error| BenchError::io(path, e);
    let f = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
    for i in 0..n {
        let t = &templates[i % templates.len()];
        let line = t.replace("@LINE@", &(i + 1).to_string());
        w.write_all(line.as_bytes()).map_err(io)?;
        w.write_all(b"\n").map_err(io)?;
    }
    w.flush().map_err(io)?;
    Ok(std::fs::metadata(path).map_err(io)?.len())
}

/// Upstream's scorer to compare with: the interpreter and `cal_acc.py`.
#[derive(Debug, Clone)]
pub struct Upstream {
    /// The Python to run it with.
    pub python: String,
    /// The script.
    pub script: PathBuf,
}

/// Write `rows` rows to `dir/critic_merged.jsonl`, score them on `threads` threads (after one
/// warm-up pass, so both tools read from the page cache), and, with `upstream`, run `cal_acc.py`
/// on the same file and compare outputs byte for byte.
pub fn measure(rows: usize, threads: usize, dir: &Path, upstream: Option<&Upstream>, progress: &mut dyn FnMut(&str)) -> Result<PerfReport, BenchError> {
    let path = dir.join("critic_merged.jsonl");
    progress(&format!("writing {rows} generated output rows to {} ...", path.display()));
    let bytes = synthetic_rows(rows, &path)?;
    let opts = ScoreOptions { threads, ..ScoreOptions::default() };
    let paths = vec![path.clone()];
    let _ = score(&paths, &opts)?;
    let t = Instant::now();
    let report = score(&paths, &opts)?;
    let ours = t.elapsed().as_secs_f64();
    let ours_text = render_cal_acc(&report);
    let mut perf = PerfReport {
        rows,
        bytes,
        threads,
        precritic_seconds: ours,
        precritic_rows_per_second: rows as f64 / ours,
        cal_acc_seconds: None,
        cal_acc_rows_per_second: None,
        speedup: None,
        identical_output: None,
    };
    if let Some(up) = upstream {
        progress(&format!("running {} {} on the same file ...", up.python, up.script.display()));
        let t = Instant::now();
        let out = std::process::Command::new(&up.python)
            .arg(&up.script)
            .arg("--jsonl")
            .arg(&path)
            .output()
            .map_err(|e| BenchError::Input { path: up.script.clone(), message: format!("running {}: {e}", up.python) })?;
        let theirs = t.elapsed().as_secs_f64();
        if !out.status.success() {
            return Err(BenchError::Input { path: up.script.clone(), message: format!("cal_acc.py failed: {}", String::from_utf8_lossy(&out.stderr)) });
        }
        perf.cal_acc_seconds = Some(theirs);
        perf.cal_acc_rows_per_second = Some(rows as f64 / theirs);
        perf.speedup = Some(theirs / ours);
        perf.identical_output = Some(out.stdout == ours_text.as_bytes());
    }
    Ok(perf)
}
