//! The model-call client shared by agents and critics: OpenAI-compatible chat completions (OpenAI,
//! vLLM, SGLang, Gemini's compatibility endpoint) and Anthropic's Messages API.
//!
//! - Requests are provider-neutral ([`ChatRequest`]); `wire.rs` translates them.
//! - [`ModelClient`] bounds concurrency per endpoint, times out, retries 429/5xx/network errors
//!   with exponential backoff and full jitter (honouring `Retry-After`), classifies errors
//!   ([`crate::ErrorClass`]), caches responses on disk and accounts usage and cost.
//! - API keys come from environment variables named in the endpoint config, are held in
//!   [`Secret`] (which never prints) and are never written anywhere.

pub mod backends;
pub mod cache;
pub mod client;
pub mod image;
pub mod loopback;
pub mod price;
pub mod wire;

use std::fmt;
use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};

pub use self::backends::{Backends, Family, ModelConfig};
pub use self::cache::ResponseCache;
pub use self::client::{ClientOptions, ModelClient, NOT_JSON_TRIES};
pub use self::price::{Price, PriceTable};
pub use crate::prepared_image::{ImageData, ImagePolicy};
use crate::record::Usage;

/// Which wire protocol an endpoint speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Provider {
    /// `POST {base_url}/chat/completions` (OpenAI, vLLM, SGLang, Gemini's compatibility layer).
    OpenAi,
    /// `POST {base_url}/v1/messages` (Anthropic).
    Anthropic,
}

/// An API key. `Debug` and `Display` print `<redacted>`; it has no `Serialize`.
#[derive(Clone, PartialEq, Eq)]
pub struct Secret(Arc<str>);

impl Secret {
    /// Wrap a key.
    pub fn new(s: impl Into<String>) -> Self {
        Secret(Arc::from(s.into()))
    }

    /// The key itself, for an `Authorization` header and nothing else.
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("<redacted>")
    }
}

impl fmt::Display for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("<redacted>")
    }
}

/// Everything needed to call one model on one endpoint. Serialisable without the key: the
/// manifest stores the name of the variable it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Endpoint {
    /// Protocol.
    pub provider: Provider,
    /// Base URL (`https://api.openai.com/v1`, `http://localhost:8000/v1`, `https://api.anthropic.com`).
    pub base_url: String,
    /// Model name as the server knows it.
    pub model: String,
    /// The environment variable holding the key (`None`: the server needs no key).
    pub api_key_env: Option<String>,
    /// The key, read from `api_key_env` when the endpoint is built.
    #[serde(skip)]
    pub api_key: Option<Secret>,
    /// Requests in flight at once to this base URL (shared by every component using it).
    pub max_concurrency: usize,
    /// Per-request timeout.
    #[serde(with = "duration_secs")]
    pub timeout: Duration,
    /// Retries after the first try.
    pub max_retries: u32,
    /// How images are prepared.
    pub images: ImagePolicy,
}

mod duration_secs {
    use std::time::Duration;

    use serde::{Deserialize, Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        let secs = f64::deserialize(d)?;
        Ok(Duration::from_secs_f64(secs.max(0.0)))
    }
}

/// Why an endpoint could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EndpointError {
    /// The key's environment variable is unset or empty.
    #[error("the API key variable {var} is not set (export {var}=... for {model} at {base_url})")]
    MissingKey {
        /// The variable.
        var: String,
        /// The model.
        model: String,
        /// The base URL.
        base_url: String,
    },
    /// The base URL is not http(s).
    #[error("base URL {0:?} must start with http:// or https://")]
    BadUrl(String),
}

impl Endpoint {
    /// An endpoint with the defaults for `provider`: 8 requests in flight, 120 s timeout, 5
    /// retries, OS-Oracle's image policy.
    pub fn new(provider: Provider, base_url: impl Into<String>, model: impl Into<String>, api_key_env: Option<String>) -> Self {
        Endpoint {
            provider,
            base_url: base_url.into().trim_end_matches('/').to_string(),
            model: model.into(),
            api_key_env,
            api_key: None,
            max_concurrency: 8,
            timeout: Duration::from_secs(120),
            max_retries: 5,
            images: ImagePolicy::OS_ORACLE_API,
        }
    }

    /// Read the key from the environment; fail with the variable's name when it is missing.
    pub fn with_key_from_env(mut self) -> Result<Self, EndpointError> {
        if !(self.base_url.starts_with("http://") || self.base_url.starts_with("https://")) {
            return Err(EndpointError::BadUrl(self.base_url.clone()));
        }
        if let Some(var) = self.api_key_env.clone().filter(|v| !v.is_empty()) {
            match std::env::var(&var) {
                Ok(k) if !k.trim().is_empty() => self.api_key = Some(Secret::new(k.trim())),
                _ => return Err(EndpointError::MissingKey { var, model: self.model.clone(), base_url: self.base_url.clone() }),
            }
        }
        Ok(self)
    }
}

/// A message author.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// System prompt.
    System,
    /// The user.
    User,
    /// The model.
    Assistant,
}

/// A part of a message.
#[derive(Debug, Clone, PartialEq)]
pub enum Part {
    /// Text.
    Text(String),
    /// An image.
    Image(ImageData),
}

/// A chat message.
#[derive(Debug, Clone, PartialEq)]
pub struct ChatMessage {
    /// Author.
    pub role: Role,
    /// Parts, in order.
    pub content: Vec<Part>,
}

impl ChatMessage {
    /// A text-only message.
    pub fn text(role: Role, text: impl Into<String>) -> Self {
        ChatMessage { role, content: vec![Part::Text(text.into())] }
    }
}

/// Generation settings; `None` leaves the server's default.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Generation {
    /// Sampling temperature.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    /// Nucleus sampling.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top_p: Option<f64>,
    /// Completion token limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tokens: Option<u32>,
    /// OpenAI's frequency penalty (UI-TARS runs with 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_penalty: Option<f64>,
    /// Ask for token log-probabilities with this many alternatives per position.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top_logprobs: Option<u32>,
    /// Sampling seed, where the server supports one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

/// A provider-neutral chat request.
#[derive(Debug, Clone, PartialEq)]
pub struct ChatRequest {
    /// Messages, in order.
    pub messages: Vec<ChatMessage>,
    /// Settings.
    pub generation: Generation,
}

/// One output token with its log-probability and the top alternatives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TokenLogprob {
    /// The token text.
    pub token: String,
    /// Its log-probability.
    pub logprob: f64,
    /// The most likely alternatives at this position, including the token itself.
    #[serde(default)]
    pub top: Vec<(String, f64)>,
}

/// The model's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChatResponse {
    /// The text of the first choice.
    pub text: String,
    /// Token log-probabilities, when asked for and returned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub logprobs: Option<Vec<TokenLogprob>>,
    /// Why generation stopped.
    #[serde(default)]
    pub finish_reason: Option<String>,
    /// Calls, tokens, latency and cost of this answer (a cache hit counts `cached_calls`).
    #[serde(default)]
    pub usage: Usage,
    /// Failed tries before this answer (never cached: a cache hit had none).
    #[serde(default, skip_serializing)]
    pub faults: Vec<crate::component::CallFault>,
}
