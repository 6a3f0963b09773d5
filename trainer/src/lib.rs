//! Critic training: the data flywheel and the two-stage recipe of OS-Oracle (§3–§4).
//!
//! # What it owns
//! - [`synth`]: **synthesis** of critic training data from trajectory datasets and precritic
//!   runs — positives, and the four negative types of the paper: OF (type before click, repeated
//!   clicks, boundary scrolls), IESR (injected error states where only Back is right), MTT
//!   (actions after completion, premature terminate), IEL (wrong elements) — annotated with
//!   rationales (a template, or a model: [`synth::model_annotator`]), optionally filtered by a
//!   critic ([`synth::critic_filter`]) and given detected elements ([`synth::elements`]'s
//!   OmniParser client), written as an OS-Critic Bench corpus plus LLaMA-Factory and ms-swift SFT
//!   files.
//! - [`flywheel`]: **filtering** agent runs with a critic's verdicts (recorded online or replayed)
//!   into the agent's SFT conversations and preference pairs ([`flywheel::agent_data`]), with a
//!   quality report against step labels, and task generation by a model. The conversations come
//!   from the agents' own prompt builders, passed in by the binary.
//! - [`reward`]: the **CP-GRPO reward** (accuracy, format, consistency; α = 0.9, β = 0.05,
//!   γ = 0.05), its tie judges, the reward server and its load benchmark — the one implementation
//!   the engines' plug-ins and native training use.
//! - [`engines`]: **engine exports** of a synthesized corpus (EasyR1, verl, LLaMA-Factory,
//!   ms-swift) with the paper's recipe and the reward plug-ins of `python/precritic_plugins/`.
//! - [`sft_tokens`]: SFT samples as token ids and labels, exactly as LLaMA-Factory's `qwen2_vl`
//!   template makes them.
//! - [`native`]: **native training** in candle — LoRA SFT and CP-GRPO for runs that fit one
//!   machine, on the local critic's model, adapters (PEFT format) and batched generation.
//! - [`recipe`]: the recipe on the embedded default (the tiny base, the default data and held-out
//!   bench, the baselines the trained critics are scored against).
//! - [`progress`]: the one progress interface of the crate's long stages.
//!
//! # What it must not do
//! - Reimplement the verdict parser, the prompt builder or the local model: it reuses `critics`
//!   (the one sideways edge of the crate graph, see docs/ARCHITECTURE.md).
//! - Run an environment or build components from specs: synthesis reads recorded trajectories
//!   only, and what the recipe needs of a simulator run or a critic spec it borrows from the
//!   binary through [`recipe::RecipeHost`] (simulator validation of samples lives in `envs`).
//! - Own an async runtime: the components that call models or serve HTTP take the caller's
//!   runtime handle.

pub mod engines;
pub mod flywheel;
pub mod native;
pub mod pipeline;
pub mod progress;
pub mod recipe;
pub mod reward;
pub mod sft_tokens;
pub mod synth;
