//! Append-only JSON Lines files that survive being killed: the run journal, benchmark outputs,
//! replay outputs.
//!
//! Each record is written with one `write` ending in its newline, so a crash can tear at most the
//! last line. [`AppendLog::open`] finds such a torn tail (a last line without its newline), moves
//! it to `<name>.torn.<n>` beside the file — never silently dropped — and truncates the file to
//! its last complete line before anything is appended. Every other line is handed to the caller's
//! parser with its 1-based line number, so a bad line becomes an error naming the file and line,
//! and nothing is changed.
//!
//! Durability comes two ways. [`AppendLog::append`] with `durable` calls `fdatasync` itself before
//! it returns. With group commit on ([`AppendLog::enable_group_commit`]),
//! [`AppendLog::append_async`] writes its line and then *waits* for a syncer thread whose one
//! `fdatasync` covers every line written before it began — so hundreds of concurrent episodes
//! share one sync instead of queueing on one each, and none of them blocks a runtime thread while
//! it waits. Either way a durable append returns only once its line (and every earlier line) is on
//! disk.

use crate::cpu_stages::{measure, Stage};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

use tokio::sync::watch;

use serde::Serialize;

use crate::error::Error;

/// An open append-only JSONL file.
#[derive(Debug)]
pub struct AppendLog {
    path: PathBuf,
    file: Mutex<File>,
    sync: bool,
    /// Lines written so far (the sequence number of the last one).
    written: Arc<AtomicU64>,
    /// `fdatasync` calls made so far, by either path.
    syncs: Arc<AtomicU64>,
    group: Option<GroupCommit>,
}

/// The syncer thread of a log with group commit, and what its waiters share with it.
#[derive(Debug)]
struct GroupCommit {
    wake: Arc<(Mutex<Wake>, Condvar)>,
    synced: watch::Receiver<Synced>,
    thread: Option<std::thread::JoinHandle<()>>,
}

#[derive(Debug, Default)]
struct Wake {
    /// The highest line a waiter needs on disk.
    requested: u64,
    shutdown: bool,
}

#[derive(Debug, Clone, Default)]
struct Synced {
    /// Every line up to this one is on disk.
    upto: u64,
    /// A failed `fdatasync`: nothing after it is known to be on disk, so every later wait fails.
    failed: Option<String>,
}

impl GroupCommit {
    fn start(file: File, path: PathBuf, written: Arc<AtomicU64>, syncs: Arc<AtomicU64>) -> Result<GroupCommit, Error> {
        let wake = Arc::new((Mutex::new(Wake::default()), Condvar::new()));
        let (tx, synced) = watch::channel(Synced::default());
        let shared = wake.clone();
        let thread = std::thread::Builder::new()
            .name("journal-sync".into())
            .spawn(move || {
                let (lock, cond) = &*shared;
                let mut upto = 0;
                loop {
                    {
                        let mut w = lock.lock().unwrap_or_else(|p| p.into_inner());
                        while w.requested <= upto && !w.shutdown {
                            w = cond.wait(w).unwrap_or_else(|p| p.into_inner());
                        }
                        if w.requested <= upto {
                            return;
                        }
                    }
                    // Every line counted here was written before this sync starts, so it covers them.
                    let target = written.load(Ordering::SeqCst);
                    syncs.fetch_add(1, Ordering::Relaxed);
                    match file.sync_data() {
                        Ok(()) => {
                            upto = target;
                            tx.send_modify(|s| s.upto = target);
                        }
                        Err(e) => {
                            let message = format!("{}: fdatasync failed: {e}", path.display());
                            tx.send_modify(|s| s.failed = Some(message));
                            return;
                        }
                    }
                }
            })
            .map_err(|e| Error::Plan(format!("starting the journal's sync thread: {e}")))?;
        Ok(GroupCommit { wake, synced, thread: Some(thread) })
    }

    async fn wait(&self, seq: u64) -> Result<(), Error> {
        let mut rx = self.synced.clone();
        {
            let (lock, cond) = &*self.wake;
            let mut w = lock.lock().map_err(|_| Error::Poisoned("group commit"))?;
            w.requested = w.requested.max(seq);
            cond.notify_one();
        }
        let state = rx.wait_for(|s| s.upto >= seq || s.failed.is_some()).await.map_err(|_| Error::Poisoned("group commit (the sync thread ended)"))?;
        match &state.failed {
            Some(message) if state.upto < seq => Err(Error::Plan(message.clone())),
            _ => Ok(()),
        }
    }
}

impl Drop for GroupCommit {
    fn drop(&mut self) {
        let (lock, cond) = &*self.wake;
        lock.lock().unwrap_or_else(|p| p.into_inner()).shutdown = true;
        cond.notify_one();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What [`AppendLog::open`] found in the file.
#[derive(Debug)]
pub struct Existing<T> {
    /// Every complete non-blank line, parsed, in file order.
    pub records: Vec<T>,
    /// Where a torn last line was moved, if there was one.
    pub recovered_torn_line: Option<PathBuf>,
}

impl AppendLog {
    /// Open `path` for appending (creating it and its directory if needed) after recovering a torn
    /// last line; `parse(line_no, text)` reads every complete line already there. With `sync`,
    /// [`AppendLog::append`] calls made `durable` are `fdatasync`ed.
    pub fn open<T>(path: &Path, sync: bool, mut parse: impl FnMut(usize, &str) -> Result<T, Error>) -> Result<(AppendLog, Existing<T>), Error> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let mut file = OpenOptions::new().read(true).append(true).create(true).open(path).map_err(|e| Error::io(path, e))?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
        let mut records = Vec::new();
        let mut recovered = None;
        let mut offset = 0usize;
        let mut line_no = 0usize;
        while offset < bytes.len() {
            line_no += 1;
            let Some(len) = bytes[offset..].iter().position(|&b| b == b'\n') else {
                // A last line without its newline is a write torn by a crash: keep it aside.
                let tail = &bytes[offset..];
                let torn = next_torn_path(path);
                std::fs::write(&torn, tail).map_err(|e| Error::io(&torn, e))?;
                file.set_len(offset as u64).map_err(|e| Error::io(path, e))?;
                file.seek(SeekFrom::End(0)).map_err(|e| Error::io(path, e))?;
                file.sync_all().map_err(|e| Error::io(path, e))?;
                tracing::warn!(file = %path.display(), line = line_no, saved = %torn.display(),
                    "recovered a torn last line (a crash during a write): saved it and truncated the file before it");
                recovered = Some(torn);
                break;
            };
            let line = &bytes[offset..offset + len];
            offset += len + 1;
            let text = std::str::from_utf8(line).map_err(|_| Error::Line { path: path.to_path_buf(), line: line_no, message: "not UTF-8".into() })?;
            if !text.trim().is_empty() {
                records.push(parse(line_no, text)?);
            }
        }
        let log = AppendLog {
            path: path.to_path_buf(),
            file: Mutex::new(file),
            sync,
            written: Arc::new(AtomicU64::new(0)),
            syncs: Arc::new(AtomicU64::new(0)),
            group: None,
        };
        Ok((log, Existing { records, recovered_torn_line: recovered }))
    }

    /// Share `fdatasync`s between concurrent [`AppendLog::append_async`] calls through a syncer
    /// thread (a no-op when the log does not sync).
    pub fn enable_group_commit(&mut self) -> Result<(), Error> {
        if !self.sync || self.group.is_some() {
            return Ok(());
        }
        let file = self.file.lock().map_err(|_| Error::Poisoned("append log"))?.try_clone().map_err(|e| Error::io(&self.path, e))?;
        self.group = Some(GroupCommit::start(file, self.path.clone(), self.written.clone(), self.syncs.clone())?);
        Ok(())
    }

    /// `fdatasync` calls made so far.
    pub fn syncs(&self) -> u64 {
        self.syncs.load(Ordering::Relaxed)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Append one record as a line; with `durable` (and `sync` on), return only once it is on disk.
    pub fn append<T: Serialize + ?Sized>(&self, record: &T, durable: bool) -> Result<(), Error> {
        let f = measure(Stage::Journal, || self.write(&Self::line(record)?))?;
        if self.sync && durable {
            self.syncs.fetch_add(1, Ordering::Relaxed);
            f.sync_data().map_err(|e| Error::io(&self.path, e))?;
        }
        Ok(())
    }

    /// As [`AppendLog::append`], but a durable append waits for the group commit (when it is on)
    /// instead of syncing by itself.
    pub async fn append_async<T: Serialize + ?Sized>(&self, record: &T, durable: bool) -> Result<(), Error> {
        let Some(group) = self.group.as_ref().filter(|_| self.sync && durable) else { return self.append(record, durable) };
        let seq = measure(Stage::Journal, || -> Result<_, Error> {
            let line = Self::line(record)?;
            let _f = self.write(&line)?;
            Ok(self.written.load(Ordering::SeqCst))
        })?;
        group.wait(seq).await
    }

    fn line<T: Serialize + ?Sized>(record: &T) -> Result<Vec<u8>, Error> {
        let mut line = serde_json::to_vec(record).map_err(|e| Error::Serialize(e.to_string()))?;
        line.push(b'\n');
        Ok(line)
    }

    /// Write one line with one `write`, count it, and hand back the file, still locked.
    fn write(&self, line: &[u8]) -> Result<std::sync::MutexGuard<'_, File>, Error> {
        let mut f = self.file.lock().map_err(|_| Error::Poisoned("append log"))?;
        f.write_all(line).map_err(|e| Error::io(&self.path, e))?;
        self.written.fetch_add(1, Ordering::SeqCst);
        Ok(f)
    }
}

fn next_torn_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "log".into());
    (1..).map(|n| path.with_file_name(format!("{name}.torn.{n}"))).find(|p| !p.exists()).unwrap_or_else(|| path.with_file_name(format!("{name}.torn")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(_: usize, s: &str) -> Result<serde_json::Value, Error> {
        serde_json::from_str(s).map_err(|e| Error::Serialize(e.to_string()))
    }

    #[test]
    fn a_torn_tail_is_kept_aside_and_appending_continues_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub").join("out.jsonl");
        let (log, existing) = AppendLog::open(&p, true, parse).unwrap();
        assert!(existing.records.is_empty());
        log.append(&serde_json::json!({"a": 1}), true).unwrap();
        drop(log);
        std::fs::OpenOptions::new().append(true).open(&p).unwrap().write_all(b"{\"a\": 2").unwrap();
        let (log, existing) = AppendLog::open(&p, true, parse).unwrap();
        assert_eq!(existing.records, vec![serde_json::json!({"a": 1})]);
        let torn = existing.recovered_torn_line.unwrap();
        assert_eq!(std::fs::read_to_string(torn).unwrap(), "{\"a\": 2");
        log.append(&serde_json::json!({"a": 3}), false).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{\"a\":1}\n{\"a\":3}\n");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn concurrent_durable_appends_share_syncs_and_lose_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.jsonl");
        let (mut log, _) = AppendLog::open(&p, true, parse).unwrap();
        log.enable_group_commit().unwrap();
        let log = Arc::new(log);
        let (tasks, each) = (64, 10);
        let mut set = tokio::task::JoinSet::new();
        for t in 0..tasks {
            let log = log.clone();
            set.spawn(async move {
                for i in 0..each {
                    log.append_async(&serde_json::json!({"t": t, "i": i}), true).await.unwrap();
                    // What a durable append returned for is counted as synced.
                    assert!(log.group.as_ref().unwrap().synced.borrow().upto >= 1);
                }
            });
        }
        while let Some(r) = set.join_next().await {
            r.unwrap();
        }
        let syncs = log.syncs();
        drop(log);
        let (_, existing) = AppendLog::open(&p, false, parse).unwrap();
        assert_eq!(existing.records.len(), tasks * each);
        let mut seen: Vec<(u64, u64)> = existing.records.iter().map(|r| (r["t"].as_u64().unwrap(), r["i"].as_u64().unwrap())).collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), tasks * each, "every line once");
        assert!(syncs >= 1 && syncs < (tasks * each) as u64, "{syncs} syncs for {} durable appends", tasks * each);
    }

    #[tokio::test]
    async fn without_group_commit_each_durable_append_syncs() {
        let dir = tempfile::tempdir().unwrap();
        let (log, _) = AppendLog::open(&dir.path().join("out.jsonl"), true, parse).unwrap();
        for i in 0..5 {
            log.append_async(&serde_json::json!({"i": i}), true).await.unwrap();
            log.append_async(&serde_json::json!({"i": i}), false).await.unwrap();
        }
        assert_eq!(log.syncs(), 5);
    }

    #[test]
    fn a_bad_middle_line_is_the_parsers_error_and_nothing_changes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.jsonl");
        std::fs::write(&p, "{}\nnope\n{}\n").unwrap();
        let mut seen = Vec::new();
        let r = AppendLog::open(&p, false, |n, s| {
            seen.push(n);
            parse(n, s)
        });
        assert!(r.is_err());
        assert_eq!(seen, vec![1, 2]);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{}\nnope\n{}\n");
    }
}
