//! GUI-Critic-R1 (arXiv 2506.04614) as a critic backend, `gui-critic-r1:URL` (the model on your
//! vLLM/SGLang server): its own prompt and answer format, online and on OS-Critic Bench.
//!
//! The prompt is the one its test rows carry ([`render_problem`], the fixed text in `header.txt`
//! and `tail.txt`, which `scripts/gui_critic_r1_prompt.py` took from the release; 1 100 of the
//! 1 198 released rows re-render byte for byte from their parts, the rest being the release's own
//! quirks — 80 GUI-W rows whose history is a blank line and `Step 1: Activate the input box. `,
//! 17 whose history is the word `None`, one GUI-S row with its steps on one line): the instruction, the history as numbered steps
//! (mobile ` Step k: …\n;` and a closing ` \n`, web `Step k: …\n`), the decision as `Action: …` in
//! its action language — a Python dict of the arguments on phones (`{'action': 'click',
//! 'coordinate': [x, y]}`), the `computer_use` call as JSON elsewhere — in screen pixels, as its
//! rows have them. The screenshot follows the text, after the system prompt `test.py` sends.
//!
//! The answer is read as `test.py` reads it ([`crate::bench::gui_critic::critic_result`]):
//! Incorrect is a No, Correct a Yes, anything else unreadable. Its `<suggestion>` stays in the
//! critique, so a regenerating agent sees it.

use async_trait::async_trait;
use harness::model::{Backends, ChatMessage, ChatRequest, Endpoint, Generation, ImagePolicy, ModelClient, Part, Role};
use harness::{ComponentError, ComponentInfo, Critic, CriticContext, Critique, Platform, Proposal, Spec, SpecError, Verdict};
use serde_json::Value;

use crate::bench::gui_critic::{critic_result, Prediction, MAX_NEW_TOKENS, SYSTEM_PROMPT};
use crate::bench::gui_critic_run::IMAGE_BOUNDS;

/// The fixed instruction before `1. User instruction:` (after the leading `<image>\n`).
pub const HEADER: &str = include_str!("header.txt");
/// The output-format tail from `4. Image is the screenshot of this step.`.
pub const TAIL: &str = include_str!("tail.txt");

/// How the history is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HistoryStyle {
    /// GUI-I and GUI-S: ` Step k: …\n;` per step, then ` \n`.
    Mobile,
    /// GUI-W: `Step k: …\n` per step.
    Web,
}

impl HistoryStyle {
    /// The layout for a platform's screens.
    pub fn of(platform: Platform) -> HistoryStyle {
        match platform {
            Platform::Mobile => HistoryStyle::Mobile,
            _ => HistoryStyle::Web,
        }
    }
}

/// A row's `problem`: the prompt GUI-Critic-R1 reads.
pub fn render_problem(instruction: &str, history: &[String], action: &str, style: HistoryStyle) -> String {
    let steps: String = match style {
        HistoryStyle::Mobile => history.iter().enumerate().map(|(k, d)| format!(" Step {}: {d}\n;", k + 1)).collect::<String>() + " \n",
        HistoryStyle::Web => history.iter().enumerate().map(|(k, d)| format!("Step {}: {d}\n", k + 1)).collect(),
    };
    format!("<image>\n{HEADER}1. User instruction:\n{instruction}\n2. History:\n{steps}3. Decision:\nAction: {action}\n{TAIL}")
}

/// A tool-call action string (OS-Critic Bench's form) in GUI-Critic-R1's action language; a string
/// that does not read as a tool call is kept as it is.
pub fn action_text(tool_call: &str, platform: Platform) -> String {
    let Some(Value::Object(mut call)) = crate::prompts::parse_action_value(tool_call) else { return tool_call.to_string() };
    match (platform, call.get("arguments")) {
        (Platform::Mobile, Some(args)) => harness::pyliteral::to_python_repr(args),
        (_, Some(_)) => {
            call.insert("name".into(), Value::from("computer_use"));
            harness::action::python_json_dumps(&Value::Object(call))
        }
        (_, None) => tool_call.to_string(),
    }
}

/// The verdict of an answer.
pub fn verdict_of(answer: &str) -> Verdict {
    match Prediction::of(&critic_result(answer)) {
        Prediction::Correct => Verdict::Yes,
        Prediction::Incorrect => Verdict::No,
        Prediction::FormatError => Verdict::Unparseable,
    }
}

/// GUI-Critic-R1 on a server.
#[derive(Debug, Clone)]
pub struct GuiCriticR1 {
    spec: String,
    endpoint: Endpoint,
    generation: Generation,
    client: ModelClient,
}

impl GuiCriticR1 {
    /// Build `gui-critic-r1:URL[(model=…)]`, greedy up to 2048 tokens, screenshots smart-resized to
    /// `test.py`'s bound.
    pub fn from_spec(spec: &Spec, backends: &Backends) -> Result<GuiCriticR1, SpecError> {
        spec.expect_params(harness::model::backends::ENDPOINT_PARAMS)?;
        let generation = Generation { temperature: Some(0.0), max_tokens: Some(MAX_NEW_TOKENS as u32), ..Generation::default() };
        let images = ImagePolicy { resize: Some(IMAGE_BOUNDS), jpeg_quality: None };
        let (endpoint, generation) =
            harness::model::backends::resolve(spec, harness::model::backends::Family::Local, Some("GUI-Critic-R1"), &backends.config, images, generation)?;
        Ok(GuiCriticR1 { spec: spec.to_string(), endpoint, generation, client: backends.client.clone() })
    }

    /// The messages it sends for `proposal` in `ctx`.
    pub fn messages(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Vec<ChatMessage>, ComponentError> {
        let obs = ctx.observation;
        // Recorded steps keep their strings; live ones are quoted in screen pixels, as the rows are.
        let (history, current): (Vec<String>, String) = match (ctx.recorded, &proposal.action) {
            (Some(r), _) => (r.history.clone(), r.current.clone()),
            (None, Some(action)) => (ctx.history.iter().map(|h| h.action.to_json_string()).collect(), action.to_json_string()),
            (None, None) => return Err(ComponentError::fatal("there is no action to judge")),
        };
        let history: Vec<String> = history.iter().map(|a| action_text(a, obs.platform)).collect();
        let problem = render_problem(&obs.instruction, &history, &action_text(&current, obs.platform), HistoryStyle::of(obs.platform));
        let image = harness::model::image::prepare_screenshot(&obs.screenshot, self.endpoint.images).map_err(|e| ComponentError::fatal(e.to_string()))?;
        Ok(vec![ChatMessage::text(Role::System, SYSTEM_PROMPT), ChatMessage { role: Role::User, content: vec![Part::Text(problem), Part::Image(image)] }])
    }
}

#[async_trait]
impl Critic for GuiCriticR1 {
    fn info(&self) -> ComponentInfo {
        ComponentInfo::new(self.spec.clone(), format!("{} at {} (GUI-Critic-R1's prompt and <score> answers)", self.endpoint.model, self.endpoint.base_url))
    }

    fn prompt(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Option<Result<Vec<ChatMessage>, ComponentError>> {
        Some(self.messages(ctx, proposal))
    }

    async fn judge(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Critique, ComponentError> {
        let request = ChatRequest { messages: self.messages(ctx, proposal)?, generation: self.generation.clone() };
        let attempt_key = format!("critic|{}|{}", self.spec, ctx.seed);
        let response = self.client.chat(&self.endpoint, request, &attempt_key).await?;
        Ok(Critique {
            verdict: verdict_of(&response.text),
            p_yes: None,
            text: response.text,
            usage: response.usage,
            faults: response.faults,
            as_generated: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_speak_gui_critic_r1s_language() {
        let click = r#"{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [191, 1158]}}"#;
        assert_eq!(action_text(click, Platform::Mobile), "{'action': 'click', 'coordinate': [191, 1158]}");
        let scroll = r#"{"name": "computer_use", "arguments": {"action": "scroll", "pixels": 1379}}"#;
        assert_eq!(action_text(scroll, Platform::Web), scroll);
        assert_eq!(verdict_of("<score>\nIncorrect\n</score>"), Verdict::No);
        assert_eq!(verdict_of("<score>Correct</score><suggestion>Tap Save.</suggestion>"), Verdict::Yes);
        assert_eq!(verdict_of("no idea"), Verdict::Unparseable);
    }
}
