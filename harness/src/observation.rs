//! What an agent and a critic see: the platform, the screenshot, the optional UI-element list.

use std::fmt;
use std::sync::{Arc, Mutex, OnceLock};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::action::ActionSpace;
use crate::geometry::{Rect, Size};
use crate::prepared_image::{hex, ImageData, ImagePolicy};
// Where it always was for callers; it lives below this module, beside the hash it computes for
// prepared images.
pub use crate::prepared_image::hex_sha256;

/// The three platforms of OS-Critic Bench and the paper's online experiments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Platform {
    /// Phones (AndroidWorld, AndroidControl, GUI-Odyssey); the `mobile_use` action space.
    Mobile,
    /// Desktops (OSWorld, AgentNet); `computer_use`.
    Desktop,
    /// Web browsers (Mind2Web, ScaleCUA-Web); `computer_use` with the desktop prompt.
    Web,
}

impl Platform {
    /// All platforms, in report order.
    pub const ALL: [Platform; 3] = [Platform::Mobile, Platform::Desktop, Platform::Web];

    /// The action space agents use on this platform.
    pub fn action_space(self) -> ActionSpace {
        match self {
            Platform::Mobile => ActionSpace::MobileUse,
            Platform::Desktop | Platform::Web => ActionSpace::ComputerUse,
        }
    }

    /// Lower-case name (`mobile`, `desktop`, `web`), as OS-Critic Bench's `domain` field.
    pub fn as_str(self) -> &'static str {
        match self {
            Platform::Mobile => "mobile",
            Platform::Desktop => "desktop",
            Platform::Web => "web",
        }
    }
}

impl fmt::Display for Platform {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Platform {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "mobile" => Ok(Platform::Mobile),
            "desktop" => Ok(Platform::Desktop),
            "web" => Ok(Platform::Web),
            other => Err(format!("unknown platform {other:?} (mobile, desktop, web)")),
        }
    }
}

/// Renders a scene description to PNG bytes. A plain function pointer keeps `harness` free of any
/// renderer's dependencies: the environment that made the scene supplies it.
pub type SceneRenderer = fn(&[u8]) -> Result<Vec<u8>, String>;

/// A screenshot: its size, its content id and its pixels, possibly rendered on first use.
///
/// The id is a SHA-256 over the content: over the PNG bytes for captured screenshots, and over a
/// versioned scene description for rendered ones (the simulator renders deterministically, so equal
/// scenes give equal pixels). Run directories store screenshots under their id.
///
/// Clones share the pixels and the images prepared from them for model calls
/// ([`Screenshot::prepared`]), so the agent, the critic and every attempt of a step (and the
/// history of later steps) prepare each screenshot once per image policy.
#[derive(Clone)]
pub struct Screenshot {
    id: Arc<str>,
    /// The id is the SHA-256 of the PNG bytes (a captured screenshot under its own id).
    id_hashes_png: bool,
    size: Size,
    data: Arc<Shared>,
}

struct Shared {
    content: ScreenshotData,
    /// Images prepared for model calls, one per policy, each with whether it was asked for since
    /// the last [`Screenshot::drop_unused_prepared`].
    prepared: Mutex<Vec<Prepared>>,
}

struct Prepared {
    policy: ImagePolicy,
    image: ImageData,
    used: bool,
}

enum ScreenshotData {
    /// Shared with the images prepared from it that send the bytes as they are.
    Png(Arc<[u8]>),
    /// The pixels were let go: the screenshot left the history window every component reads.
    Released,
    /// The PNG is in a file (the run directory's copy), read again on each use: a history
    /// screenshot the agent still reads costs no memory between its uses.
    Stored(std::path::PathBuf),
    Scene {
        kind: &'static str,
        scene: Vec<u8>,
        render: SceneRenderer,
        png: OnceLock<Result<Arc<[u8]>, String>>,
    },
}

fn shared(content: ScreenshotData) -> Arc<Shared> {
    Arc::new(Shared { content, prepared: Mutex::new(Vec::new()) })
}

impl fmt::Debug for Screenshot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Screenshot").field("id", &self.id).field("size", &self.size).finish_non_exhaustive()
    }
}

impl Screenshot {
    /// A screenshot from PNG bytes (what real environments return).
    pub fn from_png(png: Vec<u8>, size: Size) -> Self {
        let id = hex_sha256(&png);
        Screenshot { id: id.into(), id_hashes_png: true, size, data: shared(ScreenshotData::Png(png.into())) }
    }

    /// A screenshot described by a scene that `render` turns into a PNG when someone needs pixels.
    /// `kind` names the scene format (and its version) so a run directory can be rendered later.
    pub fn from_scene(kind: &'static str, scene: Vec<u8>, size: Size, render: SceneRenderer) -> Self {
        let mut h = Sha256::new();
        h.update(kind.as_bytes());
        h.update([0]);
        h.update(&scene);
        let id = hex(&h.finalize());
        Screenshot { id: id.into(), id_hashes_png: false, size, data: shared(ScreenshotData::Scene { kind, scene, render, png: OnceLock::new() }) }
    }

    /// The same screenshot under the id it was recorded with. For screenshots read back from a
    /// run directory, whose stored bytes (a re-serialised scene, say) need not hash to the id the
    /// journal refers to.
    pub fn with_recorded_id(mut self, id: &str) -> Self {
        self.id_hashes_png = self.id_hashes_png && *self.id == *id;
        self.id = id.into();
        self
    }

    /// The content id (64 hex digits).
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Width and height in pixels.
    pub fn size(&self) -> Size {
        self.size
    }

    /// The same id and size without the pixels (or anything prepared from them), for history
    /// entries older than any component reads: an episode's memory stays bounded however long it
    /// runs.
    pub fn released(&self) -> Screenshot {
        Screenshot { id: self.id.clone(), id_hashes_png: self.id_hashes_png, size: self.size, data: shared(ScreenshotData::Released) }
    }

    /// The same screenshot reading its PNG from `path` (where it was stored, byte for byte) on
    /// each use instead of holding it, with the images prepared from it that do not carry those
    /// bytes (a resized JPEG stays prepared; the PNG as it came is read again when sent). For
    /// history screenshots between their uses; a screenshot without its own PNG bytes under their
    /// hash (a scene, a released one, one under a recorded id) stays as it is.
    pub fn stored_at(&self, path: std::path::PathBuf) -> Screenshot {
        if !matches!(self.data.content, ScreenshotData::Png(_)) || !self.id_hashes_png {
            return self.clone();
        }
        let memo = self.data.prepared.lock().unwrap_or_else(|p| p.into_inner());
        let kept =
            memo.iter().filter(|p| !self.carries_own_bytes(&p.image)).map(|p| Prepared { policy: p.policy, image: p.image.clone(), used: p.used }).collect();
        let data = Arc::new(Shared { content: ScreenshotData::Stored(path), prepared: Mutex::new(kept) });
        Screenshot { id: self.id.clone(), id_hashes_png: self.id_hashes_png, size: self.size, data }
    }

    /// True for a [`Screenshot::stored_at`] one.
    pub fn is_stored(&self) -> bool {
        matches!(self.data.content, ScreenshotData::Stored(_))
    }

    /// `image` is this screenshot's PNG as it came (sent unchanged).
    fn carries_own_bytes(&self, image: &ImageData) -> bool {
        // Mime and size first: a prepared JPEG's hash is not computed to find it is not the PNG.
        self.id_hashes_png && image.mime == "image/png" && image.size == self.size && image.sha256() == &*self.id
    }

    /// True for a [`Screenshot::released`] one.
    pub fn is_released(&self) -> bool {
        matches!(self.data.content, ScreenshotData::Released)
    }

    /// The PNG bytes, rendering the scene on first call (or reading a stored screenshot's file),
    /// shared: an image that sends the bytes as they are holds these, not a copy.
    pub fn png(&self) -> Result<Arc<[u8]>, String> {
        match &self.data.content {
            ScreenshotData::Png(b) => Ok(b.clone()),
            ScreenshotData::Released => {
                Err(format!("screenshot {} was released from memory: it is older than the history screenshots the agent and critic said they read", self.id))
            }
            ScreenshotData::Stored(path) => std::fs::read(path).map(Arc::from).map_err(|e| format!("screenshot {}: reading {}: {e}", self.id, path.display())),
            ScreenshotData::Scene { scene, render, png, .. } => match png.get_or_init(|| render(scene).map(Arc::from)) {
                Ok(b) => Ok(b.clone()),
                Err(e) => Err(e.clone()),
            },
        }
    }

    /// Hex SHA-256 of [`Screenshot::png`]: the id itself for a captured screenshot.
    pub fn png_sha256(&self) -> Result<String, String> {
        if self.id_hashes_png {
            return Ok(self.id.to_string());
        }
        self.png().map(|b| hex_sha256(&b))
    }

    /// True when the pixels exist already (captured, or rendered earlier).
    pub fn is_rendered(&self) -> bool {
        match &self.data.content {
            ScreenshotData::Png(_) | ScreenshotData::Stored(_) => true,
            ScreenshotData::Released => false,
            ScreenshotData::Scene { png, .. } => matches!(png.get(), Some(Ok(_))),
        }
    }

    /// The scene kind and description, for screenshots that were described rather than captured.
    pub fn scene(&self) -> Option<(&'static str, &[u8])> {
        match &self.data.content {
            ScreenshotData::Png(_) | ScreenshotData::Released | ScreenshotData::Stored(_) => None,
            ScreenshotData::Scene { kind, scene, .. } => Some((kind, scene)),
        }
    }

    /// This screenshot prepared under `policy`, made by `prepare` from the PNG bytes on the first
    /// call for that policy and shared by every clone afterwards. The lock is held while preparing,
    /// so concurrent callers wait for the one preparation instead of repeating it.
    pub fn prepared<E>(&self, policy: ImagePolicy, prepare: impl FnOnce(&[u8]) -> Result<ImageData, E>) -> Result<ImageData, E>
    where
        E: From<String>,
    {
        let mut memo = self.data.prepared.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(hit) = memo.iter_mut().find(|p| p.policy == policy) {
            hit.used = true;
            return Ok(hit.image.clone());
        }
        let image = prepare(&self.png().map_err(E::from)?)?;
        // A stored screenshot's own bytes are read again next time rather than held.
        if !(self.is_stored() && self.carries_own_bytes(&image)) {
            memo.push(Prepared { policy, image: image.clone(), used: true });
        }
        Ok(image)
    }

    /// Let go of the prepared images nobody asked for since the last call (and start counting
    /// afresh). The loop calls it on its history screenshots once a step: what the agent reads
    /// every step stays, the critic's preparation of a screen it judged (critics read no history)
    /// goes. Asking again later prepares again.
    pub fn drop_unused_prepared(&self) {
        let mut memo = self.data.prepared.lock().unwrap_or_else(|p| p.into_inner());
        memo.retain(|p| p.used);
        for p in memo.iter_mut() {
            p.used = false;
        }
    }

    /// How many prepared images this screenshot holds.
    pub fn prepared_count(&self) -> usize {
        self.data.prepared.lock().unwrap_or_else(|p| p.into_inner()).len()
    }

    /// A reference for journals and reports.
    pub fn reference(&self) -> ScreenshotRef {
        ScreenshotRef { id: self.id.to_string(), width: self.size.width, height: self.size.height }
    }
}

/// A stored reference to a screenshot: its content id and size.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ScreenshotRef {
    /// Content id (see [`Screenshot::id`]).
    pub id: String,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

/// Which ways a scroll container can still move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ScrollState {
    /// Content above the viewport (scrolling up would move).
    pub can_scroll_up: bool,
    /// Content below the viewport (scrolling down would move).
    pub can_scroll_down: bool,
}

/// One element of the UI tree, flattened, as accessibility trees expose it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UiElement {
    /// Stable identifier within the screen.
    pub id: String,
    /// Role (`button`, `text_field`, `switch`, `list_item`, `dialog`, ...).
    pub role: String,
    /// Visible text or accessible label.
    #[serde(default)]
    pub text: String,
    /// Bounds on screen, in screenshot pixels (already clipped to what is visible).
    pub bounds: Rect,
    /// Reacts to a click or tap.
    #[serde(default)]
    pub clickable: bool,
    /// Accepts typed text.
    #[serde(default)]
    pub editable: bool,
    /// Has the keyboard focus.
    #[serde(default)]
    pub focused: bool,
    /// Enabled (a disabled control ignores input).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// For checkable controls (switches, checkboxes, radio buttons): whether checked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checked: Option<bool>,
    /// A scroll container.
    #[serde(default)]
    pub scrollable: bool,
    /// For scroll containers: which ways they can move.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scroll: Option<ScrollState>,
    /// A modal surface: while present, input outside its bounds is ignored.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub modal: bool,
}

fn yes() -> bool {
    true
}

impl UiElement {
    /// An element of a detector's or an OCR pass's list (no accessibility state): enabled, not
    /// editable, focused, checked, scrollable or modal.
    pub fn detected(id: impl Into<String>, role: impl Into<String>, text: impl Into<String>, bounds: Rect, clickable: bool) -> Self {
        UiElement {
            id: id.into(),
            role: role.into(),
            text: text.into(),
            bounds,
            clickable,
            editable: false,
            focused: false,
            enabled: true,
            checked: None,
            scrollable: false,
            scroll: None,
            modal: false,
        }
    }

    /// True when the element takes pointer input: enabled and clickable or editable.
    pub fn is_interactive(&self) -> bool {
        self.enabled && (self.clickable || self.editable)
    }
}

/// Everything the agent and the critic get to see at a step.
#[derive(Debug, Clone)]
pub struct Observation {
    /// Which platform (and so which action space and prompt).
    pub platform: Platform,
    /// The task instruction as the user wrote it.
    pub instruction: String,
    /// The current screenshot.
    pub screenshot: Screenshot,
    /// The UI-element list, where the environment exposes one.
    pub elements: Option<Vec<UiElement>>,
}

impl Observation {
    /// The screen size.
    pub fn size(&self) -> Size {
        self.screenshot.size()
    }

    /// The topmost modal element, if a dialog is open.
    pub fn modal(&self) -> Option<&UiElement> {
        self.elements.as_ref()?.iter().rev().find(|e| e.modal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake_render(scene: &[u8]) -> Result<Vec<u8>, String> {
        if scene == b"bad" {
            Err("cannot render".into())
        } else {
            Ok(scene.to_vec())
        }
    }

    #[test]
    fn scene_screenshots_render_lazily_and_hash_by_content() {
        let a = Screenshot::from_scene("test-v1", b"abc".to_vec(), Size::new(2, 2), fake_render);
        let b = Screenshot::from_scene("test-v1", b"abc".to_vec(), Size::new(2, 2), fake_render);
        let c = Screenshot::from_scene("test-v2", b"abc".to_vec(), Size::new(2, 2), fake_render);
        assert_eq!(a.id(), b.id());
        assert_ne!(a.id(), c.id());
        assert!(!a.is_rendered());
        assert_eq!(&*a.png().unwrap(), b"abc");
        assert!(a.is_rendered());
        let bad = Screenshot::from_scene("test-v1", b"bad".to_vec(), Size::new(2, 2), fake_render);
        assert!(bad.png().is_err());
        assert!(!bad.is_rendered());
    }

    #[test]
    fn png_screenshots_hash_their_bytes() {
        let s = Screenshot::from_png(b"png".to_vec(), Size::new(1, 1));
        assert_eq!(s.id(), hex_sha256(b"png"));
        assert_eq!(s.id().len(), 64);
    }

    #[test]
    fn a_stored_screenshot_reads_its_file_on_each_use_and_keeps_only_images_made_from_it() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("shot.png");
        std::fs::write(&path, b"png").unwrap();
        let shot = Screenshot::from_png(b"png".to_vec(), Size::new(1, 1));
        let own = |png: &[u8]| Ok::<_, String>(ImageData::new("image/png", Arc::from(png), hex_sha256(png), Size::new(1, 1)));
        let small = |_: &[u8]| Ok::<_, String>(ImageData::new("image/jpeg", Arc::from(&b"jpg"[..]), hex_sha256(b"jpg"), Size::new(1, 1)));
        shot.prepared(ImagePolicy::NATIVE_PNG, own).unwrap();
        shot.prepared(ImagePolicy::OS_ORACLE_API, small).unwrap();
        assert_eq!(shot.prepared_count(), 2);

        let stored = shot.stored_at(path.clone());
        assert!(stored.is_stored() && stored.is_rendered() && !shot.is_stored());
        assert_eq!((stored.id(), stored.size(), stored.png_sha256().unwrap()), (shot.id(), shot.size(), shot.id().to_string()));
        assert_eq!(stored.prepared_count(), 1, "the resized image stays, the PNG as it came is read again");
        assert_eq!(&*stored.prepared(ImagePolicy::OS_ORACLE_API, |_| Err("prepared again".to_string())).unwrap().bytes, b"jpg");
        assert_eq!(&*stored.prepared(ImagePolicy::NATIVE_PNG, own).unwrap().bytes, b"png");
        assert_eq!(stored.prepared_count(), 1, "its own bytes are not held after a use");
        // Read from the file, not from memory: another file content shows, a missing file errors.
        std::fs::write(&path, b"other").unwrap();
        assert_eq!(&*stored.png().unwrap(), b"other");
        std::fs::remove_file(&path).unwrap();
        let e = stored.png().unwrap_err();
        assert!(e.contains(shot.id()) && e.contains("shot.png"), "{e}");

        // Nothing of its own to read back: a scene, a released one, one under a recorded id.
        let scene = Screenshot::from_scene("test-v1", b"abc".to_vec(), Size::new(2, 2), fake_render);
        let renamed = Screenshot::from_png(b"png".to_vec(), Size::new(1, 1)).with_recorded_id(&"0".repeat(64));
        for s in [scene, shot.released(), renamed] {
            assert!(!s.stored_at(path.clone()).is_stored());
        }
    }
}
