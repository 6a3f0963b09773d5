//! Model critics behind an HTTP API: GPT-4o, OS-Oracle-7B (vLLM/SGLang), Qwen2.5-VL, Qwen3-VL,
//! Claude, Gemini, any OpenAI-compatible model.
//!
//! Each judgement sends OS-Oracle's unified prompt (`prompts.rs`) with the screenshot prepared as
//! OS-Oracle's evaluation prepares it for API critics (smart-resize with the critic bounds,
//! Lanczos, JPEG q95), reads the verdict with `cal_acc.py`'s rules (`verdict.rs`), and, when the
//! server returns log-probabilities, p(Yes) at the verdict token.
//!
//! Actions reach the prompt in the smart-resized pixel space the critic sees (as OS-Critic Bench
//! stores them), or on a 0–1000 grid for Qwen3-VL.

use async_trait::async_trait;
use harness::model::backends::{resolve, Backends, Family, ENDPOINT_PARAMS};
use harness::model::{ChatMessage, ChatRequest, Endpoint, Generation, ImagePolicy, ModelClient, Part, Role, TokenLogprob};
use harness::{ComponentError, ComponentInfo, Critic, CriticContext, Critique, Proposal, Spec, SpecError};

use crate::prompts::{build, CriticInput, CriticPrompt, PromptStyle};

/// A critic that calls a model.
#[derive(Debug, Clone)]
pub struct ApiCritic {
    spec: String,
    endpoint: Endpoint,
    style: PromptStyle,
    generation: Generation,
    client: ModelClient,
}

/// The named API critics: (name, family, default model, style, what it is).
pub const KINDS: &[(&str, Family, Option<&str>, PromptStyle, &str)] = &[
    ("gpt-4o", Family::OpenAi, Some("gpt-4o"), PromptStyle::Standard, "GPT-4o through OpenAI's API (OPENAI_API_KEY)"),
    ("os-oracle", Family::Local, Some("OS-Oracle-7B"), PromptStyle::Standard, "OS-Oracle-7B on your vLLM/SGLang server: os-oracle:http://HOST:PORT/v1"),
    ("qwen2.5-vl", Family::Local, Some("Qwen2.5-VL-7B-Instruct"), PromptStyle::Standard, "Qwen2.5-VL on your server: qwen2.5-vl:http://HOST:PORT/v1"),
    (
        "qwen3-vl",
        Family::Local,
        Some("Qwen3-VL-8B-Instruct"),
        PromptStyle::Qwen3Vl,
        "Qwen3-VL on your server, 0-1000 coordinates: qwen3-vl:http://HOST:PORT/v1",
    ),
    ("claude", Family::Anthropic, None, PromptStyle::Standard, "Claude through Anthropic's API: claude:MODEL (ANTHROPIC_API_KEY)"),
    ("gemini", Family::Gemini, None, PromptStyle::Standard, "Gemini through Google's OpenAI-compatible API: gemini:MODEL (GEMINI_API_KEY)"),
    ("openai", Family::OpenAi, None, PromptStyle::Standard, "any OpenAI-compatible model: openai:MODEL or openai:MODEL@URL"),
];

/// The provider family and default model of the API critic kind `name`, if it is one: what every
/// component that calls a model by spec (critics, judges, annotators) resolves its endpoint from.
pub fn kind(name: &str) -> Option<(Family, Option<&'static str>)> {
    KINDS.iter().find(|k| k.0 == name).map(|k| (k.1, k.2))
}

/// The API critic kinds' names, comma-separated, for errors that list them.
pub fn kind_names() -> String {
    KINDS.iter().map(|k| k.0).collect::<Vec<_>>().join(", ")
}

impl ApiCritic {
    /// Build `spec` if it names an API critic.
    pub fn from_spec(spec: &Spec, backends: &Backends) -> Option<Result<Self, SpecError>> {
        let (_, family, default_model, style, _) = KINDS.iter().find(|k| k.0 == spec.name)?;
        Some((|| {
            spec.expect_params(ENDPOINT_PARAMS)?;
            // OS-Oracle's evaluation: temperature 0.2 and max_tokens 1024 on the API path; the
            // local HF path generates up to 1024 tokens with the model's defaults, which for the
            // Qwen-VL checkpoints is near-greedy, so self-served models run greedy here.
            let generation = match family {
                Family::Local => Generation { temperature: Some(0.0), max_tokens: Some(1024), ..Generation::default() },
                _ => Generation { temperature: Some(0.2), max_tokens: Some(1024), ..Generation::default() },
            };
            let (endpoint, generation) = resolve(spec, *family, *default_model, &backends.config, ImagePolicy::OS_ORACLE_API, generation)?;
            Ok(ApiCritic { spec: spec.to_string(), endpoint, style: *style, generation, client: backends.client.clone() })
        })())
    }

    /// The endpoint it calls.
    pub fn endpoint(&self) -> &Endpoint {
        &self.endpoint
    }

    /// Its spec.
    pub fn spec(&self) -> &str {
        &self.spec
    }

    /// Its sampling settings.
    pub fn generation(&self) -> &Generation {
        &self.generation
    }

    /// The shared client it calls through.
    pub fn client(&self) -> &ModelClient {
        &self.client
    }

    /// The same critic under another spec (a wrapper's, e.g. with parameters only it reads).
    pub fn with_spec(mut self, spec: String) -> Self {
        self.spec = spec;
        self
    }

    /// The messages it sends for `proposal` in `ctx`.
    pub fn messages(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Vec<ChatMessage>, ComponentError> {
        let obs = ctx.observation;
        let prompt = context_prompt(ctx, proposal, self.style)?;
        let image = harness::model::image::prepare_screenshot(&obs.screenshot, self.endpoint.images).map_err(|e| ComponentError::fatal(e.to_string()))?;
        Ok(vec![
            ChatMessage::text(Role::System, prompt.system),
            ChatMessage { role: Role::User, content: vec![Part::Image(image), Part::Text(prompt.user_text)] },
        ])
    }
}

/// The unified critic prompt for `proposal` in `ctx`: what every model-backed critic sends.
pub(crate) fn context_prompt(ctx: &CriticContext<'_>, proposal: &Proposal, style: PromptStyle) -> Result<CriticPrompt, ComponentError> {
    let obs = ctx.observation;
    let (history, current) = judged_actions(ctx, proposal)?;
    let input = CriticInput {
        platform: obs.platform,
        instruction: &obs.instruction,
        history_actions: &history,
        current_action: &current,
        image_size: Some(obs.size()),
    };
    Ok(build(&input, style))
}

/// The executed actions and the action to judge as the prompt quotes them: verbatim for recorded
/// steps, else serialised in the smart-resized pixel space the critic sees.
pub(crate) fn judged_actions(ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<(Vec<String>, String), ComponentError> {
    let obs = ctx.observation;
    let screen = obs.size();
    let quote = |a: &harness::Action| crate::prompts::quoted_action(a, obs.platform, screen);
    match (ctx.recorded, &proposal.action) {
        (Some(r), _) => Ok((r.history.clone(), r.current.clone())),
        (None, Some(action)) => Ok((ctx.history.iter().map(|h| quote(&h.action)).collect(), quote(action))),
        (None, None) => Err(ComponentError::fatal("there is no action to judge")),
    }
}

/// p(Yes) at the verdict: the last output token that reads Yes or No, with the probabilities of
/// the Yes-like and No-like alternatives at that position renormalised.
pub fn p_yes(tokens: &[TokenLogprob]) -> Option<f64> {
    let is = |t: &str, w: &str| t.trim().trim_matches(|c: char| !c.is_alphanumeric()).eq_ignore_ascii_case(w);
    let at = tokens.iter().rposition(|t| is(&t.token, "yes") || is(&t.token, "no"))?;
    let tok = &tokens[at];
    let mut alts: Vec<(String, f64)> = tok.top.clone();
    if !alts.iter().any(|(t, _)| t == &tok.token) {
        alts.push((tok.token.clone(), tok.logprob));
    }
    let mass = |w: &str| -> f64 { alts.iter().filter(|(t, _)| is(t, w)).map(|(_, lp)| lp.exp()).sum() };
    let (y, n) = (mass("yes"), mass("no"));
    (y + n > 0.0).then(|| y / (y + n))
}

#[async_trait]
impl Critic for ApiCritic {
    fn info(&self) -> ComponentInfo {
        let style = match self.style {
            PromptStyle::Standard => "",
            PromptStyle::Qwen3Vl => ", 0-1000 coordinates",
        };
        ComponentInfo::new(
            self.spec.clone(),
            format!("{} at {} ({:?}), OS-Oracle unified prompt{style}", self.endpoint.model, self.endpoint.base_url, self.endpoint.provider),
        )
    }

    fn prompt(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Option<Result<Vec<ChatMessage>, ComponentError>> {
        Some(self.messages(ctx, proposal))
    }

    async fn judge(&self, ctx: &CriticContext<'_>, proposal: &Proposal) -> Result<Critique, ComponentError> {
        let request = ChatRequest { messages: self.messages(ctx, proposal)?, generation: self.generation.clone() };
        let attempt_key = format!("critic|{}|{}", self.spec, ctx.seed);
        let response = self.client.chat(&self.endpoint, request, &attempt_key).await?;
        Ok(Critique {
            verdict: crate::verdict::parse(&response.text),
            p_yes: response.logprobs.as_deref().and_then(p_yes),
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

    fn tok(t: &str, lp: f64, top: &[(&str, f64)]) -> TokenLogprob {
        TokenLogprob { token: t.into(), logprob: lp, top: top.iter().map(|(a, b)| (a.to_string(), *b)).collect() }
    }

    #[test]
    fn p_yes_reads_the_last_verdict_token() {
        let toks = vec![
            tok("(Yes", -0.5, &[]),
            tok("/No", -0.1, &[]),
            tok(")", -0.1, &[]),
            tok(" No", (0.2f64).ln(), &[(" No", (0.2f64).ln()), (" Yes", (0.6f64).ln()), ("Yes", (0.2f64).ln())]),
        ];
        let p = p_yes(&toks).unwrap();
        assert!((p - 0.8).abs() < 1e-9, "{p}");
        assert!(p_yes(&[tok("hello", -1.0, &[])]).is_none());
    }
}
