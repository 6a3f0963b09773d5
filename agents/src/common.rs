//! What the model-backed agents share: screenshots as images, the regeneration message.

use harness::model::{image, ImageData, ImagePolicy, Part};
use harness::{ComponentError, Feedback, Screenshot};

/// A screenshot prepared for a request.
pub fn image_part(shot: &Screenshot, policy: ImagePolicy) -> Result<ImageData, ComponentError> {
    image::prepare_screenshot(shot, policy).map_err(|e| ComponentError::fatal(e.to_string()))
}

/// The message that tells an agent its earlier proposals of this step were rejected.
///
/// precritic's regeneration message (the paper only says the agent "is prompted to regenerate"):
/// every rejected or unparseable attempt of the step, oldest first, with the critique that
/// rejected it, then the request for a different action in the agent's own output format.
pub fn regeneration_text(feedback: &[Feedback]) -> Option<String> {
    if feedback.is_empty() {
        return None;
    }
    let mut s = String::from("Your previous proposal for this step was not accepted.\n");
    for (i, f) in feedback.iter().enumerate() {
        s.push_str(&format!("\nRejected proposal {}:\n{}\n", i + 1, f.proposal.raw.trim()));
        match &f.critique {
            Some(c) if !c.text.trim().is_empty() => s.push_str(&format!("Critique:\n{}\n", c.text.trim())),
            Some(_) => s.push_str("Critique: (the critic rejected it without comment)\n"),
            None => s.push_str(&format!("It could not be parsed: {}\n", f.proposal.parse_error.as_deref().unwrap_or("no action found"))),
        }
    }
    s.push_str("\nTake the critique into account and propose a different next action, in the same output format.");
    Some(s)
}

/// The regeneration message as a message part, if this is a regeneration.
pub fn regeneration_part(feedback: &[Feedback]) -> Option<Part> {
    regeneration_text(feedback).map(Part::Text)
}

/// A part of a message whose images are of any kind: prepared [`harness::model::ImageData`]
/// when the agent calls its model, file names when the flywheel exports training data. One
/// builder per agent makes both, so the training prompt is the online prompt.
#[derive(Debug, Clone, PartialEq)]
pub enum Segment<I> {
    /// Text.
    Text(String),
    /// An image.
    Image(I),
}

/// A message of [`Segment`]s.
#[derive(Debug, Clone, PartialEq)]
pub struct Turn<I> {
    /// Author.
    pub role: harness::model::Role,
    /// Parts, in order.
    pub content: Vec<Segment<I>>,
}

impl<I> Turn<I> {
    /// A text-only turn.
    pub fn text(role: harness::model::Role, text: impl Into<String>) -> Self {
        Turn { role, content: vec![Segment::Text(text.into())] }
    }
}

impl Turn<harness::model::ImageData> {
    /// The chat message to send.
    pub fn into_message(self) -> harness::model::ChatMessage {
        let content = self
            .content
            .into_iter()
            .map(|s| match s {
                Segment::Text(t) => Part::Text(t),
                Segment::Image(i) => Part::Image(i),
            })
            .collect();
        harness::model::ChatMessage { role: self.role, content }
    }
}
