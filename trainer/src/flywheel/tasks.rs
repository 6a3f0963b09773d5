//! Task generation for the flywheel (the paper had GPT-4o "generate diverse tasks"): the prompt,
//! parsing a model's answer into instructions, and de-duplication. The model call itself is the
//! binary's (through the model client: cache, retries, cost).
//!
//! The prompt is precritic's own (the paper does not publish one), in one file:
//! `trainer/src/flywheel/task_prompt.md`. It shows the app's existing task templates as
//! examples of what is feasible, and the tasks generated so far as what not to repeat.

use std::collections::HashSet;

use serde::{Deserialize, Serialize};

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
