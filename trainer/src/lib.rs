//! Critic training: the data flywheel and the two-stage recipe of OS-Oracle (§3–§4).
//!
//! # What it owns
//! - [`synth`]: **synthesis** of critic training data from trajectory datasets and precritic
//!   runs — positives, and the four negative types of the paper: OF (type before click, repeated
//!   clicks, boundary scrolls), IESR (injected error states where only Back is right), MTT
//!   (actions after completion, premature terminate), IEL (wrong elements) — annotated with
//!   rationales and written as an OS-Critic Bench corpus plus LLaMA-Factory and ms-swift SFT files.
//!
//! - [`flywheel`]: **filtering** agent runs with a critic's verdicts (recorded online or replayed)
//!   into the agent's SFT conversations and preference pairs, with a quality report against step
//!   labels. The conversations come from the agents' own prompt builders, passed in by the binary.
//!
//! # What it will own
//! - **Training**: SFT, then CP-GRPO (accuracy, format and consistency rewards, α = 0.9, β = 0.05,
//!   γ = 0.05), natively for small runs and as exports (LLaMA-Factory, EasyR1, verl) for 7B runs.
//!
//! # What it must not do
//! - Reimplement the verdict parser, the prompt builder or the local model: it reuses `critics`
//!   (the one sideways edge of the crate graph, see docs/ARCHITECTURE.md).
//! - Run an environment: synthesis reads recorded trajectories only (simulator validation of its
//!   samples lives in the binary, which may wire both).

pub mod export;
pub mod flywheel;
pub mod reward;
pub mod sft;
pub mod synth;
