//! What `bench score` reads: `cal_acc.collect_paths`, with Python's `glob` and `os.walk` orders.

use super::*;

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
pub(super) fn walk_jsonl(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), BenchError> {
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
pub(super) fn glob(pattern: &str) -> Result<Vec<PathBuf>, BenchError> {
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
pub(super) fn fnmatch(p: &[u8], s: &[u8]) -> bool {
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
