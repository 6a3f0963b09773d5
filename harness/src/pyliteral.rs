//! Python literals (`repr` of dicts, lists, strings, numbers, `True`/`False`/`None`) to and from JSON.
//!
//! Upstream logs often store actions as `str(dict)` rather than JSON:
//! `{'name': 'mobile_use', 'arguments': {'action': 'click', 'coordinate': [462, 1030]}}`.
//! OS-Oracle's `data_formatter._parse_action_str` accepts both through `ast.literal_eval`; this is the
//! subset of `ast.literal_eval` those strings use. Tuples are read as lists.

use serde_json::{Map, Number, Value};

/// Where and why a Python literal could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("python literal, byte {offset}: {message}")]
pub struct PyLiteralError {
    /// Byte offset into the input.
    pub offset: usize,
    /// What was expected.
    pub message: String,
}

/// Parse a Python literal into a JSON value.
pub fn parse(input: &str) -> Result<Value, PyLiteralError> {
    let mut p = Parser { s: input.as_bytes(), src: input, i: 0 };
    p.ws();
    let v = p.value(0)?;
    p.ws();
    if p.i != p.s.len() {
        return Err(p.err("trailing characters after the literal"));
    }
    Ok(v)
}

struct Parser<'a> {
    s: &'a [u8],
    src: &'a str,
    i: usize,
}

const MAX_DEPTH: usize = 64;

impl Parser<'_> {
    fn err(&self, m: &str) -> PyLiteralError {
        PyLiteralError { offset: self.i, message: m.to_string() }
    }

    fn ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) -> bool {
        if self.s.get(self.i) == Some(&c) {
            self.i += 1;
            true
        } else {
            false
        }
    }

    fn value(&mut self, depth: usize) -> Result<Value, PyLiteralError> {
        if depth > MAX_DEPTH {
            return Err(self.err("nesting too deep"));
        }
        match self.s.get(self.i) {
            None => Err(self.err("unexpected end of input")),
            Some(b'{') => self.dict(depth),
            Some(b'[') => self.seq(b']', depth),
            Some(b'(') => self.seq(b')', depth),
            Some(b'\'') | Some(b'"') => Ok(Value::String(self.string()?)),
            Some(c) if c.is_ascii_digit() || *c == b'-' || *c == b'+' || *c == b'.' => self.number(),
            Some(_) => self.word(),
        }
    }

    fn dict(&mut self, depth: usize) -> Result<Value, PyLiteralError> {
        self.i += 1;
        let mut map = Map::new();
        loop {
            self.ws();
            if self.eat(b'}') {
                return Ok(Value::Object(map));
            }
            let key = match self.value(depth + 1)? {
                Value::String(s) => s,
                Value::Number(n) => n.to_string(),
                Value::Bool(b) => if b { "True" } else { "False" }.to_string(),
                _ => return Err(self.err("dict keys must be strings or numbers")),
            };
            self.ws();
            if !self.eat(b':') {
                return Err(self.err("expected ':' after a dict key"));
            }
            self.ws();
            let v = self.value(depth + 1)?;
            map.insert(key, v);
            self.ws();
            if self.eat(b',') {
                continue;
            }
            self.ws();
            if self.eat(b'}') {
                return Ok(Value::Object(map));
            }
            return Err(self.err("expected ',' or '}' in a dict"));
        }
    }

    fn seq(&mut self, close: u8, depth: usize) -> Result<Value, PyLiteralError> {
        self.i += 1;
        let mut items = Vec::new();
        loop {
            self.ws();
            if self.eat(close) {
                return Ok(Value::Array(items));
            }
            items.push(self.value(depth + 1)?);
            self.ws();
            if self.eat(b',') {
                continue;
            }
            self.ws();
            if self.eat(close) {
                return Ok(Value::Array(items));
            }
            return Err(self.err("expected ',' or the closing bracket"));
        }
    }

    fn string(&mut self) -> Result<String, PyLiteralError> {
        let quote = self.s[self.i];
        self.i += 1;
        let mut out = String::new();
        loop {
            let Some(&c) = self.s.get(self.i) else {
                return Err(self.err("unterminated string"));
            };
            if c == quote {
                self.i += 1;
                return Ok(out);
            }
            if c == b'\\' {
                self.i += 1;
                let Some(&e) = self.s.get(self.i) else {
                    return Err(self.err("unterminated escape"));
                };
                self.i += 1;
                match e {
                    b'n' => out.push('\n'),
                    b't' => out.push('\t'),
                    b'r' => out.push('\r'),
                    b'0' => out.push('\0'),
                    b'\\' => out.push('\\'),
                    b'\'' => out.push('\''),
                    b'"' => out.push('"'),
                    b'x' => out.push(self.hex_escape(2)?),
                    b'u' => out.push(self.hex_escape(4)?),
                    b'U' => out.push(self.hex_escape(8)?),
                    b'\n' => {}
                    _ => {
                        // Python keeps unknown escapes verbatim: the backslash, then the next
                        // character as it is (copied whole below, which may take several bytes).
                        out.push('\\');
                        self.i -= 1;
                    }
                }
                continue;
            }
            // Copy one UTF-8 character.
            let rest = &self.src[self.i..];
            let ch = rest.chars().next().ok_or_else(|| self.err("invalid utf-8"))?;
            out.push(ch);
            self.i += ch.len_utf8();
        }
    }

    fn hex_escape(&mut self, n: usize) -> Result<char, PyLiteralError> {
        let end = self.i + n;
        let digits = self.src.get(self.i..end).ok_or_else(|| self.err("short hex escape"))?;
        let code = u32::from_str_radix(digits, 16).map_err(|_| self.err("bad hex escape"))?;
        self.i = end;
        char::from_u32(code).ok_or_else(|| self.err("escape is not a unicode scalar value"))
    }

    fn number(&mut self) -> Result<Value, PyLiteralError> {
        let start = self.i;
        while self.i < self.s.len() && matches!(self.s[self.i], b'0'..=b'9' | b'-' | b'+' | b'.' | b'e' | b'E' | b'_') {
            self.i += 1;
        }
        let text: String = self.src[start..self.i].chars().filter(|c| *c != '_').collect();
        if let Ok(i) = text.parse::<i64>() {
            return Ok(Value::Number(i.into()));
        }
        let f: f64 = text.parse().map_err(|_| PyLiteralError { offset: start, message: format!("bad number {text:?}") })?;
        Number::from_f64(f).map(Value::Number).ok_or(PyLiteralError { offset: start, message: "non-finite number".into() })
    }

    fn word(&mut self) -> Result<Value, PyLiteralError> {
        let start = self.i;
        while self.i < self.s.len() && (self.s[self.i].is_ascii_alphanumeric() || self.s[self.i] == b'_') {
            self.i += 1;
        }
        match &self.src[start..self.i] {
            "True" => Ok(Value::Bool(true)),
            "False" => Ok(Value::Bool(false)),
            "None" => Ok(Value::Null),
            "" => Err(self.err("unexpected character")),
            w => Err(PyLiteralError { offset: start, message: format!("unknown name {w:?} (only True, False, None)") }),
        }
    }
}

/// Parse one Python literal at the start of `input`; return it and the byte offset after it
/// (leading whitespace is skipped, trailing text is left for the caller).
pub fn parse_prefix(input: &str) -> Result<(Value, usize), PyLiteralError> {
    let mut p = Parser { s: input.as_bytes(), src: input, i: 0 };
    p.ws();
    let v = p.value(0)?;
    Ok((v, p.i))
}

/// Render a JSON value the way Python's `repr()` prints the equivalent dict/list.
pub fn to_python_repr(v: &Value) -> String {
    let mut out = String::new();
    write_repr(v, &mut out);
    out
}

fn write_repr(v: &Value, out: &mut String) {
    match v {
        Value::Null => out.push_str("None"),
        Value::Bool(b) => out.push_str(if *b { "True" } else { "False" }),
        Value::Number(n) => out.push_str(&python_number(n)),
        Value::String(s) => write_py_str(s, out),
        Value::Array(items) => {
            out.push('[');
            for (i, it) in items.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                write_repr(it, out);
            }
            out.push(']');
        }
        Value::Object(map) => {
            out.push('{');
            for (i, (k, it)) in map.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                write_py_str(k, out);
                out.push_str(": ");
                write_repr(it, out);
            }
            out.push('}');
        }
    }
}

fn python_number(n: &Number) -> String {
    if let Some(i) = n.as_i64() {
        return i.to_string();
    }
    if let Some(u) = n.as_u64() {
        return u.to_string();
    }
    let f = n.as_f64().unwrap_or(f64::NAN);
    if f.fract() == 0.0 && f.abs() < 1e16 {
        format!("{f:.1}")
    } else {
        format!("{f}")
    }
}

/// Python's string repr: single quotes unless the string holds a single quote and no double quote.
fn write_py_str(s: &str, out: &mut String) {
    let quote = if s.contains('\'') && !s.contains('"') { '"' } else { '\'' };
    out.push(quote);
    for c in s.chars() {
        match c {
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c == quote => {
                out.push('\\');
                out.push(c);
            }
            c if (c as u32) < 0x20 || c as u32 == 0x7f => out.push_str(&format!("\\x{:02x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push(quote);
}

/// A Python call with literal arguments, `name(1, 'a', key=[2, 3])`, as datasets store actions
/// (`pyautogui.click(x=0.5, y=0.2)`, ScaleCUA's `click(x=0.3674, y=0.9192)`).
#[derive(Debug, Clone, PartialEq)]
pub struct PyCall {
    /// The dotted name (`pyautogui.click`).
    pub name: String,
    /// Positional arguments, in order.
    pub args: Vec<Value>,
    /// Keyword arguments, in order.
    pub kwargs: Vec<(String, Value)>,
}

impl PyCall {
    /// The keyword argument `key`, else the positional argument at `position`.
    pub fn arg(&self, key: &str, position: usize) -> Option<&Value> {
        self.kwargs.iter().find(|(k, _)| k == key).map(|(_, v)| v).or_else(|| self.args.get(position))
    }

    /// The name after its last dot (`click` for `pyautogui.click`).
    pub fn short_name(&self) -> &str {
        self.name.rsplit('.').next().unwrap_or(&self.name)
    }
}

/// Parse one call statement; trailing text other than a `#` comment is an error.
pub fn parse_call(input: &str) -> Result<PyCall, PyLiteralError> {
    let s = input.trim_start();
    let lead = input.len() - s.len();
    let err = |offset: usize, message: &str| PyLiteralError { offset: lead + offset, message: message.to_string() };
    let name_len = s.find(|c: char| !(c.is_alphanumeric() || c == '_' || c == '.')).unwrap_or(s.len());
    if name_len == 0 {
        return Err(err(0, "expected a function name"));
    }
    let name = s[..name_len].to_string();
    let mut i = name_len + s[name_len..].len() - s[name_len..].trim_start().len();
    if !s[i..].starts_with('(') {
        return Err(err(i, "expected `(` after the function name"));
    }
    i += 1;
    let mut call = PyCall { name, args: Vec::new(), kwargs: Vec::new() };
    loop {
        i += s[i..].len() - s[i..].trim_start().len();
        if s[i..].starts_with(')') {
            let rest = s[i + 1..].trim();
            if !rest.is_empty() && !rest.starts_with('#') {
                return Err(err(i + 1, "unexpected text after the call"));
            }
            return Ok(call);
        }
        // `key=` (but not `key==`) starts a keyword argument.
        let ident_len = s[i..].find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(s.len() - i);
        let after_ident = s[i + ident_len..].trim_start();
        let keyword = ident_len > 0 && !s[i..].starts_with(|c: char| c.is_ascii_digit()) && after_ident.starts_with('=') && !after_ident.starts_with("==");
        if keyword {
            let key = s[i..i + ident_len].to_string();
            i = s.len() - after_ident.len() + 1;
            let (v, used) = parse_prefix(&s[i..]).map_err(|e| err(i + e.offset, &format!("argument {key}: {}", e.message)))?;
            call.kwargs.push((key, v));
            i += used;
        } else {
            let (v, used) = parse_prefix(&s[i..]).map_err(|e| err(i + e.offset, &e.message))?;
            if !call.kwargs.is_empty() {
                return Err(err(i, "positional argument after a keyword argument"));
            }
            call.args.push(v);
            i += used;
        }
        i += s[i..].len() - s[i..].trim_start().len();
        if s[i..].starts_with(',') {
            i += 1;
        } else if !s[i..].starts_with(')') {
            return Err(err(i, "expected `,` or `)`"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn reads_upstream_action_dicts() {
        let v = parse("{'name': 'mobile_use', 'arguments': {'action': 'click', 'coordinate': [462, 1030]}}").unwrap();
        assert_eq!(v, json!({"name": "mobile_use", "arguments": {"action": "click", "coordinate": [462, 1030]}}));
    }

    #[test]
    fn reads_escapes_tuples_and_constants() {
        let v = parse(r#"{"text": 'it\'s "ok"\n', 'xs': (1, -2.5, True, None,), 'u': '\u00e9'}"#).unwrap();
        assert_eq!(v, json!({"text": "it's \"ok\"\n", "xs": [1, -2.5, true, null], "u": "é"}));
    }

    #[test]
    fn unknown_escapes_stay_verbatim_even_before_a_multibyte_character() {
        // Found by the fuzz harness: the escaped character was cut in the middle of its bytes.
        assert_eq!(parse(r"'done\é'").unwrap(), json!("done\\é"));
        assert_eq!(parse(r"'a\qb'").unwrap(), json!("a\\qb"), "as Python keeps `\\q`");
        assert_eq!(parse_prefix("'x\\💥') tail").unwrap(), (json!("x\\💥"), "'x\\💥'".len()));
    }

    #[test]
    fn errors_name_the_offset() {
        let e = parse("{'a': nope}").unwrap_err();
        assert_eq!(e.offset, 6);
        assert!(parse("{'a': 1").is_err());
        assert!(parse("{'a': 1} extra").is_err());
        assert!(parse(&"[".repeat(200)).is_err());
    }

    #[test]
    fn repr_matches_python() {
        let v = json!({"name": "computer_use", "arguments": {"action": "type", "text": "it's", "pixels": -5, "t": 2.0}});
        assert_eq!(to_python_repr(&v), r#"{'name': 'computer_use', 'arguments': {'action': 'type', 'text': "it's", 'pixels': -5, 't': 2.0}}"#);
        assert_eq!(parse(&to_python_repr(&v)).unwrap(), v);
    }
    #[test]
    fn calls_read_positional_and_keyword_literals() {
        let c = parse_call("pyautogui.hotkey(['ctrl', 'c'], interval=0.1)").unwrap();
        assert_eq!(c.name, "pyautogui.hotkey");
        assert_eq!(c.short_name(), "hotkey");
        assert_eq!(c.args, vec![serde_json::json!(["ctrl", "c"])]);
        assert_eq!(c.arg("interval", 9), Some(&serde_json::json!(0.1)));
        let c = parse_call("  click(x=0.3674, y=-0.9192)  # tap").unwrap();
        assert_eq!(c.arg("y", 1), Some(&serde_json::json!(-0.9192)));
        assert_eq!(parse_call("scroll(-3)").unwrap().arg("clicks", 0), Some(&serde_json::json!(-3)));
        assert_eq!(parse_call("terminate(status='success')").unwrap().arg("status", 0), Some(&serde_json::json!("success")));
        for bad in ["click(x=1) extra", "click(x=1", "(1)", "f(a=1, 2)", "f(1 2)"] {
            assert!(parse_call(bad).is_err(), "{bad}");
        }
    }
}
