//! One output row: the members scoring reads, found in one structural walk (`jsonscan`), and
//! read as `cal_acc.py` reads them (gold, domain, verdict), plus what precritic adds.

use super::*;

/// The members scoring reads, in [`members`]' slot order.
pub(super) const FIELDS: [&str; 11] =
    ["domain", "pred_label", "critic_output", "critic", "source", "p_yes", "action_type", "image", "error_type", "episode_id", "critic_messages"];

/// A raw JSON string value as text (borrowed when it has no escapes).
pub(super) fn raw_str(raw: &[u8]) -> Result<Cow<'_, str>, String> {
    if raw.len() >= 2 && raw[0] == b'"' && memchr::memchr(b'\\', raw).is_none() {
        return std::str::from_utf8(&raw[1..raw.len() - 1]).map(Cow::Borrowed).map_err(|e| e.to_string());
    }
    serde_json::from_slice::<String>(raw).map(Cow::Owned).map_err(|e| e.to_string())
}

/// A raw value as text, for the functions that look at its first character.
pub(super) fn raw_text(raw: &[u8]) -> Result<&str, String> {
    std::str::from_utf8(raw).map_err(|e| e.to_string())
}

/// What `print(obj.get("critic_output", ""))` prints.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Printed {
    Missing,
    Null,
    Text(String),
    /// The critic output itself (filled in only for rows that are printed).
    Pending,
}

/// One scored row.
#[derive(Debug, Clone)]
pub(super) struct Row<'a> {
    /// The row's `critic`, or `None` for the file's default group.
    pub(super) group: Option<Cow<'a, str>>,
    pub(super) domain: Domain,
    pub(super) gold: bool,
    /// `None`: unreadable verdict.
    pub(super) verdict: Option<bool>,
    pub(super) p_yes: Option<f64>,
    pub(super) consistency: Option<consistency::Polarity>,
    pub(super) action_type: Option<Cow<'a, str>>,
    pub(super) source: Option<Cow<'a, str>>,
    pub(super) error_type: Option<Cow<'a, str>>,
    pub(super) key: RowKey,
    pub(super) printed: Option<Printed>,
}

/// How rows of different critics are matched for paired comparisons: a 64-bit hash of the
/// benchmark row (file, line) for precritic's outputs, of (domain, episode_id, image, current
/// action) for others. (A collision among a million rows has odds of about 3 in 100 million.)
pub type RowKey = u64;

pub(super) fn source_key(file: &str, line: usize) -> RowKey {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    0u8.hash(&mut h);
    file.hash(&mut h);
    line.hash(&mut h);
    h.finish()
}

pub(super) enum LineOutcome<'a> {
    Blank,
    NoGold,
    Row(Row<'a>),
    Bad(BenchError),
}

pub(super) struct FileContext<'a> {
    pub(super) path: &'a Path,
    pub(super) fallback: Fallback,
}

/// `bool(v)` for a JSON number as Python would see it.
pub(super) fn number_truth(text: &str) -> Option<bool> {
    text.parse::<f64>().ok().map(|f| f != 0.0)
}

/// `safe_bool` on a raw JSON value.
pub(super) fn gold_of(t: &str) -> Result<Option<bool>, String> {
    Ok(match t.as_bytes().first() {
        Some(b't') if t == "true" => Some(true),
        Some(b'f') if t == "false" => Some(false),
        Some(b'n') => None,
        Some(b'"') => {
            let s: Cow<str> = serde_json::from_str(t).map_err(|e| e.to_string())?;
            crate::verdict::gold_label(&serde_json::Value::String(s.into_owned()))
        }
        Some(b'-' | b'0'..=b'9') => number_truth(t),
        _ => None,
    })
}

pub(super) fn domain_of(raw: Option<&str>, ctx: &FileContext<'_>) -> Result<Domain, String> {
    let given = match raw {
        None | Some("null") | Some("false") | Some("0") | Some("\"\"") => None,
        Some(t) if t.starts_with('"') => {
            let s: Cow<str> = serde_json::from_str(t).map_err(|e| e.to_string())?;
            Domain::parse(&python_strip(&s).to_lowercase())
        }
        Some(t) => return Err(format!("expected a string, got {t}")),
    };
    Ok(given.unwrap_or_else(|| match ctx.fallback {
        Fallback::Auto => guess_domain_from_filename(ctx.path).unwrap_or(Domain::Unknown),
        Fallback::Fixed(d) => d,
    }))
}

/// Python's `str.strip()` (which also strips U+001C..U+001F).
pub(super) fn python_strip(s: &str) -> &str {
    s.trim_matches(|c: char| c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c))
}

pub(super) fn text_of(raw: Option<&[u8]>) -> Result<(Cow<'_, str>, Printed), String> {
    match raw.map(raw_text).transpose()? {
        None => Ok((Cow::Borrowed(""), Printed::Missing)),
        Some("null") => Ok((Cow::Borrowed(""), Printed::Null)),
        Some(t) if t.starts_with('"') => Ok((raw_str(t.as_bytes())?, Printed::Pending)),
        // `obj.get(...) or ""` scores these as "", and `print` shows them as Python would.
        Some("false") => Ok((Cow::Borrowed(""), Printed::Text("False".into()))),
        Some(t @ ("0" | "[]" | "{}")) => Ok((Cow::Borrowed(""), Printed::Text(t.into()))),
        Some(t) => Err(format!("expected a string, got {}", &t[..t.len().min(40)])),
    }
}

/// The image path and current action quoted in `critic_messages` (upstream rows carry nothing else).
pub(super) fn from_messages(raw: &[u8]) -> (Option<String>, Option<String>) {
    #[derive(Deserialize)]
    struct Msg<'a> {
        #[serde(borrow, default)]
        content: Vec<MsgPart<'a>>,
    }
    #[derive(Deserialize)]
    struct MsgPart<'a> {
        #[serde(borrow, default)]
        text: Option<Cow<'a, str>>,
        #[serde(borrow, default)]
        image: Option<Cow<'a, str>>,
    }
    let Ok(msgs) = serde_json::from_slice::<Vec<Msg>>(raw) else {
        return (None, None);
    };
    let mut image = None;
    let mut action = None;
    for part in msgs.iter().flat_map(|m| &m.content) {
        if let Some(i) = &part.image {
            image = Some(i.to_string());
        }
        if let Some(t) = &part.text {
            if let Some(start) = t.find("Current Action:\n") {
                let rest = &t[start + "Current Action:\n".len()..];
                let end = rest.find("\n\n").unwrap_or(rest.len());
                action = Some(rest[..end].to_string());
            }
        }
    }
    (image, action)
}

/// Score the record that starts at `buf[start]`; returns the outcome and the index of the line
/// break that ends it.
pub(super) fn score_record<'a>(ctx: &FileContext<'_>, line_no: usize, buf: &'a [u8], start: usize, memo: &mut Memo) -> (LineOutcome<'a>, usize) {
    let line_end = |from: usize| memchr::memchr(b'\n', &buf[from..]).map_or(buf.len(), |k| from + k);
    let mut first = start;
    while first < buf.len() && matches!(buf[first], b' ' | b'\t' | b'\r' | b'\x0b' | b'\x0c') {
        first += 1;
    }
    if first == buf.len() || buf[first] == b'\n' {
        return (LineOutcome::Blank, first);
    }
    let mut raw: [Option<&[u8]>; FIELDS.len()] = [None; FIELDS.len()];
    match members_in(buf, start, &FIELDS, &mut raw, memo) {
        Ok(end) => (score_fields(ctx, line_no, raw), end),
        Err(e) => {
            let at = e.at.saturating_sub(start);
            let e = BenchError::row(ctx.path, line_no, None, format!("not a JSON object ({} at byte {at})", e.message));
            (LineOutcome::Bad(e), line_end(start))
        }
    }
}

pub(super) fn score_fields<'a>(ctx: &FileContext<'_>, line_no: usize, raw: [Option<&'a [u8]>; FIELDS.len()]) -> LineOutcome<'a> {
    let bad = |field: Option<&str>, msg: String| LineOutcome::Bad(BenchError::row(ctx.path, line_no, field, msg));
    let [domain, pred_label, critic_output, critic, source, p_yes, action_type, image, error_type, episode_id, critic_messages] = raw;
    let text_field = |field: &'static str, v: Option<&'a [u8]>| -> Result<Option<Cow<'a, str>>, (&'static str, String)> {
        match v {
            None | Some(b"null") => Ok(None),
            Some(b) => raw_str(b).map(Some).map_err(|e| (field, format!("expected a string ({e})"))),
        }
    };
    let gold = match pred_label.map(raw_text).transpose().and_then(|t| t.map(gold_of).transpose()) {
        Ok(Some(Some(g))) => g,
        Ok(_) => return LineOutcome::NoGold,
        Err(e) => return bad(Some("pred_label"), e),
    };
    let domain = match domain.map(raw_text).transpose().and_then(|d| domain_of(d, ctx)) {
        Ok(d) => d,
        Err(e) => return bad(Some("domain"), e),
    };
    let (text, mut printed) = match text_of(critic_output) {
        Ok(t) => t,
        Err(e) => return bad(Some("critic_output"), e),
    };
    let verdict = crate::verdict::extract_verification(&text).map(|v| v == "yes");
    let consistency = verdict.map(|_| consistency::polarity(&text));
    if verdict.is_none() && printed == Printed::Pending {
        printed = Printed::Text(text.to_string());
    }
    #[derive(Deserialize)]
    struct SourceRef<'b> {
        #[serde(borrow)]
        file: Cow<'b, str>,
        line: usize,
    }
    let source: Option<SourceRef<'_>> = match source.filter(|s| *s != b"null") {
        None => None,
        Some(s) => match serde_json::from_slice(s) {
            Ok(v) => Some(v),
            Err(e) => return bad(Some("source"), format!("expected {{\"file\": ..., \"line\": ...}} ({e})")),
        },
    };
    let p_yes = match p_yes.filter(|s| *s != b"null") {
        None => None,
        Some(p) => match raw_text(p).ok().and_then(|t| t.parse::<f64>().ok()) {
            Some(v) => Some(v),
            None => return bad(Some("p_yes"), "expected a number".into()),
        },
    };
    let (image, action_type, critic, error_type) =
        match (text_field("image", image), text_field("action_type", action_type), text_field("critic", critic), text_field("error_type", error_type)) {
            (Ok(a), Ok(b), Ok(c), Ok(d)) => (a, b, c, d),
            (Err((field, e)), ..) | (_, Err((field, e)), ..) | (_, _, Err((field, e)), _) | (.., Err((field, e))) => return bad(Some(field), e),
        };
    let need_messages = source.is_none() || action_type.is_none() || image.is_none();
    let (msg_image, msg_action) = match (need_messages, critic_messages) {
        (true, Some(m)) => from_messages(m),
        _ => (None, None),
    };
    let image = image.or(msg_image.map(Cow::Owned));
    let action_type = action_type.or_else(|| msg_action.as_deref().and_then(action_type_of).map(Cow::Owned));
    let key = match &source {
        Some(s) => source_key(&s.file, s.line),
        None => {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            1u8.hash(&mut h);
            domain.hash(&mut h);
            episode_id.hash(&mut h);
            image.hash(&mut h);
            msg_action.hash(&mut h);
            h.finish()
        }
    };
    let source_folder = image.as_ref().and_then(|i| match i {
        Cow::Borrowed(b) => source_folder(b).map(Cow::Borrowed),
        Cow::Owned(o) => source_folder(o).map(|f| Cow::Owned(f.to_string())),
    });
    LineOutcome::Row(Row {
        group: critic,
        domain,
        gold,
        verdict,
        p_yes,
        consistency,
        action_type,
        source: source_folder,
        error_type,
        key,
        printed: verdict.is_none().then_some(printed),
    })
}
