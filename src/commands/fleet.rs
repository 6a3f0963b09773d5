//! `precritic perf fleet`: one coordinator driving N concurrent OSWorld or AndroidWorld episodes
//! (UI-TARS-1.5 as the agent, an OS-Oracle endpoint as the critic) against loopback servers that
//! speak the real wire formats — `envs::osworld::loopback` for the VMs (1920x1080 PNGs),
//! `envs::androidworld::loopback` for the phones (1080x2400 frames as nested pixel lists),
//! `harness::model::loopback` for the models — run in a child process (`perf fleet-serve`) so
//! that their CPU is not the coordinator's. The measuring is `harness::fleet`'s; this file wires
//! and prints.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{ExitCode, Stdio};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use harness::fleet::{bytes_under, sample_process, summarise, FleetRow, StepProbe};
use harness::journal::Durability;
use harness::model::loopback::{LoopbackModels, AGENT_MODEL, CRITIC_MODEL};
use harness::rundir::{Manifest, RunDir, RunSettings, MANIFEST_FORMAT, MANIFEST_VERSION};
use harness::runner::{execute, RunPlan};
use harness::{EnvironmentProvider, LoopConfig};
use serde::Serialize;

use crate::registry;

/// Which environment's servers the loopback fleet stands in for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum FleetEnv {
    /// OSWorld's VM server: 1920x1080 desktop PNGs.
    Osworld,
    /// AndroidWorld's server: 1080x2400 phone frames as nested pixel lists (~35 MB of JSON each).
    Androidworld,
}

impl FleetEnv {
    fn name(self) -> &'static str {
        match self {
            FleetEnv::Osworld => "osworld",
            FleetEnv::Androidworld => "androidworld",
        }
    }

    fn screen(self) -> (u32, u32) {
        match self {
            FleetEnv::Osworld => DESKTOP_SCREEN,
            FleetEnv::Androidworld => PHONE_SCREEN,
        }
    }
}

#[derive(Debug, Args)]
pub(crate) struct FleetArgs {
    /// The environment whose servers the loopback fleet speaks for.
    #[arg(long, value_enum, default_value = "osworld")]
    pub env: FleetEnv,
    /// Concurrency levels, comma-separated (one loopback VM or phone per episode).
    #[arg(long, default_value = "64,256,1024")]
    pub concurrent: String,
    /// Seconds each level runs; steps/s, CPU and memory are read over its last two thirds.
    #[arg(long, default_value_t = 90.0)]
    pub seconds: f64,
    /// Multiply every injected latency by this (0.01 makes a quick check of the plumbing).
    #[arg(long, default_value_t = 1.0)]
    pub latency_scale: f64,
    /// Seconds per agent answer (mean; ±30 % uniform).
    #[arg(long, default_value_t = 3.0)]
    pub agent_latency: f64,
    /// Seconds per critic answer.
    #[arg(long, default_value_t = 6.0)]
    pub critic_latency: f64,
    /// Seconds per executed action (`POST /execute`, `POST /execute_action`).
    #[arg(long, default_value_t = 1.0)]
    pub action_latency: f64,
    /// Seconds per screenshot (one in 50 is five times slower).
    #[arg(long, default_value_t = 0.3)]
    pub screenshot_latency: f64,
    /// Seconds of the settle wait after each action (`--sleep-after-action`; OSWorld's by default).
    #[arg(long, default_value_t = 5.0)]
    pub settle: f64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub(crate) struct ServeArgs {
    #[arg(long, value_enum)]
    pub env: FleetEnv,
    /// Task instances the loopback AndroidWorld suite lists.
    #[arg(long, default_value_t = 1)]
    pub tasks: u32,
    #[arg(long)]
    pub agent_latency: f64,
    #[arg(long)]
    pub critic_latency: f64,
    #[arg(long)]
    pub action_latency: f64,
    #[arg(long)]
    pub screenshot_latency: f64,
}

const DESKTOP_SCREEN: (u32, u32) = (1920, 1080);
const PHONE_SCREEN: (u32, u32) = (1080, 2400);
const SLOW_EVERY: u64 = 50;
const SLOW_FACTOR: f64 = 5.0;

/// The child: both loopback servers on one port until its stdin closes (the parent ended).
pub(crate) fn serve(args: ServeArgs) -> Result<ExitCode> {
    let secs = |s: f64| Duration::try_from_secs_f64(s).context("latencies must be non-negative seconds");
    let screen = args.env.screen();
    let models = LoopbackModels { agent_latency: secs(args.agent_latency)?, critic_latency: secs(args.critic_latency)?, jitter: 0.3, screen };
    let latencies = envs::loopback::Latencies {
        screenshot: secs(args.screenshot_latency)?,
        execute: secs(args.action_latency)?,
        slow_screenshot_every: SLOW_EVERY,
        slow_factor: SLOW_FACTOR,
        ..Default::default()
    };
    let env_router = match args.env {
        FleetEnv::Osworld => {
            let vms = envs::osworld::loopback::LoopbackVms { screen, latencies, ..Default::default() };
            envs::osworld::loopback::router(vms).0
        }
        FleetEnv::Androidworld => {
            let phones = envs::androidworld::loopback::LoopbackPhones { screen, tasks: args.tasks.max(1), latencies, ..Default::default() };
            envs::androidworld::loopback::router(phones).0
        }
    };
    let router = harness::model::loopback::router(models).merge(env_router);
    let policy = harness::http::ServePolicy {
        max_body_bytes: harness::model::loopback::MAX_REQUEST_BYTES,
        request_timeout: Duration::from_secs(600),
        max_concurrency: 16_384,
        ..Default::default()
    };
    let runtime = crate::runtime::get()?;
    runtime.block_on(async {
        let stdin_closed = async {
            let _ = tokio::task::spawn_blocking(|| {
                let mut sink = Vec::new();
                let _ = std::io::stdin().read_to_end(&mut sink);
            })
            .await;
        };
        let ready = |addr: std::net::SocketAddr| {
            println!("http://{addr}");
            let _ = std::io::stdout().flush();
        };
        harness::http::serve(router, &policy, "127.0.0.1:0".parse().expect("a literal address"), ready, stdin_closed).await
    })?;
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Serialize)]
struct FleetReport {
    env: &'static str,
    latency_scale: f64,
    seconds: f64,
    /// Over every level, as the loopback fleet counted them.
    screenshots_served: u64,
    actions_executed: u64,
    rows: Vec<FleetRow>,
}

pub(crate) fn fleet(args: FleetArgs) -> Result<ExitCode> {
    let levels: Vec<usize> = args
        .concurrent
        .split(',')
        .map(|s| s.trim().parse::<usize>().ok().filter(|n| *n > 0).with_context(|| format!("--concurrent: {s:?} is not a positive count")))
        .collect::<Result<_>>()?;
    if !(args.seconds >= 3.0 && args.seconds <= 3600.0) {
        bail!("--seconds must be between 3 and 3600");
    }
    if !(args.latency_scale > 0.0 && args.latency_scale <= 10.0) {
        bail!("--latency-scale must be in (0, 10]");
    }
    let scale = args.latency_scale;
    let scaled = |s: f64| s * scale;
    let most = levels.iter().copied().max().unwrap_or(1);
    let mut child = std::process::Command::new(std::env::current_exe().context("finding precritic's own binary")?)
        .args(["perf", "fleet-serve", "--env", args.env.name(), "--tasks", &most.to_string(), "--agent-latency"])
        .arg(scaled(args.agent_latency).to_string())
        .arg("--critic-latency")
        .arg(scaled(args.critic_latency).to_string())
        .arg("--action-latency")
        .arg(scaled(args.action_latency).to_string())
        .arg("--screenshot-latency")
        .arg(scaled(args.screenshot_latency).to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the loopback servers")?;
    let mut first_line = String::new();
    BufReader::new(child.stdout.take().context("the servers' stdout")?).read_line(&mut first_line).context("reading the servers' address")?;
    let base = first_line.trim().to_string();
    if !base.starts_with("http://") {
        let _ = child.kill();
        bail!("the loopback servers did not start (they said {first_line:?})");
    }
    harness::cpu_stages::set_counting(true);
    let result = run_levels(&args, &levels, &base);
    let stats = crate::runtime::get()?.block_on(envs::loopback::fetch_stats(&base));
    drop(child.stdin.take());
    let _ = child.wait();
    let rows = result?;
    let stats = stats.map_err(|e| anyhow::anyhow!("reading the loopback servers' counts: {}", e.message))?;
    let unknown_routes = stats["unknown_routes"].as_u64().unwrap_or(u64::MAX);
    if unknown_routes > 0 {
        bail!("precritic called {unknown_routes} route(s) the {} server does not have (the loopback fleet counted them)", args.env.name());
    }
    let report = FleetReport {
        env: args.env.name(),
        latency_scale: scale,
        seconds: args.seconds,
        screenshots_served: stats["screenshots"].as_u64().unwrap_or(0),
        actions_executed: stats["executed"].as_u64().unwrap_or(0),
        rows,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    match args.env {
        FleetEnv::Osworld => println!("\nOSWorld episodes, ui-tars-1.5 + os-oracle critic, 1920x1080 PNG screenshots, loopback servers in another process"),
        FleetEnv::Androidworld => println!(
            "\nAndroidWorld episodes, ui-tars-1.5 + os-oracle critic, 1080x2400 frames as nested pixel lists (~35 MB of JSON each), loopback servers in another process"
        ),
    }
    println!(
        "(latencies x{scale}: agent {} s, critic {} s, action {} s, settle {} s, screenshot {} s, 1 in {SLOW_EVERY} x{SLOW_FACTOR})\n",
        args.agent_latency, args.critic_latency, args.action_latency, args.settle, args.screenshot_latency
    );
    println!("| episodes at once | ideal steps/s | steps/s | of ideal | by Little's law | coordinator CPU per step | cores | RSS start → end (peak) | sockets | bytes per step | step p50 / p99 | errored |");
    println!("|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---|---:|");
    for r in &report.rows {
        println!(
            "| {} | {:.2} | {:.2} | {:.1} % | {:.1} % | {:.1} ms | {:.2} | {:.0} → {:.0} ({:.0}) MB | {} | {:.0} | {:.2} / {:.2} s | {} |",
            r.concurrent,
            r.ideal_steps_per_s,
            r.steps_per_s,
            100.0 * r.share_of_ideal,
            100.0 * r.littles_law_share_of_ideal,
            r.cpu_ms_per_step,
            r.cpu_cores,
            r.rss_start_mb,
            r.rss_end_mb,
            r.rss_peak_mb,
            r.sockets_peak,
            r.bytes_per_step,
            r.step_time_p50_s,
            r.step_time_p99_s,
            r.errored
        );
    }
    println!(
        "\n`of ideal` counts the steps in the steady window; `by Little's law` is episodes at once over the mean step's duration there, which does not move with how many waves of episodes that started together the window holds"
    );
    println!("\nRSS (and open sockets) over each run\n");
    for r in &report.rows {
        let points: Vec<String> = r.timeline.iter().map(|p| format!("{:.0} s {:.2} GB ({})", p.at_s, p.rss_mb / 1000.0, p.sockets)).collect();
        println!("- {} episodes: {}", r.concurrent, points.join(", "));
    }
    println!("\nCoordinator CPU per step by stage, ms (thread CPU time; `other` is what no stage counts)\n");
    let stages: Vec<&str> = report.rows.first().map(|r| r.cpu_ms_per_step_by_stage.iter().map(|s| s.stage).collect()).unwrap_or_default();
    println!("| episodes at once | {} |", stages.join(" | "));
    println!("|---:|{}", "---:|".repeat(stages.len()));
    for r in &report.rows {
        let cells: Vec<String> = r.cpu_ms_per_step_by_stage.iter().map(|s| format!("{:.1}", s.ms_per_step)).collect();
        println!("| {} | {} |", r.concurrent, cells.join(" | "));
    }
    Ok(ExitCode::SUCCESS)
}

fn run_levels(args: &FleetArgs, levels: &[usize], base: &str) -> Result<Vec<FleetRow>> {
    let scratch = tempfile::tempdir().context("creating a scratch directory")?;
    let most = levels.iter().copied().max().unwrap_or(1);
    let examples = scratch.path().join("evaluation_examples");
    if args.env == FleetEnv::Osworld {
        write_infeasible_tasks(&examples, most)?;
    }
    let scale = args.latency_scale;
    let step_latency = scale
        * (args.agent_latency
            + args.critic_latency
            + args.action_latency
            + args.settle
            + args.screenshot_latency * (1.0 + (SLOW_FACTOR - 1.0) / SLOW_EVERY as f64));
    let runtime = crate::runtime::get()?;
    let mut rows = Vec::new();
    for &n in levels {
        let provider: Arc<dyn EnvironmentProvider> = match args.env {
            FleetEnv::Osworld => {
                let config = envs::osworld::OsWorldConfig {
                    urls: (0..n).map(|i| format!("{base}/vm/{i}")).collect(),
                    meta: examples.join("test_all.json"),
                    examples: examples.clone(),
                    domains: vec![],
                    settle: Duration::ZERO,
                    accessibility: false,
                    sidecar: None,
                    client_password: "password".into(),
                    wait_seconds: 1.0,
                    retry: envs::remote::RetryPolicy::default(),
                    cache_dir: scratch.path().join("osworld-cache"),
                };
                Arc::new(envs::osworld::OsWorldProvider::new(config).map_err(|e| anyhow::anyhow!("{}", e.message))?)
            }
            FleetEnv::Androidworld => {
                let config = envs::androidworld::AndroidWorldConfig {
                    urls: (0..n).map(|i| format!("{base}/phone/{i}")).collect(),
                    family: "android_world".into(),
                    combinations: 1,
                    seed: 30,
                    metadata: None,
                    retry: envs::remote::RetryPolicy::default(),
                };
                let connected = runtime.block_on(envs::androidworld::AndroidWorldProvider::connect(config));
                Arc::new(connected.map_err(|e| anyhow::anyhow!("{}", e.message))?)
            }
        };
        let tasks: Vec<_> = provider.tasks().into_iter().take(n).collect();
        let backends = registry::backends(None, true)?;
        let agents = registry::agents(&format!("ui-tars-1.5:{base}/v1(model={AGENT_MODEL}, concurrency={n})"), &backends)?;
        let critics = registry::critics(&format!("os-oracle:{base}/v1(model={CRITIC_MODEL}, concurrency={n})"), &backends)?;
        let plan = RunPlan {
            environment: provider.clone(),
            tasks,
            seeds: vec![0],
            agents,
            critics,
            loop_config: LoopConfig { max_steps: Some(100_000), sleep_after_action_ms: (args.settle * scale * 1000.0).round() as u64, ..LoopConfig::default() },
            jobs: n,
            retry_errored: true,
            render_screenshots: false,
            durability: Durability::GroupCommit,
            shard: None,
            limits: harness::limits::RunLimits::default(),
        };
        let run_dir = scratch.path().join(format!("run-{n}"));
        let fresh = Manifest {
            format: MANIFEST_FORMAT.into(),
            format_version: MANIFEST_VERSION,
            created: chrono::Utc::now().to_rfc3339(),
            settings: RunSettings { environment: args.env.name().into(), loop_config: plan.loop_config.clone(), shard: None },
            environment: provider.info(),
            tasks: vec![],
            seeds: vec![],
            agents: vec![],
            critics: vec![],
            invocations: vec![],
        };
        let (dir, manifest) = RunDir::open_or_create(&run_dir, &fresh)?;
        let dir = Arc::new(dir);
        let probe = Arc::new(StepProbe::new());
        let (samples, ended) = runtime.block_on(async {
            let run = tokio::spawn({
                let (probe, dir) = (probe.clone(), dir.clone());
                async move { execute(&plan, dir, manifest, super::run::invocation(), probe).await }
            });
            let mut samples = Vec::new();
            let every = Duration::from_secs_f64((args.seconds / 90.0).clamp(0.1, 1.0));
            while probe.elapsed() < args.seconds {
                if let Some(s) = sample_process(probe.elapsed()) {
                    samples.push(s);
                }
                if run.is_finished() {
                    break;
                }
                tokio::time::sleep(every).await;
            }
            if let Some(s) = sample_process(probe.elapsed()) {
                samples.push(s);
            }
            // The run is bounded by time, not by its plan: cut it off (its tries stay unended).
            run.abort();
            let ended = run.await;
            (samples, ended)
        });
        if let Ok(Err(e)) = ended {
            bail!("the fleet run at {n} episodes failed: {e}");
        }
        let row = summarise(n, step_latency, &probe, &samples, (args.seconds / 3.0, args.seconds), bytes_under(&run_dir));
        tracing::info!(concurrent = n, steps = row.steps, "fleet level done");
        rows.push(row);
    }
    Ok(rows)
}

/// `evaluation_examples/` with `n` infeasible tasks (scored without OSWorld's Python: the agent
/// never answers FAIL here, so they score 0; the benchmark is about throughput).
fn write_infeasible_tasks(root: &std::path::Path, n: usize) -> Result<()> {
    let dir = root.join("examples").join("fleet");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let ids: Vec<String> = (0..n).map(|i| format!("task-{i:05}")).collect();
    for id in &ids {
        let task =
            serde_json::json!({"id": id, "instruction": format!("Open the settings and find option {id}."), "config": [], "evaluator": {"func": "infeasible"}});
        std::fs::write(dir.join(format!("{id}.json")), serde_json::to_vec(&task)?).with_context(|| format!("writing task {id}"))?;
    }
    std::fs::write(root.join("test_all.json"), serde_json::to_vec(&serde_json::json!({ "fleet": ids }))?).context("writing test_all.json")?;
    Ok(())
}
