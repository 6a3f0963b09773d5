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

/// `cal_acc.collect_paths`: each input is a glob pattern, a directory (walked for files ending in
/// `.jsonl`) or a `.jsonl` file; duplicates are dropped, first occurrence kept. Directories are
/// walked and globs listed in the order the operating system returns entries, as `os.walk` and
/// `glob.glob` do (unsorted), so invalid outputs print in `cal_acc.py`'s order byte for byte. An
/// input that matches nothing is an error here (upstream skips it silently).
pub fn collect_paths(inputs: &[String]) -> Result<Vec<PathBuf>, BenchError> {
    let mut out: Vec<PathBuf> = Vec::new();
    for input in inputs.iter().filter(|i| !i.is_empty()) {
        let matched = glob(input)?;
        let before = out.len();
        for p in matched {
            if p.is_dir() {
                walk_jsonl(&p, &mut out)?;
            } else if p.is_file() && p.to_string_lossy().ends_with(".jsonl") {
                out.push(p);
            }
        }
        if out.len() == before {
            return Err(BenchError::Input { path: PathBuf::from(input), message: "matches no .jsonl file".into() });
        }
    }
    let mut seen = HashSet::new();
    out.retain(|p| seen.insert(p.clone()));
    Ok(out)
}

/// `os.walk(dir)` with its defaults, keeping the `.jsonl` files: top-down, each directory's files
/// in listing order before its subdirectories, which are walked in listing order; an entry is a
/// directory when it or its symlink's target is one, and symlinked directories are listed but not
/// entered (`followlinks=False`).
fn walk_jsonl(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), BenchError> {
    let mut subdirs = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| BenchError::io(dir, e))? {
        let Ok(entry) = entry else { continue };
        let path = entry.path();
        if path.is_dir() {
            if !entry.file_type().is_ok_and(|t| t.is_symlink()) {
                subdirs.push(path);
            }
        } else if path.to_string_lossy().ends_with(".jsonl") {
            out.push(path);
        }
    }
    for d in subdirs {
        walk_jsonl(&d, out)?;
    }
    Ok(())
}

/// Python's `glob.glob` without `recursive`: `*`, `?` and `[...]` per path component, names
/// starting with `.` only matched by patterns that start with `.`. A pattern without wildcards is
/// returned as is when it exists.
fn glob(pattern: &str) -> Result<Vec<PathBuf>, BenchError> {
    let has_magic = |s: &str| s.contains(['*', '?', '[']);
    if !has_magic(pattern) {
        let p = PathBuf::from(pattern);
        return Ok(if p.exists() { vec![p] } else { Vec::new() });
    }
    let absolute = pattern.starts_with('/');
    let mut current: Vec<PathBuf> = vec![if absolute { PathBuf::from("/") } else { PathBuf::new() }];
    for comp in pattern.split('/').filter(|c| !c.is_empty()) {
        let mut next = Vec::new();
        for base in &current {
            if !has_magic(comp) {
                let p = base.join(comp);
                if p.exists() {
                    next.push(p);
                }
                continue;
            }
            let dir = if base.as_os_str().is_empty() { Path::new(".") } else { base.as_path() };
            let Ok(rd) = std::fs::read_dir(dir) else { continue };
            // Listing order, as `glob.glob` (through `os.scandir`) gives it.
            let names: Vec<String> = rd.filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned())).collect();
            for name in names {
                if name.starts_with('.') && !comp.starts_with('.') {
                    continue;
                }
                if fnmatch(comp.as_bytes(), name.as_bytes()) {
                    next.push(base.join(&name));
                }
            }
        }
        current = next;
    }
    Ok(current)
}

/// `fnmatch.fnmatchcase` on one name: `*`, `?`, `[seq]`, `[!seq]`.
fn fnmatch(p: &[u8], s: &[u8]) -> bool {
    match (p.first(), s.first()) {
        (None, None) => true,
        (Some(b'*'), _) => fnmatch(&p[1..], s) || (!s.is_empty() && fnmatch(p, &s[1..])),
        (Some(b'?'), Some(_)) => fnmatch(&p[1..], &s[1..]),
        (Some(b'['), Some(&c)) => match p.iter().skip(1).position(|&b| b == b']').map(|i| i + 1) {
            Some(end) if end > 1 => {
                let set = &p[1..end];
                let (negate, set) = if set.first() == Some(&b'!') { (true, &set[1..]) } else { (false, set) };
                let mut hit = false;
                let mut i = 0;
                while i < set.len() {
                    if i + 2 < set.len() && set[i + 1] == b'-' {
                        hit |= set[i] <= c && c <= set[i + 2];
                        i += 3;
                    } else {
                        hit |= set[i] == c;
                        i += 1;
                    }
                }
                hit != negate && fnmatch(&p[end + 1..], &s[1..])
            }
            _ => c == b'[' && fnmatch(&p[1..], &s[1..]),
        },
        (Some(a), Some(b)) => a == b && fnmatch(&p[1..], &s[1..]),
        _ => false,
    }
}

// --- Reading rows --------------------------------------------------------------------------

/// The members scoring reads, in [`members`]' slot order.
const FIELDS: [&str; 11] =
    ["domain", "pred_label", "critic_output", "critic", "source", "p_yes", "action_type", "image", "error_type", "episode_id", "critic_messages"];

/// A raw JSON string value as text (borrowed when it has no escapes).
fn raw_str(raw: &[u8]) -> Result<Cow<'_, str>, String> {
    if raw.len() >= 2 && raw[0] == b'"' && memchr::memchr(b'\\', raw).is_none() {
        return std::str::from_utf8(&raw[1..raw.len() - 1]).map(Cow::Borrowed).map_err(|e| e.to_string());
    }
    serde_json::from_slice::<String>(raw).map(Cow::Owned).map_err(|e| e.to_string())
}

/// A raw value as text, for the functions that look at its first character.
fn raw_text(raw: &[u8]) -> Result<&str, String> {
    std::str::from_utf8(raw).map_err(|e| e.to_string())
}

/// What `print(obj.get("critic_output", ""))` prints.
#[derive(Debug, Clone, PartialEq)]
enum Printed {
    Missing,
    Null,
    Text(String),
    /// The critic output itself (filled in only for rows that are printed).
    Pending,
}

/// One scored row.
#[derive(Debug, Clone)]
struct Row<'a> {
    /// The row's `critic`, or `None` for the file's default group.
    group: Option<Cow<'a, str>>,
    domain: Domain,
    gold: bool,
    /// `None`: unreadable verdict.
    verdict: Option<bool>,
    p_yes: Option<f64>,
    consistency: Option<consistency::Polarity>,
    action_type: Option<Cow<'a, str>>,
    source: Option<Cow<'a, str>>,
    error_type: Option<Cow<'a, str>>,
    key: RowKey,
    printed: Option<Printed>,
}

/// How rows of different critics are matched for paired comparisons: a 64-bit hash of the
/// benchmark row (file, line) for precritic's outputs, of (domain, episode_id, image, current
/// action) for others. (A collision among a million rows has odds of about 3 in 100 million.)
pub type RowKey = u64;

fn source_key(file: &str, line: usize) -> RowKey {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    0u8.hash(&mut h);
    file.hash(&mut h);
    line.hash(&mut h);
    h.finish()
}

enum LineOutcome<'a> {
    Blank,
    NoGold,
    Row(Row<'a>),
    Bad(BenchError),
}

struct FileContext<'a> {
    path: &'a Path,
    fallback: Fallback,
}

/// `bool(v)` for a JSON number as Python would see it.
fn number_truth(text: &str) -> Option<bool> {
    text.parse::<f64>().ok().map(|f| f != 0.0)
}

/// `safe_bool` on a raw JSON value.
fn gold_of(t: &str) -> Result<Option<bool>, String> {
    Ok(match t.as_bytes().first() {
        Some(b't') if t == "true" => Some(true),
        Some(b'f') if t == "false" => Some(false),
        Some(b'n') => None,
        Some(b'"') => {
            let s: Cow<str> = serde_json::from_str(t).map_err(|e| e.to_string())?;
            crate::verdict::gold_label(&serde_json::Value::String(s.into_owned()))
        }
        Some(b'-' | b'0'..=b'9') => number_truth(t),
        _ => None,
    })
}

fn domain_of(raw: Option<&str>, ctx: &FileContext<'_>) -> Result<Domain, String> {
    let given = match raw {
        None | Some("null") | Some("false") | Some("0") | Some("\"\"") => None,
        Some(t) if t.starts_with('"') => {
            let s: Cow<str> = serde_json::from_str(t).map_err(|e| e.to_string())?;
            Domain::parse(&python_strip(&s).to_lowercase())
        }
        Some(t) => return Err(format!("expected a string, got {t}")),
    };
    Ok(given.unwrap_or_else(|| match ctx.fallback {
        Fallback::Auto => guess_domain_from_filename(ctx.path).unwrap_or(Domain::Unknown),
        Fallback::Fixed(d) => d,
    }))
}

/// Python's `str.strip()` (which also strips U+001C..U+001F).
fn python_strip(s: &str) -> &str {
    s.trim_matches(|c: char| c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c))
}

fn text_of(raw: Option<&[u8]>) -> Result<(Cow<'_, str>, Printed), String> {
    match raw.map(raw_text).transpose()? {
        None => Ok((Cow::Borrowed(""), Printed::Missing)),
        Some("null") => Ok((Cow::Borrowed(""), Printed::Null)),
        Some(t) if t.starts_with('"') => Ok((raw_str(t.as_bytes())?, Printed::Pending)),
        // `obj.get(...) or ""` scores these as "", and `print` shows them as Python would.
        Some("false") => Ok((Cow::Borrowed(""), Printed::Text("False".into()))),
        Some(t @ ("0" | "[]" | "{}")) => Ok((Cow::Borrowed(""), Printed::Text(t.into()))),
        Some(t) => Err(format!("expected a string, got {}", &t[..t.len().min(40)])),
    }
}

/// The image path and current action quoted in `critic_messages` (upstream rows carry nothing else).
fn from_messages(raw: &[u8]) -> (Option<String>, Option<String>) {
    #[derive(Deserialize)]
    struct Msg<'a> {
        #[serde(borrow, default)]
        content: Vec<MsgPart<'a>>,
    }
    #[derive(Deserialize)]
    struct MsgPart<'a> {
        #[serde(borrow, default)]
        text: Option<Cow<'a, str>>,
        #[serde(borrow, default)]
        image: Option<Cow<'a, str>>,
    }
    let Ok(msgs) = serde_json::from_slice::<Vec<Msg>>(raw) else {
        return (None, None);
    };
    let mut image = None;
    let mut action = None;
    for part in msgs.iter().flat_map(|m| &m.content) {
        if let Some(i) = &part.image {
            image = Some(i.to_string());
        }
        if let Some(t) = &part.text {
            if let Some(start) = t.find("Current Action:\n") {
                let rest = &t[start + "Current Action:\n".len()..];
                let end = rest.find("\n\n").unwrap_or(rest.len());
                action = Some(rest[..end].to_string());
            }
        }
    }
    (image, action)
}

/// Score the record that starts at `buf[start]`; returns the outcome and the index of the line
/// break that ends it.
fn score_record<'a>(ctx: &FileContext<'_>, line_no: usize, buf: &'a [u8], start: usize, memo: &mut Memo) -> (LineOutcome<'a>, usize) {
    let line_end = |from: usize| memchr::memchr(b'\n', &buf[from..]).map_or(buf.len(), |k| from + k);
    let mut first = start;
    while first < buf.len() && matches!(buf[first], b' ' | b'\t' | b'\r' | b'\x0b' | b'\x0c') {
        first += 1;
    }
    if first == buf.len() || buf[first] == b'\n' {
        return (LineOutcome::Blank, first);
    }
    let mut raw: [Option<&[u8]>; FIELDS.len()] = [None; FIELDS.len()];
    match members_in(buf, start, &FIELDS, &mut raw, memo) {
        Ok(end) => (score_fields(ctx, line_no, raw), end),
        Err(e) => {
            let at = e.at.saturating_sub(start);
            let e = BenchError::row(ctx.path, line_no, None, format!("not a JSON object ({} at byte {at})", e.message));
            (LineOutcome::Bad(e), line_end(start))
        }
    }
}

fn score_fields<'a>(ctx: &FileContext<'_>, line_no: usize, raw: [Option<&'a [u8]>; FIELDS.len()]) -> LineOutcome<'a> {
    let bad = |field: Option<&str>, msg: String| LineOutcome::Bad(BenchError::row(ctx.path, line_no, field, msg));
    let [domain, pred_label, critic_output, critic, source, p_yes, action_type, image, error_type, episode_id, critic_messages] = raw;
    let text_field = |field: &'static str, v: Option<&'a [u8]>| -> Result<Option<Cow<'a, str>>, (&'static str, String)> {
        match v {
            None | Some(b"null") => Ok(None),
            Some(b) => raw_str(b).map(Some).map_err(|e| (field, format!("expected a string ({e})"))),
        }
    };
    let gold = match pred_label.map(raw_text).transpose().and_then(|t| t.map(gold_of).transpose()) {
        Ok(Some(Some(g))) => g,
        Ok(_) => return LineOutcome::NoGold,
        Err(e) => return bad(Some("pred_label"), e),
    };
    let domain = match domain.map(raw_text).transpose().and_then(|d| domain_of(d, ctx)) {
        Ok(d) => d,
        Err(e) => return bad(Some("domain"), e),
    };
    let (text, mut printed) = match text_of(critic_output) {
        Ok(t) => t,
        Err(e) => return bad(Some("critic_output"), e),
    };
    let verdict = crate::verdict::extract_verification(&text).map(|v| v == "yes");
    let consistency = verdict.map(|_| consistency::polarity(&text));
    if verdict.is_none() && printed == Printed::Pending {
        printed = Printed::Text(text.to_string());
    }
    #[derive(Deserialize)]
    struct SourceRef<'b> {
        #[serde(borrow)]
        file: Cow<'b, str>,
        line: usize,
    }
    let source: Option<SourceRef<'_>> = match source.filter(|s| *s != b"null") {
        None => None,
        Some(s) => match serde_json::from_slice(s) {
            Ok(v) => Some(v),
            Err(e) => return bad(Some("source"), format!("expected {{\"file\": ..., \"line\": ...}} ({e})")),
        },
    };
    let p_yes = match p_yes.filter(|s| *s != b"null") {
        None => None,
        Some(p) => match raw_text(p).ok().and_then(|t| t.parse::<f64>().ok()) {
            Some(v) => Some(v),
            None => return bad(Some("p_yes"), "expected a number".into()),
        },
    };
    let (image, action_type, critic, error_type) =
        match (text_field("image", image), text_field("action_type", action_type), text_field("critic", critic), text_field("error_type", error_type)) {
            (Ok(a), Ok(b), Ok(c), Ok(d)) => (a, b, c, d),
            (Err((field, e)), ..) | (_, Err((field, e)), ..) | (_, _, Err((field, e)), _) | (.., Err((field, e))) => return bad(Some(field), e),
        };
    let need_messages = source.is_none() || action_type.is_none() || image.is_none();
    let (msg_image, msg_action) = match (need_messages, critic_messages) {
        (true, Some(m)) => from_messages(m),
        _ => (None, None),
    };
    let image = image.or(msg_image.map(Cow::Owned));
    let action_type = action_type.or_else(|| msg_action.as_deref().and_then(action_type_of).map(Cow::Owned));
    let key = match &source {
        Some(s) => source_key(&s.file, s.line),
        None => {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            1u8.hash(&mut h);
            domain.hash(&mut h);
            episode_id.hash(&mut h);
            image.hash(&mut h);
            msg_action.hash(&mut h);
            h.finish()
        }
    };
    let source_folder = image.as_ref().and_then(|i| match i {
        Cow::Borrowed(b) => source_folder(b).map(Cow::Borrowed),
        Cow::Owned(o) => source_folder(o).map(|f| Cow::Owned(f.to_string())),
    });
    LineOutcome::Row(Row {
        group: critic,
        domain,
        gold,
        verdict,
        p_yes,
        consistency,
        action_type,
        source: source_folder,
        error_type,
        key,
        printed: verdict.is_none().then_some(printed),
    })
}

/// Fold every line of `path` into per-chunk partial results on `threads` threads; partials come
/// back in file order with their line counts. `f(partial, line_no, chunk, start)` handles the line
/// starting at `chunk[start]` and returns the index of the line break ending it (the parser finds
/// it, so bytes are not scanned twice); `line_no` counts *within the chunk* (1-based), and callers
/// add the line counts of earlier chunks.
///
/// One reader fills large buffers that end at a line break and hands them to the workers, which
/// return them for reuse.
fn par_chunks<P: Send>(
    path: &Path,
    threads: usize,
    init: impl Fn() -> P + Sync,
    f: impl Fn(&mut P, usize, &[u8], usize) -> usize + Sync,
) -> Result<Vec<(P, usize)>, BenchError> {
    const CHUNK: u64 = 8 << 20;
    let mut file = std::fs::File::open(path).map_err(|e| BenchError::io(path, e))?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<(usize, Vec<u8>)>(threads * 2);
    let (back_tx, back_rx) = std::sync::mpsc::channel::<Vec<u8>>();
    let rx = std::sync::Mutex::new(rx);
    let results: std::sync::Mutex<Vec<(usize, P, usize)>> = std::sync::Mutex::new(Vec::new());
    let read_result: Result<(), BenchError> = std::thread::scope(|scope| {
        for _ in 0..threads {
            let back_tx = back_tx.clone();
            let (rx, results, f, init) = (&rx, &results, &f, &init);
            scope.spawn(move || loop {
                let job = match rx.lock() {
                    Ok(r) => r.recv(),
                    Err(_) => return,
                };
                let Ok((index, chunk)) = job else { return };
                let mut partial = init();
                let mut start = 0;
                let mut lines = 0;
                while start < chunk.len() {
                    lines += 1;
                    start = f(&mut partial, lines, &chunk, start) + 1;
                }
                let _ = back_tx.send(chunk);
                if let Ok(mut r) = results.lock() {
                    r.push((index, partial, lines));
                }
            });
        }
        drop(back_tx);
        let mut carry: Vec<u8> = Vec::new();
        let mut index = 0;
        loop {
            let mut buf = back_rx.try_recv().unwrap_or_else(|_| Vec::with_capacity(CHUNK as usize + (1 << 16)));
            buf.clear();
            buf.extend_from_slice(&carry);
            let got = (&mut file).take(CHUNK).read_to_end(&mut buf).map_err(|e| BenchError::io(path, e))?;
            if got == 0 {
                if !buf.is_empty() {
                    // A last line without its newline.
                    buf.push(b'\n');
                    let _ = tx.send((index, buf));
                }
                break;
            }
            match memchr::memrchr(b'\n', &buf) {
                Some(last) => {
                    carry = buf[last + 1..].to_vec();
                    buf.truncate(last + 1);
                    if tx.send((index, buf)).is_err() {
                        break;
                    }
                    index += 1;
                }
                None => carry = buf,
            }
        }
        drop(tx);
        Ok(())
    });
    read_result?;
    let mut parts = results.into_inner().unwrap_or_default();
    parts.sort_by_key(|p| p.0);
    Ok(parts.into_iter().map(|p| (p.1, p.2)).collect())
}

// --- Aggregates ----------------------------------------------------------------------------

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

#[derive(Default)]
struct Acc {
    files: Vec<PathBuf>,
    domains: BTreeMap<Domain, DomainScore>,
    slices: [BTreeMap<String, DomainScore>; 3],
    consistency: ConsistencyScore,
    p_yes: Vec<(f64, bool)>,
    keyed: Vec<(RowKey, bool)>,
}

impl Acc {
    fn merge(&mut self, o: Acc) {
        for f in o.files {
            if !self.files.contains(&f) {
                self.files.push(f);
            }
        }
        for (d, s) in o.domains {
            self.domains.entry(d).or_default().merge(&s);
        }
        for (mine, theirs) in self.slices.iter_mut().zip(o.slices) {
            for (k, s) in theirs {
                mine.entry(k).or_default().merge(&s);
            }
        }
        self.consistency.consistent += o.consistency.consistent;
        self.consistency.determined += o.consistency.determined;
        self.consistency.undetermined += o.consistency.undetermined;
        self.p_yes.extend(o.p_yes);
        self.keyed.extend(o.keyed);
    }
}

/// What one chunk of one file contributes.
#[derive(Default)]
struct Partial {
    /// Groups in order of first appearance; `None` is the file's default group.
    groups: Vec<(Option<String>, Acc)>,
    pooled: BTreeMap<Domain, DomainScore>,
    printed: Vec<String>,
    /// Errors of skipped lines (line numbers within the chunk).
    skipped: Vec<BenchError>,
    /// The first bad line's error (line number within the chunk).
    first_error: Option<BenchError>,
    rows_read: u64,
    rows_without_gold: u64,
    memo: Memo,
}

impl Partial {
    fn add(&mut self, ctx: &FileContext<'_>, policy: BadRowPolicy, line_no: usize, buf: &[u8], start: usize) -> usize {
        let (outcome, end) = score_record(ctx, line_no, buf, start, &mut self.memo);
        self.fold(outcome, policy, line_no);
        end
    }

    fn fold(&mut self, outcome: LineOutcome, policy: BadRowPolicy, _line_no: usize) {
        let row = match outcome {
            LineOutcome::Blank => return,
            LineOutcome::NoGold => {
                self.rows_read += 1;
                self.rows_without_gold += 1;
                return;
            }
            LineOutcome::Bad(e) => {
                match policy {
                    BadRowPolicy::Error => {
                        if self.first_error.is_none() {
                            self.first_error = Some(e);
                        }
                    }
                    BadRowPolicy::Skip => self.skipped.push(e),
                }
                return;
            }
            LineOutcome::Row(r) => r,
        };
        self.rows_read += 1;
        self.pooled.entry(row.domain).or_default().add(row.gold, row.verdict);
        if let Some(p) = &row.printed {
            self.printed.push(match p {
                Printed::Missing | Printed::Pending => String::new(),
                Printed::Null => "None".into(),
                Printed::Text(t) => t.clone(),
            });
        }
        let gi = match self.groups.iter().position(|g| g.0.as_deref() == row.group.as_deref()) {
            Some(i) => i,
            None => {
                self.groups.push((row.group.as_deref().map(str::to_string), Acc::default()));
                self.groups.len() - 1
            }
        };
        add_row(&mut self.groups[gi].1, &row);
    }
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

fn add_row(acc: &mut Acc, row: &Row) {
    acc.domains.entry(row.domain).or_default().add(row.gold, row.verdict);
    let mut add_slice = |i: usize, name: &str| match acc.slices[i].get_mut(name) {
        Some(s) => s.add(row.gold, row.verdict),
        None => acc.slices[i].entry(name.to_string()).or_default().add(row.gold, row.verdict),
    };
    add_slice(0, row.action_type.as_deref().unwrap_or("(none)"));
    add_slice(1, row.source.as_deref().unwrap_or("(none)"));
    // Error types: correct rows have none; a mistake without a recorded type is "other".
    add_slice(
        2,
        match (&row.error_type, row.gold) {
            (_, true) => "correct",
            (Some(e), false) => e,
            (None, false) => "other",
        },
    );
    match row.consistency {
        Some(consistency::Polarity::Undetermined) => acc.consistency.undetermined += 1,
        Some(p) => {
            acc.consistency.determined += 1;
            let says_yes = row.verdict == Some(true);
            if (p == consistency::Polarity::Positive) == says_yes {
                acc.consistency.consistent += 1;
            }
        }
        None => {}
    }
    if let Some(p) = row.p_yes {
        acc.p_yes.push((p, row.gold));
    }
    acc.keyed.push((row.key, row.verdict == Some(row.gold)));
}

fn finish(critic: String, acc: Acc, opts: &ScoreOptions) -> CriticScore {
    let mut overall = DomainScore::default();
    for d in acc.domains.values() {
        overall.merge(d);
    }
    let strata: Vec<Confusion> = acc.domains.values().map(|d| d.confusion).collect();
    let seed = opts.seed ^ harness::rng::derive_seed(&[&critic]);
    let bootstrap = (opts.bootstrap > 0 && overall.total_with_gold > 0).then(|| bootstrap_confusion(&strata, opts.bootstrap, 0.05, seed));
    let [actions, sources, errors] = acc.slices;
    let slices = |m: BTreeMap<String, DomainScore>| -> Vec<Slice> {
        let mut v: Vec<Slice> = m.into_iter().map(|(name, score)| Slice { name, metrics: score.metrics(), score }).collect();
        v.sort_by(|a, b| b.score.total_with_gold.cmp(&a.score.total_with_gold).then_with(|| a.name.cmp(&b.name)));
        v
    };
    let mut consistency = acc.consistency;
    consistency.rate = harness::stats::ratio(consistency.consistent as f64, consistency.determined as f64);
    let probability = (!acc.p_yes.is_empty()).then(|| ProbabilityScore {
        n: acc.p_yes.len() as u64,
        auc: roc_auc(&acc.p_yes),
        calibration: calibration(&acc.p_yes, opts.calibration_bins),
    });
    // Only where the benchmark records error types (otherwise it would just split correct/other).
    let by_error_type = if errors.keys().any(|k| k != "correct" && k != "other") { slices(errors) } else { Vec::new() };
    CriticScore {
        critic,
        files: acc.files,
        domains: acc.domains,
        overall,
        bootstrap,
        by_action_type: slices(actions),
        by_source: slices(sources),
        by_error_type,
        consistency,
        probability,
        keyed: acc.keyed,
    }
}

// --- Rendering -----------------------------------------------------------------------------

/// `cal_acc.pretty_pct`.
pub fn pct(x: f64) -> String {
    format!("{:.2}%", x * 100.0)
}

/// Exactly what `cal_acc.py` prints for these inputs (all rows pooled; failed rows ignored, as
/// upstream never sees them).
pub fn render_cal_acc(report: &ScoreReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for p in &report.pooled.printed_invalid {
        let _ = writeln!(s, "{p}");
    }
    let files = report.files.len();
    let _ = writeln!(s, "\n=== Critic Evaluation (by domain) ===");
    for d in Domain::ALL {
        let Some(c) = report.pooled.domains.get(&d).filter(|c| c.total_with_gold > 0) else { continue };
        let m = c.metrics();
        let cf = &c.confusion;
        let _ = writeln!(s, "\n[Domain: {}]", d.as_str());
        let _ = writeln!(s, "  Files Scanned: {files}  (global count)");
        let _ = writeln!(s, "  Total (with gold): {}", c.total_with_gold);
        let _ = writeln!(s, "  Confusion: TP={}  TN={}  FP={}  FN={}", cf.tp, cf.tn, cf.fp, cf.fn_);
        write_rates(&mut s, &m);
        let _ = writeln!(
            s,
            "  Invalid-as-error: {}  ({})  |  split FP={}, FN={}",
            c.invalid,
            pct(c.invalid as f64 / c.total_with_gold as f64),
            c.invalid_fp,
            c.invalid_fn
        );
    }
    let o = &report.pooled.overall;
    let cf = &o.confusion;
    let _ = writeln!(s, "\n=== Critic Evaluation (overall) ===");
    let _ = writeln!(s, "  Files Scanned: {files}");
    let _ = writeln!(s, "  Total (with gold): {} | Counted in confusion: {}", o.total_with_gold, cf.total());
    let _ = writeln!(s, "  Confusion: TP={}  TN={}  FP={}  FN={}", cf.tp, cf.tn, cf.fp, cf.fn_);
    write_rates(&mut s, &o.metrics());
    let inv = harness::stats::ratio(o.invalid as f64, o.total_with_gold as f64);
    let _ = writeln!(s, "  Invalid-as-error (overall): {}  ({})  | split FP={}, FN={}", o.invalid, pct(inv), o.invalid_fp, o.invalid_fn);
    s
}

fn write_rates(s: &mut String, m: &Metrics) {
    use std::fmt::Write;
    let _ = writeln!(s, "  Accuracy:    {}", pct(m.accuracy));
    let _ = writeln!(s, "  Precision:   {}", pct(m.precision));
    let _ = writeln!(s, "  Recall:      {}", pct(m.recall));
    let _ = writeln!(s, "  F1:          {}", pct(m.f1));
    let _ = writeln!(s, "  Specificity: {}", pct(m.specificity));
    let _ = writeln!(s, "  NPV:         {}", pct(m.npv));
}

/// The human-readable report: per critic a domain table with intervals, the breakdowns,
/// consistency and p(yes); then the paired comparisons.
pub fn render_text(report: &ScoreReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} file(s), {} row(s) read, {} without gold (skipped, as cal_acc.py does)",
        report.files.len(),
        report.rows_read,
        report.rows_without_gold
    );
    if !report.skipped.is_empty() {
        let _ = writeln!(s, "{} malformed line(s) skipped (--on-bad-row skip); first: {}", report.skipped.len(), report.skipped[0].reason);
    }
    for c in &report.critics {
        let _ = writeln!(s, "\n## {}\n", c.critic);
        let _ = writeln!(
            s,
            "{:<8} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>13} {:>7}",
            "domain", "n", "TP", "TN", "FP", "FN", "acc", "prec", "recall", "F1", "spec", "NPV", "invalid FP/FN", "failed"
        );
        let mut lines: Vec<(String, &DomainScore)> = Domain::ALL.iter().filter_map(|d| c.domains.get(d).map(|s| (d.as_str().to_string(), s))).collect();
        lines.push(("overall".into(), &c.overall));
        for (name, d) in lines {
            let m = d.metrics();
            let cf = &d.confusion;
            let inv = format!("{} ({}/{})", d.invalid, d.invalid_fp, d.invalid_fn);
            let _ = writeln!(
                s,
                "{name:<8} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {inv:>13} {:>7}",
                d.total_with_gold,
                cf.tp,
                cf.tn,
                cf.fp,
                cf.fn_,
                pct(m.accuracy),
                pct(m.precision),
                pct(m.recall),
                pct(m.f1),
                pct(m.specificity),
                pct(m.npv),
                d.failed
            );
        }
        if let Some(b) = &c.bootstrap {
            let _ = writeln!(
                s,
                "\noverall accuracy 95% CI [{}, {}], F1 95% CI [{}, {}] (percentile bootstrap, {} resamples, stratified by domain)",
                pct(b.accuracy.lo),
                pct(b.accuracy.hi),
                pct(b.f1.lo),
                pct(b.f1.hi),
                b.resamples
            );
        }
        if c.overall.failed > 0 {
            let how = if report.strict { "counted as invalid-as-error (--strict)" } else { "not counted; --strict counts them as invalid-as-error" };
            let _ = writeln!(s, "{} row(s) failed after retries and are not in the output: {how}", c.overall.failed);
        }
        let cs = &c.consistency;
        let _ = (cs.determined > 0)
            && writeln!(
                s,
                "reasoning/verdict consistency: {} ({} of {} determined; {} undetermined)",
                pct(cs.rate),
                cs.consistent,
                cs.determined,
                cs.undetermined
            )
            .is_ok();
        if let Some(p) = &c.probability {
            let auc = p.auc.map_or("n/a (one class)".to_string(), |a| format!("{a:.4}"));
            let _ = writeln!(s, "p(yes) on {} rows: AUC {auc}, ECE {:.4}, Brier {:.4}", p.n, p.calibration.ece, p.calibration.brier);
            for b in &p.calibration.bins {
                let _ = writeln!(s, "  p in [{:.1}, {:.1}): n={:<6} mean p={:.3}  observed correct={:.3}", b.lo, b.hi, b.count, b.mean_predicted, b.observed);
            }
        }
        for (title, slices) in [("action type", &c.by_action_type), ("source", &c.by_source)] {
            if slices.is_empty() || (slices.len() == 1 && slices[0].name == "(none)") {
                continue;
            }
            let _ = writeln!(s, "\nby {title}:");
            for sl in slices {
                let _ = writeln!(
                    s,
                    "  {:<16} n={:<6} acc {:>8}  F1 {:>8}  invalid {}",
                    sl.name,
                    sl.score.total_with_gold,
                    pct(sl.metrics.accuracy),
                    pct(sl.metrics.f1),
                    sl.score.invalid
                );
            }
        }
        if !c.by_error_type.is_empty() {
            let _ = writeln!(s, "\nby error type (correct actions accepted, mistakes caught):");
            for sl in &c.by_error_type {
                let (verb, k) = if sl.name == "correct" { ("accepted", sl.score.confusion.tp) } else { ("caught", sl.score.confusion.tn) };
                let _ =
                    writeln!(s, "  {:<16} n={:<6} {verb} {k} ({})  invalid {}", sl.name, sl.score.total_with_gold, pct(sl.metrics.accuracy), sl.score.invalid);
            }
        }
    }
    if !report.comparisons.is_empty() {
        let _ = writeln!(s, "\n## Paired comparisons (rows both critics judged)\n");
        s.push_str(&super::compare::render(&report.comparisons));
    }
    s
}

#[cfg(test)]
mod tests {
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
