//! A fast reader of the top-level members of JSON Lines objects, for scoring outputs whose rows
//! are mostly a field nobody scores (`critic_messages`, the whole prompt).
//!
//! [`members_in`] walks one line's object once and returns where the line ends, so lines are
//! never searched for separately. Members the caller asks for come back as raw value bytes (then
//! parsed by `serde_json`, so they are checked in full); every other value is skipped by
//! structure — strings to their closing quote, arrays and objects by depth, literals and numbers
//! by their characters. Skipped values are checked for structure (terminated strings, balanced
//! brackets, valid literals, no raw line break inside a value) but not for every detail of the
//! JSON grammar (other control characters, UTF-8 and escapes inside strings, number syntax). A
//! repeated key keeps its last value, as Python's `json.loads` does.
//!
//! Two things make skipping fast. Strings are searched eight bytes at a time for `"`, `\` and a
//! line break. And the rows of one output file quote the same long prompt text (the header and
//! the action-space specification): a [`Memo`] keeps the last few long strings, and a new string
//! is first compared with the one it starts like, eight bytes at a time, so the shared part is
//! crossed at memory speed and only the rest is searched.

/// Why a line is not a JSON object.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanError {
    /// Byte offset.
    pub at: usize,
    /// What was expected.
    pub message: &'static str,
}

impl std::fmt::Display for ScanError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} at byte {}", self.message, self.at)
    }
}

fn err(at: usize, message: &'static str) -> ScanError {
    ScanError { at, message }
}

/// JSON whitespace except the line break, which ends a JSON Lines record.
fn skip_ws(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && matches!(b[i], b' ' | b'\t' | b'\r') {
        i += 1;
    }
    i
}

/// The index of the first `"`, `\` or line break in `b` from `j`, eight bytes at a time (SWAR:
/// a byte equal to the target makes `x ^ target` zero, and the has-zero-byte trick finds it).
/// Prompt strings hold an escape every dozen bytes or so, too often for a vectorised search's
/// set-up cost to pay off.
fn find_special(b: &[u8], mut j: usize) -> Option<usize> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    const HIGHS: u64 = 0x8080_8080_8080_8080;
    const QUOTES: u64 = 0x2222_2222_2222_2222;
    const BACKSLASHES: u64 = 0x5C5C_5C5C_5C5C_5C5C;
    const NEWLINES: u64 = 0x0A0A_0A0A_0A0A_0A0A;
    let zero_bytes = |x: u64| x.wrapping_sub(ONES) & !x & HIGHS;
    while j + 8 <= b.len() {
        let mut word = [0u8; 8];
        word.copy_from_slice(&b[j..j + 8]);
        let v = u64::from_le_bytes(word);
        let hits = zero_bytes(v ^ QUOTES) | zero_bytes(v ^ BACKSLASHES) | zero_bytes(v ^ NEWLINES);
        if hits != 0 {
            // The lowest flagged byte is exact (false positives only sit above a true one).
            return Some(j + (hits.trailing_zeros() / 8) as usize);
        }
        j += 8;
    }
    b[j..].iter().position(|&c| matches!(c, b'"' | b'\\' | b'\n')).map(|k| j + k)
}

/// How many leading bytes `a` and `b` share: equal 1 KiB blocks first (one vectorised compare
/// each), then narrowing down through 64- and 8-byte blocks to the first differing byte.
fn common_prefix(a: &[u8], b: &[u8]) -> usize {
    let n = a.len().min(b.len());
    let mut i = 0;
    for block in [1024, 64, 8] {
        while i + block <= n && a[i..i + block] == b[i..i + block] {
            i += block;
        }
    }
    while i < n && a[i] == b[i] {
        i += 1;
    }
    i
}

/// Long strings seen recently (raw bytes, quotes included), to cross what a new string shares
/// with one of them. One per worker; it only ever speeds things up, never changes a result.
#[derive(Debug, Default)]
pub struct Memo {
    recent: Vec<Vec<u8>>,
}

impl Memo {
    /// Strings shorter than this are not remembered.
    const MIN_LEN: usize = 1024 + Self::PROBE;
    /// How many are kept (a few prompt shapes per file: mobile, desktop/web, ...).
    const KEEP: usize = 6;
    /// Bytes compared to pick a remembered string: at the start, and again at `DEEP` (prompts of
    /// different platforms share their header but not their action-space specification).
    const PROBE: usize = 48;
    const DEEP: usize = 1024;

    fn same_shape(a: &[u8], b: &[u8]) -> bool {
        a.len() >= Self::MIN_LEN
            && b.len() >= Self::MIN_LEN
            && a[..Self::PROBE] == b[..Self::PROBE]
            && a[Self::DEEP..Self::DEEP + Self::PROBE] == b[Self::DEEP..Self::DEEP + Self::PROBE]
    }

    /// Where scanning may resume in the string opened at `b[i]`: past the part it shares with a
    /// remembered string, at a point that is not in the middle of an escape. `Ok(Some(end))` when
    /// it equals a remembered string outright.
    fn resume(&self, b: &[u8], i: usize) -> Result<(usize, Option<usize>), ScanError> {
        let rest = &b[i..];
        let Some(seen) = self.recent.iter().find(|s| Self::same_shape(s, rest)) else {
            return Ok((i + 1, None));
        };
        let shared = common_prefix(rest, seen);
        if shared == seen.len() {
            return Ok((i, Some(i + shared)));
        }
        // seen[1..shared] is inside the remembered string: no closing quote and no line break.
        // Resume at `shared` unless that byte is escaped (an odd run of backslashes before it).
        let run = seen[1..shared].iter().rev().take_while(|&&c| c == b'\\').count();
        Ok((i + shared - run % 2, None))
    }

    fn remember(&mut self, s: &[u8]) {
        if s.len() < Self::MIN_LEN {
            return;
        }
        if let Some(pos) = self.recent.iter().position(|r| Self::same_shape(r, s)) {
            let slot = &mut self.recent[pos];
            slot.clear();
            slot.extend_from_slice(s);
            return;
        }
        if self.recent.len() == Self::KEEP {
            self.recent.remove(0);
        }
        self.recent.push(s.to_vec());
    }
}

/// `b[i]` is the opening quote; returns the index after the closing one, and whether the string
/// may hold escapes.
fn skip_string(b: &[u8], i: usize, memo: &mut Memo) -> Result<(usize, bool), ScanError> {
    let (mut j, whole) = memo.resume(b, i)?;
    if let Some(end) = whole {
        return Ok((end, true));
    }
    // Crossing a remembered prefix may have crossed escapes; callers only use the flag to decide
    // whether a key needs unescaping, and long strings are never keys that matter.
    let mut escaped = j > i + 1;
    loop {
        match find_special(b, j) {
            Some(k) if b[k] == b'"' => {
                memo.remember(&b[i..k + 1]);
                return Ok((k + 1, escaped));
            }
            Some(k) if b[k] == b'\\' && k + 1 < b.len() && b[k + 1] != b'\n' => {
                escaped = true;
                j = k + 2;
            }
            _ => return Err(err(i, "unterminated string")),
        }
    }
}

fn skip_value(b: &[u8], i: usize, memo: &mut Memo) -> Result<usize, ScanError> {
    match b.get(i) {
        Some(b'"') => skip_string(b, i, memo).map(|(e, _)| e),
        Some(b'{' | b'[') => {
            let mut stack: Vec<u8> = vec![b[i]];
            let mut j = i + 1;
            while let Some(&c) = b.get(j) {
                match c {
                    b'"' => {
                        j = skip_string(b, j, memo)?.0;
                        continue;
                    }
                    b'{' | b'[' => stack.push(c),
                    b'}' | b']' => {
                        let open = stack.pop().ok_or_else(|| err(j, "unbalanced bracket"))?;
                        if (open == b'{') != (c == b'}') {
                            return Err(err(j, "mismatched bracket"));
                        }
                        if stack.is_empty() {
                            return Ok(j + 1);
                        }
                    }
                    b'\n' => return Err(err(j, "the line ends inside a value")),
                    _ => {}
                }
                j += 1;
            }
            Err(err(i, "unterminated array or object"))
        }
        Some(b't') if b[i..].starts_with(b"true") => Ok(i + 4),
        Some(b'f') if b[i..].starts_with(b"false") => Ok(i + 5),
        Some(b'n') if b[i..].starts_with(b"null") => Ok(i + 4),
        // Python's json also reads these.
        Some(b'N') if b[i..].starts_with(b"NaN") => Ok(i + 3),
        Some(b'I') if b[i..].starts_with(b"Infinity") => Ok(i + 8),
        Some(b'-' | b'0'..=b'9') => {
            let mut j = i + 1;
            while j < b.len() && matches!(b[j], b'0'..=b'9' | b'.' | b'e' | b'E' | b'+' | b'-' | b'I' | b'n' | b'f' | b'i' | b't' | b'y') {
                j += 1;
            }
            Ok(j)
        }
        _ => Err(err(i, "expected a JSON value")),
    }
}

/// Walk the object of the JSON Lines record that starts at `buf[start]`. For each member whose
/// key is in `wanted` (compared after unescaping), `out[k]` gets the raw bytes of its value.
/// Returns the index of the line break that ends the record (or `buf.len()`); an error when the
/// record is not one JSON object (the caller finds the line's end itself then).
pub fn members_in<'a>(buf: &'a [u8], start: usize, wanted: &[&str], out: &mut [Option<&'a [u8]>], memo: &mut Memo) -> Result<usize, ScanError> {
    let line = buf;
    let mut i = skip_ws(line, start);
    if line.get(i) != Some(&b'{') {
        return Err(err(i, "expected `{` (a JSON object)"));
    }
    i = skip_ws(line, i + 1);
    if line.get(i) == Some(&b'}') {
        return finish(line, i + 1);
    }
    loop {
        if line.get(i) != Some(&b'"') {
            return Err(err(i, "expected a key"));
        }
        let (key_end, escaped) = skip_string(line, i, memo)?;
        let raw_key = &line[i + 1..key_end - 1];
        let slot = if escaped {
            let key: String = serde_json::from_slice(&line[i..key_end]).map_err(|_| err(i, "invalid key"))?;
            wanted.iter().position(|w| *w == key)
        } else {
            wanted.iter().position(|w| w.as_bytes() == raw_key)
        };
        i = skip_ws(line, key_end);
        if line.get(i) != Some(&b':') {
            return Err(err(i, "expected `:`"));
        }
        let value_start = skip_ws(line, i + 1);
        let end = skip_value(line, value_start, memo)?;
        if let Some(k) = slot {
            out[k] = Some(&line[value_start..end]);
        }
        i = skip_ws(line, end);
        match line.get(i) {
            Some(b',') => i = skip_ws(line, i + 1),
            Some(b'}') => return finish(line, i + 1),
            _ => return Err(err(i, "expected `,` or `}`")),
        }
    }
}

fn finish(line: &[u8], i: usize) -> Result<usize, ScanError> {
    let j = skip_ws(line, i);
    match line.get(j) {
        None | Some(b'\n') => Ok(j),
        Some(_) => Err(err(i, "text after the object")),
    }
}

/// [`members_in`] on a single line.
pub fn members<'a>(line: &'a [u8], wanted: &[&str], out: &mut [Option<&'a [u8]>]) -> Result<(), ScanError> {
    match members_in(line, 0, wanted, out, &mut Memo::default())? {
        end if end == line.len() => Ok(()),
        end => Err(err(end, "a line break inside the line")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get<'a>(line: &'a str, keys: &[&str]) -> Result<Vec<Option<&'a str>>, ScanError> {
        let mut out = vec![None; keys.len()];
        members(line.as_bytes(), keys, &mut out)?;
        Ok(out.into_iter().map(|o| o.map(|b| std::str::from_utf8(b).unwrap())).collect())
    }

    #[test]
    fn reads_wanted_members_and_skips_the_rest() {
        let line = r#" {"critic_messages": [{"role": "user", "content": [{"text": "a \"quoted\" } ] { [ text\\"}]}], "domain" : "web", "pred_label": true, "n": -1.5e3, "x": null, "critic_output": "Verification: \u0059es"} "#;
        let got = get(line, &["domain", "pred_label", "critic_output", "missing"]).unwrap();
        assert_eq!(got, vec![Some("\"web\""), Some("true"), Some("\"Verification: \\u0059es\""), None]);
        // Repeated keys: the last wins, as in Python.
        assert_eq!(get(r#"{"a": 1, "a": 2}"#, &["a"]).unwrap(), vec![Some("2")]);
        assert_eq!(get(r#"{"\u0061": 3}"#, &["a"]).unwrap(), vec![Some("3")]);
        assert_eq!(get("{}", &["a"]).unwrap(), vec![None]);
    }

    #[test]
    fn the_word_search_finds_the_first_special_byte() {
        let mut rng = harness::rng::Rng::new(5);
        for _ in 0..5000 {
            let n = rng.below(40);
            let b: Vec<u8> = (0..n).map(|_| *rng.pick(b"ab\"\\\xff\x00\n ").unwrap()).collect();
            let from = rng.below(n + 1);
            let want = b[from..].iter().position(|&c| matches!(c, b'"' | b'\\' | b'\n')).map(|k| from + k);
            assert_eq!(find_special(&b, from), want, "{b:?} from {from}");
        }
    }

    #[test]
    fn malformed_lines_are_errors() {
        for bad in [
            r#"{"a": "unterminated}"#,
            r#"{"a": [1, 2}"#,
            r#"{"a" 1}"#,
            r#"{"a": 1"#,
            r#"[1]"#,
            r#"{"a": tru}"#,
            r#"{"a": 1} x"#,
            "",
            r#"{"a": 1,}"#,
            "{\"a\": \"x\ny\"}",
            "{\"a\": [1,\n2]}",
        ] {
            assert!(get(bad, &["a"]).is_err(), "{bad:?} should not scan");
        }
    }

    #[test]
    fn records_end_at_their_line_break() {
        let buf = b"{\"a\": 1}\n  {\"a\": \"x\"}  \r\n{\"a\": \"torn\n{\"a\": 3}\n";
        let mut memo = Memo::default();
        let mut out = [None];
        assert_eq!(members_in(buf, 0, &["a"], &mut out, &mut memo).unwrap(), 8);
        assert_eq!(out[0], Some(&b"1"[..]));
        assert_eq!(members_in(buf, 9, &["a"], &mut out, &mut memo).unwrap(), 24);
        // A torn line never swallows the next one: its string stops at the line break.
        assert!(members_in(buf, 25, &["a"], &mut out, &mut memo).is_err());
        assert_eq!(members_in(buf, 37, &["a"], &mut out, &mut memo).unwrap(), 45);
    }

    #[test]
    fn agrees_with_serde_json_on_generated_objects_with_a_shared_memo() {
        let mut rng = harness::rng::Rng::new(9);
        // Long strings that share prefixes of every length, with escapes at the seams.
        let tokens: Vec<&str> = (0..700)
            .map(|i| {
                if i % 13 == 0 {
                    "\\\""
                } else if i % 17 == 0 {
                    "\\\\"
                } else if i % 29 == 0 {
                    "\\n"
                } else {
                    "x"
                }
            })
            .collect();
        let base: String = tokens.concat();
        let mut long = Vec::new();
        for cut in [0, 1, 2, 47, 48, 49, 300, 301, 302, 303, 650, 699] {
            let prefix: String = tokens[..cut].concat();
            for tail in ["", "y", "\\\"", "\\\\", "\\\\\\\"z", "\\u0041"] {
                long.push(format!("\"{prefix}{tail}{}\"", "q".repeat(600)));
            }
        }
        long.push(format!("\"{base}\""));
        let atoms = [
            r#""plain""#,
            r#""with \"escapes\" \\ and \n""#,
            "true",
            "false",
            "null",
            "12",
            "-0.5",
            "[]",
            "{}",
            r#"[1, {"k": "]}"}, "x"]"#,
            r#"{"n": {"m": [null]}}"#,
        ];
        let mut memo = Memo::default();
        for _ in 0..4000 {
            let n = rng.below(6);
            let mut obj = serde_json::Map::new();
            let mut text = String::from("{");
            for k in 0..n {
                let v: String = if rng.chance(0.4) { long[rng.below(long.len())].clone() } else { atoms[rng.below(atoms.len())].to_string() };
                if k > 0 {
                    text.push_str(", ");
                }
                text.push_str(&format!("\"k{k}\": {v}"));
                obj.insert(format!("k{k}"), serde_json::from_str(&v).unwrap());
            }
            text.push('}');
            let keys: Vec<String> = (0..6).map(|k| format!("k{k}")).collect();
            let key_refs: Vec<&str> = keys.iter().map(String::as_str).collect();
            let mut out = vec![None; keys.len()];
            let end = members_in(text.as_bytes(), 0, &key_refs, &mut out, &mut memo).unwrap();
            assert_eq!(end, text.len());
            for (k, g) in keys.iter().zip(out) {
                let parsed = g.map(|s| serde_json::from_slice::<serde_json::Value>(s).unwrap());
                assert_eq!(parsed.as_ref(), obj.get(k), "{text}");
            }
        }
    }
}
