//! `precritic bench score`: OS-Oracle's `cal_acc.py`, to the last digit, and what it leaves out.
//!
//! Inputs are what `cal_acc.py --jsonl` takes — files, directories (walked for `*.jsonl`) and
//! glob patterns — with `--fallback-domain auto|filename|desktop|mobile|web|unknown` for rows
//! without a valid `domain`. Per row, as upstream: gold is `safe_bool(pred_label)` (rows without
//! gold are skipped), the verdict is `extract_verification(critic_output)`, and an unreadable
//! verdict counts as an error against gold (gold true → FN, gold false → FP), also tallied as
//! *invalid-as-error*. Per domain (desktop, mobile, web, unknown) and overall (a micro sum):
//! confusion counts, accuracy, precision, recall, F1, specificity, NPV. The positive class is
//! "the action is correct". [`render_cal_acc`] prints exactly what `cal_acc.py` prints.
//!
//! Beyond upstream, per critic (rows are grouped by their `critic` field, or by the folder of the
//! file when rows have none):
//! - 95 % percentile-bootstrap intervals for accuracy and F1 (2,000 resamples by default, fixed
//!   seed, stratified by domain; see [`harness::stats::bootstrap_confusion`]);
//! - breakdowns by action type (`click`, `swipe`, `terminate`, ...) and by source (the folder
//!   under `images/`), and by error type where the benchmark records one;
//! - ROC AUC and a calibration table of `p_yes` where outputs carry it;
//! - the reasoning/verdict consistency rate (see [`crate::consistency`]);
//! - rows whose call failed (`failed-rows.ndjson` beside the output): reported, and with
//!   `strict` counted as invalid-as-error, which upstream cannot do because it drops them.
//!
//! Speed: files are read in large chunks and parsed on several threads; each row's members are
//! walked once (`jsonscan`), the few scoring reads are parsed in full and the rest (the prompt in
//! `critic_messages`, mostly) skipped by structure.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashSet};
use std::hash::{Hash, Hasher};
use std::io::Read;
use std::path::{Path, PathBuf};

use super::jsonscan::{members_in, Memo};
use harness::stats::{bootstrap_confusion, calibration, roc_auc, BootstrapIntervals, Calibration, Confusion};
use serde::{Deserialize, Serialize};

use super::dataset::{action_type_of, source_folder};
use super::run::{FailedRow, FAILED_FILE};
use super::{BadRowPolicy, BenchError, SkippedRow};
use crate::consistency;

mod accumulate;
mod inputs;
mod render;
mod rows;

use self::accumulate::*;
pub use self::inputs::collect_paths;
pub use self::render::{pct, render_cal_acc, render_text};
pub use self::rows::RowKey;
use self::rows::*;

/// `cal_acc.py`'s domains, in its print order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Domain {
    /// Desktop.
    Desktop,
    /// Mobile.
    Mobile,
    /// Web.
    Web,
    /// Neither the row nor the fallback says.
    Unknown,
}

impl Domain {
    /// In `cal_acc.py`'s order.
    pub const ALL: [Domain; 4] = [Domain::Desktop, Domain::Mobile, Domain::Web, Domain::Unknown];

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Domain::Desktop => "desktop",
            Domain::Mobile => "mobile",
            Domain::Web => "web",
            Domain::Unknown => "unknown",
        }
    }

    fn parse(s: &str) -> Option<Domain> {
        match s {
            "desktop" => Some(Domain::Desktop),
            "mobile" => Some(Domain::Mobile),
            "web" => Some(Domain::Web),
            _ => None,
        }
    }
}

/// `--fallback-domain`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fallback {
    /// Guess from the file name (`auto` and `filename` are the same upstream).
    #[default]
    Auto,
    /// Always this domain.
    Fixed(Domain),
}

impl std::str::FromStr for Fallback {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" | "filename" => Ok(Fallback::Auto),
            "desktop" => Ok(Fallback::Fixed(Domain::Desktop)),
            "mobile" => Ok(Fallback::Fixed(Domain::Mobile)),
            "web" => Ok(Fallback::Fixed(Domain::Web)),
            "unknown" => Ok(Fallback::Fixed(Domain::Unknown)),
            other => Err(format!("{other:?}: want auto, filename, desktop, mobile, web or unknown")),
        }
    }
}

/// `cal_acc.guess_domain_from_filename` (the order matters: "ac" is in many names).
pub fn guess_domain_from_filename(path: &Path) -> Option<Domain> {
    let name = path.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
    if name.contains("desktop") {
        Some(Domain::Desktop)
    } else if ["mobile", "android", "ac", "odyssey"].iter().any(|k| name.contains(k)) {
        Some(Domain::Mobile)
    } else if ["web", "scalecua", "guiact"].iter().any(|k| name.contains(k)) {
        Some(Domain::Web)
    } else {
        None
    }
}

/// Settings of a scoring run.
#[derive(Debug, Clone)]
pub struct ScoreOptions {
    /// Domain of rows without a valid one.
    pub fallback: Fallback,
    /// Count failed rows as invalid-as-error.
    pub strict: bool,
    /// Malformed lines: stop, or skip and count.
    pub on_bad_row: BadRowPolicy,
    /// Bootstrap resamples (0 turns intervals off).
    pub bootstrap: u32,
    /// Bootstrap seed.
    pub seed: u64,
    /// Parsing threads (0: all cores).
    pub threads: usize,
    /// Calibration bins.
    pub calibration_bins: usize,
}

impl Default for ScoreOptions {
    fn default() -> Self {
        ScoreOptions {
            fallback: Fallback::Auto,
            strict: false,
            on_bad_row: BadRowPolicy::Error,
            bootstrap: 2000,
            seed: 20_251_218,
            threads: 0,
            calibration_bins: 10,
        }
    }
}

/// `cal_acc.py`'s numbers for one domain (or overall), plus the failed rows. Serialised with its
/// [`Metrics`] under `metrics`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DomainScore {
    /// Rows with gold (plus, in strict mode, failed rows).
    pub total_with_gold: u64,
    /// The confusion counts, invalid outputs included.
    pub confusion: Confusion,
    /// Rows whose verdict could not be read.
    pub invalid: u64,
    /// Of those, gold false (counted as FP).
    pub invalid_fp: u64,
    /// Of those, gold true (counted as FN).
    pub invalid_fn: u64,
    /// Rows whose call failed and that are not in the output (counted in `invalid` when strict).
    pub failed: u64,
}

impl Serialize for DomainScore {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Out<'a> {
            total_with_gold: u64,
            confusion: &'a Confusion,
            invalid: u64,
            invalid_fp: u64,
            invalid_fn: u64,
            failed: u64,
            metrics: Metrics,
        }
        Out {
            total_with_gold: self.total_with_gold,
            confusion: &self.confusion,
            invalid: self.invalid,
            invalid_fp: self.invalid_fp,
            invalid_fn: self.invalid_fn,
            failed: self.failed,
            metrics: self.metrics(),
        }
        .serialize(s)
    }
}

impl DomainScore {
    fn add(&mut self, gold: bool, verdict: Option<bool>) {
        self.total_with_gold += 1;
        match verdict {
            Some(pred) => self.confusion.add(pred, gold),
            None => {
                self.invalid += 1;
                self.confusion.add(!gold, gold);
                if gold {
                    self.invalid_fn += 1;
                } else {
                    self.invalid_fp += 1;
                }
            }
        }
    }

    fn merge(&mut self, o: &DomainScore) {
        self.total_with_gold += o.total_with_gold;
        self.confusion += o.confusion;
        self.invalid += o.invalid;
        self.invalid_fp += o.invalid_fp;
        self.invalid_fn += o.invalid_fn;
        self.failed += o.failed;
    }

    /// Accuracy, precision, recall, F1, specificity, NPV, as `cal_acc.metrics_from_confusion`.
    pub fn metrics(&self) -> Metrics {
        let c = &self.confusion;
        Metrics { accuracy: c.accuracy(), precision: c.precision(), recall: c.recall(), f1: c.f1(), specificity: c.specificity(), npv: c.npv() }
    }
}

/// Rates of a confusion matrix (0 where a denominator is 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    /// (TP+TN)/all.
    pub accuracy: f64,
    /// TP/(TP+FP).
    pub precision: f64,
    /// TP/(TP+FN).
    pub recall: f64,
    /// F1.
    pub f1: f64,
    /// TN/(TN+FP).
    pub specificity: f64,
    /// TN/(TN+FN).
    pub npv: f64,
}

/// A breakdown row (action type, source, error type).
#[derive(Debug, Clone, Serialize)]
pub struct Slice {
    /// The value (`click`, `ac`, `OF`; `(none)` when the row has none).
    pub name: String,
    /// Counts.
    pub score: DomainScore,
    /// Rates.
    pub metrics: Metrics,
}

/// Reasoning/verdict consistency over rows with a readable verdict.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ConsistencyScore {
    /// Rows whose reasoning's polarity agrees with the verdict.
    pub consistent: u64,
    /// Rows whose polarity is determined.
    pub determined: u64,
    /// Rows whose lexicon counts tie (the paper asks a model for these; we report them).
    pub undetermined: u64,
    /// consistent / determined.
    pub rate: f64,
}

/// p(yes) quality where outputs carry it.
#[derive(Debug, Clone, Serialize)]
pub struct ProbabilityScore {
    /// Rows with p_yes.
    pub n: u64,
    /// ROC AUC of p_yes for gold (none without both classes).
    pub auc: Option<f64>,
    /// Reliability table.
    pub calibration: Calibration,
}

/// Everything computed for one critic.
#[derive(Debug, Clone, Serialize)]
pub struct CriticScore {
    /// The critic (the rows' `critic` field, or the folder of the file).
    pub critic: String,
    /// Files read.
    pub files: Vec<PathBuf>,
    /// Per domain, in `cal_acc.py`'s order, for domains with rows.
    pub domains: BTreeMap<Domain, DomainScore>,
    /// The micro sum.
    pub overall: DomainScore,
    /// Bootstrap intervals of the overall accuracy and F1.
    pub bootstrap: Option<BootstrapIntervals>,
    /// By action type.
    pub by_action_type: Vec<Slice>,
    /// By source folder.
    pub by_source: Vec<Slice>,
    /// By error type where the benchmark records them: `correct` for correct actions, the paper's
    /// codes for mistakes, `other` for mistakes without a type.
    pub by_error_type: Vec<Slice>,
    /// Reasoning/verdict consistency.
    pub consistency: ConsistencyScore,
    /// p(yes), where present.
    pub probability: Option<ProbabilityScore>,
    #[serde(skip)]
    keyed: Vec<(RowKey, bool)>,
}

impl CriticScore {
    /// (row key, verdict correct) for paired comparisons; an invalid verdict is incorrect.
    pub fn keyed_outcomes(&self) -> &[(RowKey, bool)] {
        &self.keyed
    }
}

/// The result of scoring.
#[derive(Debug, Clone, Serialize)]
pub struct ScoreReport {
    /// Files read, in order.
    pub files: Vec<PathBuf>,
    /// Rows read (lines with an object).
    pub rows_read: u64,
    /// Rows skipped because they have no gold label (as upstream).
    pub rows_without_gold: u64,
    /// Malformed lines skipped under `--on-bad-row skip`.
    pub skipped: Vec<SkippedRow>,
    /// Whether failed rows count as invalid-as-error.
    pub strict: bool,
    /// Per critic, in order of first appearance.
    pub critics: Vec<CriticScore>,
    /// All rows pooled, as `cal_acc.py` sees them.
    pub pooled: PooledScore,
    /// Paired comparisons of each pair of critics.
    pub comparisons: Vec<super::compare::Comparison>,
}

/// All rows of all inputs together: exactly what `cal_acc.py` computes.
#[derive(Debug, Clone, Serialize)]
pub struct PooledScore {
    /// Per domain.
    pub domains: BTreeMap<Domain, DomainScore>,
    /// The micro sum.
    pub overall: DomainScore,
    /// `print(obj.get("critic_output", ""))` for each invalid row, in file order (cal-acc format).
    #[serde(skip)]
    printed_invalid: Vec<String>,
}

/// Score `paths`.
pub fn score(paths: &[PathBuf], opts: &ScoreOptions) -> Result<ScoreReport, BenchError> {
    let threads = if opts.threads == 0 { std::thread::available_parallelism().map_or(2, |n| n.get()) } else { opts.threads };
    let mut groups: Vec<(String, Acc)> = Vec::new();
    let mut pooled_domains: BTreeMap<Domain, DomainScore> = BTreeMap::new();
    let mut printed_invalid = Vec::new();
    let mut skipped = Vec::new();
    let (mut rows_read, mut rows_without_gold) = (0u64, 0u64);
    let mut failed_dirs: Vec<PathBuf> = Vec::new();
    let group_index = |groups: &mut Vec<(String, Acc)>, name: &str| -> usize {
        match groups.iter().position(|g| g.0 == name) {
            Some(i) => i,
            None => {
                groups.push((name.to_string(), Acc::default()));
                groups.len() - 1
            }
        }
    };

    for path in paths {
        let default_group = path.parent().and_then(Path::file_name).map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
        let ctx = FileContext { path, fallback: opts.fallback };
        let partials = par_chunks(path, threads, Partial::default, |p, n, buf, start| p.add(&ctx, opts.on_bad_row, n, buf, start))?;
        if let Some(dir) = path.parent() {
            if !failed_dirs.iter().any(|d| d == dir) {
                failed_dirs.push(dir.to_path_buf());
            }
        }
        let mut line_base = 0;
        for (part, lines) in partials {
            let at_file_line = |mut e: BenchError| {
                if let BenchError::Row { line, .. } = &mut e {
                    *line += line_base;
                }
                e
            };
            if let Some(e) = part.first_error {
                return Err(at_file_line(e));
            }
            rows_read += part.rows_read;
            rows_without_gold += part.rows_without_gold;
            for (d, sc) in part.pooled {
                pooled_domains.entry(d).or_default().merge(&sc);
            }
            printed_invalid.extend(part.printed);
            for e in part.skipped {
                let e = at_file_line(e);
                let line = if let BenchError::Row { line, .. } = &e { *line } else { 0 };
                skipped.push(SkippedRow { file: path.clone(), line, reason: e.to_string() });
            }
            for (name, mut acc) in part.groups {
                acc.files.push(path.clone());
                let gi = group_index(&mut groups, name.as_deref().unwrap_or(&default_group));
                groups[gi].1.merge(acc);
            }
            line_base += lines;
        }
    }

    // Failed rows beside the outputs: those not judged since.
    for dir in failed_dirs {
        let failed_path = dir.join(FAILED_FILE);
        if !failed_path.is_file() {
            continue;
        }
        let text = std::fs::read_to_string(&failed_path).map_err(|e| BenchError::io(&failed_path, e))?;
        let mut counted = HashSet::new();
        let mut judged: std::collections::HashMap<usize, HashSet<RowKey>> = std::collections::HashMap::new();
        let line_count = text.lines().count();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let f: FailedRow = match serde_json::from_str(line) {
                Ok(f) => f,
                // A torn last line of a killed run: the next `bench run` recovers it.
                Err(_) if i + 1 == line_count && !text.ends_with('\n') => continue,
                Err(e) => return Err(BenchError::row(&failed_path, i + 1, None, format!("not a failed-row record ({e})"))),
            };
            let key = source_key(&f.source.file, f.source.line);
            let gi = group_index(&mut groups, &f.critic);
            let acc = &mut groups[gi].1;
            let judged = judged.entry(gi).or_insert_with(|| acc.keyed.iter().map(|k| k.0).collect());
            if !counted.insert((f.critic.clone(), key)) || judged.contains(&key) {
                continue;
            }
            let Some(gold) = crate::verdict::gold_label(&f.pred_label) else { continue };
            let domain = Domain::parse(&f.domain).unwrap_or(Domain::Unknown);
            let d = acc.domains.entry(domain).or_default();
            d.failed += 1;
            if opts.strict {
                d.add(gold, None);
                acc.keyed.push((key, false));
            }
        }
    }

    let critics: Vec<CriticScore> = groups.into_iter().map(|(name, acc)| finish(name, acc, opts)).collect();
    let mut pooled_overall = DomainScore::default();
    for d in pooled_domains.values() {
        pooled_overall.merge(d);
    }
    let comparisons = super::compare::pairwise(&critics);
    Ok(ScoreReport {
        files: paths.to_vec(),
        rows_read,
        rows_without_gold,
        skipped,
        strict: opts.strict,
        critics,
        pooled: PooledScore { domains: pooled_domains, overall: pooled_overall, printed_invalid },
        comparisons,
    })
}

#[cfg(test)]
mod tests {
    use super::inputs::fnmatch;
    use super::*;

    #[test]
    fn fnmatch_like_python() {
        assert!(fnmatch(b"*.jsonl", b"critic_merged.jsonl"));
        assert!(!fnmatch(b"*.jsonl", b"failed-rows.ndjson"));
        assert!(fnmatch(b"rank[0-3].jsonl", b"rank2.jsonl"));
        assert!(!fnmatch(b"rank[!0-3].jsonl", b"rank2.jsonl"));
        assert!(fnmatch(b"r?nk*", b"rank"));
    }

    #[test]
    fn domains_from_file_names_in_upstream_order() {
        assert_eq!(guess_domain_from_filename(Path::new("x/desktop_mobile.jsonl")), Some(Domain::Desktop));
        assert_eq!(guess_domain_from_filename(Path::new("oracle.jsonl")), Some(Domain::Mobile));
        // "guiact" contains "ac", which upstream checks first: mobile, not web.
        assert_eq!(guess_domain_from_filename(Path::new("guiact.jsonl")), Some(Domain::Mobile));
        assert_eq!(guess_domain_from_filename(Path::new("scalecua.jsonl")), Some(Domain::Web));
        assert_eq!(guess_domain_from_filename(Path::new("critic_merged.jsonl")), None);
    }

    #[test]
    fn gold_like_safe_bool() {
        let g = |t: &str| gold_of(t).unwrap();
        assert_eq!(g("true"), Some(true));
        assert_eq!(g("0"), Some(false));
        assert_eq!(g("0.5"), Some(true));
        assert_eq!(g("\" Yes \""), Some(true));
        assert_eq!(g("\"incorrect\""), Some(false));
        assert_eq!(g("\"maybe\""), None);
        assert_eq!(g("null"), None);
        assert_eq!(g("[1]"), None);
    }
}
