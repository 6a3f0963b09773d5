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
//! - [`reward`]: the **CP-GRPO reward** (accuracy, format, consistency; α = 0.9, β = 0.05,
//!   γ = 0.05), the one implementation the reward server and (later) native training use.
//! - [`export`]: **engine exports** of a synthesized corpus (EasyR1, verl, LLaMA-Factory, ms-swift)
//!   with the paper's recipe and the reward plug-ins of `plugins/`.
//! - [`sft`]: SFT samples as token ids and labels, exactly as LLaMA-Factory's `qwen2_vl` template
//!   makes them.
//! - [`native`]: **native training** in candle — LoRA SFT and CP-GRPO for runs that fit one
//!   machine, on the local critic's model, adapters (PEFT format) and batched generation.
//!
//! # What it must not do
//! - Reimplement the verdict parser, the prompt builder or the local model: it reuses `critics`
//!   (the one sideways edge of the crate graph, see docs/ARCHITECTURE.md).
//! - Run an environment: synthesis reads recorded trajectories only (simulator validation of its
//!   samples lives in the binary, which may wire both).
//! - Serve HTTP or call models: the reward server, the tie judge's model calls and task
//!   generation live in the binary, on the model client and `harness::http`.

pub mod export;
pub mod flywheel;
pub mod native;
pub mod reward;
pub mod sft;
pub mod synth;
