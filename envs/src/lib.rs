//! Environments for precritic.
//!
//! # What it owns
//! - [`sim`]: the embedded GUI simulator — the default environment, in-process, needing no VM,
//!   emulator, GPU or API key. It is also the only environment with privileged step labels and an
//!   expert policy, which the `oracle` critic, the `scripted` agent and the online critic metrics use.
//! - [`osworld`]: OSWorld's in-VM server driven over HTTP (screenshots, pyautogui actions, the
//!   accessibility tree, setup), with a Python sidecar for evaluation; OSWorld's result layout;
//!   a loopback fleet of its VM servers for load tests ([`osworld::loopback`]).
//! - [`androidworld`]: AndroidWorld's FastAPI server (its Docker image) over HTTP; a loopback
//!   fleet of its servers for load tests ([`androidworld::loopback`]).
//! - [`pool`]: pools of servers for parallel runs; [`remote`]: their HTTP plumbing;
//!   [`loopback`]: what the loopback fleets share.
//!
//! # What it must not do
//! - Let privileged information into observations: screenshots and element lists show only what a
//!   user would see; expert hints and labels go through their own trait methods.
//! - Depend on agents or critics.
//! - Port OSWorld's or AndroidWorld's evaluators: scoring stays in their own Python code (the
//!   OSWorld sidecar, AndroidWorld's server).
//!
//! # Feature flags
//! None yet.

pub mod androidworld;
pub mod loopback;
pub mod osworld;
pub mod pool;
pub mod preflight;
pub mod remote;
pub mod sim;

/// Render a stored scene of `kind` to PNG bytes, if this crate knows the kind.
pub fn render_scene(kind: &str, scene_json: &[u8]) -> Option<Result<Vec<u8>, String>> {
    scene_renderer(kind).map(|(_, render)| render(scene_json))
}

/// The bundled DejaVu Sans (regular), for whoever draws text outside the simulator (the report's
/// plots); its licence is in `envs/assets/DejaVu-LICENSE.txt`.
pub fn font() -> &'static [u8] {
    sim::render::REGULAR
}

/// The run-directory hook of the environment `name` (a spec's name: `osworld`, `androidworld`):
/// what it adds to a finished run directory, whether the run just ended or is re-reported
/// without its servers.
pub fn run_extras(name: &str) -> Option<harness::RunExtras> {
    match name {
        "osworld" => Some(osworld::write_run_extras),
        "androidworld" => Some(androidworld::write_run_extras),
        _ => None,
    }
}

/// The renderer of scenes of `kind` (with the kind's static name), for restoring screenshots
/// from a run directory (`harness::rundir::RunDir::load_screenshot`).
pub fn scene_renderer(kind: &str) -> Option<(&'static str, harness::observation::SceneRenderer)> {
    (kind == sim::SCENE_KIND).then_some((sim::SCENE_KIND, sim::render_scene_png as harness::observation::SceneRenderer))
}
