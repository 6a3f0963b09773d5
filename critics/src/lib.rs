//! Critics for precritic: the things that judge a proposed action before it runs.
//!
//! # What it owns
//! - Baselines: [`baseline::NoCritic`] (`none`), [`baseline::RandomCritic`] (`random:P`) and the
//!   privileged [`baseline::OracleCritic`] (`oracle`, simulator only).
//! - [`rules::RulesCritic`] (`rules`): checks on the UI tree and history, no model.
//! - The paper's unified prompts ([`prompts`], byte-exact), verdict parsing ([`verdict`], exactly as
//!   OS-Oracle's `cal_acc.py`), API critics ([`api`]), composite critics ([`composite`]), and the
//!   local Qwen2.5-VL critic in candle (`local`, behind the `candle` feature) with what training
//!   needs of the model: LoRA adapters in PEFT's format, a differentiable fused causal attention,
//!   teacher-forced logits, and batched generation (which also serves concurrent online judges).
//! - The reasoning/verdict consistency lexicons ([`consistency`]), the only copy.
//! - OS-Critic Bench offline ([`bench`]): loading, judging, scoring with `cal_acc.py` parity,
//!   comparing, and making benchmarks from runs.
//!
//! # What it must not do
//! - Read step labels, except the critic that declares [`harness::Privilege::StepLabels`] — and
//!   only `oracle` does (a test in this crate checks it).
//!
//! # Feature flags
//! - `candle` (default): the local critic `local:PATH` (candle, tokenizers). CI builds it.
//! - `cuda`: CUDA for the local critic.

pub mod api;
pub mod baseline;
pub mod bench;
pub mod composite;
pub mod consistency;
pub mod gui_critic_r1;
#[cfg(feature = "candle")]
pub mod local;
pub mod outcome;
pub mod prompts;
pub mod rules;
pub mod verdict;

use harness::model::Backends;
use harness::{Critic, Spec, SpecError};

/// Critic names this crate can build, with one line each.
pub const NAMES: &[(&str, &str)] = &[
    ("none", "no critic: every proposal executes (the baseline)"),
    ("rules", "rule checks on the UI tree and history"),
    ("oracle", "privileged: the simulator's step labels (an upper bound)"),
    ("random:P", "rejects a random share P of proposals (a calibration baseline)"),
    ("gpt-4o", "GPT-4o through OpenAI's API (OPENAI_API_KEY)"),
    ("os-oracle:URL", "OS-Oracle-7B on your vLLM/SGLang server"),
    ("qwen2.5-vl:URL", "Qwen2.5-VL on your server"),
    ("qwen3-vl:URL", "Qwen3-VL on your server (0-1000 coordinates)"),
    ("gui-critic-r1:URL", "GUI-Critic-R1 on your server, with its own prompt and <score> answers"),
    ("claude:MODEL", "Claude through Anthropic's API (ANTHROPIC_API_KEY)"),
    ("gemini:MODEL", "Gemini through Google's OpenAI-compatible API (GEMINI_API_KEY)"),
    ("openai:MODEL@URL", "any OpenAI-compatible model (URL optional)"),
    ("local:PATH", "Qwen2.5-VL / OS-Oracle-7B in-process (candle) from a checkpoint directory"),
    ("local-os-oracle:PATH", "the same, named for OS-Oracle-7B checkpoints"),
    ("cascade(A, B)", "A first; B only where A does not reject"),
    ("vote(A, B, C)", "majority of the members' verdicts (tie=yes|no)"),
];

/// Build the critic `spec` names, or `None` when this crate has no critic of that name. Model
/// critics read their keys from the environment now, so a missing key fails here, before any work.
pub fn build(spec: &Spec, backends: &Backends) -> Option<Result<Box<dyn Critic>, SpecError>> {
    let plain = |c: Box<dyn Critic>| -> Result<Box<dyn Critic>, SpecError> {
        spec.expect_params(&[])?;
        if let Some(a) = &spec.arg {
            return Err(SpecError { input: spec.to_string(), message: format!("`{}` takes no argument (got {a:?})", spec.name) });
        }
        Ok(c)
    };
    Some(match spec.name.as_str() {
        "none" => plain(Box::new(baseline::NoCritic)),
        "rules" => plain(Box::new(rules::RulesCritic)),
        "oracle" => plain(Box::new(baseline::OracleCritic)),
        "random" => baseline::RandomCritic::from_spec(spec).map(|c| Box::new(c) as Box<dyn Critic>),
        "cascade" | "vote" => {
            let member = |s: &Spec| -> Result<Box<dyn Critic>, SpecError> {
                build(s, backends).unwrap_or_else(|| Err(SpecError { input: s.to_string(), message: format!("unknown critic `{}`", s.name) }))
            };
            composite::Composite::from_spec(spec, &member).map(|c| Box::new(c) as Box<dyn Critic>)
        }
        "gui-critic-r1" => gui_critic_r1::GuiCriticR1::from_spec(spec, backends).map(|c| Box::new(c) as Box<dyn Critic>),
        #[cfg(feature = "candle")]
        "local" | "local-os-oracle" => local::LocalCritic::from_spec(spec).map(|c| Box::new(c) as Box<dyn Critic>),
        _ => return api::ApiCritic::from_spec(spec, backends).map(|r| r.map(|c| Box::new(c) as Box<dyn Critic>)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness::model::{ClientOptions, ModelClient, ModelConfig};
    use harness::Privilege;

    fn backends() -> Backends {
        Backends { client: ModelClient::new(ClientOptions::default()).unwrap(), config: ModelConfig::default() }
    }

    /// A buildable spec for each entry of [`NAMES`]; an entry this does not know fails the test,
    /// so a new critic cannot skip the privilege check.
    fn instance(template: &str) -> Vec<String> {
        let url = "http://127.0.0.1:9/v1";
        let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/qwen25vl_tiny");
        match template {
            "none" | "rules" | "oracle" => vec![template.to_string()],
            "random:P" => vec!["random:0.5".into()],
            "gpt-4o" => vec!["gpt-4o(key_env=)".into()],
            "os-oracle:URL" | "qwen2.5-vl:URL" | "qwen3-vl:URL" | "gui-critic-r1:URL" => vec![template.replace("URL", url)],
            "claude:MODEL" | "gemini:MODEL" => vec![template.replace("MODEL", "m") + "(key_env=)"],
            "openai:MODEL@URL" => vec![format!("openai:m@{url}(key_env=)")],
            "local:PATH" | "local-os-oracle:PATH" => {
                if cfg!(feature = "candle") {
                    vec![template.replace("PATH", fixture)]
                } else {
                    vec![]
                }
            }
            "cascade(A, B)" => vec!["cascade(rules, none)".into(), "cascade(rules, oracle)".into(), "cascade(oracle, rules)".into()],
            "vote(A, B, C)" => vec!["vote(rules, none, random:0.1)".into(), "vote(rules, oracle, none)".into()],
            other => panic!("no test instance for the registered critic `{other}`: add one here"),
        }
    }

    #[test]
    fn only_the_oracle_and_what_holds_it_are_privileged() {
        let mut checked = 0;
        for (template, _) in NAMES {
            for name in instance(template) {
                let spec = Spec::parse(&name).unwrap();
                let critic = build(&spec, &backends()).expect("listed critics build").unwrap_or_else(|e| panic!("{name}: {e}"));
                let holds_oracle = name == "oracle" || name.contains("oracle)") || name.contains("(oracle") || name.contains(" oracle,");
                assert_eq!(critic.info().privilege, if holds_oracle { Privilege::StepLabels } else { Privilege::None }, "{name}");
                checked += 1;
            }
        }
        assert!(checked >= NAMES.len(), "every registered name was built ({checked})");
    }
    #[test]
    fn specs_are_validated() {
        let b = backends();
        assert!(build(&Spec::parse("random:1.5").unwrap(), &b).unwrap().is_err());
        assert!(build(&Spec::parse("rules:x").unwrap(), &b).unwrap().is_err());
        assert!(build(&Spec::parse("rules(k=1)").unwrap(), &b).unwrap().is_err());
        assert!(build(&Spec::parse("gpt-5").unwrap(), &b).is_none());
        assert!(build(&Spec::parse("cascade(rules)").unwrap(), &b).unwrap().is_err());
        assert!(build(&Spec::parse("os-oracle").unwrap(), &b).unwrap().is_err(), "the URL is required");
        assert_eq!(build(&Spec::parse("random:0.25").unwrap(), &b).unwrap().unwrap().info().spec, "random:0.25");
    }
}
