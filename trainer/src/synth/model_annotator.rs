//! Rationales from a model ([`super::annotate::Annotator`]), through the model client (cache,
//! retries with backoff, bounded concurrency, cost accounting): the prompt is
//! `annotation_prompt.md`, the screenshot goes first as the critic's does.

use std::sync::Mutex;

use harness::model::{Backends, ChatMessage, ChatRequest, Endpoint, Generation, ModelClient, Part, Role};
use harness::{Spec, Usage};

use super::annotate::{AnnotationRequest, Annotator, ANNOTATION_PROMPT};
use super::SynthError;

/// A model that writes rationales, called on a runtime the caller owns.
#[derive(Debug)]
pub struct ModelAnnotator {
    spec: String,
    endpoint: Endpoint,
    generation: Generation,
    client: ModelClient,
    runtime: tokio::runtime::Handle,
    spent: Mutex<Usage>,
}

impl ModelAnnotator {
    /// The annotator a model spec names (`gpt-4o`, `os-oracle:URL`, ...: the API critic kinds).
    pub fn new(spec_text: &str, backends: &Backends, runtime: tokio::runtime::Handle) -> Result<ModelAnnotator, SynthError> {
        let bad = |m: String| SynthError::Usage(format!("--annotator {spec_text:?}: {m}"));
        let spec = Spec::parse(spec_text).map_err(|e| bad(e.to_string()))?;
        let Some((family, default_model)) = critics::api::kind(&spec.name) else {
            return Err(bad(format!("`template`, or a model: {}", critics::api::kind_names())));
        };
        let generation = Generation { temperature: Some(0.2), max_tokens: Some(1024), ..Default::default() };
        let (endpoint, generation) =
            harness::model::backends::resolve(&spec, family, default_model, &backends.config, harness::model::ImagePolicy::OS_ORACLE_API, generation)
                .map_err(|e| bad(e.to_string()))?;
        Ok(ModelAnnotator { spec: spec_text.to_string(), endpoint, generation, client: backends.client.clone(), runtime, spent: Mutex::default() })
    }
}

impl Annotator for ModelAnnotator {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn annotate(&self, requests: &[AnnotationRequest]) -> Vec<Result<String, SynthError>> {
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
                            .chat(&endpoint, ChatRequest { messages, generation }, "synth-annotation")
                            .await
                            .map_err(|e| SynthError::Usage(format!("annotation call: {e}"))),
                    };
                    (i, answer)
                },
                &self.runtime,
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
