//! Sharding a run (`vp2p bench --shard K/N`): shard K of N takes the pairs at positions
//! K-1, K-1+N, K-1+2N... of the run's order ([`super::select`]). The assignment depends on a
//! pair's position alone, so it is the same whatever the threads, the machine or which pairs
//! fail; the shards of a run are disjoint and cover it, and their sizes differ by at most one
//! pair, each taking its share of every sequence.
//!
//! A shard's `run.json` records its [`ShardPlan`] beside the run's identity: which shard, the
//! whole run's selection, the models in order and the shard's own pairs, so that the shards
//! merge ([`super::merge`]) without the dataset at hand.

use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};

use super::select::PairJob;

/// The most shards a run may be cut into.
pub const MAX_SHARDS: usize = 100_000;

/// Shard `index` (from 1) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Shard `index` of `count`: `1 <= index <= count <= MAX_SHARDS`.
    pub fn new(index: usize, count: usize) -> Result<Self> {
        if !(1..=MAX_SHARDS).contains(&count) || !(1..=count).contains(&index) {
            return Err(Error::InvalidInput {
                what: format!(
                    "shard {index}/{count}: expected K/N with 1 <= K <= N <= {MAX_SHARDS}"
                ),
            });
        }
        Ok(Self { index, count })
    }

    /// Whether the pair at position `pair` of the run belongs to this shard.
    pub fn holds(&self, pair: usize) -> bool {
        pair % self.count == self.index - 1
    }

    /// This shard's pairs of the run's `jobs`, in order.
    pub fn take(&self, jobs: &[PairJob]) -> Vec<PairJob> {
        jobs.iter().filter(|j| self.holds(j.pair)).cloned().collect()
    }

    /// How many of a run's `total` pairs this shard takes.
    pub fn len_of(&self, total: usize) -> usize {
        (total + self.count - self.index) / self.count
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let bad = || Error::InvalidInput {
            what: format!(
                "shard '{s}': expected K/N, two whole numbers with 1 <= K <= N <= {MAX_SHARDS}"
            ),
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n) = (
            k.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        Self::new(k, n)
    }
}

/// What a shard's `run.json` records besides the run's identity.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ShardPlan {
    pub shard: Shard,
    /// The whole run's filters (sequences, frames, cameras, limit), as text.
    pub selection: String,
    /// How many pairs the whole run holds.
    pub selected: usize,
    /// The cameras of each frame, in order.
    pub cameras: Vec<String>,
    /// The models' labels, in the order of the run's `--models` (the summary's rows).
    pub labels: Vec<String>,
    /// One pair at a time (`--latency`): what the stage times mean.
    pub latency: bool,
    /// Worker threads of the shard's run (reported, not compared).
    pub threads: usize,
    /// The shard's pairs, in the run's order.
    pub jobs: Vec<PairJob>,
}

#[cfg(test)]
mod tests {
    use super::super::select::FrameId;
    use super::*;

    fn jobs(n: usize) -> Vec<PairJob> {
        (0..n)
            .map(|i| PairJob {
                pair: i,
                frame: FrameId {
                    sequence: "00".into(),
                    name: format!("{i:06}"),
                    index: i,
                    source: i,
                },
                camera: "2".into(),
            })
            .collect()
    }

    #[test]
    fn shards_are_disjoint_cover_the_run_and_are_balanced() {
        let all = jobs(23);
        for n in [1, 2, 3, 7, 23, 40] {
            let mut seen = vec![0; all.len()];
            for k in 1..=n {
                let shard = Shard::new(k, n).unwrap();
                let part = shard.take(&all);
                assert_eq!(part.len(), shard.len_of(all.len()), "{shard}");
                assert!(
                    part.len() <= all.len().div_ceil(n) && part.len() >= all.len() / n,
                    "{shard}"
                );
                part.iter().for_each(|j| seen[j.pair] += 1);
                assert!(part.windows(2).all(|w| w[0].pair < w[1].pair), "in the run's order");
            }
            assert!(seen.iter().all(|&c| c == 1), "N = {n}: {seen:?}");
        }
    }

    #[test]
    fn specs_parse_within_their_range() {
        assert_eq!("2/5".parse::<Shard>().unwrap(), Shard { index: 2, count: 5 });
        assert_eq!(" 1 / 1 ".parse::<Shard>().unwrap().to_string(), "1/1");
        for bad in ["0/3", "4/3", "1/0", "3", "a/b", "-1/3", "1/3/4", "", "1/100001", "1.5/3"] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains("1 <= K <= N <= 100000"), "{bad}: {e}");
        }
    }
}
