//! Folding rows into per-critic, per-domain counts: chunked files read on several threads
//! ([`par_chunks`]), partial folds merged in file order, and the finishing statistics.

use super::*;

/// Fold every line of `path` into per-chunk partial results on `threads` threads; partials come
/// back in file order with their line counts. `f(partial, line_no, chunk, start)` handles the line
/// starting at `chunk[start]` and returns the index of the line break ending it (the parser finds
/// it, so bytes are not scanned twice); `line_no` counts *within the chunk* (1-based), and callers
/// add the line counts of earlier chunks.
///
/// One reader fills large buffers that end at a line break and hands them to the workers, which
/// return them for reuse.
pub(super) fn par_chunks<P: Send>(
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

#[derive(Default)]
pub(super) struct Acc {
    pub(super) files: Vec<PathBuf>,
    pub(super) domains: BTreeMap<Domain, DomainScore>,
    pub(super) slices: [BTreeMap<String, DomainScore>; 3],
    pub(super) consistency: ConsistencyScore,
    pub(super) p_yes: Vec<(f64, bool)>,
    pub(super) keyed: Vec<(RowKey, bool)>,
}

impl Acc {
    pub(super) fn merge(&mut self, o: Acc) {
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
pub(super) struct Partial {
    /// Groups in order of first appearance; `None` is the file's default group.
    pub(super) groups: Vec<(Option<String>, Acc)>,
    pub(super) pooled: BTreeMap<Domain, DomainScore>,
    pub(super) printed: Vec<String>,
    /// Errors of skipped lines (line numbers within the chunk).
    pub(super) skipped: Vec<BenchError>,
    /// The first bad line's error (line number within the chunk).
    pub(super) first_error: Option<BenchError>,
    pub(super) rows_read: u64,
    pub(super) rows_without_gold: u64,
    pub(super) memo: Memo,
}

impl Partial {
    pub(super) fn add(&mut self, ctx: &FileContext<'_>, policy: BadRowPolicy, line_no: usize, buf: &[u8], start: usize) -> usize {
        let (outcome, end) = score_record(ctx, line_no, buf, start, &mut self.memo);
        self.fold(outcome, policy, line_no);
        end
    }

    pub(super) fn fold(&mut self, outcome: LineOutcome, policy: BadRowPolicy, _line_no: usize) {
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

pub(super) fn add_row(acc: &mut Acc, row: &Row) {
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

pub(super) fn finish(critic: String, acc: Acc, opts: &ScoreOptions) -> CriticScore {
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
