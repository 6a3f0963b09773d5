//! `precritic inspect` (resize, parse, prompt) and `precritic cache` (stats, clear): the
//! debugging commands for model backends.

use std::process::ExitCode;

use anyhow::{Context, Result};
use harness::geometry::{smart_resize, CoordinateSpace, ResizeParams, Size};
use harness::model::{Part, ResponseCache};
use harness::{Action, CriticContext, Environment, Platform, Spec};
use serde_json::json;

use crate::registry;
use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;

// ---- flags ----

#[derive(Debug, Args)]
pub(crate) struct InspectArgs {
    #[command(subcommand)]
    pub command: InspectCommand,
}

/// Model output formats `inspect parse` reads.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ParseFormat {
    /// UI-TARS `Thought: / Action:` responses.
    #[value(name = "ui-tars")]
    UiTars,
    /// Qwen2.5-VL `<tool_call>` answers.
    #[value(name = "qwen2.5-vl")]
    Qwen,
}

#[derive(Debug, Subcommand)]
pub(crate) enum InspectCommand {
    /// What smart_resize makes of a size (defaults: OS-Oracle's critic bounds).
    Resize {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// Multiple both sides must have.
        #[arg(long, default_value_t = 28)]
        factor: u32,
        /// Lower bound on the area.
        #[arg(long)]
        min_pixels: Option<u64>,
        /// Upper bound on the area.
        #[arg(long)]
        max_pixels: Option<u64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Parse a model's output into the unified action and its screen-pixel target.
    Parse {
        /// The output format.
        #[arg(long, value_enum)]
        format: ParseFormat,
        /// Screen width in pixels.
        #[arg(long)]
        width: u32,
        /// Screen height in pixels.
        #[arg(long)]
        height: u32,
        /// Platform (mobile, desktop, web).
        #[arg(long, default_value = "desktop")]
        platform: String,
        /// The model's output.
        text: String,
    },
    /// Print the exact messages a critic would send on a simulator task's first screen.
    Prompt {
        /// Critic spec (e.g. `os-oracle:http://localhost:8000/v1`).
        #[arg(long)]
        critic: String,
        /// Simulator task id.
        #[arg(long, default_value = "contacts.add")]
        task: String,
        /// Seed of the variation.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The action to judge (tool-call JSON, screen pixels); default: the expert's.
        #[arg(long)]
        action: Option<String>,
        /// Model endpoints (default ./precritic.toml).
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

#[derive(Debug, Args)]
pub(crate) struct CacheArgs {
    /// Cache directory (default: $PRECRITIC_CACHE_DIR, else ~/.cache/precritic/responses).
    #[arg(long, global = true)]
    pub dir: Option<PathBuf>,
    #[command(subcommand)]
    pub command: CacheCommand,
}

#[derive(Debug, Subcommand)]
pub(crate) enum CacheCommand {
    /// How many responses are cached, and how much space they take.
    Stats {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Delete every cached response.
    Clear,
}

pub(crate) fn inspect(args: InspectArgs) -> Result<ExitCode> {
    match args.command {
        InspectCommand::Resize { width, height, factor, min_pixels, max_pixels, json } => {
            let params = ResizeParams {
                factor,
                min_pixels: min_pixels.unwrap_or(ResizeParams::OS_ORACLE.min_pixels),
                max_pixels: max_pixels.unwrap_or(ResizeParams::OS_ORACLE.max_pixels),
            };
            let out = smart_resize(Size::new(width, height), params).map_err(anyhow::Error::msg)?;
            if json {
                println!("{}", json!({"input": [width, height], "params": params, "resized": [out.width, out.height]}));
            } else {
                println!(
                    "{width}x{height} -> {}x{} (factor {}, min_pixels {}, max_pixels {})",
                    out.width, out.height, params.factor, params.min_pixels, params.max_pixels
                );
            }
        }
        InspectCommand::Parse { format, width, height, platform, text } => {
            let screen = Size::new(width, height);
            let platform: Platform = platform.parse().map_err(anyhow::Error::msg)?;
            let (action, sent) = match format {
                ParseFormat::UiTars => {
                    let (a, _) = agents::uitars::parse_action(&text, platform, screen, screen).map_err(anyhow::Error::msg)?;
                    (a, smart_resize(screen, agents::uitars::RESIZE).map_err(anyhow::Error::msg)?)
                }
                ParseFormat::Qwen => {
                    let sent = smart_resize(screen, ResizeParams::QWEN_DEFAULT).map_err(anyhow::Error::msg)?;
                    (agents::function_call::parse_answer(&text, platform.action_space(), sent, screen).map_err(anyhow::Error::msg)?, sent)
                }
            };
            let model = action.to_space(screen, CoordinateSpace::Resized { size: sent });
            println!(
                "{}",
                serde_json::to_string_pretty(&json!({
                    "action": action,
                    "screen_target": action.point().map(|p| [p.x, p.y]),
                    "model_image": [sent.width, sent.height],
                    "action_in_model_pixels": model,
                }))?
            );
        }
        InspectCommand::Prompt { critic, task, seed, action, config } => {
            let backends = registry::backends(config.as_deref(), true)?;
            let critic = registry::critic(&Spec::parse(&critic)?, &backends)?;
            let info = envs::sim::tasks().into_iter().find(|t| t.id == task).with_context(|| format!("no simulator task {task:?} (see `precritic tasks`)"))?;
            let rt = crate::runtime::get()?;
            let (obs, expert) = rt.block_on(async {
                let mut env = envs::sim::SimEnvironment::default();
                let obs = env.reset(&info, seed).await?;
                Ok::<_, harness::ComponentError>((obs, env.expert_action()))
            })?;
            let action = match action {
                Some(a) => Action::parse(&a)?,
                None => expert.context("the simulator has no expert action here")?,
            };
            let ctx = CriticContext { task: &info, observation: &obs, history: &[], step: 1, attempt: 1, seed: 0, label: None, recorded: None };
            let proposal = harness::Proposal::parsed(action.to_json_string(), action);
            let Some(messages) = critic.prompt(&ctx, &proposal) else {
                println!("`{}` sends no prompt (it is not a model critic).", critic.info().spec);
                return Ok(ExitCode::SUCCESS);
            };
            for m in messages? {
                println!("===== {:?}", m.role);
                for part in &m.content {
                    match part {
                        Part::Text(t) => println!("{t}"),
                        Part::Image(i) => println!("[image {} {}x{}, {} bytes, sha256 {}]", i.mime, i.size.width, i.size.height, i.bytes.len(), i.sha256()),
                    }
                }
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn cache(args: CacheArgs) -> Result<ExitCode> {
    let cache = ResponseCache::new(args.dir.clone().unwrap_or_else(ResponseCache::default_dir));
    match args.command {
        CacheCommand::Stats { json } => {
            let s = cache.stats();
            if json {
                println!("{}", json!({"dir": cache.dir(), "entries": s.entries, "bytes": s.bytes}));
            } else {
                println!("{}: {} cached responses, {:.1} MB", cache.dir().display(), s.entries, s.bytes as f64 / 1e6);
            }
        }
        CacheCommand::Clear => {
            if !cache.dir().exists() {
                println!("{}: nothing cached", cache.dir().display());
            } else {
                let n = cache.clear().with_context(|| format!("clearing {}", cache.dir().display()))?;
                println!("{}: removed {n} cached responses", cache.dir().display());
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
