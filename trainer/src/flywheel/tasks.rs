//! Task generation for the flywheel (the paper had GPT-4o "generate diverse tasks"): the prompt,
//! parsing a model's answer into instructions, de-duplication, and the generation loop
//! ([`generate`]) that asks a model (through the model client: cache, retries, cost) app by app
//! and appends each new task at once, so a killed run continues where it stopped.
//!
//! The prompt is precritic's own (the paper does not publish one), in one file:
//! `trainer/src/flywheel/task_prompt.md`. It shows the app's existing task templates as
//! examples of what is feasible, and the tasks generated so far as what not to repeat.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use harness::model::{Backends, ChatMessage, ChatRequest, Endpoint, Generation, ModelClient, Role};
use harness::{Platform, Spec, TaskInfo};
use serde::{Deserialize, Serialize};

use super::FlywheelError;

/// The prompt template (placeholders `{platform}`, `{app}`, `{examples}`, `{count}`, `{existing}`).
pub const TASK_PROMPT: &str = include_str!("task_prompt.md");

/// How many existing tasks the prompt lists at most (the newest), to bound its length.
pub const EXISTING_SHOWN: usize = 40;

/// The prompt asking for `count` tasks of `app`.
pub fn task_prompt(platform: &str, app: &str, examples: &[String], existing: &[String], count: usize) -> String {
    let bullets =
        |items: &[String]| if items.is_empty() { "- (none)".to_string() } else { items.iter().map(|t| format!("- {t}")).collect::<Vec<_>>().join("\n") };
    let shown = &existing[existing.len().saturating_sub(EXISTING_SHOWN)..];
    TASK_PROMPT
        .replace("{platform}", platform)
        .replace("{app}", app)
        .replace("{examples}", &bullets(examples))
        .replace("{count}", &count.to_string())
        .replace("{existing}", &bullets(shown))
}

/// The instructions of an answer: one per line, with list markers, numbering and quotes removed;
/// lines that are not a task (empty, headings, too short) are dropped.
pub fn parse_tasks(answer: &str) -> Vec<String> {
    answer
        .lines()
        .map(|l| {
            let l = l.trim();
            let l = l.trim_start_matches(['-', '*', '•']).trim_start();
            let l = match l.find(['.', ')']) {
                Some(i) if i > 0 && i <= 3 && l[..i].chars().all(|c| c.is_ascii_digit()) => l[i + 1..].trim_start(),
                _ => l,
            };
            l.trim_matches(['"', '\'', '`', '“', '”']).trim().to_string()
        })
        .filter(|l| l.split_whitespace().count() >= 3 && !l.ends_with(':') && !l.starts_with('#'))
        .collect()
}

/// The comparison key: lower case, letters and digits only, single spaces.
pub fn normalize(s: &str) -> String {
    s.to_lowercase().split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).collect::<Vec<_>>().join(" ")
}

/// One generated task, a line of the tasks file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GeneratedTask {
    /// `gen/<app>/<n>`.
    pub id: String,
    /// The environment it is for.
    pub env: String,
    /// The app.
    pub app: String,
    /// `mobile`, `desktop` or `web`.
    pub platform: String,
    /// The instruction.
    pub instruction: String,
    /// The model that wrote it.
    pub model: String,
}

/// Instructions seen so far, by normalized text.
#[derive(Debug, Default)]
pub struct TaskSet {
    seen: HashSet<String>,
}

impl TaskSet {
    /// A set that already holds `existing` (the environment's own task titles, a file's tasks).
    pub fn new<'a>(existing: impl IntoIterator<Item = &'a str>) -> Self {
        TaskSet { seen: existing.into_iter().map(normalize).collect() }
    }

    /// Add `task`; false when it (or one differing only in case and punctuation) is there.
    pub fn insert(&mut self, task: &str) -> bool {
        self.seen.insert(normalize(task))
    }
}

/// The model that writes tasks, resolved from its spec.
#[derive(Debug)]
pub struct TaskModel {
    spec: String,
    endpoint: Endpoint,
    generation: Generation,
    client: ModelClient,
}

impl TaskModel {
    /// The model `spec` names (an API critic kind), sampling at `temperature`.
    pub fn new(spec_text: &str, backends: &Backends, temperature: f64) -> Result<TaskModel, FlywheelError> {
        let bad = |m: String| FlywheelError::Usage(format!("--model {spec_text:?}: {m}"));
        let spec = Spec::parse(spec_text).map_err(|e| bad(e.to_string()))?;
        let Some((family, default_model)) = critics::api::kind(&spec.name) else {
            return Err(bad(format!("a model spec: {}", critics::api::kind_names())));
        };
        let generation = Generation { temperature: Some(temperature), max_tokens: Some(2048), ..Generation::default() };
        let (endpoint, generation) =
            harness::model::backends::resolve(&spec, family, default_model, &backends.config, harness::model::ImagePolicy::NATIVE_PNG, generation)
                .map_err(|e| bad(e.to_string()))?;
        Ok(TaskModel { spec: spec_text.to_string(), endpoint, generation, client: backends.client.clone() })
    }
}

/// What to generate.
#[derive(Debug, Clone)]
pub struct TaskGeneration {
    /// The environment's spec name, recorded in each task.
    pub env: String,
    /// The tasks file: appended to, and read first for what exists.
    pub out: PathBuf,
    /// Tasks wanted in the file in all.
    pub count: usize,
    /// Tasks asked for per call.
    pub per_call: usize,
    /// Distinguishes the cache keys of otherwise identical calls.
    pub seed: u64,
}

/// The apps of `tasks` in order of first appearance, narrowed to `wanted` (case-insensitive)
/// when given; `env` names the environment in errors.
pub fn apps_of(tasks: &[TaskInfo], wanted: Option<&[&str]>, env: &str) -> Result<Vec<(String, Platform)>, FlywheelError> {
    let mut apps: Vec<(String, Platform)> = Vec::new();
    for t in tasks {
        if !apps.iter().any(|(a, _)| *a == t.app) {
            apps.push((t.app.clone(), t.platform));
        }
    }
    if let Some(want) = wanted {
        for w in want {
            if !apps.iter().any(|(a, _)| a.eq_ignore_ascii_case(w)) {
                let names: Vec<&str> = apps.iter().map(|(a, _)| a.as_str()).collect();
                return Err(FlywheelError::Usage(format!("--apps: {w:?} is not an app of {env} (apps: {})", names.join(", "))));
            }
        }
        apps.retain(|(a, _)| want.iter().any(|w| a.eq_ignore_ascii_case(w)));
    }
    if apps.is_empty() {
        return Err(FlywheelError::Usage(format!("{env} offers no app to write tasks for")));
    }
    Ok(apps)
}

fn read_tasks(path: &Path) -> Result<Vec<GeneratedTask>, FlywheelError> {
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path).map_err(|e| FlywheelError::io(path, e))?;
    let mut tasks = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        tasks.push(serde_json::from_str(line).map_err(|e| FlywheelError::Usage(format!("{}, line {}: not a generated task: {e}", path.display(), i + 1)))?);
    }
    Ok(tasks)
}

/// Ask `model` for tasks of `apps`, round-robin, until the file holds `job.count` (the
/// environment's own `tasks` are examples of what is feasible and, like the file's tasks, never
/// repeated). Each accepted task is appended and synced at once. Returns the tasks in the file.
pub fn generate(
    job: &TaskGeneration,
    apps: &[(String, Platform)],
    tasks: &[TaskInfo],
    model: &TaskModel,
    runtime: &tokio::runtime::Handle,
) -> Result<usize, FlywheelError> {
    if job.per_call == 0 {
        return Err(FlywheelError::Usage("--per-call must be at least 1".into()));
    }
    if apps.is_empty() {
        return Err(FlywheelError::Usage("no app to write tasks for".into()));
    }
    let mut existing = read_tasks(&job.out)?;
    let mut seen = TaskSet::new(tasks.iter().map(|t| t.title.as_str()).chain(existing.iter().map(|t| t.instruction.as_str())));
    let log = harness::jsonl::AppendLog::open(&job.out, true, |_, _| Ok(()))?.0;
    let mut made = existing.len();
    let mut dry_rounds = 0;
    let mut round = 0usize;
    while made < job.count {
        let (app, platform) = &apps[round % apps.len()];
        let examples: Vec<String> = tasks.iter().filter(|t| t.app == *app).map(|t| t.title.clone()).collect();
        let mine: Vec<String> = existing.iter().filter(|t| t.app == *app).map(|t| t.instruction.clone()).collect();
        let prompt = task_prompt(platform.as_str(), app, &examples, &mine, job.per_call.min(job.count - made));
        let request = ChatRequest { messages: vec![ChatMessage::text(Role::User, prompt)], generation: model.generation.clone() };
        let key = format!("flywheel-tasks|{}|{}|{round}", job.seed, mine.len());
        let answer = runtime
            .block_on(model.client.chat(&model.endpoint, request, &key))
            .map_err(|e| FlywheelError::Usage(format!("the task model's call failed: {e}")))?;
        let mut added = 0;
        for instruction in parse_tasks(&answer.text) {
            if made >= job.count || !seen.insert(&instruction) {
                continue;
            }
            let n = existing.iter().filter(|t| t.app == *app).count();
            let task = GeneratedTask {
                id: format!("gen/{app}/{n}"),
                env: job.env.clone(),
                app: app.clone(),
                platform: platform.as_str().to_string(),
                instruction,
                model: model.spec.clone(),
            };
            log.append(&task, true)?;
            existing.push(task);
            made += 1;
            added += 1;
        }
        // A model that keeps repeating itself stops the loop rather than spinning.
        dry_rounds = if added == 0 { dry_rounds + 1 } else { 0 };
        if dry_rounds >= 3 * apps.len() {
            return Err(FlywheelError::Usage(format!(
                "the model gave no new task in {dry_rounds} calls in a row; {made} of {} written to {}",
                job.count,
                job.out.display()
            )));
        }
        round += 1;
    }
    Ok(made)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_are_read_one_task_a_line_without_their_markers() {
        let answer =
            "Here are the tasks:\n1. Set an alarm for 6:45 AM labelled Gym.\n- \"Delete the alarm at 9:00 PM.\"\n2) Start a 3 minute timer\n\n* ok\n## Notes";
        assert_eq!(parse_tasks(answer), vec!["Set an alarm for 6:45 AM labelled Gym.", "Delete the alarm at 9:00 PM.", "Start a 3 minute timer"]);
    }

    #[test]
    fn duplicates_differ_at_most_in_case_and_punctuation() {
        let mut set = TaskSet::new(["Turn on dark theme"]);
        assert!(!set.insert("turn on Dark Theme."));
        assert!(set.insert("Turn off dark theme"));
        assert!(!set.insert("Turn  off dark-theme!"));
    }

    #[test]
    fn the_prompt_fills_every_placeholder() {
        let p = task_prompt("phone", "Clock", &["Set an alarm for {time}.".into()], &[], 5);
        assert!(p.contains("\"Clock\"") && p.contains("Write 5 new tasks") && p.contains("- (none)"));
        assert!(!p.contains("{app}") && !p.contains("{count}") && !p.contains("{existing}"));
    }
}
