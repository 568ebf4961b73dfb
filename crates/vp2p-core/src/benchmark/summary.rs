//! The published table's figures per model over a run's records.
//!
//! Over the selected pairs, in selection order (so sums do not depend on which pair finished
//! first, and a resumed run gives the very same figures): pairs, failed (no pose, or an
//! error), Acc, RTE / RRE / geodesic RRE mean, std, median over the pairs with a pose, each
//! metric's own share under its threshold, the same statistics over the successful pairs only
//! (labelled so), and the median time of each stage.

use std::collections::HashMap;

use serde::Serialize;

use crate::metrics::{self, ErrorStats, PoseError, Summary, ACC_MAX_RRE_DEG, ACC_MAX_RTE_M};
use crate::support::is_low_support;

use super::record::{PairRecord, RecordKey, Status};
use super::resume::key_of;
use super::select::PairJob;

/// One metric over a run: mean, std (population), median over the pairs with a pose, and the
/// share of all pairs (failed ones count as above) under `threshold`. NaN (null in JSON) when
/// no pair has a pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MetricStats {
    pub mean: f64,
    pub std: f64,
    pub median: f64,
    pub acc: f64,
    pub threshold: f64,
}

/// Median time of each stage, milliseconds, over the pairs with a pose (a pipeline that finds
/// no pose may stop early and report no stage times), or, when none has one, over the pairs
/// the registrar ran on; never over the pairs that failed with an error. NaN (null in JSON)
/// when there are none.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TimeMedians {
    pub load: f64,
    pub preprocess: f64,
    pub plan: f64,
    pub network: f64,
    #[serde(rename = "match")]
    pub match_: f64,
    pub pnp: f64,
    pub refine: f64,
    pub total: f64,
}

/// A model's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelSummary {
    pub model: String,
    /// Selected pairs with a record.
    pub pairs: usize,
    /// Pairs without a pose: `no_pose + errors`.
    pub failed: usize,
    pub no_pose: usize,
    pub errors: usize,
    /// Selected pairs with no record yet (an interrupted run).
    pub missing: usize,
    /// Share of `pairs` with RTE < 2 m and RRE < 5 deg.
    pub acc: f64,
    pub rte_m: MetricStats,
    /// The published form (sum of absolute 'xzy' Euler angles).
    pub rre_deg: MetricStats,
    pub rre_geodesic_deg: MetricStats,
    /// Statistics over the successful pairs only (RTE < 2 m and RRE < 5 deg), as some later
    /// papers report them; not the published figures.
    pub successful_only: Option<ErrorStats>,
    /// Pairs with a pose of low support (under [`crate::support::LOW_SUPPORT_SHARE`] of the
    /// matches inliers), and how many of those poses are successes.
    pub low_support: usize,
    pub low_support_successes: usize,
    pub time_ms: TimeMedians,
}

fn metric(
    errors: &[PoseError],
    pairs: usize,
    threshold: f64,
    f: fn(&PoseError) -> f64,
) -> MetricStats {
    let values: Vec<f64> = errors.iter().map(f).collect();
    let under = values.iter().filter(|&&v| v < threshold).count();
    let stats = metrics::Stats::of(&values);
    MetricStats {
        mean: stats.map_or(f64::NAN, |s| s.mean),
        std: stats.map_or(f64::NAN, |s| s.std),
        median: stats.map_or(f64::NAN, |s| s.median),
        acc: if pairs == 0 { 0.0 } else { under as f64 / pairs as f64 },
        threshold,
    }
}

/// Summarises `records` per model (in `models` order) over the pairs of `jobs`; records of
/// pairs outside `jobs` are ignored.
pub fn summarise(records: &[PairRecord], jobs: &[PairJob], models: &[String]) -> Vec<ModelSummary> {
    let by_key: HashMap<RecordKey, &PairRecord> = records.iter().map(|r| (r.key(), r)).collect();
    models
        .iter()
        .map(|model| {
            let recs: Vec<&PairRecord> =
                jobs.iter().filter_map(|j| by_key.get(&key_of(j, model)).copied()).collect();
            let results: Vec<Option<PoseError>> = recs.iter().map(|r| r.pose_error).collect();
            let summary = Summary::of(&results);
            let posed: Vec<PoseError> = results.iter().flatten().copied().collect();
            let any_posed = recs.iter().any(|r| r.status == Status::Posed);
            let ran: Vec<&PairRecord> = recs
                .iter()
                .copied()
                .filter(|r| {
                    if any_posed {
                        r.status == Status::Posed
                    } else {
                        r.status != Status::Error
                    }
                })
                .collect();
            let low: Vec<&PairRecord> = recs
                .iter()
                .copied()
                .filter(|r| {
                    r.status == Status::Posed && is_low_support(r.inliers, r.correspondences)
                })
                .collect();
            let med = |k: usize| {
                metrics::median(&ran.iter().map(|r| r.times.to_array()[k]).collect::<Vec<_>>())
            };
            ModelSummary {
                model: model.clone(),
                pairs: summary.pairs,
                failed: summary.failed,
                no_pose: recs.iter().filter(|r| r.status == Status::NoPose).count(),
                errors: recs.iter().filter(|r| r.status == Status::Error).count(),
                missing: jobs.len() - recs.len(),
                acc: summary.acc,
                rte_m: metric(&posed, summary.pairs, ACC_MAX_RTE_M, |e| e.rte_m),
                rre_deg: metric(&posed, summary.pairs, ACC_MAX_RRE_DEG, |e| e.rre_deg),
                rre_geodesic_deg: metric(&posed, summary.pairs, ACC_MAX_RRE_DEG, |e| {
                    e.rre_geodesic_deg
                }),
                successful_only: summary.successful_only,
                low_support: low.len(),
                low_support_successes: low
                    .iter()
                    .filter(|r| r.pose_error.is_some_and(|e| e.success()))
                    .count(),
                time_ms: TimeMedians {
                    load: med(0),
                    preprocess: med(1),
                    plan: med(2),
                    network: med(3),
                    match_: med(4),
                    pnp: med(5),
                    refine: med(6),
                    total: med(7),
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::select::FrameId;
    use super::super::StageTimes;
    use super::*;

    fn job(i: usize) -> PairJob {
        PairJob {
            pair: i,
            frame: FrameId { sequence: "b00".into(), name: format!("{i:06}"), index: i, source: i },
            camera: "2".into(),
        }
    }

    fn rec(model: &str, i: usize, status: Status, rte: f64, rre: f64, total: f64) -> PairRecord {
        PairRecord {
            model: model.into(),
            sequence: "b00".into(),
            frame: format!("{i:06}"),
            camera: "2".into(),
            status,
            pose_error: (status == Status::Posed).then_some(PoseError {
                rte_m: rte,
                rre_deg: rre,
                rre_geodesic_deg: rre * 0.5,
            }),
            inliers: 10,
            correspondences: 100,
            times: StageTimes { total_ms: total, preprocess_ms: total / 2.0, ..Default::default() },
            message: if status == Status::Error { "boom".into() } else { String::new() },
        }
    }

    #[test]
    fn summary_equals_a_direct_computation() {
        let jobs: Vec<PairJob> = (0..6).map(job).collect();
        let data = [(0.5, 1.0), (3.0, 2.0), (1.0, 8.0), (0.2, 0.3)];
        let mut records: Vec<PairRecord> = data
            .iter()
            .enumerate()
            .map(|(i, &(t, r))| rec("a", i, Status::Posed, t, r, 10.0 * (i + 1) as f64))
            .collect();
        records.push(rec("a", 4, Status::NoPose, 0.0, 0.0, 50.0));
        records.push(rec("a", 5, Status::Error, 0.0, 0.0, 999.0));
        // Another model's records and a pair outside the selection are left out.
        records.push(rec("b", 0, Status::Posed, 9.0, 9.0, 1.0));
        records.push(rec("a", 7, Status::Posed, 9.0, 9.0, 1.0));
        records.reverse();
        let s = &summarise(&records, &jobs, &["a".to_string()])[0];
        assert_eq!((s.pairs, s.failed, s.no_pose, s.errors, s.missing), (6, 2, 1, 1, 0));
        assert!((s.acc - 2.0 / 6.0).abs() < 1e-15);
        let rte: Vec<f64> = data.iter().map(|d| d.0).collect();
        let mean = rte.iter().sum::<f64>() / 4.0;
        let std = (rte.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 4.0).sqrt();
        assert_eq!((s.rte_m.mean, s.rte_m.std, s.rte_m.median), (mean, std, 0.75));
        assert!(
            (s.rte_m.acc - 3.0 / 6.0).abs() < 1e-15 && (s.rre_deg.acc - 3.0 / 6.0).abs() < 1e-15
        );
        assert_eq!(s.rre_deg.median, 1.5);
        assert_eq!(s.rre_geodesic_deg.median, 0.75);
        // Every test record has 10 inliers of 100 matches: above the low-support share.
        assert_eq!((s.low_support, s.low_support_successes), (0, 0));
        let good = s.successful_only.unwrap();
        assert_eq!(good.pairs, 2);
        assert!((good.rte_m.mean - 0.35).abs() < 1e-15);
        // Times: over the posed pairs; medians of 10, 20, 30, 40.
        assert_eq!((s.time_ms.total, s.time_ms.preprocess), (25.0, 12.5));
        // Fewer records than pairs: counted as missing; no model record at all: NaN statistics.
        let s = &summarise(
            &records,
            &(0..9).map(job).collect::<Vec<_>>(),
            &["a".to_string(), "z".to_string()],
        );
        assert_eq!((s[0].pairs, s[0].missing), (7, 2));
        assert_eq!((s[1].pairs, s[1].missing, s[1].acc), (0, 9, 0.0));
        assert!(s[1].rte_m.mean.is_nan() && s[1].time_ms.total.is_nan());
    }

    #[test]
    fn low_support_pairs_are_counted_with_their_successes() {
        let jobs: Vec<PairJob> = (0..4).map(job).collect();
        let mut records: Vec<PairRecord> = [(0.5, 1.0), (3.0, 9.0), (0.4, 0.5), (0.1, 0.1)]
            .iter()
            .enumerate()
            .map(|(i, &(t, r))| rec("a", i, Status::Posed, t, r, 1.0))
            .collect();
        // Pairs 0 and 1 low (5 and 7 % inliers), pair 2 at 8 % exactly (not low); pair 3 finds no pose.
        for (r, inliers) in records.iter_mut().zip([5, 7, 8]) {
            r.inliers = inliers;
        }
        records[3].status = Status::NoPose;
        records[3].inliers = 0;
        let s = &summarise(&records, &jobs, &["a".to_string()])[0];
        assert_eq!((s.low_support, s.low_support_successes), (2, 1));
    }

    #[test]
    fn order_of_records_does_not_change_the_figures() {
        let jobs: Vec<PairJob> = (0..50).map(job).collect();
        let mut records: Vec<PairRecord> = (0..50)
            .map(|i| {
                rec(
                    "a",
                    i,
                    Status::Posed,
                    (i as f64 * 0.37).sin().abs() * 3.0,
                    (i as f64 * 1.7).cos().abs() * 9.0,
                    1.0,
                )
            })
            .collect();
        let a = summarise(&records, &jobs, &["a".to_string()]);
        records.reverse();
        records.swap(3, 17);
        assert_eq!(a, summarise(&records, &jobs, &["a".to_string()]));
    }
}
