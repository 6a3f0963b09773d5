//! Component specs: the serialisable names that build environments, agents and critics.
//!
//! Grammar (one spec):
//! ```text
//! spec   := name [":" arg] ["(" item ("," item)* ")"]
//! item   := key "=" value | spec
//! ```
//! `random:0.3`, `openai:gpt-4o@http://localhost:8000/v1`, `scripted(iel=0.2, heed=0.5)` and
//! `cascade(rules, gpt-4o)` are all specs. A list of specs (`--critics none,rules,random:0.3`) is
//! split on commas outside parentheses. Every run stores its specs, so a run can be rebuilt.

use std::fmt;

/// A parsed component spec.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Spec {
    /// Registered name (`rules`, `scripted`, `openai`).
    pub name: String,
    /// The positional argument after `:`, if any.
    pub arg: Option<String>,
    /// `key=value` parameters, in order.
    pub params: Vec<(String, String)>,
    /// Nested specs (for composites).
    pub children: Vec<Spec>,
}

/// A spec that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("spec {input:?}: {message}")]
pub struct SpecError {
    /// The spec text.
    pub input: String,
    /// What is wrong.
    pub message: String,
}

impl Spec {
    /// A bare name.
    pub fn named(name: impl Into<String>) -> Self {
        Spec { name: name.into(), arg: None, params: vec![], children: vec![] }
    }

    /// Parse one spec.
    pub fn parse(input: &str) -> Result<Spec, SpecError> {
        let err = |m: &str| SpecError { input: input.to_string(), message: m.to_string() };
        let s = input.trim();
        if s.is_empty() {
            return Err(err("empty spec"));
        }
        let (head, inner) = match s.find('(') {
            Some(open) => {
                if !s.ends_with(')') {
                    return Err(err("unbalanced parentheses: expected `)` at the end"));
                }
                (&s[..open], Some(&s[open + 1..s.len() - 1]))
            }
            None => (s, None),
        };
        if head.contains(')') {
            return Err(err("unbalanced parentheses"));
        }
        let (name, arg) = match head.split_once(':') {
            Some((n, a)) => (n.trim(), Some(a.trim().to_string())),
            None => (head.trim(), None),
        };
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')) {
            return Err(err("a name is letters, digits, `-`, `_` or `.`"));
        }
        let mut spec = Spec { name: name.to_string(), arg: arg.filter(|a| !a.is_empty()), params: vec![], children: vec![] };
        if let Some(inner) = inner {
            for item in split_top_level(inner).map_err(|m| err(&m))? {
                let item = item.trim();
                if item.is_empty() {
                    continue;
                }
                match item.split_once('=') {
                    Some((k, v)) if !k.contains('(') && !k.contains(':') => spec.params.push((k.trim().to_string(), v.trim().to_string())),
                    _ => spec.children.push(Spec::parse(item)?),
                }
            }
        }
        Ok(spec)
    }

    /// Parse a comma-separated list of specs.
    pub fn parse_list(input: &str) -> Result<Vec<Spec>, SpecError> {
        let parts = split_top_level(input).map_err(|m| SpecError { input: input.to_string(), message: m })?;
        let specs: Vec<Spec> = parts.iter().filter(|p| !p.trim().is_empty()).map(|p| Spec::parse(p)).collect::<Result<_, _>>()?;
        if specs.is_empty() {
            return Err(SpecError { input: input.to_string(), message: "empty list".into() });
        }
        Ok(specs)
    }

    /// The value of parameter `key`, if given.
    pub fn param(&self, key: &str) -> Option<&str> {
        self.params.iter().rev().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    /// Parameter `key` as a probability in `[0, 1]`, or `default`.
    pub fn probability(&self, key: &str, default: f64) -> Result<f64, SpecError> {
        match self.param(key) {
            None => Ok(default),
            Some(v) => parse_probability(v).map_err(|m| SpecError { input: self.to_string(), message: format!("`{key}`: {m}") }),
        }
    }

    /// Parameter `key` as a finite number within `range`, or `None` when absent. NaN, infinities
    /// and values outside the range are refused with a message naming the parameter: they would
    /// otherwise panic later (`Duration::from_secs_f64(inf)`) or mean nothing.
    pub fn number(&self, key: &str, range: std::ops::RangeInclusive<f64>) -> Result<Option<f64>, SpecError> {
        let Some(v) = self.param(key) else { return Ok(None) };
        parse_number(v, range).map(Some).map_err(|m| SpecError { input: self.to_string(), message: format!("`{key}`: {m}") })
    }

    /// Fail on parameters outside `allowed`, naming the first unknown one.
    pub fn expect_params(&self, allowed: &[&str]) -> Result<(), SpecError> {
        for (k, _) in &self.params {
            if !allowed.contains(&k.as_str()) {
                return Err(SpecError {
                    input: self.to_string(),
                    message: format!("unknown parameter `{k}` (known: {})", if allowed.is_empty() { "none".to_string() } else { allowed.join(", ") }),
                });
            }
        }
        Ok(())
    }
}

/// Read a finite number within `range`.
pub fn parse_number(v: &str, range: std::ops::RangeInclusive<f64>) -> Result<f64, String> {
    let x: f64 = v.trim().parse().map_err(|_| format!("{v:?} is not a number"))?;
    if !x.is_finite() {
        return Err(format!("{v:?} is not a finite number"));
    }
    if !range.contains(&x) {
        return Err(format!("{x} is outside [{}, {}]", range.start(), range.end()));
    }
    Ok(x)
}

/// Read a probability: a number in `[0, 1]`.
pub fn parse_probability(v: &str) -> Result<f64, String> {
    let p: f64 = v.trim().parse().map_err(|_| format!("{v:?} is not a number"))?;
    if (0.0..=1.0).contains(&p) {
        Ok(p)
    } else {
        Err(format!("{p} is not a probability in [0, 1]"))
    }
}

fn split_top_level(s: &str) -> Result<Vec<String>, String> {
    let mut out = vec![];
    let mut depth = 0i32;
    let mut cur = String::new();
    for c in s.chars() {
        match c {
            '(' => depth += 1,
            ')' => {
                depth -= 1;
                if depth < 0 {
                    return Err("unbalanced parentheses".into());
                }
            }
            ',' if depth == 0 => {
                out.push(std::mem::take(&mut cur));
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    if depth != 0 {
        return Err("unbalanced parentheses".into());
    }
    out.push(cur);
    Ok(out)
}

/// A file-system-safe name for a component spec, for folders and files of its outputs
/// (`os-oracle:http://h:8000/v1` becomes `os-oracle_http_h_8000_v1`).
pub fn slug(spec: &str) -> String {
    let mut out = String::with_capacity(spec.len());
    for c in spec.chars() {
        if c.is_ascii_alphanumeric() || matches!(c, '-' | '.' | '=') {
            out.push(c);
        } else if !out.ends_with('_') {
            out.push('_');
        }
    }
    let out = out.trim_matches('_').to_string();
    if out.is_empty() {
        "component".into()
    } else {
        out
    }
}

impl fmt::Display for Spec {
    /// The canonical form: parameters and children in their given order, no spaces but after commas.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)?;
        if let Some(a) = &self.arg {
            write!(f, ":{a}")?;
        }
        if !self.params.is_empty() || !self.children.is_empty() {
            f.write_str("(")?;
            let mut first = true;
            for c in &self.children {
                if !first {
                    f.write_str(", ")?;
                }
                first = false;
                write!(f, "{c}")?;
            }
            for (k, v) in &self.params {
                if !first {
                    f.write_str(", ")?;
                }
                first = false;
                write!(f, "{k}={v}")?;
            }
            f.write_str(")")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slugs_are_path_safe() {
        assert_eq!(slug("os-oracle:http://h:8000/v1"), "os-oracle_http_h_8000_v1");
        assert_eq!(slug("random:0.3"), "random_0.3");
        assert_eq!(slug("cascade(rules, gpt-4o)"), "cascade_rules_gpt-4o");
        assert_eq!(slug("///"), "component");
    }

    fn check(input: &str, canonical: &str) {
        let s = Spec::parse(input).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.to_string(), canonical);
        assert_eq!(Spec::parse(canonical).unwrap(), s);
    }

    #[test]
    fn parses_the_forms_in_use() {
        check("none", "none");
        check("random:0.3", "random:0.3");
        check("openai:gpt-4o@http://localhost:8000/v1", "openai:gpt-4o@http://localhost:8000/v1");
        check("scripted( iel=0.2,heed=0.5 )", "scripted(iel=0.2, heed=0.5)");
        check("cascade(rules, openai:m@http://h:1/v1)", "cascade(rules, openai:m@http://h:1/v1)");
        check("vote(rules, random:0.1, k=2)", "vote(rules, random:0.1, k=2)");
    }

    #[test]
    fn splits_lists_outside_parentheses() {
        let l = Spec::parse_list("none,rules,cascade(rules,random:0.2),random:0.1").unwrap();
        let names: Vec<String> = l.iter().map(|s| s.to_string()).collect();
        assert_eq!(names, ["none", "rules", "cascade(rules, random:0.2)", "random:0.1"]);
    }

    #[test]
    fn rejects_malformed_specs() {
        for bad in ["", "a(b", "a)b", "with space", "x(y))", ","] {
            assert!(Spec::parse_list(bad).is_err(), "{bad:?}");
        }
        let s = Spec::parse("scripted(bogus=1)").unwrap();
        let e = s.expect_params(&["iel"]).unwrap_err();
        assert!(e.message.contains("unknown parameter `bogus`"), "{e}");
        assert!(Spec::parse("x(p=2)").unwrap().probability("p", 0.0).is_err());
    }
}
