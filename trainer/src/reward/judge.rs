//! The tie judges of the consistency reward: what decides a rationale whose lexicon counts tie.
//! The paper feeds the reason to Qwen3-8B and compares its Yes and No logits; both judges here
//! decide by that rule ([`critics::consistency::model_polarity_is_yes`]: ℓYes > ℓNo, a tie is No).

use std::path::Path;
use std::sync::Arc;

use harness::model::{Backends, ChatMessage, ChatRequest, Endpoint, Generation, ModelClient, Role};
use harness::Spec;

use super::score::{judge_prompt, PolarityJudge};

/// A `--judge SPEC` that cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum JudgeError {
    /// The spec names no judge kind.
    #[error("--judge {spec:?}: `qwen3-local:DIR`, or a model spec ({known})")]
    UnknownKind {
        /// The spec as given.
        spec: String,
        /// The model spec names known.
        known: String,
    },
    /// The spec does not parse, or its endpoint does not resolve.
    #[error("--judge {spec:?}: {message}")]
    Spec {
        /// The spec as given.
        spec: String,
        /// Why.
        message: String,
    },
    /// The local checkpoint does not load.
    #[error("--judge {spec}: {source}")]
    Local {
        /// The spec as given.
        spec: String,
        /// Why.
        source: critics::local::LocalError,
    },
}

/// Decides tied rationales with a local Qwen3 checkpoint in candle (`qwen3-local:DIR`).
#[derive(Debug)]
pub struct LocalJudge {
    spec: String,
    judge: critics::local::qwen3::Qwen3Judge,
}

impl LocalJudge {
    /// Load `dir` on the CPU; `spec` names it in logs and health checks.
    pub fn load(spec: &str, dir: &Path) -> Result<LocalJudge, JudgeError> {
        let judge = critics::local::qwen3::Qwen3Judge::load_cpu(dir).map_err(|source| JudgeError::Local { spec: spec.to_string(), source })?;
        Ok(LocalJudge { spec: spec.to_string(), judge })
    }
}

impl PolarityJudge for LocalJudge {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn judge(&self, rationales: &[&str]) -> Vec<Result<bool, String>> {
        rationales.iter().map(|r| self.judge.says_yes(&judge_prompt(r)).map_err(|e| e.to_string())).collect()
    }
}

/// Decides tied rationales by a model's next-token log-probabilities for Yes vs No, through the
/// model client (cache, retries, bounded concurrency), on a runtime the caller owns.
#[derive(Debug)]
pub struct ModelJudge {
    spec: String,
    endpoint: Endpoint,
    generation: Generation,
    client: ModelClient,
    runtime: tokio::runtime::Handle,
}

impl ModelJudge {
    /// The judge a model spec names (`qwen2.5-vl:URL(model=...)` and the other API kinds).
    pub fn new(spec_text: &str, backends: &Backends, runtime: tokio::runtime::Handle) -> Result<ModelJudge, JudgeError> {
        let bad = |message: String| JudgeError::Spec { spec: spec_text.to_string(), message };
        let spec = Spec::parse(spec_text).map_err(|e| bad(e.to_string()))?;
        let Some((family, default_model)) = critics::api::kind(&spec.name) else {
            return Err(JudgeError::UnknownKind { spec: spec_text.to_string(), known: critics::api::kind_names() });
        };
        let generation = Generation { temperature: Some(0.0), max_tokens: Some(1), top_logprobs: Some(20), ..Generation::default() };
        let (endpoint, generation) =
            harness::model::backends::resolve(&spec, family, default_model, &backends.config, harness::model::ImagePolicy::NATIVE_PNG, generation)
                .map_err(|e| bad(e.to_string()))?;
        Ok(ModelJudge { spec: spec_text.to_string(), endpoint, generation, client: backends.client.clone(), runtime })
    }
}

/// The judge's answer: p(Yes) from the log-probabilities by the paper's rule, or the text itself
/// when the server gives none.
fn read_answer(answer: &harness::model::ChatResponse) -> Result<bool, String> {
    match answer.logprobs.as_deref().and_then(critics::api::p_yes) {
        Some(p) => Ok(critics::consistency::model_polarity_is_yes_from_p(p)),
        None => match answer.text.trim().trim_matches(|c: char| !c.is_alphanumeric()).to_ascii_lowercase().as_str() {
            "yes" => Ok(true),
            "no" => Ok(false),
            other => Err(format!("the judge answered {other:?}, not Yes or No, and gave no log-probabilities")),
        },
    }
}

impl PolarityJudge for ModelJudge {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn judge(&self, rationales: &[&str]) -> Vec<Result<bool, String>> {
        let mut calls = tokio::task::JoinSet::new();
        for (i, r) in rationales.iter().enumerate() {
            let request = ChatRequest { messages: vec![ChatMessage::text(Role::User, judge_prompt(r))], generation: self.generation.clone() };
            let (client, endpoint) = (self.client.clone(), self.endpoint.clone());
            calls.spawn_on(
                async move {
                    let answer = client.chat(&endpoint, request, "reward-judge").await.map_err(|e| e.to_string());
                    (i, answer)
                },
                &self.runtime,
            );
        }
        let mut out: Vec<Result<bool, String>> = (0..rationales.len()).map(|_| Err("the judge's call did not finish".to_string())).collect();
        self.runtime.block_on(async {
            while let Some(done) = calls.join_next().await {
                let Ok((i, answer)) = done else { continue };
                out[i] = answer.and_then(|a| read_answer(&a));
            }
        });
        out
    }
}

/// The consistency tie judge `--judge SPEC` names: `qwen3-local:DIR` in-process, else a model
/// spec called through `backends`' client on `runtime`.
pub fn polarity_judge(
    spec: &str,
    backends: impl FnOnce() -> Result<Backends, String>,
    runtime: tokio::runtime::Handle,
) -> Result<Arc<dyn PolarityJudge>, JudgeError> {
    if let Some(dir) = spec.strip_prefix("qwen3-local:") {
        return Ok(Arc::new(LocalJudge::load(spec, Path::new(dir))?));
    }
    let backends = backends().map_err(|message| JudgeError::Spec { spec: spec.to_string(), message })?;
    Ok(Arc::new(ModelJudge::new(spec, &backends, runtime)?))
}
