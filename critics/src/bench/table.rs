//! One table across benchmarks: every critic on every benchmark it ran, side by side.
//!
//! Inputs are the output directories `bench run` writes (and a judgments directory for
//! AgentRewardBench), each recognised by its layout: OS-Critic Bench outputs (scored with
//! `cal_acc.py`'s rules), GUI-Critic-Test outputs (`test.py`'s files, read with `statistic.py`'s
//! rules), CUARewardBench verdict files (ORM and PRM as two columns) and AgentRewardBench
//! judgments (with `--annotations`: primary labels, Unsure dropped, one split).
//!
//! What a cell shows is what every benchmark shares: per item, was the critic's answer right —
//! an unreadable answer counts as wrong, as each benchmark's own accuracy counts it — so the cell
//! is an accuracy with its Wilson interval and the number of items. Each benchmark's own headline
//! metric (F1, precision, NPV …) stays in `bench score`. Per benchmark, the most accurate critic is
//! marked, and every other critic is compared with it on the items both judged: the paired
//! difference with Newcombe's interval and the exact McNemar p-value; `p < 0.05` marks a critic
//! as significantly below the best.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use harness::stats::{wilson, Interval, PairedCounts, Z95};
use serde::Serialize;

use super::BenchError;

/// A benchmark's items as one critic answered them: (item key, answer right).
#[derive(Debug, Clone, PartialEq)]
pub struct CriticItems {
    /// The critic (or judge).
    pub critic: String,
    /// Its items.
    pub items: Vec<(String, bool)>,
}

/// One benchmark column.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchmarkItems {
    /// Its name (`OS-Critic Bench`, `GUI-Critic-Test`, `CUARewardBench ORM`, …).
    pub benchmark: String,
    /// Where it was read from.
    pub source: PathBuf,
    /// Per critic.
    pub critics: Vec<CriticItems>,
}

/// What `read` needs besides the directories.
#[derive(Debug, Clone, Default)]
pub struct TableOptions {
    /// AgentRewardBench's annotations.csv and splits.csv.
    pub annotations: Option<PathBuf>,
    /// AgentRewardBench's split.
    pub split: String,
}

fn files_named(dir: &Path, keep: &dyn Fn(&str) -> bool) -> Result<Vec<PathBuf>, BenchError> {
    let entries = std::fs::read_dir(dir).map_err(|e| BenchError::io(dir, e))?;
    let mut out: Vec<PathBuf> =
        entries.filter_map(Result::ok).map(|e| e.path()).filter(|p| p.is_file() && p.file_name().is_some_and(|n| keep(&n.to_string_lossy()))).collect();
    out.sort();
    Ok(out)
}

fn is_gui_output(name: &str) -> bool {
    super::gui_critic::Subset::FILES.iter().any(|(_, f)| f.replace(".jsonl", "_output.jsonl") == name)
}

/// Read every directory into benchmark columns.
pub fn read(dirs: &[PathBuf], opts: &TableOptions) -> Result<Vec<BenchmarkItems>, BenchError> {
    let mut out = Vec::new();
    for dir in dirs {
        if !dir.is_dir() {
            return Err(BenchError::Input { path: dir.clone(), message: "not a directory".into() });
        }
        let verdicts = files_named(dir, &|n| (n.starts_with("orm_") || n.starts_with("prm_")) && n.ends_with(".jsonl"))?;
        let gui: Vec<PathBuf> =
            super::sorted_subdirs(dir)?.into_iter().filter(|d| files_named(d, &|n| is_gui_output(n)).is_ok_and(|f| !f.is_empty())).collect();
        let arb = super::sorted_subdirs(dir)?.iter().any(|d| super::agent_reward::BENCHMARKS.iter().any(|(b, _)| d.file_name().is_some_and(|n| n == *b)));
        if !verdicts.is_empty() {
            out.extend(cua_reward(dir, &verdicts)?);
        } else if !gui.is_empty() {
            out.push(gui_critic(dir, &gui)?);
        } else if arb {
            let Some(annotations) = &opts.annotations else {
                return Err(BenchError::Input {
                    path: dir.clone(),
                    message: "AgentRewardBench judgments: give --annotations DIR (its annotations.csv and splits.csv)".into(),
                });
            };
            out.push(agent_reward(dir, annotations, &opts.split)?);
        } else {
            out.push(os_critic(dir)?);
        }
    }
    Ok(out)
}

fn os_critic(dir: &Path) -> Result<BenchmarkItems, BenchError> {
    let files = super::score::collect_paths(&[dir.to_string_lossy().into_owned()])?;
    let report = super::score::score(&files, &super::score::ScoreOptions { bootstrap: 0, ..super::score::ScoreOptions::default() })?;
    let critics = report
        .critics
        .iter()
        .map(|c| CriticItems { critic: c.critic.clone(), items: c.keyed_outcomes().iter().map(|(k, ok)| (format!("{k:?}"), *ok)).collect() })
        .collect();
    Ok(BenchmarkItems { benchmark: "OS-Critic Bench".into(), source: dir.to_path_buf(), critics })
}

fn gui_critic(dir: &Path, critic_dirs: &[PathBuf]) -> Result<BenchmarkItems, BenchError> {
    use super::gui_critic::{gold_of, read_outputs, Prediction};
    let mut critics = Vec::new();
    for d in critic_dirs {
        let mut items = Vec::new();
        for f in files_named(d, &|n| is_gui_output(n))? {
            let subset = f.file_name().map(|n| n.to_string_lossy().replace("_output.jsonl", "")).unwrap_or_default();
            let text = std::fs::read_to_string(&f).map_err(|e| BenchError::io(&f, e))?;
            // The row's own line in its subset file, where the output records it (precritic's
            // outputs do; test.py's keep the rows in order, so the output line stands in).
            let row_lines: Vec<Option<u64>> = text
                .lines()
                .filter(|l| !l.trim().is_empty())
                .map(|l| serde_json::from_str::<serde_json::Value>(l).ok().and_then(|v| v.get("row_line").and_then(serde_json::Value::as_u64)))
                .collect();
            for (i, row) in read_outputs(&f)?.iter().enumerate() {
                let line = row_lines.get(i).copied().flatten().unwrap_or(row.line as u64);
                let right = Prediction::of(&row.critic_result).as_label() == Some(gold_of(&row.solution));
                items.push((format!("{subset}:{line}"), right));
            }
        }
        critics.push(CriticItems { critic: d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(), items });
    }
    Ok(BenchmarkItems { benchmark: "GUI-Critic-Test".into(), source: dir.to_path_buf(), critics })
}

fn cua_reward(dir: &Path, files: &[PathBuf]) -> Result<Vec<BenchmarkItems>, BenchError> {
    use super::cua_reward::Kind;
    let mut by_kind: BTreeMap<Kind, Vec<CriticItems>> = BTreeMap::new();
    for f in files {
        let text = std::fs::read_to_string(f).map_err(|e| BenchError::io(f, e))?;
        let mut last: BTreeMap<(String, Kind, usize, Option<usize>), bool> = BTreeMap::new();
        for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let v: super::cua_reward::Verdict = serde_json::from_str(line).map_err(|e| BenchError::Row {
                path: f.clone(),
                line: i + 1,
                field: None,
                message: format!("not a CUARewardBench verdict: {e}"),
            })?;
            last.insert((v.critic.clone(), v.kind, v.item, v.step), v.predicted == Some(v.label));
        }
        let mut per: BTreeMap<(String, Kind), Vec<(String, bool)>> = BTreeMap::new();
        for ((critic, kind, item, step), right) in last {
            per.entry((critic, kind)).or_default().push((format!("{item}:{}", step.unwrap_or(0)), right));
        }
        for ((critic, kind), items) in per {
            by_kind.entry(kind).or_default().push(CriticItems { critic, items });
        }
    }
    Ok(by_kind
        .into_iter()
        .map(|(kind, critics)| BenchmarkItems {
            benchmark: match kind {
                Kind::Orm => "CUARewardBench ORM".into(),
                Kind::Prm => "CUARewardBench PRM".into(),
            },
            source: dir.to_path_buf(),
            critics,
        })
        .collect())
}

fn agent_reward(dir: &Path, annotations: &Path, split: &str) -> Result<BenchmarkItems, BenchError> {
    use super::agent_reward::{combine, judges_in, numerize, read_annotations, read_splits, Category, JudgeLabel};
    let rows = read_annotations(&annotations.join("annotations.csv"))?;
    let splits = read_splits(&annotations.join("splits.csv"))?;
    let mut critics = Vec::new();
    for judge in judges_in(dir)? {
        let mut items = Vec::new();
        for r in combine(&rows, &splits, dir, &judge)? {
            let human = &r.annotation.labels[0];
            if !r.primary || r.split != split || human == "Unsure" {
                continue;
            }
            let truth = numerize(&JudgeLabel::Text(human.clone())).map_err(|m| BenchError::Row {
                path: annotations.join("annotations.csv"),
                line: r.annotation.line,
                field: Some(Category::Success.column().into()),
                message: m,
            })?;
            let predicted = numerize(&r.judgment.labels[0]).unwrap_or(-1);
            items.push((format!("{}/{}/{}", r.annotation.benchmark, r.annotation.model_name, r.annotation.task_id), predicted == truth));
        }
        critics.push(CriticItems { critic: judge, items });
    }
    Ok(BenchmarkItems { benchmark: format!("AgentRewardBench ({split})"), source: dir.to_path_buf(), critics })
}

/// One critic on one benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    /// Items judged.
    pub n: u64,
    /// Share answered right.
    pub accuracy: f64,
    /// Its Wilson interval (95 %).
    pub interval: Interval,
    /// The most accurate critic of this benchmark.
    pub best: bool,
    /// Against the best, on the items both judged (absent for the best itself).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub versus_best: Option<VersusBest>,
}

/// A critic against its benchmark's best.
#[derive(Debug, Clone, Serialize)]
pub struct VersusBest {
    /// The best critic.
    pub best: String,
    /// Items both judged.
    pub matched: u64,
    /// This critic minus the best.
    pub difference: f64,
    /// Newcombe's 95 % interval of the difference.
    pub interval: Interval,
    /// Exact McNemar p-value.
    pub mcnemar_p: f64,
    /// `p < 0.05`.
    pub significant: bool,
}

/// The whole table.
#[derive(Debug, Clone, Serialize)]
pub struct Table {
    /// Benchmark columns, in input order.
    pub benchmarks: Vec<String>,
    /// Critic rows, in order of first appearance.
    pub critics: Vec<String>,
    /// `cells[critic][benchmark]`, absent where the critic did not run the benchmark.
    pub cells: BTreeMap<String, BTreeMap<String, Cell>>,
}

fn paired(a: &[(String, bool)], b: &[(String, bool)]) -> PairedCounts {
    let other: HashMap<&str, bool> = b.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let mut c = PairedCounts::default();
    for (k, ra) in a {
        let Some(rb) = other.get(k.as_str()) else { continue };
        match (ra, rb) {
            (true, true) => c.both += 1,
            (true, false) => c.only_first += 1,
            (false, true) => c.only_second += 1,
            (false, false) => c.neither += 1,
        }
    }
    c
}

/// Build the table.
pub fn build(columns: &[BenchmarkItems]) -> Table {
    let mut benchmarks = Vec::new();
    let mut critics: Vec<String> = Vec::new();
    let mut cells: BTreeMap<String, BTreeMap<String, Cell>> = BTreeMap::new();
    for col in columns {
        // Two sources of one benchmark name stay apart.
        let mut name = col.benchmark.clone();
        if benchmarks.contains(&name) {
            name = format!("{} ({})", col.benchmark, col.source.display());
        }
        benchmarks.push(name.clone());
        let accuracy = |c: &CriticItems| harness::stats::ratio(c.items.iter().filter(|(_, ok)| *ok).count() as f64, c.items.len() as f64);
        let best = col.critics.iter().filter(|c| !c.items.is_empty()).max_by(|a, b| accuracy(a).total_cmp(&accuracy(b)).then_with(|| b.critic.cmp(&a.critic)));
        for c in &col.critics {
            if !critics.contains(&c.critic) {
                critics.push(c.critic.clone());
            }
            let right = c.items.iter().filter(|(_, ok)| *ok).count() as u64;
            let n = c.items.len() as u64;
            let is_best = best.is_some_and(|b| b.critic == c.critic);
            let versus_best = best.filter(|_| !is_best).map(|b| {
                let p = paired(&c.items, &b.items);
                let mcnemar_p = p.mcnemar_p();
                VersusBest {
                    best: b.critic.clone(),
                    matched: p.n(),
                    difference: p.difference(),
                    interval: p.newcombe_interval(Z95),
                    mcnemar_p,
                    significant: mcnemar_p < 0.05,
                }
            });
            cells
                .entry(c.critic.clone())
                .or_default()
                .insert(name.clone(), Cell { n, accuracy: accuracy(c), interval: wilson(right, n, Z95), best: is_best, versus_best });
        }
    }
    Table { benchmarks, critics, cells }
}

/// The table as Markdown: accuracy [95 % CI] (n); `best` marks each benchmark's most accurate
/// critic, `*` a critic significantly below it (paired McNemar p < 0.05), `≈` one not
/// distinguishable from it.
pub fn render(t: &Table) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "| critic | {} |", t.benchmarks.join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(t.benchmarks.len()));
    for critic in &t.critics {
        let mut row = format!("| {critic} |");
        for b in &t.benchmarks {
            let cell = t.cells.get(critic).and_then(|m| m.get(b));
            let text = match cell {
                None => " – |".to_string(),
                Some(c) => {
                    let mark = match (&c.versus_best, c.best) {
                        (_, true) => " best".to_string(),
                        (Some(v), _) if v.significant => format!(" * (p={:.3})", v.mcnemar_p),
                        (Some(v), _) => format!(" ≈ (p={:.2})", v.mcnemar_p),
                        (None, false) => String::new(),
                    };
                    format!(" {:.1} [{:.1}, {:.1}] ({}){mark} |", c.accuracy * 100.0, c.interval.lo * 100.0, c.interval.hi * 100.0, c.n)
                }
            };
            row.push_str(&text);
        }
        let _ = writeln!(s, "{row}");
    }
    let _ = writeln!(
        s,
        "\nAccuracy in % [Wilson 95 % CI] (items) — an unreadable answer counts as wrong. `best`: the most accurate critic of the benchmark; `*`: significantly below it on the items both judged (exact McNemar, p < 0.05); `≈`: not distinguishable from it. Each benchmark's own metrics: `precritic bench score`."
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn items(right: &[bool]) -> Vec<(String, bool)> {
        right.iter().enumerate().map(|(i, r)| (format!("k{i}"), *r)).collect()
    }

    #[test]
    fn the_best_is_marked_and_the_others_are_paired_against_it() {
        let strong = vec![true; 40];
        let mut weak = vec![true; 40];
        for w in weak.iter_mut().take(15) {
            *w = false;
        }
        let mut close = strong.clone();
        close[0] = false;
        let col = BenchmarkItems {
            benchmark: "B".into(),
            source: PathBuf::from("x"),
            critics: vec![
                CriticItems { critic: "weak".into(), items: items(&weak) },
                CriticItems { critic: "strong".into(), items: items(&strong) },
                CriticItems { critic: "close".into(), items: items(&close) },
            ],
        };
        let t = build(&[col.clone(), BenchmarkItems { benchmark: "C".into(), critics: vec![col.critics[0].clone()], ..col.clone() }]);
        let cell = |c: &str, b: &str| t.cells[c][b].clone();
        assert!(cell("strong", "B").best && cell("strong", "B").versus_best.is_none());
        let weak_b = cell("weak", "B").versus_best.unwrap_or_else(|| panic!("paired"));
        assert!(weak_b.significant && weak_b.matched == 40 && (weak_b.difference + 15.0 / 40.0).abs() < 1e-12, "{weak_b:?}");
        assert!(!cell("close", "B").versus_best.unwrap_or_else(|| panic!("paired")).significant);
        assert!(cell("weak", "C").best, "alone on a benchmark");
        let md = render(&t);
        assert!(md.contains("| strong | 100.0") && md.contains(" * (p=") && md.contains(" – |"), "{md}");
    }
}
