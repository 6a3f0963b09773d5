//! Shards of a run across machines (`run --shard I/N`); [`crate::merge`] joins them.
//!
//! A cell belongs to shard `hash(task, seed, critic) mod N`, a stable hash ([`crate::rng::derive_seed`],
//! SHA-256 based), so the N shards of one plan are disjoint and together complete whatever
//! machine runs them and in whatever order. Each shard is an ordinary run directory whose settings
//! record the shard, so a directory refuses a command for another shard.

use serde::{Deserialize, Serialize};

use crate::journal::CellKey;

/// Shard `index` of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based.
    pub index: u32,
    /// How many shards.
    pub count: u32,
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// `I/N` (0 ≤ I < N), or `N` alone with the index from `index_from_env` (a Kubernetes
    /// Indexed Job's `JOB_COMPLETION_INDEX`).
    pub fn parse(s: &str, index_from_env: Option<&str>) -> Result<Shard, String> {
        let number = |t: &str, what: &str| t.trim().parse::<u32>().map_err(|_| format!("--shard {s:?}: {what} {t:?} is not a whole number"));
        let (index, count) = match s.split_once('/') {
            Some((i, n)) => (number(i, "the index")?, number(n, "the count")?),
            None => {
                let count = number(s, "the count")?;
                let Some(i) = index_from_env else {
                    return Err(format!("--shard {s:?}: give I/N, or N with JOB_COMPLETION_INDEX set (a Kubernetes Indexed Job)"));
                };
                (number(i, "JOB_COMPLETION_INDEX")?, count)
            }
        };
        if count == 0 || index >= count {
            return Err(format!("--shard {s:?}: the index must be below the count (0 ≤ I < N), got {index}/{count}"));
        }
        Ok(Shard { index, count })
    }

    /// Whether `cell` is this shard's.
    pub fn contains(&self, cell: &CellKey) -> bool {
        let h = crate::rng::derive_seed(&["shard", &cell.task, &cell.seed.to_string(), &cell.critic]);
        h % u64::from(self.count) == u64::from(self.index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(task: &str, seed: u64, critic: &str) -> CellKey {
        CellKey { task: task.into(), seed, agent: "a".into(), critic: critic.into() }
    }

    #[test]
    fn shards_are_disjoint_and_complete() {
        let shards: Vec<Shard> = (0..4).map(|i| Shard { index: i, count: 4 }).collect();
        let mut sizes = [0usize; 4];
        for t in ["contacts.add", "clock.new_alarm", "shop.checkout", "files.move"] {
            for seed in 0..10 {
                for critic in ["none", "rules", "oracle"] {
                    let owners: Vec<usize> = (0..4).filter(|&i| shards[i].contains(&cell(t, seed, critic))).collect();
                    assert_eq!(owners.len(), 1, "{t} {seed} {critic}: {owners:?}");
                    sizes[owners[0]] += 1;
                }
            }
        }
        assert!(sizes.iter().all(|&n| n > 10), "roughly even: {sizes:?}");
        assert_eq!(Shard::parse("2/4", None), Ok(Shard { index: 2, count: 4 }));
        assert_eq!(Shard::parse("4", Some("3")), Ok(Shard { index: 3, count: 4 }));
        assert!(Shard::parse("4/4", None).is_err() && Shard::parse("4", None).is_err() && Shard::parse("x/2", None).is_err());
    }
}
