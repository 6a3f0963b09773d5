//! `precritic bench run|score|make|perf` and `precritic replay`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use critics::bench::dataset::Bench;
use critics::bench::make::{make, MakeOptions};
use critics::bench::run::{run, RunObserver, RunOptions};
use critics::bench::score::{collect_paths, render_cal_acc, render_text, score, Fallback, ScoreOptions, ScoreReport};
use critics::bench::BadRowPolicy;
use harness::replay::{render_summary, replay as replay_run, ReplayObserver, ReplayOptions};
use harness::rundir::RunDir;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

use crate::cli::{BenchArgs, BenchCommand, BenchMakeArgs, BenchPerfArgs, BenchRunArgs, BenchScoreArgs, OnBadRow, ReplayArgs, ScoreFormat};
use crate::registry;

pub(crate) fn bench(args: BenchArgs, quiet: bool) -> Result<ExitCode> {
    match args.command {
        BenchCommand::Run(a) => bench_run(a, quiet),
        BenchCommand::Score(a) => bench_score(a),
        BenchCommand::Make(a) => bench_make(a),
        BenchCommand::Perf(a) => bench_perf(a, quiet),
        BenchCommand::Report(a) => {
            let s = critics::bench::report::write(&a.out)?;
            println!("{} rows; open {}", s.rows, s.page.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The benchmark shipped with precritic: `bench/sim` under the working directory, else in the
/// source tree this binary was built from.
fn default_bench() -> Result<PathBuf> {
    let candidates = [PathBuf::from("bench/sim"), Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/sim")];
    candidates
        .into_iter()
        .find(|p| p.join("mobile.jsonl").exists())
        .context("no --data given and the shipped benchmark (bench/sim) is not here; pass --data DIR (an OS-Critic-Bench-format directory)")
}

fn policy(p: OnBadRow) -> BadRowPolicy {
    match p {
        OnBadRow::Error => BadRowPolicy::Error,
        OnBadRow::Skip => BadRowPolicy::Skip,
    }
}

fn runtime(threads: usize) -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(threads.max(1)).enable_all().build().context("starting the async runtime")
}

fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2)
}

struct Bar(ProgressBar);

impl Bar {
    fn new(quiet: bool, what: &str) -> Bar {
        let bar = ProgressBar::with_draw_target(Some(0), if quiet { ProgressDrawTarget::hidden() } else { ProgressDrawTarget::stderr() });
        if let Ok(style) =
            ProgressStyle::with_template(&format!("{{spinner}} [{{elapsed_precise}}] {{bar:36}} {{pos}}/{{len}} {what}  {{per_sec}}  eta {{eta}}  {{msg}}"))
        {
            bar.set_style(style.progress_chars("=> "));
        }
        Bar(bar)
    }
}

impl RunObserver for Bar {
    fn planned(&self, total: usize, already_done: usize) {
        self.0.set_length(total as u64);
        self.0.set_position(already_done as u64);
        if already_done > 0 {
            self.0.println(format!("resuming: {already_done} of {total} judgements already done"));
        }
    }
    fn judged(&self, critic: &str, ok: bool) {
        self.0.inc(1);
        if !ok {
            self.0.println(format!("a call of {critic} failed (recorded in failed-rows.ndjson; re-run to retry)"));
        }
    }
}

impl ReplayObserver for Bar {
    fn planned(&self, total: usize, done: usize) {
        self.0.set_length(total as u64);
        self.0.set_position(done as u64);
    }
    fn judged(&self) {
        self.0.inc(1);
    }
}

fn bench_run(args: BenchRunArgs, quiet: bool) -> Result<ExitCode> {
    let data = match &args.data {
        Some(d) => d.clone(),
        None => default_bench()?,
    };
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let critics = registry::critics(&args.critics, &backends)?;
    let bench = Bench::load(&data, policy(args.on_bad_row))?;
    if bench.rows.is_empty() {
        bail!("{}: no valid rows", data.display());
    }
    let counts = bench.counts();
    eprintln!(
        "{}: {} rows ({}){}",
        data.display(),
        bench.rows.len(),
        counts.iter().map(|(p, n)| format!("{p} {n}")).collect::<Vec<_>>().join(", "),
        if bench.skipped.is_empty() { String::new() } else { format!("; {} bad rows skipped", bench.skipped.len()) }
    );
    for s in &bench.skipped {
        eprintln!("  skipped: {}", s.reason);
    }
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("bench-runs").join(chrono::Utc::now().format("%Y%m%d-%H%M%S").to_string()));
    let jobs = args.jobs.unwrap_or(8 * cores());
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let opts = RunOptions { out: out.clone(), jobs, sync: true };
    let bar = Arc::new(Bar::new(quiet, "judgements"));
    let rt = runtime(cores())?;
    let summaries = rt.block_on(run(Arc::new(bench), critics, &opts, bar.clone()));
    bar.0.finish_and_clear();
    let summaries = summaries?;
    let failed: usize = summaries.iter().map(|s| s.failed).sum();

    let outputs: Vec<String> = summaries.iter().map(|s| s.output.display().to_string()).collect();
    let report = score(&collect_paths(&outputs)?, &ScoreOptions { strict: args.strict, ..ScoreOptions::default() })?;
    if args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            runs: &'a [critics::bench::run::CriticRunSummary],
            scores: &'a ScoreReport,
        }
        println!("{}", serde_json::to_string_pretty(&Out { runs: &summaries, scores: &report })?);
    } else {
        for s in &summaries {
            println!(
                "{:<28} {} rows: {} judged now, {} done before, {} failed -> {}",
                s.critic,
                s.rows,
                s.judged,
                s.already_done,
                s.failed,
                s.output.display()
            );
        }
        print!("{}", render_text(&report));
        println!("\noutputs in {} (score again with `precritic bench score {}`; upstream cal_acc.py reads them unchanged)", out.display(), out.display());
    }
    if failed > 0 {
        eprintln!("{failed} row(s) failed after retries; re-running the same command retries them");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

fn score_options(args: &BenchScoreArgs) -> Result<ScoreOptions> {
    Ok(ScoreOptions {
        fallback: args.fallback_domain.parse::<Fallback>().map_err(|e| anyhow::anyhow!("--fallback-domain {e}"))?,
        strict: args.strict,
        on_bad_row: policy(args.on_bad_row),
        bootstrap: args.bootstrap,
        seed: args.seed,
        threads: args.threads.unwrap_or(0),
        ..ScoreOptions::default()
    })
}

fn bench_score(args: BenchScoreArgs) -> Result<ExitCode> {
    let opts = score_options(&args)?;
    let paths = collect_paths(&args.inputs)?;
    let report = score(&paths, &opts)?;
    let format = if args.json { ScoreFormat::Json } else { args.format };
    let mut stdout = std::io::stdout().lock();
    match format {
        ScoreFormat::Json => writeln!(stdout, "{}", serde_json::to_string_pretty(&report)?)?,
        ScoreFormat::CalAcc => write!(stdout, "{}", render_cal_acc(&report))?,
        ScoreFormat::Text => write!(stdout, "{}", render_text(&report))?,
    }
    Ok(ExitCode::SUCCESS)
}

fn bench_make(args: BenchMakeArgs) -> Result<ExitCode> {
    if args.per_platform < 2 {
        bail!("--per-platform must be at least 2 (one correct and one mistaken proposal)");
    }
    let opts = MakeOptions { out: args.out.clone(), per_platform: args.per_platform, seed: args.seed, history_images: args.history_images };
    let summary = make(&args.from_run, &opts, envs::scene_renderer)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{:<8} {:>10} {:>9}  negatives by error type", "platform", "candidates", "positives");
    for (p, rows) in &summary.platforms {
        let negs: Vec<String> = rows.negatives.iter().map(|(e, n)| format!("{e} {n}")).collect();
        println!("{p:<8} {:>10} {:>9}  {}", summary.candidates.get(p).copied().unwrap_or(0), rows.positives, negs.join(", "));
    }
    println!("{} images; benchmark written to {} (run it with `precritic bench run --data {}`)", summary.images, summary.out.display(), summary.out.display());
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn replay(args: ReplayArgs, quiet: bool) -> Result<ExitCode> {
    let backends = registry::backends(args.models.config.as_deref(), args.models.no_cache)?;
    let critics = registry::critics(&args.critic, &backends)?;
    let (dir, manifest) = RunDir::open(&args.run_dir)?;
    let dir = Arc::new(dir);
    let jobs = args.jobs.unwrap_or(8 * cores());
    let rt = runtime(cores())?;
    let mut summaries = Vec::new();
    let mut failed = 0;
    for critic in critics {
        let bar = Arc::new(Bar::new(quiet, "proposals"));
        let opts = ReplayOptions { jobs, sync: true };
        let s = rt.block_on(replay_run(dir.clone(), &manifest, critic, envs::scene_renderer, &opts, bar.clone()));
        bar.0.finish_and_clear();
        let s = s?;
        failed += s.failed;
        if !args.json {
            println!("{}", render_summary(&s));
        }
        summaries.push(s);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summaries)?);
    }
    if failed > 0 {
        eprintln!("{failed} judgement(s) failed after retries; re-running the same command retries them");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

// --- bench perf ------------------------------------------------------------------------------

#[derive(Debug, Serialize)]
struct PerfReport {
    rows: usize,
    bytes: u64,
    threads: usize,
    precritic_seconds: f64,
    precritic_rows_per_second: f64,
    cal_acc_seconds: Option<f64>,
    cal_acc_rows_per_second: Option<f64>,
    speedup: Option<f64>,
    /// Whether `--format cal-acc` printed exactly what cal_acc.py printed.
    identical_output: Option<bool>,
}

/// Critiques in the shapes real critics produce (and that the parser must handle), of the length
/// of the paper's "concise rationales": a few sentences on the screen, the action and the task,
/// then the verdict — or one of the other formats `cal_acc.py` reads, or none.
const CRITIQUES: &[&str] = &[
    "The screenshot shows the contact editor with the First name field focused and empty. The task asks to add a new contact named Wei Dubois, so typing the first name into the focused field is the relevant next step. The action types exactly the requested text and aligns with the instruction.\n\nVerification: Does this action contribute to the completion of the task? (Yes/No) Yes",
    "The current screen is the message thread with Alex, and the task is to archive this conversation. The proposed action taps the Delete button in the toolbar instead of Archive. Deleting removes the conversation permanently, which is incorrect and not aligned with the goal.\n\n**Verification:** Does this action contribute to the completion of the task? (Yes/No)\n**No**",
    "The Settings page is open at Display, but the Dark theme switch is below the visible area. Scrolling down reveals the remaining options, so this swipe is a valid way to reach the target toggle. Nothing else on screen is closer to the goal.\nVerification: Does this action contribute to the completion of the task? (Yes)",
    "The document still shows unsaved changes: the title bar carries an asterisk and the Save dialog has not been confirmed. Terminating now would end the episode before the file is written, a premature termination error. The agent should press Save first.\nVerification: Does this action contribute to the completion of the task? (Yes/No) No\nGrade: No",
    "The click at the given coordinates lands between two list items, on the divider, where no element reacts. It is hard to tell whether the list would register the tap at all. Verification: Yes? It is uncertain whether this helps.",
    "{\"Observation\": \"The Files window lists the Documents folder with report.txt selected.\", \"Reason\": \"the click on Rename opens the inline editor the task needs\", \"Correctness\": True}",
    "<thinking>**Observation** The checkout form is open with the address field focused. **Possible Result** Typing the address fills the required field. **Critique** The coordinates fall on the Save button, which is what the step needs.</thinking><score>Correct</score><suggestion>none</suggestion>",
    "The screen shows a promotional dialog covering the app. The proposed action is a long press on the background behind the dialog. I cannot determine from the screenshot whether this gesture does anything useful here.",
];

fn synthetic_rows(n: usize, path: &Path) -> Result<u64> {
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
        let input = critics::prompts::CriticInput {
            platform,
            instruction: "Open the Settings app and turn on Wi-Fi, then go back to the home screen.",
            history_actions: &history,
            current_action: action,
            image_size: Some(size),
        };
        let prompt = critics::prompts::build(&input, critics::prompts::PromptStyle::Standard);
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
        let text = serde_json::to_string(&row)?.replace("\"@LINE@\"", "@LINE@");
        templates.push(text);
    }
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
    for i in 0..n {
        let t = &templates[i % templates.len()];
        let line = t.replace("@LINE@", &(i + 1).to_string());
        w.write_all(line.as_bytes())?;
        w.write_all(b"\n")?;
    }
    w.flush()?;
    Ok(std::fs::metadata(path)?.len())
}

fn bench_perf(args: BenchPerfArgs, quiet: bool) -> Result<ExitCode> {
    let tmp;
    let dir = match &args.dir {
        Some(d) => {
            std::fs::create_dir_all(d)?;
            d.clone()
        }
        None => {
            tmp = tempfile::tempdir()?;
            tmp.path().to_path_buf()
        }
    };
    let path = dir.join("critic_merged.jsonl");
    if !quiet {
        eprintln!("writing {} generated output rows to {} ...", args.rows, path.display());
    }
    let bytes = synthetic_rows(args.rows, &path)?;
    let threads = args.threads.unwrap_or_else(cores);
    let opts = ScoreOptions { threads, ..ScoreOptions::default() };
    let paths = vec![path.clone()];
    // Warm the page cache so both tools read from memory.
    let _ = score(&paths, &opts)?;
    let t = Instant::now();
    let report = score(&paths, &opts)?;
    let ours = t.elapsed().as_secs_f64();
    let ours_text = render_cal_acc(&report);

    let mut perf = PerfReport {
        rows: args.rows,
        bytes,
        threads,
        precritic_seconds: ours,
        precritic_rows_per_second: args.rows as f64 / ours,
        cal_acc_seconds: None,
        cal_acc_rows_per_second: None,
        speedup: None,
        identical_output: None,
    };
    if let Some(script) = &args.cal_acc {
        if !quiet {
            eprintln!("running {} {} on the same file ...", args.python, script.display());
        }
        let t = Instant::now();
        let out = std::process::Command::new(&args.python)
            .arg(script)
            .arg("--jsonl")
            .arg(&path)
            .output()
            .with_context(|| format!("running {} {}", args.python, script.display()))?;
        let theirs = t.elapsed().as_secs_f64();
        if !out.status.success() {
            bail!("cal_acc.py failed: {}", String::from_utf8_lossy(&out.stderr));
        }
        perf.cal_acc_seconds = Some(theirs);
        perf.cal_acc_rows_per_second = Some(args.rows as f64 / theirs);
        perf.speedup = Some(theirs / ours);
        perf.identical_output = Some(out.stdout == ours_text.as_bytes());
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&perf)?);
    } else {
        println!("{} rows ({:.1} MB) on {} thread(s)", perf.rows, bytes as f64 / 1e6, threads);
        println!("precritic bench score: {:.2} s, {:.0} rows/s", perf.precritic_seconds, perf.precritic_rows_per_second);
        if let (Some(s), Some(r), Some(x)) = (perf.cal_acc_seconds, perf.cal_acc_rows_per_second, perf.speedup) {
            println!("cal_acc.py:            {s:.2} s, {r:.0} rows/s");
            println!("ratio: precritic is {x:.1}x faster; identical cal-acc output: {}", perf.identical_output.unwrap_or(false));
        }
    }
    Ok(ExitCode::SUCCESS)
}
