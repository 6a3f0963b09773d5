//! The subcommands: each turns its flags into a validated plan, then does the work.

pub(crate) mod bench;
pub(crate) mod completions;
pub(crate) mod env;
pub(crate) mod fleet;
pub(crate) mod flywheel;
pub(crate) mod inspect;
pub(crate) mod merge;
pub(crate) mod perf;
pub(crate) mod reward;
pub(crate) mod run;
pub(crate) mod synth;
pub(crate) mod train;

use std::collections::BTreeSet;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use harness::rundir::RunDir;
use harness::{Platform, TaskInfo};

use crate::cli::RealEnvArgs;
use crate::cli::{Cli, Command};
use crate::registry;
use clap::Args;
use std::path::PathBuf;

// ---- flags ----

#[derive(Debug, Args)]
pub(crate) struct ReportArgs {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Print JSON instead of the Markdown summary.
    #[arg(long)]
    pub json: bool,
    /// Write the HTML viewer (viewer/index.html) with every screenshot it shows rendered.
    #[arg(long)]
    pub html: bool,
    /// Serve the run directory and its viewer on a loopback port (screenshots render on request).
    #[arg(long)]
    pub serve: bool,
    /// Port for --serve (0 picks a free one).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Address for --serve (loopback by default; `0.0.0.0` for every interface).
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: std::net::IpAddr,
    /// A host name --serve answers to besides its address (repeatable): what others type in the
    /// browser to reach it. Requests for any other name are refused (DNS rebinding).
    #[arg(long, value_name = "NAME")]
    pub allow_host: Vec<String>,
}

#[derive(Debug, Args)]
pub(crate) struct TasksArgs {
    /// Environment spec.
    #[arg(long, default_value = "sim")]
    pub env: String,
    #[command(flatten)]
    pub real: RealEnvArgs,
    /// Only tasks of these platforms.
    #[arg(long)]
    pub platform: Option<String>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct RenderArgs {
    /// The run directory.
    pub run_dir: PathBuf,
}

pub(crate) fn dispatch(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Run(args) => run::run(*args, cli.quiet),
        Command::Synth(args) => synth::synth(args, cli.quiet),
        Command::Flywheel(args) => flywheel::flywheel(args, cli.quiet),
        Command::Reward(args) => reward::reward(args, cli.quiet),
        Command::Train(args) => train::train(args, cli.quiet),
        Command::Report(args) => report(args),
        Command::Merge(args) => merge::merge(args),
        Command::Tasks(args) => tasks(args),
        Command::Components => components(),
        Command::Render(args) => render(args, cli.quiet),
        Command::Perf(args) => perf::perf(args),
        Command::Bench(args) => bench::bench(args, cli.quiet),
        Command::Replay(args) => bench::replay(args, cli.quiet),
        Command::Inspect(args) => inspect::inspect(args),
        Command::Cache(args) => inspect::cache(args),
        Command::Env(args) => env::env(args),
        Command::Completions(args) => completions::completions(args),
        Command::Man(args) => completions::man(args),
    }
}

/// A new directory under `parent` named by the current time (`runs/20261216-134200`), with a
/// `-2`, `-3`... suffix when one of that second exists.
pub(crate) fn timestamped_dir(parent: &str) -> std::path::PathBuf {
    let stamp = chrono::Utc::now().format("%Y%m%d-%H%M%S").to_string();
    let base = std::path::Path::new(parent).join(&stamp);
    if !base.exists() {
        return base;
    }
    (2..).map(|n| std::path::Path::new(parent).join(format!("{stamp}-{n}"))).find(|p| !p.exists()).unwrap_or(base)
}

/// Parse `--seeds`: a count, a list, or a range.
pub(crate) fn parse_seeds(s: &str) -> Result<Vec<u64>> {
    let s = s.trim();
    let num = |x: &str| x.trim().parse::<u64>().with_context(|| format!("--seeds: {x:?} is not a non-negative integer"));
    let seeds: Vec<u64> = if let Some((a, b)) = s.split_once("..=") {
        (num(a)?..=num(b)?).collect()
    } else if let Some((a, b)) = s.split_once("..") {
        (num(a)?..num(b)?).collect()
    } else if s.contains(',') {
        s.split(',').filter(|x| !x.trim().is_empty()).map(num).collect::<Result<_>>()?
    } else {
        (0..num(s)?).collect()
    };
    if seeds.is_empty() {
        bail!("--seeds {s:?} selects no seed");
    }
    let unique: BTreeSet<u64> = seeds.iter().copied().collect();
    if unique.len() != seeds.len() {
        bail!("--seeds {s:?} lists a seed twice");
    }
    Ok(seeds)
}

pub(crate) fn parse_platforms(s: Option<&str>) -> Result<Option<Vec<Platform>>> {
    let Some(s) = s else { return Ok(None) };
    let list: Vec<Platform> = s.split(',').map(|p| p.trim().parse::<Platform>().map_err(anyhow::Error::msg)).collect::<Result<_>>()?;
    Ok(Some(list))
}

/// `*` matches any run of characters; everything else matches itself.
fn glob_match(pattern: &str, text: &str) -> bool {
    fn m(p: &[u8], t: &[u8]) -> bool {
        match p.first() {
            None => t.is_empty(),
            Some(b'*') => (0..=t.len()).any(|i| m(&p[1..], &t[i..])),
            Some(c) => t.first() == Some(c) && m(&p[1..], &t[1..]),
        }
    }
    m(pattern.as_bytes(), text.as_bytes())
}

/// Select tasks by `--tasks` and `--platform`, in the environment's order.
pub(crate) fn select_tasks(all: Vec<TaskInfo>, selector: &str, platform: Option<&str>) -> Result<Vec<TaskInfo>> {
    let platforms = parse_platforms(platform)?;
    let patterns: Vec<&str> = selector.split(',').map(str::trim).filter(|p| !p.is_empty()).collect();
    if patterns.is_empty() {
        bail!("--tasks is empty; use `all` or task ids (see `precritic tasks`)");
    }
    for p in &patterns {
        if *p != "all" && !all.iter().any(|t| glob_match(p, &t.id)) {
            let near: Vec<&str> = all.iter().map(|t| t.id.as_str()).filter(|id| id.split('.').next() == p.split('.').next()).take(6).collect();
            bail!(
                "--tasks: no task matches `{p}`{}; see `precritic tasks` for the list",
                if near.is_empty() { String::new() } else { format!(" (tasks of that app: {})", near.join(", ")) }
            );
        }
    }
    let picked: Vec<TaskInfo> = all
        .into_iter()
        .filter(|t| patterns.iter().any(|p| *p == "all" || glob_match(p, &t.id)))
        .filter(|t| platforms.as_ref().is_none_or(|ps| ps.contains(&t.platform)))
        .collect();
    if picked.is_empty() {
        bail!("--tasks {selector:?} with --platform {:?} selects no task", platform.unwrap_or("any"));
    }
    Ok(picked)
}

fn report(args: ReportArgs) -> Result<ExitCode> {
    let (dir, manifest) = RunDir::open(&args.run_dir)?;
    let report = harness::report::load(&dir, &manifest)?;
    harness::report::write(&dir, &report)?;
    let viewer = write_viewer(&dir, &manifest, &report, args.html || args.serve)?;
    let extras = env::write_extras(&dir, &manifest, &report)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", harness::report::render_markdown(&report));
        println!("Written: {0}/report.md, {0}/report.csv, {0}/report.json, {1}", dir.root().display(), viewer.index.display());
        if viewer.rendered_now > 0 {
            println!("rendered {} screenshots for the viewer", viewer.rendered_now);
        }
        for line in &extras {
            println!("{line}");
        }
    }
    if args.serve {
        let dir = std::sync::Arc::new(dir);
        let runtime = crate::runtime::get()?;
        let addr = std::net::SocketAddr::new(args.bind, args.port);
        runtime.block_on(harness::viewer::serve::serve(dir, envs::scene_renderer, addr, args.allow_host.clone(), |bound| {
            eprintln!("serving the viewer at http://{bound}/viewer/index.html (Ctrl-C to stop)");
        }))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Write the HTML viewer; with `render`, render every screenshot it shows (simulator scenes).
pub(crate) fn write_viewer(
    dir: &RunDir,
    manifest: &harness::rundir::Manifest,
    report: &harness::report::Report,
    render: bool,
) -> Result<harness::viewer::ViewerSummary> {
    let opts = harness::viewer::ViewerOptions { font: envs::font(), renderers: envs::scene_renderer, render_missing: render };
    Ok(harness::viewer::write(dir, manifest, report, &opts)?)
}

fn tasks(args: TasksArgs) -> Result<ExitCode> {
    let env = registry::environment(&args.env, &args.real)?.provider;
    let tasks = select_tasks(env.tasks(), "all", args.platform.as_deref())?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&tasks)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{:<28} {:<8} {:<9} {:>6}  instruction template", "task", "platform", "app", "budget");
    for t in &tasks {
        println!("{:<28} {:<8} {:<9} {:>6}  {}", t.id, t.platform, t.app, t.max_steps.map(|m| m.to_string()).unwrap_or_default(), t.title);
    }
    println!("\n{} tasks", tasks.len());
    Ok(ExitCode::SUCCESS)
}

fn components() -> Result<ExitCode> {
    println!("Environments (--env):");
    for (n, d) in registry::ENVIRONMENTS {
        println!("  {n:<12} {d}");
    }
    println!("\nAgents (--agent):");
    for (n, d) in agents::NAMES {
        println!("  {n:<12} {d}");
    }
    println!("\nCritics (--critics):");
    for (n, d) in critics::NAMES {
        println!("  {n:<12} {d}");
    }
    println!("\nOutcome critics (--outcome-critic; screenshots=K on any):");
    for (n, d) in critics::outcome::NAMES {
        println!("  {n:<12} {d}");
    }
    Ok(ExitCode::SUCCESS)
}

fn render(args: RenderArgs, quiet: bool) -> Result<ExitCode> {
    let (dir, _) = RunDir::open(&args.run_dir)?;
    let ids = dir.unrendered_scenes()?;
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(ids.len() as u64),
        if quiet { indicatif::ProgressDrawTarget::hidden() } else { indicatif::ProgressDrawTarget::stderr() },
    );
    let mut failed = 0;
    for id in &ids {
        let scene = dir.load_scene(id)?;
        let bytes = serde_json::to_vec(&scene.scene)?;
        match envs::render_scene(&scene.kind, &bytes) {
            Some(Ok(png)) => dir.write_atomic(&dir.image_path(id), &png)?,
            Some(Err(e)) => {
                failed += 1;
                tracing::error!(scene = %id, "cannot render: {e}");
            }
            None => {
                failed += 1;
                tracing::error!(scene = %id, kind = %scene.kind, "no renderer for this scene kind");
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!("rendered {} screenshots into {}/images ({} failed)", ids.len() - failed, dir.root().display(), failed);
    Ok(if failed == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_forms() {
        assert_eq!(parse_seeds("3").unwrap(), vec![0, 1, 2]);
        assert_eq!(parse_seeds("4,1").unwrap(), vec![4, 1]);
        assert_eq!(parse_seeds("2..4").unwrap(), vec![2, 3]);
        assert_eq!(parse_seeds("2..=4").unwrap(), vec![2, 3, 4]);
        assert!(parse_seeds("0").is_err());
        assert!(parse_seeds("x").is_err());
        assert!(parse_seeds("1,1").is_err());
    }

    #[test]
    fn globs() {
        assert!(glob_match("contacts.*", "contacts.add"));
        assert!(glob_match("*.add", "contacts.add"));
        assert!(glob_match("*", "x"));
        assert!(!glob_match("contacts.*", "clock.timer"));
        assert!(glob_match("a*c*e", "abcde"));
    }
}
