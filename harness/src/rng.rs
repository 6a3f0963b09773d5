//! Deterministic randomness that does not depend on any crate's version.
//!
//! Runs must be reproducible from their seeds years later, so precritic owns its generator
//! (SplitMix64, Steele et al. 2014) and derives per-use seeds by hashing labelled parts.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Derive a 64-bit seed from labelled parts (`["cell", task, "7", ...]`). Equal parts give equal
/// seeds on every platform and version.
pub fn derive_seed(parts: &[&str]) -> u64 {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p.as_bytes());
    }
    let d = h.finalize();
    let mut b = [0u8; 8];
    b.copy_from_slice(&d[..8]);
    u64::from_le_bytes(b)
}

/// How the loop derives each attempt's seeds. Stored in the run's settings, so a run directory
/// keeps the scheme it was made with when it is resumed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SeedScheme {
    /// Before 0.2: the agent's seed also hashed the critic's spec, so two critics of one
    /// (task, seed) saw different proposals from the first step. Kept only to resume old runs.
    AgentAndCritic,
    /// Common random numbers: the agent's seed depends on (agent, task, seed, step, attempt) and
    /// never on the critic, so critics of one (task, seed) judge identical proposals until their
    /// trajectories diverge — the paired comparison's premise.
    #[default]
    CommonRandomNumbers,
}

impl SeedScheme {
    /// The scheme of a run directory that predates the field.
    pub fn legacy() -> SeedScheme {
        SeedScheme::AgentAndCritic
    }
}

/// Where one attempt sits: everything its seeds may depend on.
#[derive(Debug, Clone, Copy)]
pub struct AttemptCoordinates<'a> {
    /// The agent's spec.
    pub agent: &'a str,
    /// The critic's spec.
    pub critic: &'a str,
    /// The task id.
    pub task: &'a str,
    /// The cell's seed.
    pub seed: u64,
    /// 1-based step.
    pub step: usize,
    /// 1-based attempt.
    pub attempt: usize,
}

impl AttemptCoordinates<'_> {
    /// The agent's seed for this attempt.
    pub fn agent_seed(&self, scheme: SeedScheme) -> u64 {
        let (seed, step, attempt) = (self.seed.to_string(), self.step.to_string(), self.attempt.to_string());
        match scheme {
            SeedScheme::CommonRandomNumbers => derive_seed(&["agent/v2", self.agent, self.task, &seed, &step, &attempt]),
            SeedScheme::AgentAndCritic => {
                let label = format!("{}|{}", self.agent, self.critic);
                derive_seed(&["agent", &label, self.task, &seed, &step, &attempt])
            }
        }
    }

    /// The critic's seed for this attempt: it may depend on the critic (two `random:P` critics
    /// should not draw alike), and on the agent, as the cell does.
    pub fn critic_seed(&self) -> u64 {
        let label = format!("{}|{}", self.agent, self.critic);
        let (seed, step, attempt) = (self.seed.to_string(), self.step.to_string(), self.attempt.to_string());
        derive_seed(&["critic", &label, self.task, &seed, &step, &attempt])
    }
}

/// A small, fast, splittable generator (SplitMix64).
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator starting from `seed`.
    pub fn new(seed: u64) -> Self {
        Rng { state: seed }
    }

    /// A generator from labelled parts (see [`derive_seed`]).
    pub fn from_parts(parts: &[&str]) -> Self {
        Rng::new(derive_seed(parts))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.next_f64() < p
    }

    /// Uniform in `0..n` (`n > 0`); 0 when `n == 0`.
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        // Lemire's multiply-shift; the tiny bias is irrelevant for simulation.
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Uniform in `lo..=hi`.
    pub fn range(&mut self, lo: i64, hi: i64) -> i64 {
        if hi <= lo {
            return lo;
        }
        lo + self.below((hi - lo + 1) as usize) as i64
    }

    /// A uniformly chosen element.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> Option<&'a T> {
        if items.is_empty() {
            None
        } else {
            items.get(self.below(items.len()))
        }
    }

    /// A standard normal draw (Marsaglia's polar method).
    pub fn normal(&mut self) -> f64 {
        loop {
            let u = 2.0 * self.next_f64() - 1.0;
            let v = 2.0 * self.next_f64() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                return u * (-2.0 * s.ln() / s).sqrt();
            }
        }
    }

    /// A `Gamma(shape, 1)` draw, `shape > 0` (Marsaglia & Tsang 2000; boosted below 1).
    pub fn gamma(&mut self, shape: f64) -> f64 {
        if shape < 1.0 {
            let u = self.next_f64().max(f64::MIN_POSITIVE);
            return self.gamma(shape + 1.0) * u.powf(1.0 / shape);
        }
        let d = shape - 1.0 / 3.0;
        let c = 1.0 / (9.0 * d).sqrt();
        loop {
            let x = self.normal();
            let v = (1.0 + c * x).powi(3);
            if v <= 0.0 {
                continue;
            }
            let u = self.next_f64();
            if u < 1.0 - 0.0331 * x.powi(4) || u.max(f64::MIN_POSITIVE).ln() < 0.5 * x * x + d * (1.0 - v + v.ln()) {
                return d * v;
            }
        }
    }

    /// A `Beta(a, b)` draw.
    pub fn beta(&mut self, a: f64, b: f64) -> f64 {
        let x = self.gamma(a);
        let y = self.gamma(b);
        if x + y == 0.0 {
            0.5
        } else {
            x / (x + y)
        }
    }

    /// A `Binomial(n, p)` draw, exact for any `n`: Bernoulli trials for small `n`, otherwise the
    /// median order statistic of `n` uniforms (a Beta draw) splits the problem in two (Knuth,
    /// TAOCP vol. 2, 3.4.1), so the work grows with `log n`.
    pub fn binomial(&mut self, n: u64, p: f64) -> u64 {
        let (mut n, mut p) = (n, p.clamp(0.0, 1.0));
        let mut successes = 0;
        while n > 64 {
            if p == 0.0 {
                return successes;
            }
            if p == 1.0 {
                return successes + n;
            }
            let a = 1 + n / 2;
            let x = self.beta(a as f64, (n + 1 - a) as f64);
            if x < p {
                // The a smallest uniforms all fall below p; the rest are uniform on (x, 1).
                successes += a;
                n -= a;
                p = (p - x) / (1.0 - x);
            } else {
                // The a - 1 smaller ones are uniform on (0, x).
                n = a - 1;
                p /= x;
            }
        }
        successes + (0..n).filter(|_| self.chance(p)).count() as u64
    }

    /// Shuffle in place (Fisher–Yates).
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i + 1);
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_stable() {
        // Pinned: changing these silently would change every recorded run.
        assert_eq!(derive_seed(&["a", "b"]), derive_seed(&["a", "b"]));
        assert_ne!(derive_seed(&["ab"]), derive_seed(&["a", "b"]));
        let mut r = Rng::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn the_agent_seed_ignores_the_critic_but_not_the_rest() {
        let at = |critic, task, seed, step, attempt| AttemptCoordinates { agent: "scripted", critic, task, seed, step, attempt };
        let crn = SeedScheme::CommonRandomNumbers;
        let base = at("none", "t", 0, 1, 1);
        assert_eq!(base.agent_seed(crn), at("rules", "t", 0, 1, 1).agent_seed(crn), "common random numbers across critics");
        for other in [at("none", "u", 0, 1, 1), at("none", "t", 1, 1, 1), at("none", "t", 0, 2, 1), at("none", "t", 0, 1, 2)] {
            assert_ne!(base.agent_seed(crn), other.agent_seed(crn));
        }
        assert_ne!(base.critic_seed(), at("rules", "t", 0, 1, 1).critic_seed(), "critics draw apart");
        // The legacy scheme reproduces what runs before it derived, so they resume consistently.
        let legacy = derive_seed(&["agent", "scripted|rules", "t", "0", "1", "1"]);
        assert_eq!(at("rules", "t", 0, 1, 1).agent_seed(SeedScheme::AgentAndCritic), legacy);
        assert_ne!(base.agent_seed(SeedScheme::AgentAndCritic), at("rules", "t", 0, 1, 1).agent_seed(SeedScheme::AgentAndCritic));
    }

    #[test]
    fn draws_cover_their_range() {
        let mut r = Rng::new(7);
        let mut seen = [0usize; 5];
        for _ in 0..5000 {
            seen[r.below(5)] += 1;
        }
        assert!(seen.iter().all(|&n| n > 800), "{seen:?}");
        let f: f64 = (0..10000).map(|_| r.next_f64()).sum::<f64>() / 10000.0;
        assert!((f - 0.5).abs() < 0.02);
    }

    #[test]
    fn binomial_draws_have_the_right_mean_and_variance() {
        let mut r = Rng::new(11);
        for (n, p) in [(10u64, 0.3), (1000, 0.5), (1_000_000, 0.02), (738, 0.9)] {
            let k = 4000;
            let xs: Vec<f64> = (0..k).map(|_| r.binomial(n, p) as f64).collect();
            let mean = xs.iter().sum::<f64>() / k as f64;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (k - 1) as f64;
            let (m0, v0) = (n as f64 * p, n as f64 * p * (1.0 - p));
            // Five standard errors of the mean, and 10 % on the variance (4000 draws).
            assert!((mean - m0).abs() < 5.0 * (v0 / k as f64).sqrt(), "n={n} p={p}: mean {mean} vs {m0}");
            assert!((var / v0 - 1.0).abs() < 0.1, "n={n} p={p}: variance {var} vs {v0}");
            assert!(xs.iter().all(|&x| x >= 0.0 && x <= n as f64));
        }
        assert_eq!(r.binomial(500, 0.0), 0);
        assert_eq!(r.binomial(500, 1.0), 500);
    }
}
