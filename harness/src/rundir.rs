//! The run directory: manifest, journal, content-addressed screenshots and element lists.
//!
//! ```text
//! <run-dir>/manifest.json        what ran: settings, components, tasks, seeds, every invocation
//! <run-dir>/journal.jsonl        every event, append-only (see journal.rs)
//! <run-dir>/images/<id>.png      screenshots that exist as pixels, by content id
//! <run-dir>/scenes/<id>.json     screenshots described as scenes (rendered on demand)
//! <run-dir>/elements/<id>.json   UI-element lists, by content id
//! <run-dir>/report.{md,csv,json} the report, a pure function of the files above
//! ```
//! Every file except the journal is written to a temporary name and renamed, so a crash never
//! leaves a half-written file under its final name. The manifest and reports are also synced
//! first; screenshots and element lists are not (they are many, and a killed process loses none of
//! them — only a power cut can drop the newest few, and the journal stays intact).

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::component::{ComponentInfo, TaskInfo};
use crate::episode::LoopConfig;
use crate::error::Error;
use crate::observation::{hex_sha256, Screenshot, ScreenshotRef, UiElement};

/// Finds the renderer of a scene kind (`envs::scene_renderer`): the kind's static name and the
/// function. `harness` has no renderers of its own.
pub type SceneRenderers = fn(&str) -> Option<(&'static str, crate::observation::SceneRenderer)>;

/// `format` of every manifest.
pub const MANIFEST_FORMAT: &str = "precritic-run";
/// Manifest version this code writes and reads.
pub const MANIFEST_VERSION: u32 = 1;

/// Settings every cell of a run shares; a run directory refuses a command whose settings differ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSettings {
    /// The environment spec.
    pub environment: String,
    /// The loop settings.
    #[serde(rename = "loop")]
    pub loop_config: LoopConfig,
    /// The shard of the plan this directory runs (`run --shard I/N`); `None` for a whole run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<crate::shard::Shard>,
}

/// One command that wrote into the run directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Invocation {
    /// When it started (RFC 3339).
    pub time: String,
    /// The command line (API keys never appear in it: they come from the environment).
    pub command: Vec<String>,
    /// precritic's version.
    pub precritic_version: String,
    /// The git revision precritic was built from (`-dirty` when the tree had changes).
    pub git_revision: String,
    /// Cells the command planned.
    pub cells_planned: usize,
    /// Of those, cells already done and skipped.
    pub cells_skipped: usize,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// [`MANIFEST_VERSION`].
    pub format_version: u32,
    /// When the run directory was created.
    pub created: String,
    /// Shared settings.
    pub settings: RunSettings,
    /// The environment.
    pub environment: ComponentInfo,
    /// Every task any invocation planned, in first-seen order.
    pub tasks: Vec<TaskInfo>,
    /// Every seed any invocation planned.
    pub seeds: Vec<u64>,
    /// Every agent any invocation planned.
    pub agents: Vec<ComponentInfo>,
    /// Every critic any invocation planned.
    pub critics: Vec<ComponentInfo>,
    /// Every command that wrote here, oldest first.
    pub invocations: Vec<Invocation>,
}

impl Manifest {
    /// Merge another plan's components into this manifest (union, first-seen order kept).
    pub fn merge_plan(&mut self, tasks: &[TaskInfo], seeds: &[u64], agents: &[ComponentInfo], critics: &[ComponentInfo]) {
        for t in tasks {
            if !self.tasks.iter().any(|x| x.id == t.id) {
                self.tasks.push(t.clone());
            }
        }
        for s in seeds {
            if !self.seeds.contains(s) {
                self.seeds.push(*s);
            }
        }
        for a in agents {
            if !self.agents.iter().any(|x| x.spec == a.spec) {
                self.agents.push(a.clone());
            }
        }
        for c in critics {
            if !self.critics.iter().any(|x| x.spec == c.spec) {
                self.critics.push(c.clone());
            }
        }
    }

    /// The stored description of the critic with `spec`.
    pub fn critic(&self, spec: &str) -> Option<&ComponentInfo> {
        self.critics.iter().find(|c| c.spec == spec)
    }

    /// The stored description of the agent with `spec`.
    pub fn agent(&self, spec: &str) -> Option<&ComponentInfo> {
        self.agents.iter().find(|c| c.spec == spec)
    }

    /// The stored task with `id`.
    pub fn task(&self, id: &str) -> Option<&TaskInfo> {
        self.tasks.iter().find(|t| t.id == id)
    }
}

/// A run directory on disk.
#[derive(Debug)]
pub struct RunDir {
    root: PathBuf,
    known_blobs: Mutex<HashSet<String>>,
    sync: std::sync::atomic::AtomicBool,
}

/// A screenshot saved as a scene description.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SceneFile {
    /// The scene format (the renderer to use).
    pub kind: String,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The scene itself.
    pub scene: serde_json::Value,
}

impl RunDir {
    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `manifest.json`.
    pub fn manifest_path(&self) -> PathBuf {
        self.root.join("manifest.json")
    }

    /// `journal.jsonl`.
    pub fn journal_path(&self) -> PathBuf {
        self.root.join("journal.jsonl")
    }

    /// Where a screenshot's PNG lives (whether or not it exists yet).
    pub fn image_path(&self, id: &str) -> PathBuf {
        self.root.join("images").join(format!("{id}.png"))
    }

    /// Where a screenshot's scene lives.
    pub fn scene_path(&self, id: &str) -> PathBuf {
        self.root.join("scenes").join(format!("{id}.json"))
    }

    /// Where an element list lives.
    pub fn elements_path(&self, id: &str) -> PathBuf {
        self.root.join("elements").join(format!("{id}.json"))
    }

    /// Open an existing run directory and read its manifest.
    pub fn open(path: &Path) -> Result<(RunDir, Manifest), Error> {
        if !path.is_dir() {
            return Err(Error::RunDir {
                path: path.to_path_buf(),
                message: if path.exists() { "not a directory".into() } else { "no such run directory".into() },
            });
        }
        let dir = RunDir::at(path);
        let manifest = dir.read_manifest()?;
        Ok((dir, manifest))
    }

    /// Open the run directory at `path` for a new invocation, creating it with `fresh` as its
    /// manifest when it does not exist. An existing directory must be a precritic run with the same
    /// settings; its manifest is returned as found.
    pub fn open_or_create(path: &Path, fresh: &Manifest) -> Result<(RunDir, Manifest), Error> {
        if path.exists() {
            if !path.is_dir() {
                return Err(Error::RunDir { path: path.to_path_buf(), message: "exists and is not a directory".into() });
            }
            let dir = RunDir::at(path);
            if !dir.manifest_path().exists() {
                let empty = std::fs::read_dir(path).map_err(|e| Error::io(path, e))?.next().is_none();
                if !empty {
                    return Err(Error::RunDir {
                        path: path.to_path_buf(),
                        message: "not a precritic run directory (no manifest.json, and not empty); choose another --run-dir".into(),
                    });
                }
            } else {
                let manifest = dir.read_manifest()?;
                // A run keeps the seed scheme it was made with (older runs resume with theirs).
                let mut wanted = fresh.settings.clone();
                wanted.loop_config.seed_scheme = manifest.settings.loop_config.seed_scheme;
                if manifest.settings != wanted {
                    return Err(Error::RunDir {
                        path: path.to_path_buf(),
                        message: format!(
                            "was made with different settings ({}); resume it with the same settings or use another --run-dir",
                            describe_settings_difference(&manifest.settings, &fresh.settings)
                        ),
                    });
                }
                return Ok((dir, manifest));
            }
        }
        std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))?;
        let dir = RunDir::at(path);
        dir.write_manifest(fresh)?;
        Ok((dir, fresh.clone()))
    }

    fn at(path: &Path) -> RunDir {
        RunDir { root: path.to_path_buf(), known_blobs: Mutex::new(HashSet::new()), sync: std::sync::atomic::AtomicBool::new(true) }
    }

    fn read_manifest(&self) -> Result<Manifest, Error> {
        let p = self.manifest_path();
        let text = std::fs::read_to_string(&p)
            .map_err(|e| Error::RunDir { path: self.root.clone(), message: format!("cannot read manifest.json ({e}); is this a precritic run directory?") })?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| Error::Format { path: p.clone(), field: "(file)".into(), message: format!("not JSON: {e}") })?;
        match value.get("format").and_then(serde_json::Value::as_str) {
            Some(MANIFEST_FORMAT) => {}
            other => {
                return Err(Error::Format {
                    path: p,
                    field: "format".into(),
                    message: format!("is {other:?}, expected {MANIFEST_FORMAT:?}: not a precritic run directory"),
                })
            }
        }
        match value.get("format_version").and_then(serde_json::Value::as_u64) {
            Some(v) if v == u64::from(MANIFEST_VERSION) => {}
            other => {
                return Err(Error::Format {
                    path: p,
                    field: "format_version".into(),
                    message: format!("is {other:?}; this precritic reads version {MANIFEST_VERSION}"),
                })
            }
        }
        serde_json::from_value(value).map_err(|e| Error::Format { path: p, field: "(manifest)".into(), message: e.to_string() })
    }

    /// Whether files are synced to disk before they are renamed into place (on by default; off
    /// only to measure what durability costs).
    pub fn set_sync(&self, sync: bool) {
        self.sync.store(sync, Ordering::Relaxed);
    }

    /// Replace the manifest atomically.
    pub fn write_manifest(&self, manifest: &Manifest) -> Result<(), Error> {
        let bytes = serde_json::to_vec_pretty(manifest).map_err(|e| Error::Serialize(e.to_string()))?;
        self.write_atomic(&self.manifest_path(), &bytes)
    }

    /// Write `bytes` to `path` through a synced temporary file and a rename.
    pub fn write_atomic(&self, path: &Path, bytes: &[u8]) -> Result<(), Error> {
        self.write_renamed(path, bytes, self.sync.load(Ordering::Relaxed))
    }

    fn write_renamed(&self, path: &Path, bytes: &[u8], sync: bool) -> Result<(), Error> {
        write_file_atomic(path, bytes, sync)
    }

    fn first_time(&self, key: &str, path: &Path) -> Result<bool, Error> {
        let mut known = self.known_blobs.lock().map_err(|_| Error::Poisoned("blob store"))?;
        if known.contains(key) {
            return Ok(false);
        }
        known.insert(key.to_string());
        Ok(!path.exists())
    }

    /// Store a screenshot under its id: pixels if it has them (or `render` asks for them), its
    /// scene otherwise. Writing the same id twice is a no-op.
    pub fn store_screenshot(&self, shot: &Screenshot, render: bool) -> Result<(), Error> {
        crate::cpu_stages::measure(crate::cpu_stages::Stage::ScreenshotStorage, || self.store_screenshot_now(shot, render))
    }

    fn store_screenshot_now(&self, shot: &Screenshot, render: bool) -> Result<(), Error> {
        let id = shot.id();
        match shot.scene() {
            Some((kind, scene)) if !render && !shot.is_rendered() => {
                let path = self.scene_path(id);
                if self.first_time(&format!("scene:{id}"), &path)? {
                    let scene: serde_json::Value =
                        serde_json::from_slice(scene).map_err(|e| Error::Serialize(format!("scene of kind {kind} is not JSON: {e}")))?;
                    let file = SceneFile { kind: kind.to_string(), width: shot.size().width, height: shot.size().height, scene };
                    let bytes = serde_json::to_vec(&file).map_err(|e| Error::Serialize(e.to_string()))?;
                    self.write_renamed(&path, &bytes, false)?;
                }
            }
            _ => {
                let path = self.image_path(id);
                if self.first_time(&format!("image:{id}"), &path)? {
                    let png = shot.png().map_err(|e| Error::Serialize(format!("rendering screenshot {id}: {e}")))?;
                    self.write_renamed(&path, &png, false)?;
                }
            }
        }
        Ok(())
    }

    /// `shot` reading its PNG from this directory's copy ([`Screenshot::stored_at`]), when
    /// [`RunDir::store_screenshot`] stored its pixels here (not only its scene).
    pub fn stored_copy(&self, shot: &Screenshot) -> Option<Screenshot> {
        if shot.scene().is_some() {
            return None;
        }
        let path = self.image_path(shot.id());
        path.is_file().then(|| shot.stored_at(path))
    }

    /// Store an element list and return its content id.
    pub fn store_elements(&self, elements: &[UiElement]) -> Result<String, Error> {
        let bytes = serde_json::to_vec(elements).map_err(|e| Error::Serialize(e.to_string()))?;
        let id = hex_sha256(&bytes);
        let path = self.elements_path(&id);
        if self.first_time(&format!("elements:{id}"), &path)? {
            self.write_renamed(&path, &bytes, false)?;
        }
        Ok(id)
    }

    /// Read a stored element list.
    pub fn load_elements(&self, id: &str) -> Result<Vec<UiElement>, Error> {
        let p = self.elements_path(id);
        let bytes = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
        serde_json::from_slice(&bytes).map_err(|e| Error::Format { path: p, field: "(elements)".into(), message: e.to_string() })
    }

    /// Read a stored scene.
    pub fn load_scene(&self, id: &str) -> Result<SceneFile, Error> {
        let p = self.scene_path(id);
        let bytes = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
        serde_json::from_slice(&bytes).map_err(|e| Error::Format { path: p, field: "(scene)".into(), message: e.to_string() })
    }

    /// The screenshot `r` refers to, as recorded: its PNG when stored, else its scene (rendered on
    /// first use by the renderer `renderers` finds for its kind). It keeps the recorded id.
    pub fn load_screenshot(&self, r: &ScreenshotRef, renderers: SceneRenderers) -> Result<Screenshot, Error> {
        let size = crate::geometry::Size::new(r.width, r.height);
        let png_path = self.image_path(&r.id);
        if png_path.exists() {
            let png = std::fs::read(&png_path).map_err(|e| Error::io(&png_path, e))?;
            return Ok(Screenshot::from_png(png, size).with_recorded_id(&r.id));
        }
        let scene_path = self.scene_path(&r.id);
        if !scene_path.exists() {
            return Err(Error::RunDir { path: self.root.clone(), message: format!("screenshot {} is neither in images/ nor in scenes/", r.id) });
        }
        let scene = self.load_scene(&r.id)?;
        let (kind, render) = renderers(&scene.kind).ok_or_else(|| Error::Format {
            path: scene_path.clone(),
            field: "kind".into(),
            message: format!("no renderer for scene kind {:?} in this build", scene.kind),
        })?;
        let bytes = serde_json::to_vec(&scene.scene).map_err(|e| Error::Serialize(e.to_string()))?;
        Ok(Screenshot::from_scene(kind, bytes, size, render).with_recorded_id(&r.id))
    }

    /// Ids of every stored scene whose PNG does not exist yet.
    pub fn unrendered_scenes(&self) -> Result<Vec<String>, Error> {
        let dir = self.root.join("scenes");
        if !dir.exists() {
            return Ok(vec![]);
        }
        let mut ids = vec![];
        for entry in std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))? {
            let entry = entry.map_err(|e| Error::io(&dir, e))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(id) = name.strip_suffix(".json") {
                if !self.image_path(id).exists() {
                    ids.push(id.to_string());
                }
            }
        }
        ids.sort();
        Ok(ids)
    }
}

fn describe_settings_difference(old: &RunSettings, new: &RunSettings) -> String {
    let mut diffs = vec![];
    if old.environment != new.environment {
        diffs.push(format!("environment {} here, {} now", old.environment, new.environment));
    }
    let (a, b) = (&old.loop_config, &new.loop_config);
    if a.max_steps != b.max_steps {
        diffs.push(format!("max steps {:?} here, {:?} now", a.max_steps, b.max_steps));
    }
    if a.max_attempts != b.max_attempts {
        diffs.push(format!("max attempts {} here, {} now", a.max_attempts, b.max_attempts));
    }
    if a.all_rejected != b.all_rejected {
        diffs.push(format!("all-rejected policy {:?} here, {:?} now", a.all_rejected, b.all_rejected));
    }
    if a.unparseable_verdict != b.unparseable_verdict {
        diffs.push(format!("unparseable-verdict policy {:?} here, {:?} now", a.unparseable_verdict, b.unparseable_verdict));
    }
    if a.on_critic_error != b.on_critic_error {
        diffs.push(format!("critic-error policy {:?} here, {:?} now", a.on_critic_error, b.on_critic_error));
    }
    if a.sleep_after_action_ms != b.sleep_after_action_ms {
        diffs.push(format!("sleep after action {} ms here, {} ms now", a.sleep_after_action_ms, b.sleep_after_action_ms));
    }
    if old.shard != new.shard {
        let show = |s: &Option<crate::shard::Shard>| s.map_or("no shard (a whole run)".to_string(), |s| format!("shard {s}"));
        diffs.push(format!("{} here, {} now", show(&old.shard), show(&new.shard)));
    }
    if diffs.is_empty() {
        "settings differ".into()
    } else {
        diffs.join("; ")
    }
}

/// Write `bytes` to `path` through a temporary file beside it and a rename, so a reader (or a
/// crash) sees the old file or the new one, never half of one; with `sync`, the data is on disk
/// before the rename.
pub fn write_file_atomic(path: &Path, bytes: &[u8], sync: bool) -> Result<(), Error> {
    use std::io::Write;
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp.{}.{n}", std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    f.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
    if sync {
        f.sync_data().map_err(|e| Error::io(&tmp, e))?;
    }
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
