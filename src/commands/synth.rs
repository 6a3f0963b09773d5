//! `precritic synth`: critic training data from datasets and runs (the pipeline is
//! `trainer::synth`), and `--validate`: the samples of simulator runs checked against the
//! simulator's own labeler.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;
use critics::bench::BadRowPolicy;
use harness::{Action, Environment, TaskInfo};
use serde::Serialize;
use serde_json::Value;
use trainer::synth::annotate::{AnnotationRequest, Annotator, TemplateAnnotator, ANNOTATION_PROMPT};
use trainer::synth::elements::ElementDetector;
use trainer::synth::readers::SourceSpec;
use trainer::synth::transforms::Rates;
use trainer::synth::{synthesize, Models, PositiveFilter, SynthOptions};

use crate::cli::{Cli, Command, OnBadRow, SynthArgs};
use crate::progress::StageBar;

/// `--rates OF=1,IESR=0.5,...` over the defaults.
fn parse_rates(s: &str, iel_per_step: usize) -> Result<Rates> {
    let mut rates = Rates { iel_per_step, ..Rates::default() };
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').with_context(|| format!("--rates: {part:?} is not TYPE=P"))?;
        let p: f64 = v.trim().parse().with_context(|| format!("--rates: {v:?} is not a number"))?;
        match k.trim().to_ascii_uppercase().as_str() {
            "OF" => rates.of = p,
            "IESR" => rates.iesr = p,
            "MTT" => rates.mtt = p,
            "IEL" => rates.iel = p,
            other => bail!("--rates: unknown type {other:?} (OF, IESR, MTT, IEL)"),
        }
    }
    if !(1..=4).contains(&rates.iel_per_step) {
        bail!("--iel-per-step must be 1 to 4 (one per cell of a 2x2 grid)");
    }
    Ok(rates)
}

/// The simulator run `synth` makes when no source is named.
fn default_sim_run(out: &Path, seeds: &str, quiet: bool) -> Result<PathBuf> {
    let dir = out.join("sim-run");
    let dir_text = dir.display().to_string();
    let cli = Cli::try_parse_from(["precritic", "run", "--env", "sim", "--critics", "none", "--seeds", seeds, "--run-dir", dir_text.as_str()])
        .context("building the default simulator run")?;
    let Command::Run(args) = cli.command else { bail!("building the default simulator run") };
    if !quiet {
        eprintln!("no --from: synthesizing from a simulator run ({dir_text}, scripted agent, seeds {seeds})");
    }
    let executed = super::run::execute_run(&args, quiet)?;
    if executed.report.run.errored > 0 {
        bail!("the simulator run in {dir_text} had errored episodes; re-run to retry them");
    }
    Ok(dir)
}

pub(crate) fn synth(args: SynthArgs, quiet: bool) -> Result<ExitCode> {
    let needs_models = args.annotator != "template" || args.positive_filter.is_some();
    let backends = if needs_models { Some(crate::registry::backends(args.models.config.as_deref(), args.models.no_cache)?) } else { None };
    let annotator: Box<dyn Annotator> = match (args.annotator.as_str(), &backends) {
        ("template", _) | (_, None) => Box::new(TemplateAnnotator),
        (spec, Some(b)) => Box::new(ModelAnnotator::new(spec, b)?),
    };
    let filter = match (&args.positive_filter, &backends) {
        (Some(spec), Some(b)) => Some(CriticFilter::new(spec, b)?),
        _ => None,
    };
    let rates = parse_rates(&args.rates, args.iel_per_step)?;
    let out = args.out.clone().unwrap_or_else(|| super::timestamped_dir("synth"));
    let mut sources: Vec<SourceSpec> = args.from.iter().map(|s| SourceSpec::parse(s)).collect::<Result<_, _>>()?;
    if sources.is_empty() {
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        let run = default_sim_run(&out, &args.sim_seeds, quiet)?;
        sources.push(SourceSpec { kind: "run".into(), path: run, params: vec![] });
    }
    let opts = SynthOptions {
        sources,
        out: out.clone(),
        seed: args.seed,
        rates,
        max_per_type: args.max_per_type,
        iesr_radius: args.iesr_radius,
        validation_fraction: args.validation_fraction,
        allow_test_splits: args.allow_test_splits,
        on_bad_row: match args.on_bad_row {
            OnBadRow::Error => BadRowPolicy::Error,
            OnBadRow::Skip => BadRowPolicy::Skip,
        },
        dedup: !args.no_dedup,
        renderers: envs::scene_renderer,
    };
    let bar = StageBar::new(quiet);
    let detector = match &args.elements {
        Some(spec) => Some(OmniParser::new(spec)?),
        None => None,
    };
    let models = Models {
        annotator: annotator.as_ref(),
        positive_filter: filter.as_ref().map(|f| f as &dyn PositiveFilter),
        elements: detector.as_ref().map(|d| d as &dyn ElementDetector),
    };
    let summary = synthesize(&opts, models, &bar);
    bar.finish();
    let summary = summary?;
    let validation = if args.validate { Some(validate(&out)?) } else { None };
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({"out": out, "stats": summary.stats, "seconds": summary.seconds, "validation": validation}))?
        );
    } else {
        print!("{}", trainer::synth::output::render_stats(&summary.stats));
        if let Some(v) = &validation {
            print!("\n{}", render_validation(v));
        }
        println!(
            "\nwritten to {}: mobile/desktop/web.jsonl + images/ (OS-Critic Bench layout), llamafactory_*.jsonl + dataset_info.json, swift_*.jsonl, stats.md",
            out.display()
        );
        let t = &summary.seconds;
        println!(
            "time: measure {:.1} s (loading screenshots {:.1} s, hashing {:.1} s, over threads), synthesize {:.1} s (transforms {:.1} s, images {:.1} s, annotation {:.1} s), write {:.1} s",
            t.measure, t.measure_load, t.measure_hash, t.synthesize, t.synthesize_transforms, t.synthesize_images, t.synthesize_annotation, t.write
        );
        if let Some(spent) = annotator.spent() {
            println!("annotation: {spent}");
        }
        if summary.resumed_trajectories > 0 {
            println!("(resumed: {} trajectories were already done)", summary.resumed_trajectories);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Agreement of one group of samples with the simulator's labeler.
#[derive(Debug, Default, Clone, Serialize)]
pub(crate) struct Agreement {
    /// Samples checked.
    pub samples: usize,
    /// Where the labeler's acceptable/unacceptable equals the sample's label.
    pub agree: usize,
    /// Of the negatives the labeler also rejects, how many it files under the same error type.
    pub same_error_type: usize,
    /// Share agreeing.
    pub rate: f64,
}

/// Per transform and per error type (`positive` for positives).
#[derive(Debug, Default, Clone, Serialize)]
pub(crate) struct Validation {
    pub by_transform: BTreeMap<String, Agreement>,
    pub by_error_type: BTreeMap<String, Agreement>,
    /// Rows without a simulator state to restore (other sources).
    pub not_restorable: usize,
    /// The first disagreements: where, which transform, and what the labeler said.
    pub disagreements: Vec<String>,
}

/// Restore every simulator sample's state (reset the task with its seed, execute the recorded
/// actions) and ask the simulator's labeler about the candidate.
pub(crate) fn validate(out: &Path) -> Result<Validation> {
    let tasks: BTreeMap<String, TaskInfo> = envs::sim::tasks().into_iter().map(|t| (t.id.clone(), t)).collect();
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let mut v = Validation::default();
    for (name, _) in critics::bench::dataset::DOMAIN_FILES {
        let path = out.join(name);
        let Ok(text) = std::fs::read_to_string(&path) else { continue };
        for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let row: Value = serde_json::from_str(line).with_context(|| format!("{}, line {}", path.display(), i + 1))?;
            let Some(restore) = row.get("restore").filter(|r| !r.is_null()) else {
                v.not_restorable += 1;
                continue;
            };
            let at = || format!("{}, line {}", path.display(), i + 1);
            let task_id = restore.get("task").and_then(Value::as_str).with_context(|| format!("{}: restore.task", at()))?;
            let Some(task) = tasks.get(task_id) else {
                v.not_restorable += 1;
                continue;
            };
            let seed = restore.get("seed").and_then(Value::as_u64).with_context(|| format!("{}: restore.seed", at()))?;
            let actions: Vec<Action> = serde_json::from_value(restore.get("actions").cloned().unwrap_or(Value::Array(vec![])))
                .with_context(|| format!("{}: restore.actions", at()))?;
            let candidate: Action =
                serde_json::from_value(restore.get("candidate").cloned().unwrap_or(Value::Null)).with_context(|| format!("{}: restore.candidate", at()))?;
            let label = runtime.block_on(async {
                let mut env = envs::sim::SimEnvironment::default();
                env.reset(task, seed).await?;
                for a in &actions {
                    env.step(a).await?;
                }
                Ok::<_, harness::ComponentError>(env.label(&candidate))
            })?;
            let Some(label) = label else { continue };
            let gold = row.get("pred_label").and_then(Value::as_bool).unwrap_or(false);
            let error = row.get("error_type").and_then(Value::as_str).unwrap_or("positive").to_string();
            let transform = row.get("transform").and_then(Value::as_str).unwrap_or("?").to_string();
            let same_type = !gold && !label.acceptable && label.error.map(|e| e.code()) == Some(error.as_str());
            if label.acceptable != gold && v.disagreements.len() < 50 {
                let verdict = if label.acceptable { "acceptable" } else { "unacceptable" };
                v.disagreements.push(format!("{} ({transform}): the labeler finds it {verdict}: {}", at(), label.reason));
            }
            for a in [v.by_transform.entry(transform).or_default(), v.by_error_type.entry(error).or_default()] {
                a.samples += 1;
                a.agree += usize::from(label.acceptable == gold);
                a.same_error_type += usize::from(same_type);
                a.rate = a.agree as f64 / a.samples as f64;
            }
        }
    }
    Ok(v)
}

fn render_validation(v: &Validation) -> String {
    let mut s = String::from("## Checked against the simulator's labeler\n\n| group | samples | labeler agrees | same error type |\n|---|---:|---:|---:|\n");
    for (title, map) in [("type", &v.by_error_type), ("transform", &v.by_transform)] {
        for (k, a) in map {
            s.push_str(&format!("| {title} {k} | {} | {:.1}% | {} |\n", a.samples, a.rate * 100.0, a.same_error_type));
        }
    }
    if v.not_restorable > 0 {
        s.push_str(&format!("\n{} rows come from sources the simulator cannot restore.\n", v.not_restorable));
    }
    s
}

/// Rationales from a model, through the model client (cache, retries with backoff, bounded
/// concurrency, cost accounting): the prompt is `trainer/src/synth/annotation_prompt.md`, the
/// screenshot goes first as the critic's does.
struct ModelAnnotator {
    spec: String,
    endpoint: harness::model::Endpoint,
    generation: harness::model::Generation,
    client: harness::model::ModelClient,
    runtime: tokio::runtime::Runtime,
    spent: std::sync::Mutex<harness::Usage>,
}

impl ModelAnnotator {
    fn new(spec_text: &str, backends: &harness::model::Backends) -> Result<ModelAnnotator> {
        let spec = harness::Spec::parse(spec_text).map_err(|e| anyhow::anyhow!("--annotator: {e}"))?;
        let Some((_, family, default_model, _, _)) = critics::api::KINDS.iter().find(|k| k.0 == spec.name) else {
            let names: Vec<&str> = critics::api::KINDS.iter().map(|k| k.0).collect();
            bail!("--annotator {spec_text:?}: `template`, or a model: {}", names.join(", "));
        };
        let generation = harness::model::Generation { temperature: Some(0.2), max_tokens: Some(1024), ..Default::default() };
        let (endpoint, generation) =
            harness::model::backends::resolve(&spec, *family, *default_model, &backends.config, harness::model::ImagePolicy::OS_ORACLE_API, generation)
                .map_err(|e| anyhow::anyhow!("--annotator: {e}"))?;
        let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
        Ok(ModelAnnotator { spec: spec_text.to_string(), endpoint, generation, client: backends.client.clone(), runtime, spent: Default::default() })
    }
}

impl Annotator for ModelAnnotator {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn annotate(&self, requests: &[AnnotationRequest]) -> Vec<Result<String, trainer::synth::SynthError>> {
        use harness::model::{ChatMessage, ChatRequest, Part, Role};
        use trainer::synth::SynthError;
        let mut tasks = tokio::task::JoinSet::new();
        for (i, r) in requests.iter().enumerate() {
            let messages = harness::model::image::prepare(&r.image, r.size, self.endpoint.images).map(|image| {
                vec![
                    ChatMessage::text(Role::System, ANNOTATION_PROMPT),
                    ChatMessage { role: Role::User, content: vec![Part::Image(image), Part::Text(r.user_text())] },
                ]
            });
            let (client, endpoint, generation) = (self.client.clone(), self.endpoint.clone(), self.generation.clone());
            tasks.spawn_on(
                async move {
                    let answer = match messages {
                        Err(e) => Err(SynthError::Image { what: "a screenshot to annotate".into(), message: e.to_string() }),
                        Ok(messages) => client
                            .chat(&endpoint, &ChatRequest { messages, generation }, "synth-annotation")
                            .await
                            .map_err(|e| SynthError::Usage(format!("annotation call: {e}"))),
                    };
                    (i, answer)
                },
                self.runtime.handle(),
            );
        }
        let mut out: Vec<Option<Result<String, SynthError>>> = (0..requests.len()).map(|_| None).collect();
        self.runtime.block_on(async {
            while let Some(done) = tasks.join_next().await {
                match done {
                    Ok((i, Ok(response))) => {
                        if let Ok(mut spent) = self.spent.lock() {
                            *spent += response.usage;
                        }
                        out[i] = Some(Ok(response.text));
                    }
                    Ok((i, Err(e))) => out[i] = Some(Err(e)),
                    Err(e) => tracing::error!("an annotation task failed: {e}"),
                }
            }
        });
        out.into_iter().map(|r| r.unwrap_or_else(|| Err(SynthError::Usage("an annotation task failed".into())))).collect()
    }

    fn spent(&self) -> Option<String> {
        let u = self.spent.lock().ok()?;
        Some(format!("{} calls ({} from the cache), {} tokens, ${:.4} by {}", u.calls, u.cached_calls, u.tokens(), u.cost_usd, self.spec))
    }
}

/// The positive filter: a critic judges each positive row as `bench run` would (same context, same
/// prompt), and a Yes keeps it.
struct CriticFilter {
    spec: String,
    critic: std::sync::Arc<dyn harness::Critic>,
    runtime: tokio::runtime::Runtime,
}

impl CriticFilter {
    fn new(spec: &str, backends: &harness::model::Backends) -> Result<CriticFilter> {
        let mut critics = crate::registry::critics(spec, backends)?;
        if critics.len() != 1 {
            bail!("--positive-filter {spec:?}: name one critic");
        }
        let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
        Ok(CriticFilter { spec: spec.to_string(), critic: critics.remove(0), runtime })
    }
}

impl PositiveFilter for CriticFilter {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn accept(&self, out: &Path, rows: &[Value]) -> Vec<Result<bool, trainer::synth::SynthError>> {
        use trainer::synth::SynthError;
        let dims = |img: &str| image::image_dimensions(out.join(img)).map(|(w, h)| harness::Size::new(w, h)).map_err(|e| e.to_string());
        let contexts: Vec<Result<critics::bench::run::RowContext, SynthError>> = rows
            .iter()
            .map(|r| {
                let platform: harness::Platform = r["domain"].as_str().unwrap_or_default().parse().map_err(SynthError::Usage)?;
                let origin = critics::bench::dataset::RowOrigin { file: "samples.jsonl", path: out, line: 0 };
                let row = critics::bench::dataset::parse_row(origin, &r.to_string(), platform, &dims).map_err(|e| SynthError::Usage(e.to_string()))?;
                critics::bench::run::RowContext::new(&row, out).map_err(|e| SynthError::Usage(e.to_string()))
            })
            .collect();
        let info = self.critic.info();
        let mut tasks = tokio::task::JoinSet::new();
        let mut out: Vec<Option<Result<bool, SynthError>>> = (0..rows.len()).map(|_| None).collect();
        for (i, rc) in contexts.into_iter().enumerate() {
            let rc = match rc {
                Ok(rc) => rc,
                Err(e) => {
                    out[i] = Some(Err(e));
                    continue;
                }
            };
            let (critic, info) = (self.critic.clone(), info.clone());
            tasks.spawn_on(
                async move {
                    let ctx = rc.context(&info, harness::rng::derive_seed(&["positive-filter", &rc.recorded.current]));
                    let verdict = critic.judge(&ctx, &rc.proposal).await.map(|c| c.verdict == harness::Verdict::Yes);
                    (i, verdict.map_err(|e| SynthError::Usage(format!("the positive filter's critic: {e}"))))
                },
                self.runtime.handle(),
            );
        }
        self.runtime.block_on(async {
            while let Some(done) = tasks.join_next().await {
                match done {
                    Ok((i, r)) => out[i] = Some(r),
                    Err(e) => tracing::error!("a positive-filter task failed: {e}"),
                }
            }
        });
        out.into_iter().map(|r| r.unwrap_or_else(|| Err(SynthError::Usage("a positive-filter task failed".into())))).collect()
    }
}

/// OmniParser V2's server (`omnitool/omniparserserver`): `POST {url}/parse/` with
/// `{"base64_image": ...}`, answered by `{"som_image_base64", "parsed_content_list", "latency"}`.
/// Calls time out after 120 s and are retried on connection errors and 5xx with jittered backoff.
struct OmniParser {
    spec: String,
    url: String,
    http: reqwest::Client,
    runtime: tokio::runtime::Runtime,
    backoff: harness::retry::Backoff,
}

impl OmniParser {
    fn new(spec: &str) -> Result<OmniParser> {
        let Some(url) = spec.strip_prefix("omniparser:") else {
            bail!("--elements {spec:?}: expected omniparser:URL (the OmniParser V2 server, e.g. omniparser:http://127.0.0.1:8000)")
        };
        if !(url.starts_with("http://") || url.starts_with("https://")) {
            bail!("--elements {spec:?}: the URL must start with http:// or https://");
        }
        let http = reqwest::Client::builder().timeout(std::time::Duration::from_secs(120)).build()?;
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        let backoff = harness::retry::Backoff::new(std::time::Duration::from_millis(500), std::time::Duration::from_secs(30));
        Ok(OmniParser { spec: spec.to_string(), url: url.trim_end_matches('/').to_string(), http, runtime, backoff })
    }
}

impl ElementDetector for OmniParser {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn detect(&self, image: &[u8], size: harness::Size) -> Result<Vec<harness::UiElement>, trainer::synth::SynthError> {
        use base64::Engine;
        use trainer::synth::SynthError;
        let endpoint = format!("{}/parse/", self.url);
        let body = serde_json::to_vec(&serde_json::json!({"base64_image": base64::engine::general_purpose::STANDARD.encode(image)}))
            .map_err(|e| SynthError::Usage(e.to_string()))?;
        let answer: Value = self.runtime.block_on(async {
            let mut tries = 0u32;
            loop {
                let sent = self.http.post(&endpoint).header(reqwest::header::CONTENT_TYPE, "application/json").body(body.clone()).send().await;
                let retryable = match &sent {
                    Ok(r) if r.status().is_success() => false,
                    Ok(r) => r.status().is_server_error() || r.status().as_u16() == 429,
                    Err(e) => e.is_connect() || e.is_timeout(),
                };
                if retryable && tries < 3 {
                    let after = sent.as_ref().ok().and_then(|r| harness::retry::retry_after(r.headers()));
                    tokio::time::sleep(self.backoff.delay(tries, after)).await;
                    tries += 1;
                    continue;
                }
                let response = sent.map_err(|e| SynthError::Usage(format!("{endpoint}: {e}")))?;
                let status = response.status();
                if !status.is_success() {
                    return Err(SynthError::Usage(format!("{endpoint}: HTTP {status}")));
                }
                let bytes = response.bytes().await.map_err(|e| SynthError::Usage(format!("{endpoint}: {e}")))?;
                return serde_json::from_slice::<Value>(&bytes).map_err(|e| SynthError::Usage(format!("{endpoint}: not JSON: {e}")));
            }
        })?;
        trainer::synth::elements::from_omniparser(answer.get("parsed_content_list").unwrap_or(&Value::Null), size, &endpoint)
    }
}
