//! `precritic train loop`: the paper's whole recipe on the embedded default in one command —
//! synthesize, SFT, CP-GRPO, score the untrained, SFT and GRPO critics on both held-out benches
//! beside the baselines, run them online against `none` and `rules` on simulator tasks the data
//! never saw, and write one report (`loop.json`, and `index.html` with every plot). Each stage
//! reuses what an earlier invocation left (the training runs resume from their checkpoints, the
//! bench judgements and the online run from their outputs), so a killed loop re-run goes on.
//!
//! The stages are [`crate::recipe`]'s and [`crate::native`]'s; what the trainer cannot do itself
//! (run the simulator, build critics, judge benches) the binary lends through [`LoopHost`].

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::Device;
use harness::report::{PairedComparison, Report};
use harness::stats::Interval;
use harness::Spec;
use serde::Serialize;

use crate::native::grpo::{run_grpo, GrpoJob, GrpoSummary};
use crate::native::sft::{run_sft, SftJob, SftSummary};
use crate::progress::Progress;
use crate::recipe::{self, BenchFigures, RecipeError, RecipeHost};

/// What the loop borrows from the binary beyond [`RecipeHost`].
pub trait LoopHost: RecipeHost {
    /// The scripted agent on simulator `tasks` x `seeds` with each of `critics` (the pre-critic
    /// loop, the main job's settings) into `run_dir`, resumed when it exists; its report.
    fn online_run(&self, run_dir: &Path, critics: &[Spec], tasks: &[String], seeds: Vec<u64>) -> Result<Report, String>;
    /// Progress display for the training stages.
    fn progress(&self) -> &dyn Progress;
    /// The font plots are drawn with.
    fn font(&self) -> &'static [u8];
}

/// How big a loop.
#[derive(Debug, Clone)]
pub struct LoopOptions {
    /// Where everything goes (`train` by default; `loop.json` and `index.html` at its top).
    pub root: PathBuf,
    /// A few steps of everything (for tests): the pipeline end to end, not a measurement.
    pub quick: bool,
    /// Where training runs.
    pub device: Device,
}

/// Seeds of the online stage (neither the data's nor the benches').
const ONLINE_SEEDS: std::ops::Range<u64> = 200..201;

/// One stage's wall time.
#[derive(Debug, Clone, Serialize)]
pub struct StageTime {
    /// The stage.
    pub stage: String,
    /// Seconds spent in it, over every invocation of this loop directory.
    pub seconds: f64,
}

#[derive(serde::Deserialize)]
struct StageTimeRead {
    stage: String,
    seconds: f64,
}

/// How the mean GRPO reward moved: the last quarter of steps against the first.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RewardRise {
    /// Mean reward over the first quarter of steps.
    pub first_quarter: f64,
    /// Over the last quarter.
    pub last_quarter: f64,
    /// Last minus first.
    pub difference: f64,
    /// Welch 95 % interval of the difference (normal quantile; steps as the samples).
    pub ci95: Interval,
}

/// The GRPO critic against the SFT critic on one bench, row by row.
#[derive(Debug, Clone, Serialize)]
pub struct PairedVerdicts {
    /// The bench.
    pub bench: String,
    /// Rows judged by both.
    pub rows: u64,
    /// Rows GRPO got right and SFT wrong.
    pub grpo_only: u64,
    /// Rows SFT got right and GRPO wrong.
    pub sft_only: u64,
    /// Exact McNemar p-value.
    pub mcnemar_p: f64,
}

/// One critic online.
#[derive(Debug, Clone, Serialize)]
pub struct OnlineRow {
    /// The critic spec.
    pub critic: String,
    /// Finished episodes.
    pub episodes: u64,
    /// Success rate.
    pub success_rate: f64,
    /// Its Wilson interval.
    pub ci95: Interval,
    /// Against `none` on the same cells.
    pub vs_none: Option<PairedComparison>,
    /// Labelled-bad proposals rejected (rejection = positive).
    pub tpr: Option<f64>,
    /// Labelled-good proposals accepted.
    pub tnr: Option<f64>,
}

/// What `train loop` reports.
#[derive(Debug, Clone, Serialize)]
pub struct LoopReport {
    /// The loop's directory.
    pub root: PathBuf,
    /// Wall time per stage.
    pub stages: Vec<StageTime>,
    /// The SFT run.
    pub sft: SftSummary,
    /// The GRPO run.
    pub grpo: GrpoSummary,
    /// GRPO's reward, first quarter against last.
    pub reward_rise: RewardRise,
    /// Per held-out bench, every critic and baseline.
    pub benches: Vec<(String, BenchFigures)>,
    /// GRPO against SFT (generated verdicts), per bench.
    pub grpo_vs_sft: Vec<PairedVerdicts>,
    /// The online run's directory.
    pub online_run: PathBuf,
    /// Per critic online.
    pub online: Vec<OnlineRow>,
    /// The HTML page.
    pub html: PathBuf,
}

fn timed<T>(stages: &mut Vec<StageTime>, name: &str, f: impl FnOnce() -> Result<T, RecipeError>) -> Result<T, RecipeError> {
    let started = Instant::now();
    let out = f()?;
    stages.push(StageTime { stage: name.into(), seconds: started.elapsed().as_secs_f64() });
    Ok(out)
}

fn train_error(e: crate::native::TrainError) -> RecipeError {
    RecipeError::Host(e.to_string())
}

/// Run the loop (or resume it) and write its report.
pub fn run_loop(options: &LoopOptions, host: &dyn LoopHost) -> Result<LoopReport, RecipeError> {
    let root = &options.root;
    let mut stages = Vec::new();
    let base = timed(&mut stages, "base", || recipe::default_base(root))?;
    let scale = if options.quick { recipe::RecipeScale::quick() } else { recipe::RecipeScale::full() };
    let data = timed(&mut stages, "synthesize", || recipe::default_data(root, host, &scale))?;
    let benches = timed(&mut stages, "held-out benches", || recipe::default_benches(root, host, &scale))?;

    let mut sft_config = recipe::sft_defaults(true);
    let mut grpo_steps = None;
    if options.quick {
        sft_config = crate::native::sft::SftConfig { max_steps: 4, eval_every: 2, eval_samples: 2, eval_max_new_tokens: 8, grad_accum: 1, ..sft_config };
        grpo_steps = Some(2);
    }
    let files = crate::native::data::resolve(&data).map_err(train_error)?;
    let sft_out = root.join("sft");
    let sft = timed(&mut stages, "sft", || {
        let job = SftJob {
            base: base.clone(),
            data: files.clone(),
            out: sft_out.clone(),
            config: sft_config.clone(),
            device: options.device.clone(),
            progress: host.progress(),
            font: host.font(),
            crash_after_step: None,
        };
        run_sft(&job).map_err(train_error)
    })?;

    let sft_model = sft.merged.clone();
    let probe = recipe::probe_checkpoint(&sft_model)?;
    let mut grpo_config = recipe::grpo_defaults(&probe);
    if let Some(steps) = grpo_steps {
        grpo_config = crate::native::grpo::GrpoConfig { steps, group_size: 4, max_new_tokens: 8, ..grpo_config };
    }
    let grpo_out = root.join("grpo");
    let grpo = timed(&mut stages, "grpo", || {
        let job = GrpoJob {
            model: sft_model.clone(),
            train: files.train.clone(),
            out: grpo_out.clone(),
            config: grpo_config.clone(),
            device: options.device.clone(),
            judge: None,
            progress: host.progress(),
            font: host.font(),
        };
        run_grpo(&job).map_err(train_error)
    })?;
    let reward_rise = reward_rise(&grpo_out)?;

    // Scored with free generation, as cal_acc.py reads verdicts; the forced variants beside them.
    let tokens = ("max_new_tokens", sft_config.eval_max_new_tokens.to_string());
    let named = [
        ("untrained", recipe::local_critic(&base, &[("max_pixels", sft_config.max_pixels.to_string()), tokens.clone()])),
        ("sft", recipe::local_critic(&sft_out, std::slice::from_ref(&tokens))),
        ("grpo", recipe::local_critic(&grpo_out, std::slice::from_ref(&tokens))),
    ];
    let critics = recipe::stage_critics(&named);
    let mut scored = Vec::new();
    let mut paired = Vec::new();
    for (title, dir) in [("held-out seeds", &benches.seeds), ("held-out templates", &benches.templates)] {
        let name = dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let out = root.join("loop").join(format!("{name}-run"));
        let figures = timed(&mut stages, &format!("bench: {title}"), || recipe::score_bench(dir, &critics, &out, Some(&data), host))?;
        paired.push(paired_verdicts(title, &out, &named[1].1, &named[2].1)?);
        scored.push((title.to_string(), figures));
    }

    let (_, held_out_tasks) = recipe::template_split(host.sim_tasks());
    let online_tasks: Vec<String> = if options.quick { held_out_tasks.into_iter().take(2).collect() } else { held_out_tasks };
    let online_tokens = ("max_new_tokens", if options.quick { "8".to_string() } else { "128".to_string() });
    let online_critics: Vec<Spec> = vec![
        Spec::parse("none").map_err(|e| RecipeError::Host(e.to_string()))?,
        Spec::parse("rules").map_err(|e| RecipeError::Host(e.to_string()))?,
        recipe::local_critic(&sft_out, std::slice::from_ref(&online_tokens)),
        recipe::local_critic(&grpo_out, std::slice::from_ref(&online_tokens)),
    ];
    let online_dir = root.join("loop").join("online-run");
    let report =
        timed(&mut stages, "online", || host.online_run(&online_dir, &online_critics, &online_tasks, ONLINE_SEEDS.collect()).map_err(RecipeError::Host))?;
    let online = report
        .groups
        .iter()
        .map(|g| OnlineRow {
            critic: g.critic.clone(),
            episodes: g.episodes,
            success_rate: g.success_rate,
            ci95: g.ci95,
            vs_none: g.vs_baseline.clone(),
            tpr: g.online.as_ref().map(|o| o.confusion.recall()),
            tnr: g.online.as_ref().map(|o| o.confusion.specificity()),
        })
        .collect();

    // Seconds add up over invocations: a resumed stage reports the time it took in all.
    let earlier: BTreeMap<String, f64> = std::fs::read_to_string(root.join("loop.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("stages").cloned())
        .and_then(|s| serde_json::from_value::<Vec<StageTimeRead>>(s).ok())
        .map(|s| s.into_iter().map(|t| (t.stage, t.seconds)).collect())
        .unwrap_or_default();
    for s in &mut stages {
        s.seconds += earlier.get(&s.stage).copied().unwrap_or(0.0);
    }
    let html = root.join("index.html");
    let out = LoopReport {
        root: root.clone(),
        stages,
        sft,
        grpo,
        reward_rise,
        benches: scored,
        grpo_vs_sft: paired,
        online_run: online_dir,
        online,
        html: html.clone(),
    };
    plot_checkpoints(&out, root, host.font())?;
    write_html(&out, &out.html)?;
    let json = serde_json::to_string_pretty(&out).map_err(|e| RecipeError::Host(e.to_string()))?;
    let path = root.join("loop.json");
    harness::rundir::write_file_atomic(&path, format!("{json}\n").as_bytes(), true).map_err(|e| RecipeError::Host(format!("{}: {e}", path.display())))?;
    Ok(out)
}

/// The mean reward over the first and the last quarter of GRPO's logged steps, with a Welch
/// interval of the difference.
fn reward_rise(grpo_out: &Path) -> Result<RewardRise, RecipeError> {
    let path = grpo_out.join("metrics.jsonl");
    let text = std::fs::read_to_string(&path).map_err(|source| RecipeError::Io { path: path.clone(), source })?;
    let rewards: Vec<f64> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|r| r.get("kind").and_then(|k| k.as_str()) == Some("train"))
        .filter_map(|r| r.get("reward").and_then(|x| x.as_f64()))
        .collect();
    let q = (rewards.len() / 4).max(1).min(rewards.len());
    let (first, last) = (&rewards[..q], &rewards[rewards.len() - q..]);
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len().max(1) as f64;
    let var = |xs: &[f64]| {
        if xs.len() < 2 {
            return 0.0;
        }
        let m = mean(xs);
        xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64
    };
    let (a, b) = (mean(first), mean(last));
    let se = (var(first) / first.len().max(1) as f64 + var(last) / last.len().max(1) as f64).sqrt();
    let d = b - a;
    Ok(RewardRise { first_quarter: a, last_quarter: b, difference: d, ci95: Interval { lo: d - 1.96 * se, hi: d + 1.96 * se } })
}

/// Per-row correctness of one critic's bench outputs (`critic_merged.jsonl` under `out`), by row.
fn row_correctness(out: &Path, spec: &Spec) -> Result<BTreeMap<(String, String), bool>, RecipeError> {
    let path = out.join(harness::spec::slug(&spec.to_string())).join(critics::bench::run::OUTPUT_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| RecipeError::Io { path: path.clone(), source })?;
    let mut rows = BTreeMap::new();
    for line in text.lines() {
        let Ok(r) = serde_json::from_str::<serde_json::Value>(line) else { continue };
        let key = (r.get("source").map(|v| v.to_string()).unwrap_or_default(), String::new());
        let gold = r.get("pred_label").and_then(|v| v.as_bool());
        let verdict = r.get("verdict").and_then(|v| v.as_str());
        let correct = match (gold, verdict) {
            (Some(g), Some("yes")) => g,
            (Some(g), Some("no")) => !g,
            _ => false,
        };
        rows.insert(key, correct);
    }
    Ok(rows)
}

fn paired_verdicts(bench: &str, out: &Path, sft: &Spec, grpo: &Spec) -> Result<PairedVerdicts, RecipeError> {
    let (a, b) = (row_correctness(out, sft)?, row_correctness(out, grpo)?);
    let (mut rows, mut sft_only, mut grpo_only) = (0, 0, 0);
    for (k, &s) in &a {
        let Some(&g) = b.get(k) else { continue };
        rows += 1;
        sft_only += u64::from(s && !g);
        grpo_only += u64::from(g && !s);
    }
    Ok(PairedVerdicts { bench: bench.into(), rows, grpo_only, sft_only, mcnemar_p: harness::stats::mcnemar_exact(grpo_only, sft_only) })
}

/// `plots/heldout_accuracy.png`: each bench's overall accuracy per checkpoint (untrained, SFT,
/// GRPO) against the two baselines.
fn plot_checkpoints(report: &LoopReport, root: &Path, font: &'static [u8]) -> Result<(), RecipeError> {
    let mut series = Vec::new();
    for (title, f) in &report.benches {
        let points: Vec<(f64, f64)> =
            ["untrained", "sft", "grpo"].iter().enumerate().filter_map(|(i, n)| f.critic(n).map(|c| (i as f64, c.overall.accuracy))).collect();
        series.push(harness::viewer::plots::Series { name: format!("{title}: critic"), points });
        series.push(harness::viewer::plots::Series {
            name: format!("{title}: majority class"),
            points: (0..3).map(|i| (i as f64, f.majority_class.overall.accuracy)).collect(),
        });
        if let Some(a) = &f.action_type_baseline {
            series.push(harness::viewer::plots::Series {
                name: format!("{title}: action type only"),
                points: (0..3).map(|i| (i as f64, a.overall.accuracy)).collect(),
            });
        }
    }
    let png = harness::viewer::plots::line_chart("held-out accuracy per checkpoint", "checkpoint: 0 untrained, 1 SFT, 2 GRPO", "accuracy", &series, font)
        .map_err(RecipeError::Host)?;
    let dir = root.join("plots");
    std::fs::create_dir_all(&dir).map_err(|source| RecipeError::Io { path: dir.clone(), source })?;
    let path = dir.join("heldout_accuracy.png");
    std::fs::write(&path, png).map_err(|source| RecipeError::Io { path, source })
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn pct(a: &recipe::Accuracy) -> String {
    format!("{:.1}% <small>[{:.1}, {:.1}]</small>", a.accuracy * 100.0, a.lo * 100.0, a.hi * 100.0)
}

/// The plots the page shows, relative to the loop's directory, those that exist.
fn plots(root: &Path) -> Vec<(&'static str, String)> {
    [
        ("Held-out accuracy per checkpoint against the baselines", "plots/heldout_accuracy.png"),
        ("SFT: training and validation loss", "sft/plots/loss.png"),
        ("SFT: validation accuracy", "sft/plots/accuracy.png"),
        ("CP-GRPO: reward and its components", "grpo/plots/reward.png"),
        ("CP-GRPO: KL to the reference", "grpo/plots/kl.png"),
        ("CP-GRPO: clip fraction and ppo_kl", "grpo/plots/clip_fraction.png"),
        ("CP-GRPO: rollout entropy", "grpo/plots/entropy.png"),
        ("CP-GRPO: response length", "grpo/plots/response_length.png"),
    ]
    .into_iter()
    .filter(|(_, p)| root.join(p).is_file())
    .map(|(t, p)| (t, p.to_string()))
    .collect()
}

fn write_html(r: &LoopReport, path: &Path) -> Result<(), RecipeError> {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>precritic train loop</title><style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #ccc;padding:.3em .6em;text-align:right}}th:first-child,td:first-child{{text-align:left}}img{{max-width:100%;display:block;margin:.5em 0 1.5em}}small{{color:#666}}</style></head><body><h1>precritic train loop</h1>"
    );
    let _ = write!(h, "<p>SFT: {} steps on {} samples ({} trainable parameters); CP-GRPO: {} steps. Online run: <a href=\"loop/online-run/viewer/index.html\">its viewer</a>.</p>", r.sft.steps, r.sft.train_samples, r.sft.trainable_parameters, r.grpo.steps);
    for (title, f) in &r.benches {
        let platforms: Vec<&String> = f.majority_class.platforms.keys().collect();
        let _ = write!(h, "<h2>{} <small>({} rows)</small></h2><table class=\"bench\"><tr><th>critic</th><th>overall</th>", esc(title), f.rows);
        for p in &platforms {
            let _ = write!(h, "<th>{}</th>", esc(p));
        }
        let _ = write!(h, "<th>F1</th><th>unreadable</th></tr>");
        let mut rows: Vec<(String, &recipe::Figures)> = f.critics.iter().map(|(n, c)| (n.clone(), c)).collect();
        rows.push(("majority class".into(), &f.majority_class));
        if let Some(a) = &f.action_type_baseline {
            rows.push(("action type only".into(), a));
        }
        for (name, c) in rows {
            let _ = write!(h, "<tr><td>{}</td><td>{}</td>", esc(&name), pct(&c.overall));
            for p in &platforms {
                let _ = write!(h, "<td>{}</td>", c.platforms.get(*p).map(pct).unwrap_or_else(|| "–".into()));
            }
            let _ = write!(
                h,
                "<td>{}</td><td>{}</td></tr>",
                c.f1.map(|x| format!("{x:.3}")).unwrap_or_else(|| "–".into()),
                c.unreadable.map(|x| x.to_string()).unwrap_or_else(|| "–".into())
            );
        }
        let _ = write!(h, "</table>");
    }
    let _ = write!(h, "<h2>GRPO against SFT, row by row</h2><table><tr><th>bench</th><th>rows</th><th>GRPO right, SFT wrong</th><th>SFT right, GRPO wrong</th><th>McNemar p</th></tr>");
    for p in &r.grpo_vs_sft {
        let _ = write!(h, "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.3}</td></tr>", esc(&p.bench), p.rows, p.grpo_only, p.sft_only, p.mcnemar_p);
    }
    let rr = &r.reward_rise;
    let _ = write!(
        h,
        "</table><p>CP-GRPO mean reward: {:.3} over the first quarter of steps, {:.3} over the last (difference {:+.3}, 95% [{:+.3}, {:+.3}]).</p>",
        rr.first_quarter, rr.last_quarter, rr.difference, rr.ci95.lo, rr.ci95.hi
    );
    let _ = write!(h, "<h2>Online, on simulator tasks the data never saw</h2><table><tr><th>critic</th><th>episodes</th><th>success</th><th>vs none</th><th>TPR</th><th>TNR</th></tr>");
    for o in &r.online {
        let vs = o
            .vs_none
            .as_ref()
            .map(|v| format!("{:+.1} pts [{:+.1}, {:+.1}]", v.difference * 100.0, v.ci95.lo * 100.0, v.ci95.hi * 100.0))
            .unwrap_or_else(|| "–".into());
        let rate = |x: Option<f64>| x.map(|v| format!("{:.1}%", v * 100.0)).unwrap_or_else(|| "–".into());
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{:.1}% <small>[{:.1}, {:.1}]</small></td><td>{vs}</td><td>{}</td><td>{}</td></tr>",
            esc(&o.critic),
            o.episodes,
            o.success_rate * 100.0,
            o.ci95.lo * 100.0,
            o.ci95.hi * 100.0,
            rate(o.tpr),
            rate(o.tnr)
        );
    }
    let _ = write!(h, "</table><h2>Where the time went</h2><table><tr><th>stage</th><th>seconds</th></tr>");
    for s in &r.stages {
        let _ = write!(h, "<tr><td>{}</td><td>{:.1}</td></tr>", esc(&s.stage), s.seconds);
    }
    let _ = write!(h, "</table><h2>Plots</h2>");
    for (title, src) in plots(&r.root) {
        let _ = write!(h, "<h3>{}</h3><img class=\"plot\" src=\"{}\" alt=\"{}\">", esc(title), esc(&src), esc(title));
    }
    // What the page decoded, readable from its DOM (the browser test checks every plot loaded).
    let _ = writeln!(h, "<script>window.addEventListener('load',()=>{{for(const i of document.querySelectorAll('img.plot')){{i.dataset.loaded=String(i.naturalWidth)}}}})</script></body></html>");
    harness::rundir::write_file_atomic(path, h.as_bytes(), true).map_err(|e| RecipeError::Host(format!("{}: {e}", path.display())))
}
