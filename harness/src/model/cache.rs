//! The response cache: one JSON file per (endpoint, model, full request with image hashes,
//! generation settings, attempt key), so re-running a benchmark or an unchanged prompt costs
//! nothing. Entries are written atomically; a damaged entry is ignored (and overwritten).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};

use super::ChatResponse;

/// Bump when the meaning of a cached entry changes.
const CACHE_VERSION: &str = "precritic-cache-v1";

/// An on-disk cache of model responses.
#[derive(Debug, Clone)]
pub struct ResponseCache {
    dir: PathBuf,
}

#[derive(Serialize, Deserialize)]
struct Entry {
    version: String,
    model: String,
    response: ChatResponse,
}

/// What the cache holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CacheStats {
    /// Cached responses.
    pub entries: u64,
    /// Bytes on disk.
    pub bytes: u64,
}

impl ResponseCache {
    /// A cache in `dir` (created on first write).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        ResponseCache { dir: dir.into() }
    }

    /// `$PRECRITIC_CACHE_DIR`, else `$XDG_CACHE_HOME/precritic/responses`, else
    /// `~/.cache/precritic/responses`, else `.precritic-cache` in the working directory.
    pub fn default_dir() -> PathBuf {
        if let Some(d) = std::env::var_os("PRECRITIC_CACHE_DIR").filter(|d| !d.is_empty()) {
            return PathBuf::from(d);
        }
        if let Some(d) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
            return PathBuf::from(d).join("precritic").join("responses");
        }
        if let Some(h) = std::env::var_os("HOME").filter(|d| !d.is_empty()) {
            return PathBuf::from(h).join(".cache").join("precritic").join("responses");
        }
        PathBuf::from(".precritic-cache")
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The key of a request view (see `wire::cache_view`) at an attempt.
    pub fn key(view: &Value, attempt_key: &str) -> String {
        let mut h = Sha256::new();
        h.update(CACHE_VERSION.as_bytes());
        h.update([0]);
        h.update(view.to_string().as_bytes());
        h.update([0]);
        h.update(attempt_key.as_bytes());
        crate::observation::hex_sha256(&h.finalize())
    }

    fn path(&self, key: &str) -> PathBuf {
        let shard = key.get(..2).unwrap_or("xx");
        self.dir.join(shard).join(format!("{key}.json"))
    }

    /// The cached response for `key`.
    pub fn get(&self, key: &str) -> Option<ChatResponse> {
        let bytes = std::fs::read(self.path(key)).ok()?;
        let entry: Entry = serde_json::from_slice(&bytes).ok()?;
        (entry.version == CACHE_VERSION).then_some(entry.response)
    }

    /// Store a response.
    pub fn put(&self, key: &str, model: &str, response: &ChatResponse) -> std::io::Result<()> {
        let path = self.path(key);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        let entry = Entry { version: CACHE_VERSION.into(), model: model.into(), response: response.clone() };
        let bytes = serde_json::to_vec(&entry).map_err(std::io::Error::other)?;
        let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
        std::fs::write(&tmp, bytes)?;
        std::fs::rename(&tmp, &path)
    }

    fn walk(&self, mut f: impl FnMut(&Path, u64)) {
        let Ok(shards) = std::fs::read_dir(&self.dir) else { return };
        for shard in shards.flatten() {
            let Ok(files) = std::fs::read_dir(shard.path()) else { continue };
            for file in files.flatten() {
                let p = file.path();
                if p.extension().is_some_and(|e| e == "json") {
                    f(&p, file.metadata().map(|m| m.len()).unwrap_or(0));
                }
            }
        }
    }

    /// Count entries and bytes.
    pub fn stats(&self) -> CacheStats {
        let mut s = CacheStats::default();
        self.walk(|_, len| {
            s.entries += 1;
            s.bytes += len;
        });
        s
    }

    /// Delete every entry; returns how many were deleted.
    pub fn clear(&self) -> std::io::Result<u64> {
        let mut paths = vec![];
        self.walk(|p, _| paths.push(p.to_path_buf()));
        for p in &paths {
            std::fs::remove_file(p)?;
        }
        Ok(paths.len() as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn round_trips_and_counts() {
        let dir = tempfile::tempdir().unwrap();
        let c = ResponseCache::new(dir.path().join("c"));
        let k = ResponseCache::key(&json!({"a": 1}), "cell/1/1");
        assert_ne!(k, ResponseCache::key(&json!({"a": 1}), "cell/1/2"), "the attempt is part of the key");
        assert!(c.get(&k).is_none());
        let r = ChatResponse { text: "Yes".into(), logprobs: None, finish_reason: None, usage: Default::default(), faults: vec![] };
        c.put(&k, "m", &r).unwrap();
        assert_eq!(c.get(&k).unwrap().text, "Yes");
        assert_eq!(c.stats().entries, 1);
        std::fs::write(c.path(&k), "garbage").unwrap();
        assert!(c.get(&k).is_none(), "a damaged entry is a miss");
        assert_eq!(c.clear().unwrap(), 1);
        assert_eq!(c.stats(), CacheStats::default());
    }
}
