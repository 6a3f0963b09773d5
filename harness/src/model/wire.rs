//! Request bodies and response parsing for the two wire protocols.
//!
//! OpenAI chat completions: images as `image_url` parts with base64 data URIs, the image before the
//! text as OS-Oracle's `_convert_messages_openai` keeps it. Anthropic Messages: system prompts
//! joined into the top-level `system` field, images as base64 `image` blocks, the text of all
//! `text` blocks joined with newlines and trimmed (as `OaiInferencer.predict` does).

use std::hash::BuildHasher as _;
use std::sync::OnceLock;

use serde_json::{json, Map, Value};

use super::{ChatMessage, ChatRequest, Endpoint, ImageData, Part, Provider, Role, TokenLogprob};

/// What went wrong reading a response body.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct WireError(pub String);

fn role_name(r: Role) -> &'static str {
    match r {
        Role::System => "system",
        Role::User => "user",
        Role::Assistant => "assistant",
    }
}

/// How a protocol writes an image's bytes into its body.
#[derive(Debug, Clone, Copy)]
enum ImageText {
    /// `data:MIME;base64,…` (OpenAI's `image_url`).
    DataUri,
    /// The base64 alone (Anthropic's `source.data`).
    Base64,
}

impl ImageText {
    fn prefix(self, img: &ImageData) -> String {
        match self {
            ImageText::DataUri => format!("data:{};base64,", img.mime),
            ImageText::Base64 => String::new(),
        }
    }
}

/// Writes one image part's text as a JSON value (the inline text, or a placeholder for it).
type ImageWriter<'a> = dyn FnMut(&ImageData, ImageText) -> Value + 'a;

fn openai_message(m: &ChatMessage, image: &mut ImageWriter<'_>) -> Value {
    let only_text = m.content.iter().all(|p| matches!(p, Part::Text(_)));
    if m.role == Role::Assistant && only_text {
        let text: String = m.content.iter().filter_map(|p| if let Part::Text(t) = p { Some(t.as_str()) } else { None }).collect();
        return json!({"role": "assistant", "content": text});
    }
    let parts: Vec<Value> = m
        .content
        .iter()
        .map(|p| match p {
            Part::Text(t) => json!({"type": "text", "text": t}),
            Part::Image(img) => json!({"type": "image_url", "image_url": {"url": image(img, ImageText::DataUri)}}),
        })
        .collect();
    json!({"role": role_name(m.role), "content": parts})
}

/// The JSON body for `endpoint` (images inline).
pub fn request_body(endpoint: &Endpoint, req: &ChatRequest) -> Value {
    body_with(endpoint, req, &mut |img, text| {
        let mut s = text.prefix(img).into_bytes();
        img.append_base64(&mut s);
        // Base64 and the prefix are ASCII.
        Value::String(String::from_utf8_lossy(&s).into_owned())
    })
}

/// [`request_body`] serialised: the same bytes as `serde_json::to_vec(&request_body(..))`, made
/// without putting each image's base64 (megabytes a screenshot, several screenshots a request)
/// into a JSON string to be scanned for escapes and copied again. The body is serialised with a
/// placeholder per image, then each image's base64 is written where its placeholder was. Base64
/// and MIME types need no JSON escapes, so the result is what escaping would have given.
pub fn request_bytes(endpoint: &Endpoint, req: &ChatRequest) -> Result<Vec<u8>, WireError> {
    // A placeholder carries a NUL and a per-process random number, so no request text can spell one.
    static NONCE: OnceLock<u64> = OnceLock::new();
    let nonce = *NONCE.get_or_init(|| std::collections::hash_map::RandomState::new().hash_one(std::process::id()));
    let mut images: Vec<(ImageData, ImageText)> = Vec::new();
    let skeleton = body_with(endpoint, req, &mut |img, text| {
        let placeholder = Value::String(format!("\0precritic-image-{nonce:016x}-{}", images.len()));
        images.push((img.clone(), text));
        placeholder
    });
    let skeleton = serde_json::to_vec(&skeleton).map_err(|e| WireError(format!("serialising a request: {e}")))?;
    if images.is_empty() {
        return Ok(skeleton);
    }
    let marker = format!("\"\\u0000precritic-image-{nonce:016x}-");
    let prefixes: Vec<String> = images.iter().map(|(img, text)| text.prefix(img)).collect();
    let payload: usize = images.iter().zip(&prefixes).map(|((img, _), p)| p.len() + img.base64_len()).sum();
    let mut out = Vec::with_capacity(skeleton.len() + payload);
    let finder = memchr::memmem::Finder::new(marker.as_bytes());
    let mut rest = &skeleton[..];
    let mut written = 0;
    while let Some(at) = finder.find(rest) {
        out.extend_from_slice(&rest[..at]);
        let after = &rest[at + marker.len()..];
        let index = memchr::memchr(b'"', after)
            .and_then(|close| Some((close, std::str::from_utf8(&after[..close]).ok()?.parse::<usize>().ok()?)))
            .filter(|(_, index)| *index == written);
        let Some((close, index)) = index else {
            return Err(WireError("an image placeholder in a request body is out of order".into()));
        };
        out.push(b'"');
        out.extend_from_slice(prefixes[index].as_bytes());
        images[index].0.append_base64(&mut out);
        out.push(b'"');
        written += 1;
        rest = &after[close + 1..];
    }
    out.extend_from_slice(rest);
    if written != images.len() {
        return Err(WireError(format!("{} of {} image placeholders were found in a request body", written, images.len())));
    }
    Ok(out)
}

fn body_with(endpoint: &Endpoint, req: &ChatRequest, image: &mut ImageWriter<'_>) -> Value {
    let g = &req.generation;
    match endpoint.provider {
        Provider::OpenAi => {
            let mut body = Map::new();
            body.insert("model".into(), json!(endpoint.model));
            body.insert("messages".into(), Value::Array(req.messages.iter().map(|m| openai_message(m, image)).collect()));
            if let Some(t) = g.temperature {
                body.insert("temperature".into(), json!(t));
            }
            if let Some(p) = g.top_p {
                body.insert("top_p".into(), json!(p));
            }
            if let Some(n) = g.max_tokens {
                body.insert("max_tokens".into(), json!(n));
            }
            if let Some(f) = g.frequency_penalty {
                body.insert("frequency_penalty".into(), json!(f));
            }
            if let Some(k) = g.top_logprobs {
                body.insert("logprobs".into(), json!(true));
                body.insert("top_logprobs".into(), json!(k));
            }
            if let Some(s) = g.seed {
                body.insert("seed".into(), json!(s));
            }
            Value::Object(body)
        }
        Provider::Anthropic => {
            let system: Vec<String> = req
                .messages
                .iter()
                .filter(|m| m.role == Role::System)
                .flat_map(|m| m.content.iter().filter_map(|p| if let Part::Text(t) = p { Some(t.clone()) } else { None }))
                .filter(|t| !t.is_empty())
                .collect();
            let messages: Vec<Value> = req
                .messages
                .iter()
                .filter(|m| m.role != Role::System)
                .map(|m| {
                    let parts: Vec<Value> = m
                        .content
                        .iter()
                        .map(|p| match p {
                            Part::Text(t) => json!({"type": "text", "text": t}),
                            Part::Image(img) => json!({"type": "image", "source": {
                                "type": "base64",
                                "media_type": img.mime,
                                "data": image(img, ImageText::Base64),
                            }}),
                        })
                        .collect();
                    json!({"role": if m.role == Role::Assistant { "assistant" } else { "user" }, "content": parts})
                })
                .collect();
            let mut body = Map::new();
            body.insert("model".into(), json!(endpoint.model));
            // Anthropic requires max_tokens; OS-Oracle's evaluation uses 1024.
            body.insert("max_tokens".into(), json!(g.max_tokens.unwrap_or(1024)));
            if !system.is_empty() {
                body.insert("system".into(), json!(system.join("\n\n")));
            }
            body.insert("messages".into(), Value::Array(messages));
            if let Some(t) = g.temperature {
                body.insert("temperature".into(), json!(t));
            }
            if let Some(p) = g.top_p {
                body.insert("top_p".into(), json!(p));
            }
            Value::Object(body)
        }
    }
}

/// The request as the cache sees it: the body with every image replaced by its content hash.
pub fn cache_view(endpoint: &Endpoint, req: &ChatRequest) -> Value {
    let messages: Vec<Value> = req
        .messages
        .iter()
        .map(|m| {
            let parts: Vec<Value> = m
                .content
                .iter()
                .map(|p| match p {
                    Part::Text(t) => json!({"text": t}),
                    Part::Image(img) => json!({"image_sha256": img.sha256(), "mime": img.mime, "size": [img.size.width, img.size.height]}),
                })
                .collect();
            json!({"role": role_name(m.role), "content": parts})
        })
        .collect();
    json!({
        "provider": endpoint.provider,
        "base_url": endpoint.base_url,
        "model": endpoint.model,
        "messages": messages,
        "generation": req.generation,
    })
}

/// The URL to POST to.
pub fn url(endpoint: &Endpoint) -> String {
    match endpoint.provider {
        Provider::OpenAi => format!("{}/chat/completions", endpoint.base_url),
        Provider::Anthropic => {
            if endpoint.base_url.ends_with("/v1") {
                format!("{}/messages", endpoint.base_url)
            } else {
                format!("{}/v1/messages", endpoint.base_url)
            }
        }
    }
}

/// What a successful response body holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Parsed {
    /// The text.
    pub text: String,
    /// Token log-probabilities.
    pub logprobs: Option<Vec<TokenLogprob>>,
    /// Finish reason.
    pub finish_reason: Option<String>,
    /// Prompt tokens.
    pub input_tokens: u64,
    /// Completion tokens.
    pub output_tokens: u64,
}

fn num(v: &Value, k: &str) -> u64 {
    v.get(k).and_then(Value::as_u64).unwrap_or(0)
}

/// Parse a 2xx response body.
pub fn parse_response(provider: Provider, body: &Value) -> Result<Parsed, WireError> {
    match provider {
        Provider::OpenAi => {
            let choice = body.get("choices").and_then(|c| c.get(0)).ok_or_else(|| WireError("response has no `choices[0]`".into()))?;
            let message = choice.get("message").ok_or_else(|| WireError("response has no `choices[0].message`".into()))?;
            let text = match message.get("content") {
                Some(Value::String(s)) => s.clone(),
                Some(Value::Null) | None => String::new(),
                Some(Value::Array(parts)) => parts.iter().filter_map(|p| p.get("text").and_then(Value::as_str)).collect::<Vec<_>>().join(""),
                Some(other) => return Err(WireError(format!("`choices[0].message.content` is {other}"))),
            };
            let logprobs = choice.get("logprobs").and_then(|l| l.get("content")).and_then(Value::as_array).map(|toks| {
                toks.iter()
                    .map(|t| TokenLogprob {
                        token: t.get("token").and_then(Value::as_str).unwrap_or("").to_string(),
                        logprob: t.get("logprob").and_then(Value::as_f64).unwrap_or(f64::NEG_INFINITY),
                        top: t
                            .get("top_logprobs")
                            .and_then(Value::as_array)
                            .map(|alts| {
                                alts.iter()
                                    .map(|a| {
                                        (
                                            a.get("token").and_then(Value::as_str).unwrap_or("").to_string(),
                                            a.get("logprob").and_then(Value::as_f64).unwrap_or(f64::NEG_INFINITY),
                                        )
                                    })
                                    .collect()
                            })
                            .unwrap_or_default(),
                    })
                    .collect()
            });
            let usage = body.get("usage").cloned().unwrap_or(Value::Null);
            Ok(Parsed {
                text: text.trim().to_string(),
                logprobs,
                finish_reason: choice.get("finish_reason").and_then(Value::as_str).map(str::to_string),
                input_tokens: num(&usage, "prompt_tokens"),
                output_tokens: num(&usage, "completion_tokens"),
            })
        }
        Provider::Anthropic => {
            let blocks = body.get("content").and_then(Value::as_array).ok_or_else(|| WireError("response has no `content` array".into()))?;
            let texts: Vec<&str> =
                blocks.iter().filter(|b| b.get("type").and_then(Value::as_str) == Some("text")).filter_map(|b| b.get("text").and_then(Value::as_str)).collect();
            let usage = body.get("usage").cloned().unwrap_or(Value::Null);
            Ok(Parsed {
                text: texts.join("\n").trim().to_string(),
                logprobs: None,
                finish_reason: body.get("stop_reason").and_then(Value::as_str).map(str::to_string),
                input_tokens: num(&usage, "input_tokens"),
                output_tokens: num(&usage, "output_tokens"),
            })
        }
    }
}

/// The error message an API put in an error body, if any.
pub fn error_message(body: &str) -> Option<String> {
    let v: Value = serde_json::from_str(body).ok()?;
    let e = v.get("error")?;
    match e {
        Value::String(s) => Some(s.clone()),
        _ => e.get("message").and_then(Value::as_str).map(str::to_string),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Generation, ImageData};
    use std::sync::Arc;

    fn req() -> ChatRequest {
        ChatRequest {
            messages: vec![
                ChatMessage::text(Role::System, "You are a helpful assistant."),
                ChatMessage {
                    role: Role::User,
                    content: vec![
                        Part::Image(ImageData::new("image/png", Arc::from(&b"\x89PNG"[..]), "ab".repeat(32), crate::Size::new(1, 1))),
                        Part::Text("judge".into()),
                    ],
                },
            ],
            generation: Generation { temperature: Some(0.2), top_logprobs: Some(5), ..Generation::default() },
        }
    }

    #[test]
    fn openai_body_keeps_the_image_before_the_text() {
        let e = Endpoint::new(Provider::OpenAi, "http://h/v1/", "m", None);
        let b = request_body(&e, &req());
        assert_eq!(b["messages"][1]["content"][0]["type"], "image_url");
        assert!(b["messages"][1]["content"][0]["image_url"]["url"].as_str().unwrap().starts_with("data:image/png;base64,iVBORw"));
        assert_eq!(b["messages"][1]["content"][1]["text"], "judge");
        assert_eq!(b["logprobs"], true);
        assert_eq!(b["top_logprobs"], 5);
        assert_eq!(url(&e), "http://h/v1/chat/completions");
    }

    #[test]
    fn the_spliced_body_is_the_serialised_body_byte_for_byte() {
        let shot = |seed: u8, len: usize| {
            ImageData::new("image/jpeg", (0..len).map(|i| (i as u8).wrapping_mul(seed)).collect::<Vec<u8>>().into(), "cd".repeat(32), crate::Size::new(3, 2))
        };
        let mut r = req();
        // Text that looks like a placeholder (without this process's number) stays text.
        r.messages[1].content.push(Part::Text("\0precritic-image-0000000000000000-0 \"quoted\" \\ é".into()));
        r.messages.push(ChatMessage { role: Role::User, content: vec![Part::Image(shot(7, 1000)), Part::Text("and".into()), Part::Image(shot(13, 4097))] });
        for provider in [Provider::OpenAi, Provider::Anthropic] {
            let e = Endpoint::new(provider, "http://h/v1/", "m", None);
            let expected = serde_json::to_vec(&request_body(&e, &r)).unwrap();
            assert_eq!(String::from_utf8(request_bytes(&e, &r).unwrap()).unwrap(), String::from_utf8(expected).unwrap(), "{provider:?}");
        }
        // And the base64 is the bytes' (4 097 bytes: padding).
        use base64::Engine as _;
        let e = Endpoint::new(Provider::OpenAi, "http://h/v1/", "m", None);
        let body: Value = serde_json::from_slice(&request_bytes(&e, &r).unwrap()).unwrap();
        let url = body["messages"][2]["content"][2]["image_url"]["url"].as_str().unwrap();
        let decoded = base64::engine::general_purpose::STANDARD.decode(url.strip_prefix("data:image/jpeg;base64,").unwrap()).unwrap();
        assert_eq!(decoded, &*shot(13, 4097).bytes);
        let text_only = ChatRequest { messages: vec![ChatMessage::text(Role::User, "hi")], generation: Generation::default() };
        assert_eq!(request_bytes(&e, &text_only).unwrap(), serde_json::to_vec(&request_body(&e, &text_only)).unwrap());
    }

    #[test]
    fn anthropic_body_lifts_the_system_prompt() {
        let e = Endpoint::new(Provider::Anthropic, "https://api.anthropic.com", "claude-x", None);
        let b = request_body(&e, &req());
        assert_eq!(b["system"], "You are a helpful assistant.");
        assert_eq!(b["max_tokens"], 1024);
        assert_eq!(b["messages"].as_array().unwrap().len(), 1);
        assert_eq!(b["messages"][0]["content"][0]["source"]["media_type"], "image/png");
        assert!(b.get("logprobs").is_none());
        assert_eq!(url(&e), "https://api.anthropic.com/v1/messages");
    }

    #[test]
    fn parses_both_response_shapes() {
        let oai = json!({"choices": [{"message": {"content": " Yes "}, "finish_reason": "stop",
            "logprobs": {"content": [{"token": "Yes", "logprob": -0.1, "top_logprobs": [{"token": "Yes", "logprob": -0.1}, {"token": "No", "logprob": -2.4}]}]}}],
            "usage": {"prompt_tokens": 10, "completion_tokens": 2}});
        let p = parse_response(Provider::OpenAi, &oai).unwrap();
        assert_eq!(p.text, "Yes");
        assert_eq!((p.input_tokens, p.output_tokens), (10, 2));
        assert_eq!(p.logprobs.unwrap()[0].top[1], ("No".to_string(), -2.4));
        let ant = json!({"content": [{"type": "text", "text": "A"}, {"type": "text", "text": "B"}], "stop_reason": "end_turn", "usage": {"input_tokens": 3, "output_tokens": 4}});
        assert_eq!(parse_response(Provider::Anthropic, &ant).unwrap().text, "A\nB");
        assert!(parse_response(Provider::OpenAi, &json!({"nope": 1})).is_err());
        assert_eq!(error_message(r#"{"error": {"message": "bad key"}}"#).as_deref(), Some("bad key"));
    }
}
