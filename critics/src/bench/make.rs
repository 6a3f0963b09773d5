//! `precritic bench make --from-run RUN_DIR --out DIR`: a benchmark in OS-Critic Bench's layout
//! from the proposals a run recorded, with the environment's step labels as gold.
//!
//! - Every parseable, labelled proposal of the run's finished episodes is a candidate (rejected
//!   attempts too: they were proposed on the same screen and history); identical ones (same
//!   screen, history and action, as cells of different critics share trajectories) count once.
//! - Per platform, positives and negatives are balanced 1:1, negatives drawn round-robin over the
//!   error types (OF, IESR, MTT, IEL) so rare types are not crowded out; the draw is fixed by
//!   `seed`. `per_platform` caps each platform's rows.
//! - Rows carry the format's fields — action strings in the smart-resized pixel space OS-Critic
//!   Bench uses, `pred_label` the label — plus precritic's: `error_type`, `label_reason`,
//!   `ui_elements` (so `rules` can judge), and the task, seed, step and attempt they came from.
//!   `answer` is null: the run records which proposals were acceptable, not one gold action.
//! - Images are written once each under `images/<app>/<id>.png` (the app is the "source" of the
//!   per-source breakdown) as palette PNGs (see `recompress`). `history_images` lists the earlier
//!   screens only with `history_images` on (they double the size; upstream never sends them).

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use harness::recorded::{finished_episodes, RecordedEpisode};
use harness::rng::Rng;
use harness::rundir::{RunDir, SceneRenderers};
use harness::{Action, ErrorType, Platform, Screenshot, Size};
use serde::Serialize;
use serde_json::{json, Value};

use super::dataset::DOMAIN_FILES;
use super::BenchError;
use crate::prompts::resized_resolution;

/// Settings of `bench make`.
#[derive(Debug, Clone)]
pub struct MakeOptions {
    /// The benchmark directory to write (must be empty or absent).
    pub out: PathBuf,
    /// At most this many rows per platform (half positive, half negative).
    pub per_platform: usize,
    /// Fixes the draw.
    pub seed: u64,
    /// Also write the screens of earlier steps and list them in `history_images`.
    pub history_images: bool,
}

/// What was written.
#[derive(Debug, Clone, Serialize)]
pub struct MakeSummary {
    /// The benchmark directory.
    pub out: PathBuf,
    /// Rows per platform: (positives, negatives per error type).
    pub platforms: BTreeMap<String, PlatformRows>,
    /// Images written.
    pub images: usize,
    /// Candidates seen (after de-duplication), per platform.
    pub candidates: BTreeMap<String, usize>,
}

/// Rows of one platform.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PlatformRows {
    /// Correct proposals.
    pub positives: usize,
    /// Mistakes, by error type code.
    pub negatives: BTreeMap<String, usize>,
}

struct Candidate {
    episode: usize,
    step: usize,
    attempt: usize,
    gold: bool,
    error: Option<ErrorType>,
}

/// Make a benchmark from the run in `run_dir`.
pub fn make(run_dir: &Path, opts: &MakeOptions, renderers: SceneRenderers) -> Result<MakeSummary, BenchError> {
    if opts.out.exists() && std::fs::read_dir(&opts.out).map_err(|e| BenchError::io(&opts.out, e))?.next().is_some() {
        return Err(BenchError::Input { path: opts.out.clone(), message: "exists and is not empty; choose a new --out".into() });
    }
    let (dir, manifest) = RunDir::open(run_dir)?;
    let (events, _) = harness::journal::read(&dir.journal_path())?;
    let episodes = finished_episodes(&manifest, &events);
    if episodes.is_empty() {
        return Err(BenchError::Input { path: run_dir.to_path_buf(), message: "has no finished episodes".into() });
    }

    // Candidates per platform, de-duplicated by (screen, history, action).
    let mut by_platform: BTreeMap<Platform, Vec<Candidate>> = BTreeMap::new();
    let mut seen = HashSet::new();
    for (ei, ep) in episodes.iter().enumerate() {
        let mut history: Vec<String> = Vec::new();
        for (si, st) in ep.steps.iter().enumerate() {
            for (ai, a) in st.attempts.iter().enumerate() {
                let (Some(action), Some(label)) = (&a.proposal.action, &a.label) else { continue };
                let key = (st.screenshot.id.clone(), history.join("\n"), action.to_json_string());
                if !seen.insert(key) {
                    continue;
                }
                by_platform.entry(ep.task.platform).or_default().push(Candidate {
                    episode: ei,
                    step: si,
                    attempt: ai,
                    gold: label.acceptable,
                    error: label.error,
                });
            }
            if let Some(d) = &st.decision {
                if let Some(a) = &d.action {
                    history.push(a.to_json_string());
                }
            }
        }
    }

    let mut chosen: Vec<(Platform, Candidate)> = Vec::new();
    let mut summary = MakeSummary { out: opts.out.clone(), platforms: BTreeMap::new(), images: 0, candidates: BTreeMap::new() };
    for (platform, cands) in by_platform {
        summary.candidates.insert(platform.to_string(), cands.len());
        let mut rng = Rng::new(opts.seed ^ harness::rng::derive_seed(&["bench-make", platform.as_str()]));
        let (mut pos, neg): (Vec<Candidate>, Vec<Candidate>) = cands.into_iter().partition(|c| c.gold);
        rng.shuffle(&mut pos);
        let mut buckets: BTreeMap<Option<ErrorType>, Vec<Candidate>> = BTreeMap::new();
        for c in neg {
            buckets.entry(c.error).or_default().push(c);
        }
        for b in buckets.values_mut() {
            rng.shuffle(b);
        }
        let neg_total: usize = buckets.values().map(Vec::len).sum();
        let n = pos.len().min(neg_total).min(opts.per_platform / 2);
        let mut negs = Vec::with_capacity(n);
        while negs.len() < n {
            for b in buckets.values_mut() {
                if negs.len() < n {
                    if let Some(c) = b.pop() {
                        negs.push(c);
                    }
                }
            }
        }
        let rows = summary.platforms.entry(platform.to_string()).or_default();
        rows.positives = n;
        for c in &negs {
            *rows.negatives.entry(c.error.map_or("other".into(), |e| e.code().to_string())).or_insert(0) += 1;
        }
        chosen.extend(pos.into_iter().take(n).map(|c| (platform, c)));
        chosen.extend(negs.into_iter().map(|c| (platform, c)));
    }
    // Rows in recording order, so a file reads like the episodes it came from.
    chosen.sort_by_key(|(_, c)| (c.episode, c.step, c.attempt));

    std::fs::create_dir_all(opts.out.join("images")).map_err(|e| BenchError::io(&opts.out, e))?;
    let mut written_images = HashSet::new();
    let mut lines: BTreeMap<Platform, String> = BTreeMap::new();
    for (platform, c) in &chosen {
        let ep = &episodes[c.episode];
        let row = build_row(&dir, ep, c, renderers, opts, &mut written_images)?;
        let text = serde_json::to_string(&row).map_err(|e| BenchError::Input { path: opts.out.clone(), message: e.to_string() })?;
        let out = lines.entry(*platform).or_default();
        out.push_str(&text);
        out.push('\n');
    }
    for (name, platform) in DOMAIN_FILES {
        if let Some(text) = lines.get(&platform) {
            let path = opts.out.join(name);
            std::fs::write(&path, text).map_err(|e| BenchError::io(&path, e))?;
        }
    }
    summary.images = written_images.len();
    let provenance = json!({
        "format": "precritic-bench",
        "made_from": run_dir,
        "environment": manifest.settings.environment,
        "agents": manifest.agents.iter().map(|a| &a.spec).collect::<Vec<_>>(),
        "per_platform": opts.per_platform,
        "history_images": opts.history_images,
        "seed": opts.seed,
        "rows": summary.platforms,
        "candidates": summary.candidates,
        "images": summary.images,
    });
    let path = opts.out.join("bench.json");
    let text = serde_json::to_string_pretty(&provenance).map_err(|e| BenchError::Input { path: path.clone(), message: e.to_string() })?;
    std::fs::write(&path, text + "\n").map_err(|e| BenchError::io(&path, e))?;
    Ok(summary)
}

/// The action as OS-Critic Bench writes it: tool-call JSON in the smart-resized pixels of `screen`.
fn bench_action(action: &Action, platform: Platform, screen: Size) -> String {
    crate::prompts::quoted_action(action, platform, screen)
}

fn write_image(shot: &Screenshot, app: &str, out: &Path, written: &mut HashSet<String>) -> Result<String, BenchError> {
    let id = shot.id();
    let rel = format!("images/{app}/{}.png", &id[..id.len().min(16)]);
    if written.insert(rel.clone()) {
        let png = shot.png().map_err(|e| BenchError::Input { path: out.to_path_buf(), message: format!("rendering screenshot {id}: {e}") })?;
        let compact = recompress(&png).map_err(|e| BenchError::Input { path: out.to_path_buf(), message: format!("re-encoding screenshot {id}: {e}") })?;
        let path = out.join(&rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| BenchError::io(parent, e))?;
        }
        std::fs::write(&path, compact).map_err(|e| BenchError::io(&path, e))?;
    }
    Ok(rel)
}

/// The screenshot as a palette PNG at high compression, so committed benchmarks stay small.
/// Simulator screens are flat colours plus anti-aliased text (about a thousand colours): the 256
/// most frequent colours are kept exactly and every other pixel takes its nearest palette colour,
/// which only shifts anti-aliasing shades. A screen of at most 256 colours is stored losslessly.
fn recompress(png: &[u8]) -> Result<Vec<u8>, String> {
    let img = image::load_from_memory(png).map_err(|e| e.to_string())?.to_rgb8();
    let (w, h) = img.dimensions();
    let mut counts: std::collections::HashMap<[u8; 3], u64> = std::collections::HashMap::new();
    for p in img.pixels() {
        *counts.entry(p.0).or_insert(0) += 1;
    }
    let mut by_count: Vec<([u8; 3], u64)> = counts.into_iter().collect();
    by_count.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let palette: Vec<[u8; 3]> = by_count.iter().take(256).map(|c| c.0).collect();
    let mut index_of: std::collections::HashMap<[u8; 3], u8> = palette.iter().enumerate().map(|(i, c)| (*c, i as u8)).collect();
    let nearest = |c: [u8; 3]| -> u8 {
        let d = |p: &[u8; 3]| (0..3).map(|k| (i32::from(p[k]) - i32::from(c[k])).pow(2)).sum::<i32>();
        palette.iter().enumerate().min_by_key(|(_, p)| d(p)).map_or(0, |(i, _)| i as u8)
    };
    let mut indices = Vec::with_capacity((w * h) as usize);
    for p in img.pixels() {
        let i = match index_of.get(&p.0) {
            Some(i) => *i,
            None => {
                let i = nearest(p.0);
                index_of.insert(p.0, i);
                i
            }
        };
        indices.push(i);
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Indexed);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_palette(palette.concat());
        enc.set_compression(png::Compression::High);
        let mut writer = enc.write_header().map_err(|e| e.to_string())?;
        writer.write_image_data(&indices).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

fn build_row(
    dir: &RunDir,
    ep: &RecordedEpisode,
    c: &Candidate,
    renderers: SceneRenderers,
    opts: &MakeOptions,
    written: &mut HashSet<String>,
) -> Result<Value, BenchError> {
    let out = opts.out.as_path();
    let st = &ep.steps[c.step];
    let attempt = &st.attempts[c.attempt];
    let platform = ep.task.platform;
    let app = super::slug(&ep.task.app).to_lowercase();
    let observation = ep.observation(st, dir, renderers)?;
    let screen = observation.size();
    let image = write_image(&observation.screenshot, &app, out, written)?;
    let history = ep.history_before(st.step, dir, renderers)?;
    let mut history_images = Vec::new();
    let mut history_actions = Vec::new();
    for h in &history {
        if opts.history_images {
            history_images.push(write_image(&h.screenshot, &app, out, written)?);
        }
        history_actions.push(bench_action(&h.action, platform, h.screenshot.size()));
    }
    let Some(action) = &attempt.proposal.action else {
        return Err(BenchError::Input { path: dir.root().to_path_buf(), message: "a chosen proposal has no action".into() });
    };
    let resized = resized_resolution(platform, Some(screen));
    let label = attempt.label.as_ref();
    Ok(json!({
        "episode_id": format!("{}#{}", ep.task.id, ep.cell.seed),
        "domain": platform.as_str(),
        "image": image,
        "history_images": history_images,
        "instruction": ep.instruction,
        "history_instructions": [],
        "history_actions": history_actions,
        "current_action": bench_action(action, platform, screen),
        "pred_label": c.gold,
        "answer": Value::Null,
        "orig_prediction": attempt.proposal.raw,
        "image_width": screen.width,
        "image_height": screen.height,
        "resized_image_width": resized.width,
        "resized_image_height": resized.height,
        "error_type": c.error.map(|e| e.code()),
        "label_reason": label.map(|l| l.reason.clone()),
        "ui_elements": observation.elements,
        "task": ep.task.id,
        "seed": ep.cell.seed,
        "step": st.step,
        "attempt": attempt.attempt,
        "agent": ep.cell.agent,
    }))
}
