//! `precritic merge`: the N shard directories of one run (`run --shard I/N`) joined into one run
//! directory whose cells, outcomes and statistics are those of the unsharded run. Refused: shards
//! of different settings, a shard given twice, a missing shard, a directory that is not a shard,
//! a cell found in two shards, a torn journal, and an output directory that is not empty.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::Error;
use crate::rundir::{Manifest, RunDir};

/// What a merge joined.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MergeSummary {
    /// The shard directories, by index.
    pub shards: Vec<PathBuf>,
    /// Journal lines written.
    pub events: usize,
    /// Cells in the merged run.
    pub cells: usize,
    /// Stored files (screenshots, scenes, element lists) copied.
    pub files: usize,
}

/// The stored-file folders of a run directory that a merge copies.
const STORED: [&str; 3] = ["images", "scenes", "elements"];

fn err(path: &Path, message: impl Into<String>) -> Error {
    Error::RunDir { path: path.to_path_buf(), message: message.into() }
}

/// Join the shard directories `dirs` into a new run directory `out` (absent or empty).
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<(RunDir, Manifest, MergeSummary), Error> {
    if dirs.is_empty() {
        return Err(err(out, "no shard directories to merge"));
    }
    let mut opened: BTreeMap<u32, (PathBuf, RunDir, Manifest)> = BTreeMap::new();
    let mut count = None;
    for d in dirs {
        let (dir, manifest) = RunDir::open(d)?;
        let Some(shard) = manifest.settings.shard else {
            return Err(err(d, "is not a shard (it was not run with --shard I/N)"));
        };
        match count {
            None => count = Some(shard.count),
            Some(n) if n != shard.count => return Err(err(d, format!("is shard {shard}, but the others are of {n} shards"))),
            Some(_) => {}
        }
        if let Some((other, _, _)) = opened.get(&shard.index) {
            return Err(err(d, format!("is shard {shard}, as {} is: a shard given twice", other.display())));
        }
        opened.insert(shard.index, (d.clone(), dir, manifest));
    }
    let count = count.unwrap_or(0);
    let missing: Vec<String> = (0..count).filter(|i| !opened.contains_key(i)).map(|i| format!("{i}/{count}")).collect();
    if !missing.is_empty() {
        return Err(err(out, format!("shard(s) {} missing: merge all {count} shards", missing.join(", "))));
    }
    let first = opened.values().next().map(|(_, _, m)| m.clone()).ok_or_else(|| err(out, "no shard directories to merge"))?;
    let unsharded = |m: &Manifest| crate::rundir::RunSettings { shard: None, ..m.settings.clone() };
    for (path, _, m) in opened.values() {
        if unsharded(m) != unsharded(&first) || m.environment.spec != first.environment.spec {
            return Err(err(path, "was run with other settings than the first shard: these are not shards of one run"));
        }
    }
    if out.exists() && std::fs::read_dir(out).map_err(|e| Error::io(out, e))?.next().is_some() {
        return Err(err(out, "exists and is not empty: merge into a new directory"));
    }

    let mut merged =
        Manifest { settings: unsharded(&first), tasks: vec![], seeds: vec![], agents: vec![], critics: vec![], invocations: vec![], ..first.clone() };
    let mut journal = Vec::new();
    let mut owner: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut events = 0;
    for (path, dir, m) in opened.values() {
        merged.merge_plan(&m.tasks, &m.seeds, &m.agents, &m.critics);
        merged.invocations.extend(m.invocations.iter().cloned());
        if m.created < merged.created {
            merged.created = m.created.clone();
        }
        let (evs, torn) = crate::journal::read(&dir.journal_path())?;
        if torn {
            return Err(err(path, "its journal ends in a torn line (a shard killed mid-write): resume that shard first, then merge"));
        }
        let mine: HashSet<String> = evs.iter().filter_map(|e| e.cell_try()).map(|(cell, _)| cell.to_string()).collect();
        for cell in &mine {
            if let Some(other) = owner.insert(cell.clone(), path.clone()) {
                return Err(err(path, format!("holds cell {cell}, as {} does: overlapping shards", other.display())));
            }
        }
        // The lines as written (read above, so each is a whole, valid event).
        let path = dir.journal_path();
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        for line in bytes.split(|&b| b == b'\n').filter(|l| !l.iter().all(u8::is_ascii_whitespace)) {
            journal.extend_from_slice(line);
            journal.push(b'\n');
            events += 1;
        }
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let (dir, manifest) = RunDir::open_or_create(out, &merged)?;
    let mut files = 0;
    for (_, shard_dir, _) in opened.values() {
        for folder in STORED {
            let from = shard_dir.root().join(folder);
            let Ok(entries) = std::fs::read_dir(&from) else { continue };
            let to = out.join(folder);
            std::fs::create_dir_all(&to).map_err(|e| Error::io(&to, e))?;
            for entry in entries.flatten() {
                let target = to.join(entry.file_name());
                // Stored files are content-addressed: one already there is the same file.
                if entry.path().is_file() && !target.exists() {
                    std::fs::copy(entry.path(), &target).map_err(|e| Error::io(&target, e))?;
                    files += 1;
                }
            }
        }
    }
    crate::rundir::write_file_atomic(&dir.journal_path(), &journal, true)?;
    let summary = MergeSummary { shards: opened.values().map(|(p, _, _)| p.clone()).collect(), events, cells: owner.len(), files };
    Ok((dir, manifest, summary))
}
