//! Merging the shard folders of one run (`vp2p bench merge`) into the whole run: its identity,
//! its pairs and its records in the run's order (pair by pair, model by model), from which the
//! summary is the one an unsharded run gives ([`super::summarise`] over the same records in
//! the same order).
//!
//! Refused, naming the folder: a folder that is no shard; shards of different runs (dataset,
//! frames, seed, solver, models, selection, `--latency`, shard count); a shard given twice or
//! missing; two shards holding one pair, or a shard holding a pair that is not its own, or one
//! pair twice (in its run.json or its records); a shard whose records are incomplete (an
//! interrupted shard: resume it first).

use crate::names::Shown;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

use super::record::{PairRecord, RecordKey};
use super::resume::{key_of, RunIdentity};
use super::select::PairJob;
use super::shard::ShardPlan;

/// A shard folder as read back: its `run.json` and the records of its `pairs.csv`.
#[derive(Clone, Debug)]
pub struct ShardRun {
    pub dir: PathBuf,
    pub identity: RunIdentity,
    pub records: Vec<PairRecord>,
}

/// The whole run the shards make.
#[derive(Clone, Debug, PartialEq)]
pub struct MergedRun {
    /// The run's identity without a shard: the merged folder reads as an unsharded run's.
    pub identity: RunIdentity,
    /// Every pair of the run, in order.
    pub jobs: Vec<PairJob>,
    pub labels: Vec<String>,
    pub cameras: Vec<String>,
    pub latency: bool,
    /// The most worker threads a shard ran with.
    pub threads: usize,
    /// The records, pair by pair in the run's order, model by model in `labels` order.
    pub records: Vec<PairRecord>,
}

fn shard_error(dir: &Path, what: String) -> Error {
    Error::Shard { path: dir.to_path_buf(), what }
}

/// The first setting in which two shards differ, as `what WAS, not NOW`.
fn difference(a: &RunIdentity, pa: &ShardPlan, b: &RunIdentity, pb: &ShardPlan) -> Option<String> {
    // As JSON: names and values, the way run.json records them.
    fn text(v: &impl serde::Serialize) -> String {
        serde_json::to_string(v).unwrap_or_default()
    }
    let pairs: [(&str, String, String); 12] = [
        ("the protocol", a.protocol.name().into(), b.protocol.name().into()),
        ("dataset", a.dataset.clone(), b.dataset.clone()),
        ("frames from", a.source.clone(), b.source.clone()),
        ("seed", a.seed.to_string(), b.seed.to_string()),
        ("the PnP solver", a.solver.clone(), b.solver.clone()),
        ("models", text(&a.models), text(&b.models)),
        ("the inference settings", text(&a.settings), text(&b.settings)),
        ("the models in order", pa.labels.join(","), pb.labels.join(",")),
        ("the selection", pa.selection.clone(), pb.selection.clone()),
        ("pairs in the run", pa.selected.to_string(), pb.selected.to_string()),
        ("--latency", pa.latency.to_string(), pb.latency.to_string()),
        ("shards in the run", pa.shard.count.to_string(), pb.shard.count.to_string()),
    ];
    pairs.into_iter().find(|(_, x, y)| x != y).map(|(what, x, y)| format!("{what} {x}, not {y}"))
}

fn pair_name(j: &PairJob) -> String {
    format!("{}/{} camera {}", j.frame.sequence, j.frame.name, j.camera)
}

/// Checks that one shard holds exactly its own pairs and a record of each under every model.
fn check_shard(s: &ShardRun, plan: &ShardPlan) -> Result<()> {
    let own = plan.jobs.len() == plan.shard.len_of(plan.selected)
        && plan.jobs.iter().all(|j| j.pair < plan.selected && plan.shard.holds(j.pair));
    if !own {
        return Err(shard_error(
            &s.dir,
            format!(
                "run.json: the pairs recorded are not those of shard {} of a run of {} pairs",
                plan.shard, plan.selected
            ),
        ));
    }
    let mut seen = HashSet::new();
    if let Some(r) = s.records.iter().find(|r| !seen.insert(r.key())) {
        return Err(shard_error(
            &s.dir,
            format!(
                "pairs.csv holds pair {}/{} camera {} of model '{}' twice",
                r.sequence, r.frame, r.camera, r.model
            ),
        ));
    }
    let keys: HashSet<RecordKey> =
        plan.jobs.iter().flat_map(|j| plan.labels.iter().map(move |l| key_of(j, l))).collect();
    if let Some(r) =
        s.records.iter().find(|r| plan.labels.contains(&r.model) && !keys.contains(&r.key()))
    {
        return Err(shard_error(
            &s.dir,
            format!(
                "pairs.csv holds pair {}/{} camera {}, which is not one of shard {}'s pairs",
                r.sequence, r.frame, r.camera, plan.shard
            ),
        ));
    }
    let have = s.records.iter().filter(|r| keys.contains(&r.key())).count();
    if have < keys.len() {
        return Err(shard_error(&s.dir, format!("shard {} is incomplete: {have} of {} records (go on with its vp2p bench ... --resume)", plan.shard, keys.len())));
    }
    Ok(())
}

/// Merges the shards of one run; see the module docs for what is refused.
pub fn merge(shards: &[ShardRun]) -> Result<MergedRun> {
    let Some(first) = shards.first() else {
        return Err(Error::InvalidInput { what: "no shard folder to merge".into() });
    };
    let plan_of = |s: &ShardRun| {
        s.identity.shard.clone().ok_or_else(|| {
            shard_error(&s.dir, "not a shard: its run.json records no --shard K/N".into())
        })
    };
    let p0 = plan_of(first)?;
    let mut slots: Vec<Option<(&ShardRun, ShardPlan)>> = vec![None; p0.shard.count];
    for s in shards {
        let p = plan_of(s)?;
        if let Some(what) = difference(&first.identity, &p0, &s.identity, &p) {
            return Err(shard_error(
                &s.dir,
                format!("a shard of another run than {}: {what}", first.dir.shown()),
            ));
        }
        let slot = &mut slots[p.shard.index - 1];
        if let Some((other, _)) = slot {
            return Err(shard_error(
                &s.dir,
                format!("shard {} is given twice (also {})", p.shard, other.dir.shown()),
            ));
        }
        *slot = Some((s, p));
    }
    let missing: Vec<String> = (1..=p0.shard.count)
        .filter(|k| slots[k - 1].is_none())
        .map(|k| format!("{k}/{}", p0.shard.count))
        .collect();
    if !missing.is_empty() {
        return Err(Error::InvalidInput {
            what: format!(
                "shard {} missing: a run of {} shards merges from all of them",
                missing.join(", "),
                p0.shard.count
            ),
        });
    }
    let mut owner: HashMap<(String, String, String), &Path> = HashMap::new();
    let mut jobs = Vec::with_capacity(p0.selected);
    let mut by_key: HashMap<RecordKey, &PairRecord> = HashMap::new();
    for (s, plan) in slots.iter().flatten() {
        for j in &plan.jobs {
            if let Some(other) = owner
                .insert((j.frame.sequence.clone(), j.frame.name.clone(), j.camera.clone()), &s.dir)
            {
                if other == s.dir {
                    return Err(shard_error(
                        &s.dir,
                        format!("run.json: pair {} is listed twice", pair_name(j)),
                    ));
                }
                return Err(shard_error(
                    &s.dir,
                    format!("pair {} is also in {}", pair_name(j), other.shown()),
                ));
            }
        }
        check_shard(s, plan)?;
        jobs.extend(plan.jobs.iter().cloned());
        by_key.extend(s.records.iter().map(|r| (r.key(), r)));
    }
    jobs.sort_by_key(|j| j.pair);
    let records = jobs
        .iter()
        .flat_map(|j| p0.labels.iter().map(|l| by_key[&key_of(j, l)].clone()).collect::<Vec<_>>())
        .collect();
    let threads = slots.iter().flatten().map(|(_, p)| p.threads).max().unwrap_or(1);
    Ok(MergedRun {
        identity: RunIdentity { shard: None, ..first.identity.clone() },
        jobs,
        labels: p0.labels.clone(),
        cameras: p0.cameras.clone(),
        latency: p0.latency,
        threads,
        records,
    })
}

#[cfg(test)]
mod tests {
    use super::super::record::Status;
    use super::super::select::FrameId;
    use super::super::shard::Shard;
    use super::super::StageTimes;
    use super::*;

    fn job(i: usize) -> PairJob {
        PairJob {
            pair: i,
            frame: FrameId { sequence: "00".into(), name: format!("{i:06}"), index: i, source: i },
            camera: "2".into(),
        }
    }

    fn record(j: &PairJob, model: &str) -> PairRecord {
        PairRecord {
            model: model.into(),
            sequence: j.frame.sequence.clone(),
            frame: j.frame.name.clone(),
            camera: j.camera.clone(),
            status: Status::NoPose,
            pose_error: None,
            inliers: j.pair,
            correspondences: 0,
            times: StageTimes::default(),
            message: String::new(),
        }
    }

    /// Shard `k` of `n` of a run of `total` pairs under models a and b, complete.
    fn shard(k: usize, n: usize, total: usize) -> ShardRun {
        let all: Vec<PairJob> = (0..total).map(job).collect();
        let s = Shard::new(k, n).unwrap();
        let jobs = s.take(&all);
        let labels = vec!["a".to_string(), "b".to_string()];
        let mut records: Vec<PairRecord> = jobs
            .iter()
            .flat_map(|j| labels.iter().map(|l| record(j, l)).collect::<Vec<_>>())
            .collect();
        records.reverse();
        let plan = ShardPlan {
            shard: s,
            selection: "all".into(),
            selected: total,
            cameras: vec!["2".into()],
            labels,
            latency: false,
            threads: k,
            jobs,
        };
        let identity = RunIdentity {
            protocol: super::super::Protocol::Pairs,
            dataset: "synthetic".into(),
            source: "b00".into(),
            seed: 0,
            models: [("a".to_string(), "o".to_string()), ("b".to_string(), "o".to_string())].into(),
            solver: "upright".into(),
            settings: Default::default(),
            shard: Some(plan),
        };
        ShardRun { dir: PathBuf::from(format!("out/shard-{k}")), identity, records }
    }

    #[test]
    fn shards_merge_into_the_run_in_its_order() {
        let m = merge(&[shard(3, 3, 10), shard(1, 3, 10), shard(2, 3, 10)]).unwrap();
        assert_eq!(m.jobs, (0..10).map(job).collect::<Vec<_>>());
        let order: Vec<(usize, &str)> =
            m.records.iter().map(|r| (r.inliers, r.model.as_str())).collect();
        assert_eq!(order[..4], [(0, "a"), (0, "b"), (1, "a"), (1, "b")]);
        assert_eq!((m.records.len(), m.threads, m.identity.shard.is_none()), (20, 3, true));
        // One shard is the whole run.
        assert_eq!(merge(&[shard(1, 1, 10)]).unwrap().records, m.records);
    }

    #[test]
    fn what_cannot_merge_is_refused_naming_the_folder() {
        let err = |shards: &[ShardRun]| merge(shards).unwrap_err().to_string();
        let e = err(&[shard(1, 3, 10), shard(3, 3, 10)]);
        assert!(e.contains("shard 2/3 missing"), "{e}");
        let e = err(&[shard(1, 2, 10), shard(2, 2, 10), shard(2, 2, 10)]);
        assert!(e.contains("out/shard-2: shard 2/2 is given twice (also out/shard-2)"), "{e}");
        let mut seed = shard(2, 2, 10);
        seed.identity.seed = 4;
        let e = err(&[shard(1, 2, 10), seed]);
        assert!(
            e.contains("out/shard-2: a shard of another run than out/shard-1: seed 0, not 4"),
            "{e}"
        );
        let mut frames = shard(2, 2, 10);
        frames.identity.protocol = super::super::Protocol::Frames;
        let e = err(&[shard(1, 2, 10), frames]);
        assert!(e.contains("the protocol pairs, not frames"), "{e}");
        let e = err(&[shard(1, 2, 10), shard(2, 2, 12)]);
        assert!(e.contains("pairs in the run 10, not 12"), "{e}");
        let e = err(&[shard(1, 2, 10), shard(2, 3, 10)]);
        assert!(e.contains("shards in the run 2, not 3"), "{e}");
        // A pair in two shards: shard 2 claims shard 1's pairs.
        let mut twice = shard(2, 2, 10);
        twice.identity.shard.as_mut().unwrap().jobs = shard(1, 2, 10).identity.shard.unwrap().jobs;
        let e = err(&[shard(1, 2, 10), twice]);
        assert!(e.contains("out/shard-2: pair 00/000000 camera 2 is also in out/shard-1"), "{e}");
        // A record of another shard's pair, an incomplete shard, a folder of a whole run.
        let mut foreign = shard(2, 2, 10);
        foreign.records.push(record(&job(0), "a"));
        assert!(err(&[shard(1, 2, 10), foreign]).contains(
            "pairs.csv holds pair 00/000000 camera 2, which is not one of shard 2/2's pairs"
        ));
        let mut part = shard(2, 2, 10);
        part.records.truncate(3);
        assert!(err(&[shard(1, 2, 10), part])
            .contains("out/shard-2: shard 2/2 is incomplete: 3 of 10 records"));
        // A shard holding one pair twice: in its records, in its run.json.
        let mut doubled = shard(2, 2, 10);
        let again = doubled.records[0].clone();
        doubled.records.push(again);
        let e = err(&[shard(1, 2, 10), doubled]);
        assert!(
            e.contains("out/shard-2") && e.contains("pairs.csv holds pair") && e.contains("twice"),
            "{e}"
        );
        let mut listed = shard(2, 2, 10);
        let jobs = &mut listed.identity.shard.as_mut().unwrap().jobs;
        jobs[1] = jobs[0].clone();
        let e = err(&[shard(1, 2, 10), listed]);
        assert!(e.contains("out/shard-2: run.json: pair") && e.contains("listed twice"), "{e}");
        let mut whole = shard(1, 1, 10);
        whole.identity.shard = None;
        assert!(err(&[whole]).contains("out/shard-1: not a shard"));
        assert!(err(&[]).contains("no shard folder"));
    }
}
