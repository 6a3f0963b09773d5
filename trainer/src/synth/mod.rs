//! `precritic synth`: OS-Oracle's critic-data pipeline (§3.1, Table A2) from trajectory datasets
//! and precritic runs to training data.
//!
//! Three passes over the sources, each resumable:
//! 1. **measure** (`facts.jsonl`): every trajectory is read once; each screenshot gets its
//!    perceptual hash, each step the share of pixels its action changed. One line per trajectory
//!    (or per bad record, or per trajectory excluded as test data), appended durably.
//! 2. **synthesize** (`samples.jsonl`): readers run again; each trajectory yields its positives
//!    and its negatives ([`transforms`]), IESR drawing donors from the pHash index of pass one;
//!    samples are de-duplicated, capped, annotated ([`annotate`]), their screenshots copied to
//!    `images/`, and the trajectory's samples appended as one line.
//! 3. **write** ([`output`]): the OS-Critic Bench layout, the SFT files, the split and the stats,
//!    rewritten whole from `samples.jsonl` each time (atomic renames).
//!
//! A killed run resumes where it stopped: lines already in `facts.jsonl` / `samples.jsonl` are
//! skipped by their (source, record) position, a torn last line is set aside, and the same
//! inputs and seed give byte-identical outputs. Memory holds pass one's facts (a hash, an image
//! reference and an action per step — tens of megabytes for 300k steps), never the images.
//!
//! Contamination guard: OS-Critic Bench was built from test splits (AndroidControl, GUI-Odyssey,
//! guiact, a ScaleCUA-Web subset, AgentNet-Bench); trajectories whose source marks them `test`
//! are excluded unless `allow_test_splits`, and the stats count them.

pub mod annotate;
pub mod critic_filter;
pub mod elements;
pub mod model_annotator;
pub mod output;
pub mod phash;
pub mod readers;
pub mod trajectory;
pub mod transforms;

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use critics::bench::BadRowPolicy;
use harness::jsonl::AppendLog;
use harness::rng::{derive_seed, Rng};
use harness::rundir::SceneRenderers;
use harness::{Action, Platform, Size};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use crate::progress::{Progress, Quiet};

use self::annotate::{AnnotationRequest, Annotator};
use self::phash::HashIndex;
use self::readers::SourceSpec;
use self::trajectory::{ImageLoader, ImageRef, SimReplay, Trajectory};
use self::transforms::{Donor, Rates, StepMeasures, Synthesized, Transform};

/// Errors of synthesis. Input errors name the file, the record and the field.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A record of a source that is not what its format says.
    #[error("{path}, {record}, field `{field}`: {message}")]
    Record {
        /// The file.
        path: PathBuf,
        /// Which record (`line 12`, `step 3`, `record 1`).
        record: String,
        /// The field at fault.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// Options or inputs that cannot be used.
    #[error("{0}")]
    Usage(String),
    /// An image that could not be decoded or encoded.
    #[error("{what}: {message}")]
    Image {
        /// Which image.
        what: String,
        /// Why.
        message: String,
    },
    /// A run directory or append-only file error.
    #[error(transparent)]
    Harness(#[from] harness::Error),
}

impl SynthError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        SynthError::Io { path: path.to_path_buf(), source }
    }
}

/// Settings of one synthesis.
#[derive(Debug, Clone)]
pub struct SynthOptions {
    /// The sources, in order.
    pub sources: Vec<SourceSpec>,
    /// The output directory.
    pub out: PathBuf,
    /// Fixes every draw.
    pub seed: u64,
    /// Transform probabilities.
    pub rates: Rates,
    /// At most this many samples per (transform) type, positives included.
    pub max_per_type: Option<usize>,
    /// Hamming radius for "highly similar" screens (IESR), of 64 bits.
    pub iesr_radius: u32,
    /// Share of split groups that go to validation.
    pub validation_fraction: f64,
    /// Keep trajectories their source marks as test data.
    pub allow_test_splits: bool,
    /// What to do with a bad record.
    pub on_bad_row: BadRowPolicy,
    /// Drop samples identical to an earlier one (same screen, history and candidate).
    pub dedup: bool,
    /// Renders scene screenshots of run directories.
    pub renderers: SceneRenderers,
}

/// The defaults of a synthesis, written once: the command line's flags read them.
pub mod defaults {
    /// Fixes every draw.
    pub const SEED: u64 = 0;
    /// Hamming radius (of 64 pHash bits) within which two screens are "highly similar" (IESR).
    pub const IESR_RADIUS: u32 = 8;
    /// Share of episode groups held out for validation.
    pub const VALIDATION_FRACTION: f64 = 0.05;
}

impl SynthOptions {
    /// A synthesis of `sources` into `out` with every default: the transform rates of
    /// [`Rates::default`], no cap per type, [`defaults`]' seed, IESR radius and validation share,
    /// test splits refused, bad records an error, duplicates dropped.
    pub fn new(sources: Vec<SourceSpec>, out: PathBuf, renderers: SceneRenderers) -> SynthOptions {
        SynthOptions {
            sources,
            out,
            seed: defaults::SEED,
            rates: Rates::default(),
            max_per_type: None,
            iesr_radius: defaults::IESR_RADIUS,
            validation_fraction: defaults::VALIDATION_FRACTION,
            allow_test_splits: false,
            on_bad_row: BadRowPolicy::Error,
            dedup: true,
            renderers,
        }
    }
}

/// The models a synthesis may call, each optional but the annotator.
#[derive(Clone, Copy)]
pub struct Models<'a> {
    /// Writes the rationales.
    pub annotator: &'a dyn Annotator,
    /// Filters the dataset's positives.
    pub positive_filter: Option<&'a dyn PositiveFilter>,
    /// Detects elements where a step has none.
    pub elements: Option<&'a dyn elements::ElementDetector>,
}

impl std::fmt::Debug for Models<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Models")
            .field("annotator", &self.annotator.name())
            .field("positive_filter", &self.positive_filter.map(|p| p.name()))
            .field("elements", &self.elements.map(|e| e.name()))
            .finish()
    }
}

/// Keeps only the positives a judge accepts (the paper's GPT-based filtering of positives): it
/// gets the dataset's own positive steps as finished rows (OS-Critic Bench fields, images already
/// under the output directory) and answers, per row, whether to keep it.
pub trait PositiveFilter: Send + Sync {
    /// The judge's spec, recorded in the settings.
    fn name(&self) -> String;
    /// One answer per row, in order.
    fn accept(&self, out: &Path, rows: &[serde_json::Value]) -> Vec<Result<bool, SynthError>>;
}

/// Which side of the train/validation split a group is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// Training data.
    Train,
    /// Held out.
    Validation,
}

impl Side {
    /// `train` or `validation`.
    pub fn as_str(self) -> &'static str {
        match self {
            Side::Train => "train",
            Side::Validation => "validation",
        }
    }
}

/// The side of `group`: a hash of the seed and the group, so a group never straddles the split
/// and the split does not move when sources are added.
pub fn side_of(group: &str, seed: u64, validation_fraction: f64) -> Side {
    let h = derive_seed(&["synth-split", &seed.to_string(), group]);
    let unit = (h >> 11) as f64 / (1u64 << 53) as f64;
    if unit < validation_fraction {
        Side::Validation
    } else {
        Side::Train
    }
}

/// Pass one's line for one source record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FactsLine {
    /// Index of the source in the options.
    pub source: usize,
    /// The record's position in its source's stream.
    pub ordinal: usize,
    /// What was found.
    #[serde(flatten)]
    pub facts: Facts,
}

/// What pass one found in a record.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Facts {
    /// A trajectory, measured.
    Trajectory(TrajFacts),
    /// A trajectory of a test split, left out.
    Excluded {
        /// Its key.
        key: String,
        /// Its dataset.
        dataset: String,
        /// The split named.
        split: String,
    },
    /// A record that could not be read (kept under `--on-bad-row skip`).
    Bad {
        /// Its dataset kind.
        dataset: String,
        /// The error, naming file, record and field.
        message: String,
    },
}

/// A measured trajectory.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrajFacts {
    /// `dataset:episode`.
    pub key: String,
    /// Its dataset.
    pub dataset: String,
    /// Its split group.
    pub group: String,
    /// Its split side.
    pub side: Side,
    /// Its platform.
    pub platform: Platform,
    /// Its instruction.
    pub instruction: String,
    /// Per step.
    pub steps: Vec<StepFacts>,
    /// The screen after the last step, if the source has it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_image: Option<ImageFacts>,
    /// Why the reader cut it short, if it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truncated: Option<String>,
    /// For simulator runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replay: Option<SimReplay>,
}

/// A screenshot, measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImageFacts {
    /// pHash, 16 hex digits.
    pub hash: String,
    /// Where it is.
    pub image: ImageRef,
    /// Its size.
    pub size: Size,
}

/// A step, measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepFacts {
    /// Its screen.
    #[serde(flatten)]
    pub screen: ImageFacts,
    /// Share of pixels changed by its action (`None` without a next screen).
    pub change_after: Option<f64>,
    /// The action.
    pub action: Action,
}

fn hex(h: u64) -> String {
    format!("{h:016x}")
}

fn unhex(s: &str) -> u64 {
    u64::from_str_radix(s, 16).unwrap_or(0)
}

impl TrajFacts {
    fn image_after(&self, i: usize) -> Option<&ImageFacts> {
        self.steps.get(i + 1).map(|s| &s.screen).or(self.final_image.as_ref().filter(|_| i + 1 == self.steps.len()))
    }
}

/// What a finished synthesis wrote.
#[derive(Debug, Clone, Serialize)]
pub struct SynthSummary {
    /// The output directory.
    pub out: PathBuf,
    /// The stats (also in `stats.json`).
    pub stats: output::Stats,
    /// Trajectories already done by an earlier, interrupted run.
    pub resumed_trajectories: usize,
    /// Where the time went (never written to the output directory, whose bytes depend only on
    /// the inputs).
    pub seconds: Timings,
}

/// Seconds per stage.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Timings {
    /// Pass one, wall clock.
    pub measure: f64,
    /// Of which loading (rendering, decoding) screenshots, summed over threads.
    pub measure_load: f64,
    /// Of which hashing and change measurement, summed over threads.
    pub measure_hash: f64,
    /// Pass two, wall clock.
    pub synthesize: f64,
    /// Of which transforms and the donor search.
    pub synthesize_transforms: f64,
    /// Of which loading and storing screenshots.
    pub synthesize_images: f64,
    /// Of which annotation.
    pub synthesize_annotation: f64,
    /// Writing the derived outputs.
    pub write: f64,
}

/// Time accumulated across threads, in nanoseconds.
#[derive(Debug, Default)]
struct Clock(std::sync::atomic::AtomicU64);

impl Clock {
    fn time<T>(&self, f: impl FnOnce() -> T) -> T {
        let start = std::time::Instant::now();
        let out = f();
        self.0.fetch_add(start.elapsed().as_nanos() as u64, std::sync::atomic::Ordering::Relaxed);
        out
    }

    fn seconds(&self) -> f64 {
        self.0.load(std::sync::atomic::Ordering::Relaxed) as f64 / 1e9
    }
}

#[derive(Debug, Default)]
struct Clocks {
    load: Clock,
    hash: Clock,
    transforms: Clock,
    images: Clock,
    annotation: Clock,
}

/// The settings that must not change between an interrupted run and its resumption.
fn settings_json(opts: &SynthOptions, models: Models<'_>) -> serde_json::Value {
    serde_json::json!({
        "positive_filter": models.positive_filter.map(|f| f.name()),
        "elements": models.elements.map(|e| e.name()),
        "format": "precritic-synth",
        "format_version": 1,
        "sources": opts.sources.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
        "seed": opts.seed,
        "rates": {"OF": opts.rates.of, "IESR": opts.rates.iesr, "MTT": opts.rates.mtt, "IEL": opts.rates.iel, "iel_per_step": opts.rates.iel_per_step},
        "max_per_type": opts.max_per_type,
        "iesr_radius": opts.iesr_radius,
        "validation_fraction": opts.validation_fraction,
        "allow_test_splits": opts.allow_test_splits,
        "dedup": opts.dedup,
        "annotator": models.annotator.name(),
    })
}

fn check_settings(opts: &SynthOptions, models: Models<'_>) -> Result<(), SynthError> {
    if !(0.0..=1.0).contains(&opts.validation_fraction) {
        return Err(SynthError::Usage("--validation-fraction must be between 0 and 1".into()));
    }
    for (name, r) in [("OF", opts.rates.of), ("IESR", opts.rates.iesr), ("MTT", opts.rates.mtt), ("IEL", opts.rates.iel)] {
        if !(0.0..=1.0).contains(&r) {
            return Err(SynthError::Usage(format!("--rates {name}={r}: a rate is a probability between 0 and 1")));
        }
    }
    if opts.sources.is_empty() {
        return Err(SynthError::Usage("no sources: give --from KIND:PATH".into()));
    }
    let path = opts.out.join("synth.json");
    let wanted = settings_json(opts, models);
    if path.exists() {
        let text = std::fs::read_to_string(&path).map_err(|e| SynthError::io(&path, e))?;
        let had: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| SynthError::Usage(format!("{}: not JSON ({e}); use a new --out", path.display())))?;
        if had != wanted {
            return Err(SynthError::Usage(format!(
                "{} was made with other settings ({}); resume with the same ones, or use a new --out",
                opts.out.display(),
                diff_keys(&had, &wanted)
            )));
        }
        return Ok(());
    }
    let text = serde_json::to_string_pretty(&wanted).map_err(|e| SynthError::Usage(e.to_string()))?;
    harness::rundir::write_file_atomic(&path, format!("{text}\n").as_bytes(), true)?;
    Ok(())
}

fn diff_keys(a: &serde_json::Value, b: &serde_json::Value) -> String {
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else { return "format".into() };
    let keys: Vec<&str> = b.keys().filter(|k| a.get(*k) != b.get(*k)).map(String::as_str).collect();
    if keys.is_empty() {
        "format".into()
    } else {
        keys.join(", ")
    }
}

/// Run the pipeline.
pub fn synthesize(opts: &SynthOptions, models: Models<'_>, progress: &dyn Progress) -> Result<SynthSummary, SynthError> {
    std::fs::create_dir_all(&opts.out).map_err(|e| SynthError::io(&opts.out, e))?;
    check_settings(opts, models)?;
    let loader = ImageLoader::new(opts.renderers).with_extraction_dir(opts.out.join("extracted"));
    let clocks = Clocks::default();
    let started = std::time::Instant::now();
    let facts = measure_pass(opts, &loader, &clocks, progress)?;
    let measured = started.elapsed().as_secs_f64();
    let resumed = synthesize_pass(opts, &loader, &facts, models, &clocks, progress)?;
    let synthesized = started.elapsed().as_secs_f64();
    progress.stage("write", None);
    let stats = output::write_all(&opts.out, &facts, &models.annotator.name())?;
    let seconds = Timings {
        measure: measured,
        measure_load: clocks.load.seconds(),
        measure_hash: clocks.hash.seconds(),
        synthesize: synthesized - measured,
        synthesize_transforms: clocks.transforms.seconds(),
        synthesize_images: clocks.images.seconds(),
        synthesize_annotation: clocks.annotation.seconds(),
        write: started.elapsed().as_secs_f64() - synthesized,
    };
    Ok(SynthSummary { out: opts.out.clone(), stats, resumed_trajectories: resumed, seconds })
}

fn parse_line<T: for<'de> Deserialize<'de>>(path: &Path) -> impl Fn(usize, &str) -> Result<T, harness::Error> + '_ {
    move |line, text| {
        serde_json::from_str(text).map_err(|e| harness::Error::Line {
            path: path.to_path_buf(),
            line,
            message: format!("{e}; delete the file to start this pass over"),
        })
    }
}

/// Pass one: measure every trajectory (resuming after the last one recorded).
fn measure_pass(opts: &SynthOptions, loader: &ImageLoader, clocks: &Clocks, progress: &dyn Progress) -> Result<Vec<FactsLine>, SynthError> {
    let path = opts.out.join("facts.jsonl");
    let (log, existing) = AppendLog::open(&path, true, parse_line::<FactsLine>(&path))?;
    let mut facts = existing.records;
    let done: HashSet<(usize, usize)> = facts.iter().map(|f| (f.source, f.ordinal)).collect();
    if !done.is_empty() {
        progress.note(&format!("resuming: {} records already measured", done.len()));
    }
    progress.stage("measure", None);
    // Trajectories are measured in parallel a batch at a time, and appended in stream order.
    const BATCH: usize = 32;
    for (si, spec) in opts.sources.iter().enumerate() {
        let mut reader = readers::open(spec, loader)?.enumerate().filter(|(ordinal, _)| !done.contains(&(si, *ordinal))).peekable();
        while reader.peek().is_some() {
            let batch: Vec<(usize, Result<readers::ReadTrajectory, SynthError>)> = reader.by_ref().take(BATCH).collect();
            let measured: Vec<(usize, Result<Facts, SynthError>)> =
                batch.into_par_iter().map(|(ordinal, item)| (ordinal, measure_item(item, loader, clocks, opts))).collect();
            for (ordinal, found) in measured {
                progress.advance();
                let found = match found {
                    Ok(f) => f,
                    Err(e @ SynthError::Record { .. }) if opts.on_bad_row == BadRowPolicy::Skip => {
                        progress.note(&format!("skipped: {e}"));
                        Facts::Bad { dataset: spec.kind.clone(), message: e.to_string() }
                    }
                    Err(e) => return Err(e),
                };
                let line = FactsLine { source: si, ordinal, facts: found };
                log.append(&line, true)?;
                facts.push(line);
            }
        }
    }
    facts.sort_by_key(|f| (f.source, f.ordinal));
    Ok(facts)
}

fn measure_item(item: Result<readers::ReadTrajectory, SynthError>, loader: &ImageLoader, clocks: &Clocks, opts: &SynthOptions) -> Result<Facts, SynthError> {
    let read = item?;
    let t = read.trajectory;
    Ok(match t.provenance.split.as_deref() {
        Some(split) if is_test_split(split) && !opts.allow_test_splits => {
            Facts::Excluded { key: t.key(), dataset: t.provenance.dataset.clone(), split: split.to_string() }
        }
        _ => Facts::Trajectory(measure(&t, read.truncated, loader, clocks, opts)?),
    })
}

/// `test`, or one of a dataset's several test splits (Mind2Web's `test_task`, `test_website`,
/// `test_domain`).
fn is_test_split(split: &str) -> bool {
    split == "test" || split.starts_with("test_")
}

fn measure(t: &Trajectory, truncated: Option<String>, loader: &ImageLoader, clocks: &Clocks, opts: &SynthOptions) -> Result<TrajFacts, SynthError> {
    let measure_one = |r: &ImageRef| -> Result<phash::Measured, SynthError> {
        let shot = clocks.load.time(|| loader.load(r))?;
        let png = clocks.load.time(|| shot.png()).map_err(|m| SynthError::Image { what: r.id(), message: m })?;
        clocks.hash.time(|| phash::measure(&png)).map_err(|e| SynthError::Image { what: r.id(), message: e.to_string() })
    };
    // Consecutive screens with one content id (a step that changed nothing, in a run directory)
    // are measured once: their change is exactly zero.
    let mut screens: Vec<&ImageRef> = t.steps.iter().map(|s| &s.image).collect();
    screens.extend(t.final_image.as_ref());
    let mut measured: Vec<(u64, Size)> = Vec::with_capacity(screens.len());
    let mut changes: Vec<Option<f64>> = vec![None; screens.len()];
    let mut prev: Option<(&ImageRef, phash::Measured)> = None;
    for (i, r) in screens.iter().enumerate() {
        let same =
            prev.as_ref().is_some_and(|(p, _)| matches!((p, r), (ImageRef::Run { screenshot: a, .. }, ImageRef::Run { screenshot: b, .. }) if a.id == b.id));
        if same {
            measured.push(measured[i - 1]);
            changes[i - 1] = Some(0.0);
            continue;
        }
        let m = measure_one(r)?;
        if let Some((_, p)) = &prev {
            changes[i - 1] = Some(clocks.hash.time(|| phash::changed_fraction(p, &m)));
        }
        measured.push((m.hash, m.size));
        prev = Some((r, m));
    }
    let steps: Vec<StepFacts> = t
        .steps
        .iter()
        .enumerate()
        .map(|(i, s)| StepFacts {
            screen: ImageFacts { hash: hex(measured[i].0), image: s.image.clone(), size: s.size },
            change_after: changes[i],
            action: s.action.clone(),
        })
        .collect();
    let measured_final = t.final_image.as_ref().map(|f| {
        let (hash, size) = measured[t.steps.len()];
        ImageFacts { hash: hex(hash), image: f.clone(), size }
    });
    Ok(TrajFacts {
        key: t.key(),
        dataset: t.provenance.dataset.clone(),
        group: t.provenance.group.clone(),
        side: side_of(&t.provenance.group, opts.seed, opts.validation_fraction),
        platform: t.platform,
        instruction: t.instruction.clone(),
        steps,
        final_image: measured_final,
        truncated,
        replay: t.replay.clone(),
    })
}

/// The first fields of a `samples.jsonl` line, and what resuming needs from its samples.
#[derive(Debug, Deserialize)]
struct SampleLineHead {
    source: usize,
    ordinal: usize,
    samples: Vec<SampleHead>,
}

#[derive(Debug, Deserialize)]
struct SampleHead {
    dedup_key: String,
    transform: String,
}

/// One trajectory's line of `samples.jsonl`.
#[derive(Debug, Serialize)]
struct SampleLine<'a> {
    source: usize,
    ordinal: usize,
    key: &'a str,
    samples: Vec<serde_json::Value>,
    discarded: BTreeMap<&'static str, usize>,
}

/// The pHash index over every (trajectory, step) that has a next screen.
struct DonorIndex<'a> {
    index: HashIndex,
    entries: Vec<(&'a TrajFacts, usize)>,
}

impl<'a> DonorIndex<'a> {
    fn new(facts: &'a [FactsLine], radius: u32) -> Self {
        let mut entries = Vec::new();
        let mut hashes = Vec::new();
        for f in facts {
            let Facts::Trajectory(t) = &f.facts else { continue };
            for (j, s) in t.steps.iter().enumerate() {
                if t.image_after(j).is_some() {
                    entries.push((t, j));
                    hashes.push(unhex(&s.screen.hash));
                }
            }
        }
        DonorIndex { index: HashIndex::new(hashes, radius), entries }
    }

    /// The nearest donor for step `i` of `me` (ties drawn by `rng`), under IESR's conditions.
    fn donor(&self, me: &TrajFacts, i: usize, radius: u32, rng: &mut Rng) -> Option<Donor> {
        let here = unhex(&me.steps.get(i)?.screen.hash);
        let mine_next = unhex(&me.image_after(i)?.hash);
        let mut best: Vec<(&TrajFacts, usize, u32)> = Vec::new();
        for (e, d) in self.index.within(here) {
            if best.first().is_some_and(|b| b.2 < d) {
                break;
            }
            let (t, j) = self.entries[e as usize];
            let Some(next) = t.image_after(j) else { continue };
            let fits = t.group != me.group
                && t.instruction != me.instruction
                && t.platform == me.platform
                && t.side == me.side
                && next.size == me.steps[i].screen.size
                && phash::distance(unhex(&next.hash), mine_next) > radius
                && t.steps[j].action.to_json_string() != me.steps[i].action.to_json_string();
            if fits {
                best.push((t, j, d));
            }
        }
        let &(t, j, d) = rng.pick(&best)?;
        let next = t.image_after(j)?;
        Some(Donor {
            key: t.key.clone(),
            group: t.group.clone(),
            instruction: t.instruction.clone(),
            step: j,
            action: t.steps[j].action.clone(),
            next_image: next.image.clone(),
            next_size: next.size,
            distance: d,
            replay: t.replay.clone(),
            actions_through: t.steps[..=j].iter().map(|s| s.action.clone()).collect(),
        })
    }
}

/// Pass two: synthesize every measured trajectory's samples. Returns how many were already done.
fn synthesize_pass(
    opts: &SynthOptions,
    loader: &ImageLoader,
    facts: &[FactsLine],
    models: Models<'_>,
    clocks: &Clocks,
    progress: &dyn Progress,
) -> Result<usize, SynthError> {
    let annotator = models.annotator;
    let path = opts.out.join("samples.jsonl");
    let (log, existing) = AppendLog::open(&path, true, parse_line::<SampleLineHead>(&path))?;
    let mut seen: HashSet<String> = HashSet::new();
    let mut per_type: HashMap<String, usize> = HashMap::new();
    let mut done = HashSet::new();
    for line in &existing.records {
        done.insert((line.source, line.ordinal));
        for s in &line.samples {
            seen.insert(s.dedup_key.clone());
            *per_type.entry(s.transform.clone()).or_insert(0) += 1;
        }
    }
    let resumed = done.len();
    let by_position: HashMap<(usize, usize), &FactsLine> = facts.iter().map(|f| ((f.source, f.ordinal), f)).collect();
    let donors = DonorIndex::new(facts, opts.iesr_radius);
    let total = facts.iter().filter(|f| matches!(f.facts, Facts::Trajectory(_))).count() as u64;
    progress.stage("synthesize", Some(total));
    let mut images = output::ImageStore::new(&opts.out);
    for (si, spec) in opts.sources.iter().enumerate() {
        let reader = readers::open(spec, loader)?;
        for (ordinal, item) in reader.enumerate() {
            let Some(f) = by_position.get(&(si, ordinal)) else {
                return Err(SynthError::Usage(format!(
                    "{}: source {spec} yields more records than when it was measured; it changed since: use a new --out",
                    opts.out.display()
                )));
            };
            let Facts::Trajectory(tf) = &f.facts else { continue };
            progress.advance();
            if done.contains(&(si, ordinal)) {
                continue;
            }
            let mut t = item?.trajectory;
            if let Some(detector) = models.elements {
                clocks.images.time(|| detect_elements(&mut t, detector, loader))?;
            }
            if t.key() != tf.key {
                return Err(SynthError::Usage(format!(
                    "{}: source {spec} changed since it was measured (record {ordinal} was {}, is {}): use a new --out",
                    opts.out.display(),
                    tf.key,
                    t.key()
                )));
            }
            let candidates = clocks.transforms.time(|| synthesize_trajectory(&t, tf, &donors, opts));
            let mut discarded: BTreeMap<&'static str, usize> = BTreeMap::new();
            let mut kept: Vec<(Synthesized, String, Vec<String>, String)> = Vec::new();
            for c in candidates {
                let history = quoted_history(&t, &c);
                let current = critics::prompts::quoted_action(&c.candidate, t.platform, c.screen.size);
                let key = hex(derive_seed(&[&c.screen.image.id(), &t.prior_history.join("\n"), &history.join("\n"), &current]));
                if opts.dedup && seen.contains(&key) {
                    *discarded.entry("duplicate").or_insert(0) += 1;
                    continue;
                }
                let count = per_type.entry(c.transform.to_string()).or_insert(0);
                if opts.max_per_type.is_some_and(|cap| *count >= cap) {
                    *discarded.entry("cap").or_insert(0) += 1;
                    continue;
                }
                *count += 1;
                seen.insert(key.clone());
                kept.push((c, key, history, current));
            }
            let model = annotator.needs_images();
            // Screens not stored yet (or all, for a model that looks) are loaded in parallel.
            let wanted: Vec<&ImageRef> = {
                let mut seen_here = HashSet::new();
                kept.iter()
                    .map(|(c, ..)| &c.screen.image)
                    .filter(|r| (model || images.stored(&t.provenance.dataset, r).is_none()) && seen_here.insert(r.id()))
                    .collect()
            };
            let loaded: HashMap<String, Vec<u8>> = clocks.images.time(|| {
                wanted
                    .par_iter()
                    .map(|r| -> Result<(String, Vec<u8>), SynthError> {
                        let shot = loader.load(r)?;
                        Ok((r.id(), shot.png().map_err(|m| SynthError::Image { what: r.id(), message: m })?.to_vec()))
                    })
                    .collect::<Result<_, _>>()
            })?;
            let mut requests = Vec::with_capacity(kept.len());
            let mut images_of = Vec::with_capacity(kept.len());
            for (c, _, history, current) in &kept {
                // A screen is loaded once: to store it, or for a model annotator to see it.
                let (image, bytes) = clocks.images.time(|| -> Result<(String, Vec<u8>), SynthError> {
                    let id = c.screen.image.id();
                    let bytes = loaded.get(&id);
                    let rel = match (images.stored(&t.provenance.dataset, &c.screen.image), bytes) {
                        (Some(rel), _) => rel,
                        (None, Some(b)) => images.store(&t.provenance.dataset, &c.screen.image, b)?,
                        (None, None) => return Err(SynthError::Image { what: id, message: "was not loaded".into() }),
                    };
                    Ok((rel, if model { bytes.cloned().unwrap_or_default() } else { Vec::new() }))
                })?;
                images_of.push(image);
                requests.push(AnnotationRequest {
                    platform: t.platform,
                    instruction: t.instruction.clone(),
                    history: history.clone(),
                    candidate: current.clone(),
                    candidate_action: c.candidate.clone(),
                    label: c.label,
                    error: c.error,
                    cause: c.cause.clone(),
                    image: bytes,
                    size: c.screen.size,
                });
            }
            let rationales = clocks.annotation.time(|| annotator.annotate(&requests));
            let mut rows = Vec::with_capacity(kept.len());
            for (((c, key, history, current), image), rationale) in kept.into_iter().zip(images_of).zip(rationales) {
                let rationale = match rationale {
                    Ok(r) => r,
                    Err(e) => {
                        progress.note(&format!("annotation failed for {} step {}: {e}", t.key(), c.step));
                        *discarded.entry("annotator_error").or_insert(0) += 1;
                        continue;
                    }
                };
                if annotate::agrees(&rationale, c.label) != Some(true) {
                    *discarded.entry("annotator_conflict").or_insert(0) += 1;
                    continue;
                }
                rows.push(output::row(&t, tf, &c, &output::RowParts { dedup_key: key, history, current, image, rationale, annotator: annotator.name() }));
            }
            if let Some(filter) = models.positive_filter {
                rows = clocks.annotation.time(|| filter_positives(filter, &opts.out, rows, &mut discarded, progress));
            }
            log.append(&SampleLine { source: si, ordinal, key: &tf.key, samples: rows, discarded }, true)?;
        }
    }
    Ok(resumed)
}

/// Detected elements for the steps IEL can use (positive, pointed actions): where the step has a
/// metadata list, only the detections it confirms.
fn detect_elements(t: &mut Trajectory, detector: &dyn elements::ElementDetector, loader: &ImageLoader) -> Result<(), SynthError> {
    for i in 0..t.steps.len() {
        if !t.is_positive(i) || t.steps[i].action.point().is_none() || t.steps[i].detected.is_some() {
            continue;
        }
        let step = &t.steps[i];
        let shot = loader.load(&step.image)?;
        let png = shot.png().map_err(|m| SynthError::Image { what: step.image.id(), message: m })?;
        let found = detector.detect(&png, step.size)?;
        let detected = match &step.elements {
            Some(meta) => elements::keep_confirmed(meta, found),
            None => found,
        };
        t.steps[i].detected = Some(detected);
    }
    Ok(())
}

/// Drop the dataset's own positives the judge rejects (a failed judgement drops the row too, and
/// is counted apart).
fn filter_positives(
    filter: &dyn PositiveFilter,
    out: &Path,
    rows: Vec<serde_json::Value>,
    discarded: &mut BTreeMap<&'static str, usize>,
    progress: &dyn Progress,
) -> Vec<serde_json::Value> {
    let is_positive = |r: &serde_json::Value| r.get("transform").and_then(|t| t.as_str()) == Some(Transform::Positive.as_str());
    let judged: Vec<serde_json::Value> = rows.iter().filter(|r| is_positive(r)).cloned().collect();
    let mut answers = filter.accept(out, &judged).into_iter();
    rows.into_iter()
        .filter(|r| {
            if !is_positive(r) {
                return true;
            }
            match answers.next() {
                Some(Ok(true)) => true,
                Some(Ok(false)) => {
                    *discarded.entry("positive_filter").or_insert(0) += 1;
                    false
                }
                Some(Err(e)) => {
                    progress.note(&format!("positive filter: {e}"));
                    *discarded.entry("positive_filter_error").or_insert(0) += 1;
                    false
                }
                None => false,
            }
        })
        .collect()
}

/// The history as the critic prompt quotes it: the actions in the smart-resized pixels of the
/// judged screen (what the online critic sends). A source's text-only earlier steps (ScaleCUA)
/// have no place in OS-Oracle's prompt, which quotes actions; rows keep them as
/// `history_instructions`.
fn quoted_history(t: &Trajectory, c: &Synthesized) -> Vec<String> {
    c.history.iter().map(|(a, _)| critics::prompts::quoted_action(a, t.platform, c.screen.size)).collect()
}

/// Every sample of one trajectory, in a fixed order: positives, OF, MTT, IEL, IESR.
fn synthesize_trajectory(t: &Trajectory, tf: &TrajFacts, donors: &DonorIndex<'_>, opts: &SynthOptions) -> Vec<Synthesized> {
    let rng = |what: &str| Rng::new(derive_seed(&["synth", &opts.seed.to_string(), &tf.key, what]));
    let measures = StepMeasures { change_after: tf.steps.iter().map(|s| s.change_after).collect() };
    let mut out = transforms::positives(t);
    out.extend(transforms::operation_failures(t, &measures, &opts.rates, &mut rng("OF")));
    out.extend(transforms::mistimed_terminations(t, &opts.rates, &mut rng("MTT")));
    out.extend(transforms::element_localizations(t, &opts.rates, &mut rng("IEL")));
    let mut r = rng("IESR");
    // The step that reached the similar screen and the planned next one must both be right.
    for i in (0..t.steps.len().saturating_sub(1)).filter(|&i| t.is_positive(i) && t.is_positive(i + 1)) {
        if !r.chance(opts.rates.iesr) {
            continue;
        }
        if let Some(d) = donors.donor(tf, i, opts.iesr_radius, &mut r) {
            out.extend(transforms::error_state_recovery(t, i, d));
        }
    }
    out
}
