//! Prices per million tokens, for cost accounting. The built-in table holds list prices as
//! published by the vendors (late 2025); override or extend it in `precritic.toml` (`[prices]`).
//! Models on your own servers (vLLM, SGLang) cost nothing unless you say so.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// USD per million tokens.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Price {
    /// Prompt tokens.
    pub input_per_mtok: f64,
    /// Completion tokens.
    pub output_per_mtok: f64,
}

impl Price {
    /// The cost of a call.
    pub fn cost(&self, input_tokens: u64, output_tokens: u64) -> f64 {
        (input_tokens as f64 * self.input_per_mtok + output_tokens as f64 * self.output_per_mtok) / 1e6
    }
}

/// Model name (or prefix) to price.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PriceTable {
    prices: BTreeMap<String, Price>,
}

const BUILT_IN: &[(&str, f64, f64)] = &[
    ("gpt-4o", 2.50, 10.00),
    ("gpt-4o-mini", 0.15, 0.60),
    ("gpt-4.1", 2.00, 8.00),
    ("gpt-4.1-mini", 0.40, 1.60),
    ("gpt-5", 1.25, 10.00),
    ("gpt-5-mini", 0.25, 2.00),
    ("o4-mini", 1.10, 4.40),
    ("claude-sonnet-4", 3.00, 15.00),
    ("claude-3-7-sonnet", 3.00, 15.00),
    ("claude-3-5-sonnet", 3.00, 15.00),
    ("claude-opus-4", 15.00, 75.00),
    ("claude-haiku-4", 1.00, 5.00),
    ("gemini-2.5-pro", 1.25, 10.00),
    ("gemini-2.5-flash", 0.30, 2.50),
];

impl Default for PriceTable {
    fn default() -> Self {
        PriceTable { prices: BUILT_IN.iter().map(|(m, i, o)| (m.to_string(), Price { input_per_mtok: *i, output_per_mtok: *o })).collect() }
    }
}

impl PriceTable {
    /// Add or replace prices.
    pub fn extend(&mut self, more: impl IntoIterator<Item = (String, Price)>) {
        self.prices.extend(more);
    }

    /// The price of `model`: an exact entry, else the longest entry that prefixes it
    /// (`gpt-4o-2024-08-06` -> `gpt-4o`), else none.
    pub fn lookup(&self, model: &str) -> Option<Price> {
        if let Some(p) = self.prices.get(model) {
            return Some(*p);
        }
        self.prices.iter().filter(|(k, _)| model.starts_with(k.as_str())).max_by_key(|(k, _)| k.len()).map(|(_, p)| *p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup_prefers_exact_then_longest_prefix() {
        let t = PriceTable::default();
        assert_eq!(t.lookup("gpt-4o-mini").unwrap().input_per_mtok, 0.15);
        assert_eq!(t.lookup("gpt-4o-2024-08-06").unwrap().input_per_mtok, 2.50);
        assert_eq!(t.lookup("gpt-4o-mini-2024-07-18").unwrap().output_per_mtok, 0.60);
        assert!(t.lookup("OS-Oracle-7B").is_none());
        let p = t.lookup("claude-sonnet-4-5-20250929").unwrap();
        assert!((p.cost(1_000_000, 100_000) - 4.5).abs() < 1e-9);
    }
}
