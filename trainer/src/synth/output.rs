//! What `precritic synth` writes, all rebuilt from `samples.jsonl` (and `facts.jsonl` for the
//! counts) with atomic renames, so an interrupted write leaves the previous version:
//!
//! - `mobile.jsonl`, `desktop.jsonl`, `web.jsonl`, `images/<source>/<sha256-16>.png`: the
//!   OS-Critic Bench layout, every row with its `split`, `transform`, `error_type`, `cause`,
//!   `rationale` and `annotator`, so `bench run` / `bench score` / `bench report` take it as is.
//! - `llamafactory_{train,validation}.jsonl` + `dataset_info.json`: LLaMA-Factory's ShareGPT
//!   (`conversations` of `human`/`gpt`, a `system` column, `images`), entries
//!   `precritic_critic_train` / `precritic_critic_validation` (use the output directory as
//!   `dataset_dir`: image paths are relative to it).
//! - `swift_{train,validation}.jsonl`: ms-swift's `messages` (system, user, assistant) + `images`
//!   (run ms-swift from the output directory, or rewrite the relative paths).
//! - `stats.json`, `stats.md`: samples per source × platform × type (the paper's Table A2),
//!   what was discarded and why, what readers skipped, cut or excluded.
//!
//! The SFT prompt is the unified critic prompt built by `critics::prompts::build` from the row's
//! fields — the function online critics and `bench run` call — with `<image>` where the
//! screenshot goes (first, as the critic's message has it), and the rationale as the answer.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::BufRead;
use std::path::{Path, PathBuf};

use critics::prompts::{build, resized_resolution, CriticInput, PromptStyle};
use harness::{Platform, Size};
use serde::Serialize;
use serde_json::{json, Value};

use super::trajectory::{ImageRef, Trajectory};
use super::transforms::{error_code, Synthesized};
use super::{Facts, FactsLine, SynthError, TrajFacts};

/// Copies screenshots into `images/` once each, named by content, and remembers which source
/// image became which file (so a screen shared by several samples is loaded once).
#[derive(Debug)]
pub struct ImageStore {
    out: PathBuf,
    written: HashSet<String>,
    by_source: HashMap<(String, String), String>,
}

impl ImageStore {
    /// A store writing under `out/images`.
    pub fn new(out: &Path) -> Self {
        ImageStore { out: out.to_path_buf(), written: HashSet::new(), by_source: HashMap::new() }
    }

    /// Where `image` of `source` was stored in this run, if it was.
    pub fn stored(&self, source: &str, image: &ImageRef) -> Option<String> {
        self.by_source.get(&(source.to_string(), image.id())).cloned()
    }

    /// Store `bytes` (PNG or JPEG) of `image` for `source`; the path relative to the output
    /// directory.
    pub fn store(&mut self, source: &str, image: &ImageRef, bytes: &[u8]) -> Result<String, SynthError> {
        let ext = super::trajectory::image_extension(bytes);
        let sha = harness::observation::hex_sha256(bytes);
        let rel = format!("images/{}/{}.{ext}", harness::spec::slug(source).to_lowercase(), &sha[..16]);
        if self.written.insert(rel.clone()) {
            let path = self.out.join(&rel);
            if !path.exists() {
                harness::rundir::write_file_atomic(&path, bytes, false)?;
            }
        }
        self.by_source.insert((source.to_string(), image.id()), rel.clone());
        Ok(rel)
    }
}

/// The parts of a row computed by the pipeline.
#[derive(Debug, Clone)]
pub struct RowParts {
    /// The de-duplication key (also the sample's id).
    pub dedup_key: String,
    /// The history as the prompt quotes it.
    pub history: Vec<String>,
    /// The candidate as the prompt quotes it.
    pub current: String,
    /// The screenshot, relative to the output directory.
    pub image: String,
    /// The rationale.
    pub rationale: String,
    /// Who wrote it.
    pub annotator: String,
}

/// One output row: OS-Critic Bench's fields, then precritic's.
pub fn row(t: &Trajectory, tf: &TrajFacts, c: &Synthesized, parts: &RowParts) -> Value {
    let size = c.screen.size;
    let resized = resized_resolution(t.platform, Some(size));
    let restore = match (&c.donor, &t.replay) {
        (Some(d), _) => d.replay.as_ref().map(|r| json!({"task": r.task, "seed": r.seed, "actions": d.actions_through, "candidate": c.candidate})),
        (None, Some(r)) => {
            Some(json!({"task": r.task, "seed": r.seed, "actions": c.history.iter().map(|(a, _)| a).collect::<Vec<_>>(), "candidate": c.candidate}))
        }
        (None, None) => None,
    };
    json!({
        "episode_id": tf.key,
        "domain": t.platform.as_str(),
        "image": parts.image,
        "history_images": [],
        "instruction": t.instruction,
        "history_instructions": t.prior_history,
        "history_actions": parts.history,
        "current_action": parts.current,
        "pred_label": c.label,
        "answer": Value::Null,
        "image_width": size.width,
        "image_height": size.height,
        "resized_image_width": resized.width,
        "resized_image_height": resized.height,
        "error_type": error_code(c),
        "transform": c.transform,
        "cause": c.cause,
        "label_reason": c.cause,
        "ui_elements": c.screen.elements,
        "source": tf.dataset,
        "step": c.step,
        "split": tf.side.as_str(),
        "group": tf.group,
        "donor": c.donor.as_ref().map(|d| json!({"episode_id": d.key, "step": d.step, "distance": d.distance})),
        "restore": restore,
        "rationale": parts.rationale,
        "annotator": parts.annotator,
        "dedup_key": parts.dedup_key,
    })
}

/// The critic prompt of a row, exactly as `bench run` and online critics build it.
pub fn row_prompt(row: &Value) -> Result<(String, String), String> {
    let s = |k: &str| row.get(k).and_then(Value::as_str).ok_or_else(|| format!("row without `{k}`"));
    let platform: Platform = s("domain")?.parse()?;
    let history: Vec<String> =
        row.get("history_actions").and_then(Value::as_array).map(|a| a.iter().filter_map(Value::as_str).map(str::to_string).collect()).unwrap_or_default();
    let dim = |k: &str| row.get(k).and_then(Value::as_u64).map(|v| v as u32).ok_or_else(|| format!("row without `{k}`"));
    let size = Size::new(dim("image_width")?, dim("image_height")?);
    let current = s("current_action")?;
    let prompt = build(
        &CriticInput { platform, instruction: s("instruction")?, history_actions: &history, current_action: current, image_size: Some(size) },
        PromptStyle::Standard,
    );
    Ok((prompt.system, prompt.user_text))
}

/// Counts of one source × platform cell.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Cell {
    /// Positives (the dataset's own steps and IESR's Back).
    pub positives: usize,
    /// Negatives per error type.
    pub negatives: BTreeMap<String, usize>,
    /// Samples per transform.
    pub transforms: BTreeMap<String, usize>,
}

/// Counts per source.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct SourceCounts {
    /// Trajectories measured.
    pub trajectories: usize,
    /// Their steps.
    pub steps: usize,
    /// Records that could not be read (skipped under `--on-bad-row skip`).
    pub bad_records: usize,
    /// Trajectories of test splits left out by the contamination guard.
    pub excluded_test_split: usize,
    /// Trajectories cut short at an action without a unified equivalent, by reason.
    pub truncated: BTreeMap<String, usize>,
}

/// Everything counted.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Stats {
    /// Who wrote the rationales.
    pub annotator: String,
    /// Samples written.
    pub samples: usize,
    /// Positives and negatives overall.
    pub positives: usize,
    /// Negatives overall.
    pub negatives: usize,
    /// Per source, per platform.
    pub cells: BTreeMap<String, BTreeMap<String, Cell>>,
    /// Samples dropped, by reason (`duplicate`, `cap`, `annotator_conflict`, `annotator_error`).
    pub discarded: BTreeMap<String, usize>,
    /// Per source: what the readers found.
    pub sources: BTreeMap<String, SourceCounts>,
    /// Samples per split.
    pub splits: BTreeMap<String, usize>,
    /// The first bad records, verbatim (at most 20).
    pub bad_record_examples: Vec<String>,
}

fn line_stream(path: &Path) -> Result<impl Iterator<Item = Result<(usize, String), SynthError>> + '_, SynthError> {
    let f = std::fs::File::open(path).map_err(|e| SynthError::io(path, e))?;
    Ok(std::io::BufReader::new(f).lines().enumerate().map(move |(i, l)| l.map(|l| (i + 1, l)).map_err(|e| SynthError::io(path, e))))
}

/// Streams outputs into temporary files, renamed into place together at the end.
struct Outputs {
    files: BTreeMap<String, (PathBuf, std::io::BufWriter<std::fs::File>)>,
    out: PathBuf,
}

impl Outputs {
    fn write(&mut self, name: &str, line: &str) -> Result<(), SynthError> {
        use std::io::Write;
        if !self.files.contains_key(name) {
            let tmp = self.out.join(format!(".{name}.tmp.{}", std::process::id()));
            let f = std::fs::File::create(&tmp).map_err(|e| SynthError::io(&tmp, e))?;
            self.files.insert(name.to_string(), (tmp, std::io::BufWriter::new(f)));
        }
        let Some((tmp, w)) = self.files.get_mut(name) else { return Ok(()) };
        w.write_all(line.as_bytes()).and_then(|_| w.write_all(b"\n")).map_err(|e| SynthError::io(tmp, e))
    }

    fn commit(self, every: &[&str]) -> Result<(), SynthError> {
        use std::io::Write;
        for (name, (tmp, mut w)) in self.files {
            w.flush().map_err(|e| SynthError::io(&tmp, e))?;
            w.get_ref().sync_data().map_err(|e| SynthError::io(&tmp, e))?;
            drop(w);
            let dest = self.out.join(&name);
            std::fs::rename(&tmp, &dest).map_err(|e| SynthError::io(&dest, e))?;
        }
        // A file with no rows this time must not keep rows of an earlier version.
        for name in every {
            let p = self.out.join(name);
            if !p.exists() {
                harness::rundir::write_file_atomic(&p, b"", false)?;
            }
        }
        Ok(())
    }
}

const SFT_FILES: [&str; 4] = ["llamafactory_train.jsonl", "llamafactory_validation.jsonl", "swift_train.jsonl", "swift_validation.jsonl"];

/// Rewrite every derived output from `samples.jsonl`.
pub fn write_all(out: &Path, facts: &[FactsLine], annotator: &str) -> Result<Stats, SynthError> {
    let mut stats = Stats { annotator: annotator.to_string(), ..Stats::default() };
    for f in facts {
        match &f.facts {
            Facts::Trajectory(t) => {
                let s = stats.sources.entry(t.dataset.clone()).or_default();
                s.trajectories += 1;
                s.steps += t.steps.len();
                if let Some(why) = &t.truncated {
                    *s.truncated.entry(why.clone()).or_insert(0) += 1;
                }
            }
            Facts::Excluded { dataset, .. } => stats.sources.entry(dataset.clone()).or_default().excluded_test_split += 1,
            Facts::Bad { dataset, message } => {
                stats.sources.entry(dataset.clone()).or_default().bad_records += 1;
                if stats.bad_record_examples.len() < 20 {
                    stats.bad_record_examples.push(message.clone());
                }
            }
        }
    }
    let mut outputs = Outputs { files: BTreeMap::new(), out: out.to_path_buf() };
    let samples = out.join("samples.jsonl");
    for item in line_stream(&samples)? {
        let (line_no, text) = item?;
        if text.trim().is_empty() {
            continue;
        }
        let line: Value = serde_json::from_str(&text).map_err(|e| SynthError::Record {
            path: samples.clone(),
            record: format!("line {line_no}"),
            field: "(line)".into(),
            message: e.to_string(),
        })?;
        if let Some(d) = line.get("discarded").and_then(Value::as_object) {
            for (k, v) in d {
                *stats.discarded.entry(k.clone()).or_insert(0) += v.as_u64().unwrap_or(0) as usize;
            }
        }
        for row in line.get("samples").and_then(Value::as_array).into_iter().flatten() {
            write_row(row, &mut outputs, &mut stats).map_err(|m| SynthError::Record {
                path: samples.clone(),
                record: format!("line {line_no}"),
                field: "samples".into(),
                message: m,
            })?;
        }
    }
    let every: Vec<&str> = critics::bench::dataset::DOMAIN_FILES.iter().map(|(n, _)| *n).chain(SFT_FILES).collect();
    outputs.commit(&every)?;
    let info = json!({
        "precritic_critic_train": dataset_info_entry("llamafactory_train.jsonl"),
        "precritic_critic_validation": dataset_info_entry("llamafactory_validation.jsonl"),
    });
    write_json(&out.join("dataset_info.json"), &info)?;
    write_json(&out.join("stats.json"), &stats)?;
    harness::rundir::write_file_atomic(&out.join("stats.md"), render_stats(&stats).as_bytes(), false)?;
    Ok(stats)
}

fn dataset_info_entry(file: &str) -> Value {
    json!({
        "file_name": file,
        "formatting": "sharegpt",
        "columns": {"messages": "conversations", "system": "system", "images": "images"},
    })
}

fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<(), SynthError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| SynthError::Usage(e.to_string()))?;
    harness::rundir::write_file_atomic(path, format!("{text}\n").as_bytes(), false)?;
    Ok(())
}

fn write_row(row: &Value, outputs: &mut Outputs, stats: &mut Stats) -> Result<(), String> {
    let get = |k: &str| row.get(k).and_then(Value::as_str).ok_or_else(|| format!("a sample without `{k}`"));
    let platform: Platform = get("domain")?.parse()?;
    let split = get("split")?;
    let rationale = get("rationale")?;
    let image = get("image")?;
    let label = row.get("pred_label").and_then(Value::as_bool).ok_or("a sample without `pred_label`")?;
    let bench_file = critics::bench::dataset::DOMAIN_FILES.iter().find(|(_, p)| *p == platform).map(|(n, _)| *n).ok_or("no file for the platform")?;
    let text = serde_json::to_string(row).map_err(|e| e.to_string())?;
    outputs.write(bench_file, &text).map_err(|e| e.to_string())?;
    let (system, user) = row_prompt(row)?;
    let user = format!("<image>{user}");
    let sharegpt = json!({
        "conversations": [{"from": "human", "value": user}, {"from": "gpt", "value": rationale}],
        "system": system,
        "images": [image],
    });
    let swift = json!({
        "messages": [{"role": "system", "content": system}, {"role": "user", "content": user}, {"role": "assistant", "content": rationale}],
        "images": [image],
    });
    outputs.write(&format!("llamafactory_{split}.jsonl"), &sharegpt.to_string()).map_err(|e| e.to_string())?;
    outputs.write(&format!("swift_{split}.jsonl"), &swift.to_string()).map_err(|e| e.to_string())?;

    stats.samples += 1;
    *stats.splits.entry(split.to_string()).or_insert(0) += 1;
    let cell = stats.cells.entry(get("source")?.to_string()).or_default().entry(platform.as_str().to_string()).or_default();
    *cell.transforms.entry(get("transform")?.to_string()).or_insert(0) += 1;
    if label {
        stats.positives += 1;
        cell.positives += 1;
    } else {
        stats.negatives += 1;
        let e = row.get("error_type").and_then(Value::as_str).unwrap_or("other");
        *cell.negatives.entry(e.to_string()).or_insert(0) += 1;
    }
    Ok(())
}

/// `stats.md`: the Table A2 view, then the discards and the readers' counts.
pub fn render_stats(s: &Stats) -> String {
    let mut md = String::from("# Synthesized critic data\n\n");
    md.push_str(&format!(
        "{} samples ({} positive, {} negative); rationales by `{}`{}.\n\n",
        s.samples,
        s.positives,
        s.negatives,
        s.annotator,
        if s.annotator == "template" { " (deterministic templates, not a model)" } else { "" }
    ));
    md.push_str("| source | platform | positive | OF | IESR | MTT | IEL | total |\n|---|---|---:|---:|---:|---:|---:|---:|\n");
    for (source, platforms) in &s.cells {
        for (platform, c) in platforms {
            let n = |k: &str| c.negatives.get(k).copied().unwrap_or(0);
            let total = c.positives + c.negatives.values().sum::<usize>();
            md.push_str(&format!("| {source} | {platform} | {} | {} | {} | {} | {} | {total} |\n", c.positives, n("OF"), n("IESR"), n("MTT"), n("IEL")));
        }
    }
    md.push_str("\n## By transform\n\n| source | platform | transform | samples |\n|---|---|---|---:|\n");
    for (source, platforms) in &s.cells {
        for (platform, c) in platforms {
            for (t, n) in &c.transforms {
                md.push_str(&format!("| {source} | {platform} | {t} | {n} |\n"));
            }
        }
    }
    md.push_str("\n## Discarded\n\n");
    if s.discarded.is_empty() {
        md.push_str("Nothing.\n");
    } else {
        for (why, n) in &s.discarded {
            md.push_str(&format!("- {why}: {n}\n"));
        }
    }
    md.push_str("\n## Sources\n\n| source | trajectories | steps | bad records | excluded (test split) | cut short |\n|---|---:|---:|---:|---:|---:|\n");
    for (name, c) in &s.sources {
        md.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} |\n",
            c.trajectories,
            c.steps,
            c.bad_records,
            c.excluded_test_split,
            c.truncated.values().sum::<usize>()
        ));
    }
    let splits: Vec<String> = s.splits.iter().map(|(k, v)| format!("{k} {v}")).collect();
    md.push_str(&format!("\nSplit by episode group: {}.\n", if splits.is_empty() { "none".into() } else { splits.join(", ") }));
    md
}
