//! Outcome critics (trajectory level): did the finished episode complete its task?
//!
//! One prompt for every model backend ([`outcome_prompt`]): the instruction, the executed actions
//! in the step critic's action language, and the last K screens, asking for a reasoned answer that
//! ends in a verification line shaped like the paper's step-level one —
//! `Verification: Has the task been completed? (Yes/No) X` — so that critics trained on the
//! paper's format answer it naturally. [`parse_outcome`] reads that line (last one wins), with
//! the answer tags of the trajectory judges the field uses (`<success>`, `<answer>`) as fallbacks.
//!
//! Backends ([`build`]): every API critic kind (`gpt-4o`, `openai:M@URL`, `os-oracle:URL`, …),
//! `local:PATH` (the in-process Qwen2.5-VL, several images in one prompt), and `self-report`, the
//! no-model baseline that believes the agent's own `terminate(status=success)`. `screenshots=K`
//! on any spec sets how many of the last screens are shown (default 3; the final one always).
//!
//! This module must not read step labels or environment scores: it sees what a reward model sees.

use std::sync::OnceLock;

use async_trait::async_trait;
use harness::model::{Backends, ChatMessage, ChatRequest, Part, Role};
use harness::outcome::{OutcomeActions, OutcomeContext, OutcomeCritic, OutcomeJudgement};
use harness::{Action, ComponentError, ComponentInfo, Platform, Size, Spec, SpecError, TerminateStatus, Usage};
use regex::Regex;

/// Screens shown by default: the last two steps' screens and the final one.
pub const DEFAULT_SCREENSHOTS: usize = 3;

/// The question the answer ends with.
pub const OUTCOME_QUESTION: &str = "Verification: Has the task been completed? (Yes/No)";

const SYSTEM: &str = "You are an expert evaluator of GUI agents. An agent operated a device to carry out a user's task and has now stopped. \
From the task, the actions it executed and the last screens of its episode, judge whether the task has been completed: every requirement of the instruction is met in the final state, \
nothing was left half done, and no wrong item, value or recipient was used. The agent's own claim of success is not evidence; only what the screens show is.";

/// Outcome critic names this crate can build, with one line each.
pub const NAMES: &[(&str, &str)] = &[
    ("self-report", "no model: completed when the agent ended with terminate(status=success)"),
    ("API critic kinds", "gpt-4o, openai:MODEL@URL, os-oracle:URL, qwen2.5-vl:URL, ... with the outcome prompt"),
    ("local:PATH", "Qwen2.5-VL in-process (candle), the last K screens in one prompt"),
];

/// The system prompt and the user text (the screens go before the text, oldest first).
pub fn outcome_prompt(ctx: &OutcomeContext<'_>) -> (String, String) {
    let actions: Vec<String> = match ctx.actions {
        OutcomeActions::Recorded(texts) => texts.to_vec(),
        OutcomeActions::Executed(actions) => {
            let screen = ctx.screenshots.last().map(|s| s.size()).unwrap_or(Size::new(1000, 1000));
            actions.iter().map(|a| crate::prompts::quoted_action(a, ctx.platform, screen)).collect()
        }
    };
    let listed = if actions.is_empty() {
        "(none: the agent executed no action)".to_string()
    } else {
        actions.iter().enumerate().map(|(i, a)| format!("Step {}: {a}", i + 1)).collect::<Vec<_>>().join("\n")
    };
    let n = ctx.screenshots.len();
    let screens = match n {
        0 => "No screen of the episode is shown.".to_string(),
        1 => "The image is the final screen, after the agent stopped.".to_string(),
        n => format!("The {n} images are the last {n} screens of the episode, oldest first; the last one is the final screen, after the agent stopped."),
    };
    let user = format!(
        "Platform: {}\nTask: {}\n\nActions executed ({}):\n{listed}\n\n{screens}\n\nDescribe what the final screen shows, check it against each requirement of the task, and name anything missing or wrong. End your answer with this line, answering Yes or No:\n{OUTCOME_QUESTION}",
        platform_name(ctx.platform),
        ctx.instruction,
        actions.len(),
    );
    (SYSTEM.to_string(), user)
}

fn platform_name(p: Platform) -> &'static str {
    match p {
        Platform::Mobile => "mobile phone",
        Platform::Desktop => "desktop computer",
        Platform::Web => "web browser",
    }
}

fn patterns() -> &'static [Regex; 3] {
    static COMPILED: OnceLock<[Regex; 3]> = OnceLock::new();
    COMPILED.get_or_init(|| {
        let re = |p: &str| Regex::new(p).unwrap_or_else(|e| panic!("the constant pattern {p:?} does not compile: {e}"));
        [
            re(r"(?is)Verification\s*:?\s*(?:\*\*)?\s*Has the task been completed\?\s*(?:\*\*)?\s*\(Yes/No\)[\s*_`\x22']*(Yes|No)\b"),
            re(r"(?is)<success>\s*(Yes|No|Successful|Unsuccessful|True|False)\s*</success>"),
            re(r"(?is)<answer>\s*(Yes|No|Completed|Not completed|Success|Failure)\s*</answer>"),
        ]
    })
}

/// The answer of an outcome critique: the last verification line; failing that, the last
/// `<success>` or `<answer>` tag; `None` when nothing reads as an answer.
pub fn parse_outcome(text: &str) -> Option<bool> {
    for re in patterns() {
        if let Some(c) = re.captures_iter(text).last() {
            let word = c.get(1).map(|m| m.as_str().to_ascii_lowercase()).unwrap_or_default();
            return Some(matches!(word.as_str(), "yes" | "successful" | "true" | "completed" | "success"));
        }
    }
    None
}

/// `self-report`: completed when the last executed action is `terminate(status=success)`. The
/// baseline a judge must beat: what the agent itself claims.
#[derive(Debug, Clone, Default)]
pub struct SelfReport;

#[async_trait]
impl OutcomeCritic for SelfReport {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new("self-report", "the agent's own terminate(status=success), no model")
    }

    fn max_screenshots(&self) -> usize {
        1
    }

    async fn judge_outcome(&self, ctx: &OutcomeContext<'_>) -> Result<OutcomeJudgement, ComponentError> {
        let completed = match ctx.actions {
            OutcomeActions::Executed(actions) => actions.last().and_then(Action::terminate_status).map(|s| s == TerminateStatus::Success).unwrap_or(false),
            // Recorded texts: a terminate/stop call that says success.
            OutcomeActions::Recorded(texts) => texts.last().is_some_and(|t| {
                let t = t.to_ascii_lowercase();
                (t.contains("terminate") || t.contains("done") || t.contains("stop")) && (t.contains("success") || t.contains("done"))
            }),
        };
        let text = format!(
            "The agent's last action {} success.\n{OUTCOME_QUESTION} {}",
            if completed { "reports" } else { "does not report" },
            if completed { "Yes" } else { "No" }
        );
        Ok(OutcomeJudgement { completed: Some(completed), text, prompt: String::new(), usage: Usage::default(), faults: Vec::new() })
    }
}

/// A model outcome critic behind an API: any API critic kind, with the outcome prompt.
#[derive(Debug, Clone)]
pub struct ApiOutcomeCritic {
    critic: crate::api::ApiCritic,
    screenshots: usize,
}

#[async_trait]
impl OutcomeCritic for ApiOutcomeCritic {
    fn info(&self) -> ComponentInfo {
        let e = self.critic.endpoint();
        ComponentInfo::new(self.critic.spec().to_string(), format!("{} at {} ({:?}), precritic's outcome prompt", e.model, e.base_url, e.provider))
    }

    fn max_screenshots(&self) -> usize {
        self.screenshots
    }

    async fn judge_outcome(&self, ctx: &OutcomeContext<'_>) -> Result<OutcomeJudgement, ComponentError> {
        let (system, user) = outcome_prompt(ctx);
        let endpoint = self.critic.endpoint();
        let mut content = Vec::with_capacity(ctx.screenshots.len() + 1);
        for shot in ctx.screenshots {
            content.push(Part::Image(harness::model::image::prepare_screenshot(shot, endpoint.images).map_err(|e| ComponentError::fatal(e.to_string()))?));
        }
        content.push(Part::Text(user.clone()));
        let request = ChatRequest {
            messages: vec![ChatMessage::text(Role::System, system), ChatMessage { role: Role::User, content }],
            generation: self.critic.generation().clone(),
        };
        let response = self.critic.client().chat(endpoint, request, &format!("outcome|{}|{}", self.critic.spec(), ctx.seed)).await?;
        Ok(OutcomeJudgement { completed: parse_outcome(&response.text), text: response.text, prompt: user, usage: response.usage, faults: response.faults })
    }
}

/// The spec without its `screenshots=K` parameter, and K.
fn split_screenshots(spec: &Spec) -> Result<(Spec, usize), SpecError> {
    let k = spec.number("screenshots", 1.0..=64.0)?.map(|k| k as usize).unwrap_or(DEFAULT_SCREENSHOTS);
    let mut inner = spec.clone();
    inner.params.retain(|(key, _)| key != "screenshots");
    Ok((inner, k))
}

/// Build the outcome critic `spec` names, or `None` when no outcome critic has that name.
pub fn build(spec: &Spec, backends: &Backends) -> Option<Result<Box<dyn OutcomeCritic>, SpecError>> {
    let (inner, k) = match split_screenshots(spec) {
        Ok(x) => x,
        Err(e) => return Some(Err(e)),
    };
    Some(match inner.name.as_str() {
        "self-report" => inner.expect_params(&[]).map(|_| Box::new(SelfReport) as Box<dyn OutcomeCritic>),
        #[cfg(feature = "candle")]
        "local" | "local-os-oracle" => crate::local::LocalCritic::from_spec(&inner)
            .map(|c| Box::new(crate::local::LocalOutcomeCritic::new(c, spec.to_string(), k)) as Box<dyn OutcomeCritic>),
        _ => {
            let critic = crate::api::ApiCritic::from_spec(&inner, backends)?;
            critic.map(|c| Box::new(ApiOutcomeCritic { critic: c.with_spec(spec.to_string()), screenshots: k }) as Box<dyn OutcomeCritic>)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_verification_line_decides() {
        let q = OUTCOME_QUESTION;
        assert_eq!(parse_outcome(&format!("The list shows it.\n{q} Yes")), Some(true));
        assert_eq!(parse_outcome(&format!("{q} Yes\nOn second thought...\n{q} No")), Some(false));
        assert_eq!(parse_outcome("**Verification: Has the task been completed? (Yes/No)** **No**"), Some(false));
        assert_eq!(parse_outcome(&format!("{q}\nYes.")), Some(true), "the answer on the next line");
        assert_eq!(parse_outcome("<reasoning>r</reasoning><success>Unsuccessful</success>"), Some(false));
        assert_eq!(parse_outcome("<answer>Yes</answer>"), Some(true));
        assert_eq!(parse_outcome(&format!("<success>No</success>\n{q} Yes")), Some(true), "the verification line outranks tags");
        assert_eq!(parse_outcome("I think so."), None);
        assert_eq!(parse_outcome(&format!("{q} Maybe")), None);
    }
}
