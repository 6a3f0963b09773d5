//! From component specs to endpoints: the model families, `precritic.toml`, and the shared client.
//!
//! A spec names a family and a model: `gpt-4o`, `claude:claude-sonnet-4-5`, `gemini:gemini-2.5-pro`,
//! `openai:MODEL@URL`, `os-oracle:URL`, `qwen2.5-vl:URL`. Parameters override any field:
//! `url=`, `model=`, `key_env=` (empty for none), `concurrency=`, `timeout=` (seconds),
//! `retries=`, `temperature=`, `max_tokens=`, `logprobs=` (top alternatives to request),
//! `images=os-oracle|native|qwen`. `precritic.toml` can set per-family defaults and prices:
//!
//! ```toml
//! [endpoints.openai]
//! base_url = "https://my-proxy.example/v1"
//! max_concurrency = 16
//! [endpoints.local]
//! base_url = "http://gpu-box:8000/v1"
//! [prices."OS-Oracle-7B"]
//! input_per_mtok = 0.0
//! output_per_mtok = 0.0
//! [retry]
//! backoff_base_s = 1.0    # the first retry waits up to this long, doubling per retry
//! backoff_max_s = 60.0    # and never longer (Retry-After is capped here too)
//! ```

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::{Endpoint, Generation, ImagePolicy, ModelClient, Price, Provider};
use crate::geometry::ResizeParams;
use crate::spec::{Spec, SpecError};

/// Where a family's requests go by default.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// OpenAI's API (`OPENAI_API_KEY`; `OPENAI_BASE_URL` overrides the URL).
    OpenAi,
    /// Anthropic's API (`ANTHROPIC_API_KEY`).
    Anthropic,
    /// Google's OpenAI-compatible Gemini endpoint (`GEMINI_API_KEY`).
    Gemini,
    /// A model you serve (vLLM, SGLang): the URL is required, no key unless `key_env=` names one.
    Local,
}

impl Family {
    /// The `[endpoints.NAME]` section that configures it.
    pub fn config_name(self) -> &'static str {
        match self {
            Family::OpenAi => "openai",
            Family::Anthropic => "anthropic",
            Family::Gemini => "gemini",
            Family::Local => "local",
        }
    }
}

/// Overrides for a family, from `precritic.toml`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndpointDefaults {
    /// Base URL.
    pub base_url: Option<String>,
    /// Variable holding the key (empty string: none).
    pub api_key_env: Option<String>,
    /// Requests in flight at once.
    pub max_concurrency: Option<usize>,
    /// Timeout in seconds.
    pub timeout_s: Option<f64>,
    /// Retries after the first try.
    pub max_retries: Option<u32>,
}

/// `precritic.toml`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Per-family defaults.
    #[serde(default)]
    pub endpoints: BTreeMap<String, EndpointDefaults>,
    /// Extra or replacement prices.
    #[serde(default)]
    pub prices: BTreeMap<String, Price>,
    /// Backoff between retried calls.
    #[serde(default)]
    pub retry: RetryConfig,
}

/// `[retry]` in `precritic.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RetryConfig {
    /// The first backoff's ceiling, in seconds (default 1).
    #[serde(default)]
    pub backoff_base_s: Option<f64>,
    /// The longest wait, in seconds (default 60).
    #[serde(default)]
    pub backoff_max_s: Option<f64>,
}

impl RetryConfig {
    /// The client options these settings give, on top of `base`.
    pub fn apply(&self, mut base: super::ClientOptions) -> super::ClientOptions {
        if let Some(b) = self.backoff_base_s {
            base.backoff_base = Duration::from_secs_f64(b);
        }
        if let Some(m) = self.backoff_max_s {
            base.backoff_max = Duration::from_secs_f64(m);
        }
        base
    }
}

/// Why a config file could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ConfigError {
    /// The file.
    pub path: String,
    /// What is wrong (with line and column from the TOML parser).
    pub message: String,
}

impl ModelConfig {
    /// Read a config file.
    pub fn load(path: &Path) -> Result<ModelConfig, ConfigError> {
        let err = |message: String| ConfigError { path: path.display().to_string(), message };
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let config: ModelConfig = toml::from_str(&text).map_err(|e| err(e.to_string()))?;
        for (field, v) in [("retry.backoff_base_s", config.retry.backoff_base_s), ("retry.backoff_max_s", config.retry.backoff_max_s)] {
            if let Some(v) = v {
                if !(0.0..=3600.0).contains(&v) {
                    return Err(err(format!("`{field}`: {v} is not a number of seconds in [0, 3600]")));
                }
            }
        }
        for (family, d) in &config.endpoints {
            if let Some(t) = d.timeout_s {
                if !TIMEOUT_RANGE_S.contains(&t) {
                    return Err(err(format!(
                        "`endpoints.{family}.timeout_s`: {t} is outside [{}, {}] seconds",
                        TIMEOUT_RANGE_S.start(),
                        TIMEOUT_RANGE_S.end()
                    )));
                }
            }
        }
        Ok(config)
    }
}

/// What model components need to make calls: the shared client and the configuration.
#[derive(Debug, Clone)]
pub struct Backends {
    /// The client (shared limits, cache, prices).
    pub client: ModelClient,
    /// `precritic.toml`.
    pub config: ModelConfig,
}

fn param_err(spec: &Spec, message: String) -> SpecError {
    SpecError { input: spec.to_string(), message }
}

fn parse_param<T: std::str::FromStr>(spec: &Spec, key: &str) -> Result<Option<T>, SpecError> {
    match spec.param(key) {
        None => Ok(None),
        Some(v) => v.trim().parse().map(Some).map_err(|_| param_err(spec, format!("`{key}`: {v:?} is not a valid value"))),
    }
}

/// Call timeouts a spec or `precritic.toml` may set, in seconds: a millisecond to a day.
pub const TIMEOUT_RANGE_S: std::ops::RangeInclusive<f64> = 0.001..=86_400.0;

/// The parameters every model-backed spec accepts.
pub const ENDPOINT_PARAMS: &[&str] =
    &["url", "model", "key_env", "concurrency", "timeout", "retries", "temperature", "max_tokens", "logprobs", "images", "top_p"];

/// Split a positional argument `MODEL@URL` (or `URL`, or `MODEL`).
fn split_arg(arg: Option<&str>) -> (Option<String>, Option<String>) {
    match arg {
        None => (None, None),
        Some(a) if a.starts_with("http://") || a.starts_with("https://") => (None, Some(a.to_string())),
        Some(a) => match a.split_once('@') {
            Some((m, u)) => (Some(m.to_string()).filter(|m| !m.is_empty()), Some(u.to_string())),
            None => (Some(a.to_string()), None),
        },
    }
}

/// Resolve `spec` (of `family`, with `default_model`) into an endpoint with its key read from the
/// environment, and the generation settings the spec asks for on top of `generation`.
pub fn resolve(
    spec: &Spec,
    family: Family,
    default_model: Option<&str>,
    config: &ModelConfig,
    images: ImagePolicy,
    mut generation: Generation,
) -> Result<(Endpoint, Generation), SpecError> {
    let defaults = config.endpoints.get(family.config_name()).cloned().unwrap_or_default();
    let (arg_model, arg_url) = split_arg(spec.arg.as_deref());
    let model = spec
        .param("model")
        .map(str::to_string)
        .or(arg_model)
        .or_else(|| default_model.map(str::to_string))
        .ok_or_else(|| param_err(spec, "name the model (`family:MODEL` or `model=`)".into()))?;
    let env_url = match family {
        Family::OpenAi => std::env::var("OPENAI_BASE_URL").ok().filter(|u| !u.is_empty()),
        _ => None,
    };
    let url = spec.param("url").map(str::to_string).or(arg_url).or(defaults.base_url.clone()).or(env_url).or_else(|| match family {
        Family::OpenAi => Some("https://api.openai.com/v1".into()),
        Family::Anthropic => Some("https://api.anthropic.com".into()),
        Family::Gemini => Some("https://generativelanguage.googleapis.com/v1beta/openai".into()),
        Family::Local => None,
    });
    let url = url.ok_or_else(|| param_err(spec, format!("`{}` needs the URL of your server (`{}:http://HOST:PORT/v1` or `url=`)", spec.name, spec.name)))?;
    let key_env = spec.param("key_env").map(str::to_string).or(defaults.api_key_env.clone()).or_else(|| match family {
        Family::OpenAi => Some("OPENAI_API_KEY".into()),
        Family::Anthropic => Some("ANTHROPIC_API_KEY".into()),
        Family::Gemini => Some("GEMINI_API_KEY".into()),
        Family::Local => None,
    });
    let provider = if family == Family::Anthropic { Provider::Anthropic } else { Provider::OpenAi };
    let mut e = Endpoint::new(provider, url, model, key_env.filter(|k| !k.is_empty()));
    e.images = match spec.param("images") {
        None => images,
        Some("os-oracle") => ImagePolicy::OS_ORACLE_API,
        Some("native") => ImagePolicy::NATIVE_PNG,
        Some("qwen") => ImagePolicy { resize: Some(ResizeParams::QWEN_DEFAULT), jpeg_quality: None },
        Some(other) => return Err(param_err(spec, format!("`images`: {other:?} is not os-oracle, native or qwen"))),
    };
    if let Some(c) = parse_param::<usize>(spec, "concurrency")?.or(defaults.max_concurrency) {
        e.max_concurrency = c.max(1);
    }
    let timeout = match spec.number("timeout", TIMEOUT_RANGE_S)? {
        Some(t) => Some(t),
        None => match defaults.timeout_s {
            Some(t) if !TIMEOUT_RANGE_S.contains(&t) => {
                return Err(param_err(spec, format!("the configured timeout {t} s is outside [{}, {}] s", TIMEOUT_RANGE_S.start(), TIMEOUT_RANGE_S.end())))
            }
            t => t,
        },
    };
    if let Some(t) = timeout {
        e.timeout = Duration::from_secs_f64(t);
    }
    if let Some(r) = parse_param::<u32>(spec, "retries")?.or(defaults.max_retries) {
        e.max_retries = r;
    }
    if let Some(t) = spec.number("temperature", 0.0..=10.0)? {
        generation.temperature = Some(t);
    }
    if let Some(p) = spec.number("top_p", 0.0..=1.0)? {
        generation.top_p = Some(p);
    }
    if let Some(m) = parse_param::<u32>(spec, "max_tokens")? {
        generation.max_tokens = Some(m);
    }
    if let Some(k) = parse_param::<u32>(spec, "logprobs")? {
        generation.top_logprobs = (k > 0).then_some(k);
    }
    let e = e.with_key_from_env().map_err(|err| param_err(spec, err.to_string()))?;
    Ok((e, generation))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolves_families_and_overrides() {
        let cfg = ModelConfig::default();
        let s = Spec::parse("openai:my-model@http://127.0.0.1:9/v1").unwrap();
        let (e, _) =
            resolve(&Spec { params: vec![("key_env".into(), "".into())], ..s }, Family::OpenAi, None, &cfg, ImagePolicy::OS_ORACLE_API, Generation::default())
                .unwrap();
        assert_eq!((e.base_url.as_str(), e.model.as_str(), e.api_key_env.clone()), ("http://127.0.0.1:9/v1", "my-model", None));

        let s = Spec::parse("os-oracle(url=http://gpu:8000/v1, temperature=0, logprobs=5, concurrency=3)").unwrap();
        let (e, g) = resolve(&s, Family::Local, Some("OS-Oracle-7B"), &cfg, ImagePolicy::OS_ORACLE_API, Generation::default()).unwrap();
        assert_eq!((e.model.as_str(), e.max_concurrency, e.api_key_env.clone()), ("OS-Oracle-7B", 3, None));
        assert_eq!((g.temperature, g.top_logprobs), (Some(0.0), Some(5)));

        let s = Spec::parse("os-oracle").unwrap();
        let err = resolve(&s, Family::Local, Some("OS-Oracle-7B"), &cfg, ImagePolicy::OS_ORACLE_API, Generation::default()).unwrap_err();
        assert!(err.message.contains("needs the URL"), "{err}");

        let s = Spec::parse("claude:claude-sonnet-4-5(key_env=PRECRITIC_TEST_NO_SUCH_KEY)").unwrap();
        let err = resolve(&s, Family::Anthropic, None, &cfg, ImagePolicy::OS_ORACLE_API, Generation::default()).unwrap_err();
        assert!(err.message.contains("PRECRITIC_TEST_NO_SUCH_KEY is not set"), "{err}");
    }

    #[test]
    fn config_files_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("precritic.toml");
        std::fs::write(
            &p,
            "[endpoints.local]\nbase_url = \"http://h:1/v1\"\nmax_concurrency = 4\n[prices.\"x\"]\ninput_per_mtok = 1.0\noutput_per_mtok = 2.0\n",
        )
        .unwrap();
        let c = ModelConfig::load(&p).unwrap();
        assert_eq!(c.endpoints["local"].max_concurrency, Some(4));
        std::fs::write(&p, "[endpoints.local]\nbase_ur = \"typo\"\n").unwrap();
        let e = ModelConfig::load(&p).unwrap_err();
        assert!(e.message.contains("base_ur") && e.message.contains("line 2"), "{e}");
    }
}
