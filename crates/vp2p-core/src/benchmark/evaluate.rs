//! One frame of a run through the pair protocol and each model: one [`PairRecord`] per model.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Arc;
use std::time::Instant;

use crate::error::Result;
use crate::geometry::Rigid3;
use crate::io::Frame;
use crate::metrics::pose_error;
use crate::pairs::{make_pair, Pair, PairKey, PairMode, PairOptions};

use super::record::{PairRecord, Status};
use super::select::PairJob;
use super::{Estimate, FrameRegistrar, PairRegistrar, StageTimes};

/// A model of a run: its label (the CSV's `model` column and the table's row), the pair
/// options it was trained with (from its metadata), and its registrars: of prepared pairs (the
/// pair protocol) and, when it can register them, of whole frames (the frame protocol).
#[derive(Clone)]
pub struct BenchModel {
    pub label: String,
    pub pair_options: PairOptions,
    pub registrar: Arc<dyn PairRegistrar>,
    /// `None` for a model that registers prepared pairs only (the oracle).
    pub frame_registrar: Option<Arc<dyn FrameRegistrar>>,
}

impl std::fmt::Debug for BenchModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BenchModel")
            .field("label", &self.label)
            .field("pair_options", &self.pair_options)
            .field("registers_frames", &self.frame_registrar.is_some())
            .finish_non_exhaustive()
    }
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Evaluates the pair of `job` (seeded by `seed`) under every model: the frame as loaded (or
/// the error loading it gave, which every model's record then carries) took `load_ms`; the
/// pair protocol runs once per distinct set of pair options, and its time is each model's
/// `preprocess` stage unless the registrar measured its own. Errors and panics of the protocol
/// or a registrar become [`Status::Error`] records; nothing here aborts the run.
pub fn evaluate_frame(
    job: &PairJob,
    seed: u64,
    frame: Result<Frame>,
    load_ms: f64,
    models: &[BenchModel],
) -> Vec<PairRecord> {
    let key = PairKey {
        seed,
        sequence: &job.frame.sequence,
        frame: &job.frame.name,
        camera: &job.camera,
    };
    let mut pairs: Vec<(PairOptions, std::result::Result<Pair, String>, f64)> = Vec::new();
    models
        .iter()
        .map(|model| {
            let mut record = new_record(job, &model.label, load_ms);
            let frame = match &frame {
                Ok(f) => f,
                Err(e) => {
                    record.message = e.to_string();
                    return record;
                }
            };
            // Models whose options differ only in training augmentation share their eval pairs.
            let cached = pairs.iter().position(|(o, _, _)| o.same_eval_pairs(&model.pair_options));
            let slot = match cached {
                Some(i) => i,
                None => {
                    let t = Instant::now();
                    let made =
                        guarded(|| make_pair(frame, &key, &model.pair_options, PairMode::Eval));
                    pairs.push((model.pair_options.clone(), made, ms_since(t)));
                    pairs.len() - 1
                }
            };
            let (_, made, preprocess_ms) = &pairs[slot];
            record.times.preprocess_ms = *preprocess_ms;
            record.times.total_ms = *preprocess_ms;
            let pair = match made {
                Ok(p) => p,
                Err(msg) => {
                    record.message = msg.clone();
                    return record;
                }
            };
            let t = Instant::now();
            let est = match guarded(|| model.registrar.register(pair)) {
                Ok(est) => est,
                Err(msg) => {
                    record.message = msg;
                    record.times.total_ms = preprocess_ms + ms_since(t);
                    return record;
                }
            };
            let mut times = est.times;
            times.load_ms = load_ms;
            let charged = if times.preprocess_ms > 0.0 {
                0.0
            } else {
                times.preprocess_ms = *preprocess_ms;
                *preprocess_ms
            };
            times.total_ms = if times.total_ms > 0.0 {
                times.total_ms + charged
            } else {
                let a = times.to_array();
                a[1..7].iter().sum()
            };
            record_estimate(&mut record, times, est, &pair.cam_from_perturbed);
            record
        })
        .collect()
}

/// The record of `job` under the model `label` before it ran: an error without a message, the
/// frame's load time.
pub(super) fn new_record(job: &PairJob, label: &str, load_ms: f64) -> PairRecord {
    PairRecord {
        model: label.to_string(),
        sequence: job.frame.sequence.clone(),
        frame: job.frame.name.clone(),
        camera: job.camera.clone(),
        status: Status::Error,
        pose_error: None,
        inliers: 0,
        correspondences: 0,
        times: StageTimes { load_ms, ..Default::default() },
        message: String::new(),
    }
}

/// What the registrar found, into `record`: the stage times `times` (the estimate's, completed
/// by the caller), the counts, the message on one line, and the pose's error against `truth`.
pub(super) fn record_estimate(
    record: &mut PairRecord,
    times: StageTimes,
    est: Estimate,
    truth: &Rigid3,
) {
    record.times = times;
    record.inliers = est.inliers;
    record.correspondences = est.correspondences;
    record.message = est.message.replace(['\n', '\r'], " ");
    match est.pose {
        Some(pose) => {
            record.status = Status::Posed;
            record.pose_error = Some(pose_error(&pose, truth));
        }
        None => record.status = Status::NoPose,
    }
}

/// Runs `f`, turning its error or its panic into a message.
pub(super) fn guarded<T>(f: impl FnOnce() -> Result<T>) -> std::result::Result<T, String> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(e.to_string()),
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned());
            Err(format!("panicked: {}", what.unwrap_or_else(|| "(no message)".into())))
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use nalgebra::{Matrix3, Vector3};

    use super::super::oracle::OracleRegistrar;
    use super::super::select::FrameId;
    use super::*;
    use crate::error::Error;
    use crate::geometry::{rigid_from_parts, Intrinsics};
    use crate::PointCloud;

    /// A ground plane and two walls seen by a KITTI-sized camera (the crate doc's frame).
    pub(in crate::benchmark) fn street_frame() -> Frame {
        let mut cloud = PointCloud::default();
        for i in 0..120 {
            for j in 0..60 {
                let (x, y) = (i as f32 * 0.4 - 4.0, j as f32 * 0.4 - 12.0);
                cloud.xyz.push([x, y, -1.7]);
                cloud.xyz.push([x, 6.0, j as f32 * 0.1 - 1.7]);
                cloud.xyz.push([x, -6.0, j as f32 * 0.1 - 1.7]);
                cloud.intensity.extend([0.3, 0.5, 0.5]);
            }
        }
        let lidar_to_cam = Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
        Frame {
            sequence: "b00".into(),
            name: "000000".into(),
            camera: "2".into(),
            image: image::RgbImage::new(1242, 375),
            cloud,
            intrinsics: Intrinsics::new(721.5, 721.5, 609.6, 172.9, 1242, 375).unwrap(),
            cam_from_lidar: Some(rigid_from_parts(
                &lidar_to_cam,
                &Vector3::new(0.06, -0.08, -0.27),
            )),
            image_path: "frame.png".into(),
            cloud_path: "frame.bin".into(),
        }
    }

    pub(in crate::benchmark) fn job() -> PairJob {
        PairJob {
            pair: 0,
            frame: FrameId { sequence: "b00".into(), name: "000000".into(), index: 0, source: 0 },
            camera: "2".into(),
        }
    }

    fn model(label: &str, registrar: impl PairRegistrar + 'static) -> BenchModel {
        BenchModel {
            label: label.into(),
            pair_options: PairOptions { num_points: 4096, ..Default::default() },
            registrar: Arc::new(registrar),
            frame_registrar: None,
        }
    }

    #[test]
    fn records_every_outcome_and_goes_on() {
        // The truth moved by 0.5 m, a registrar that finds nothing, one that fails, one that panics.
        let shifted = |pair: &Pair| -> Result<Estimate> {
            Ok(Estimate {
                pose: Some(Rigid3::translation(0.3, 0.0, 0.4) * pair.cam_from_perturbed),
                inliers: 5,
                correspondences: 9,
                times: StageTimes { network_ms: 2.0, pnp_ms: 1.0, ..Default::default() },
                message: String::new(),
            })
        };
        let nothing = |_: &Pair| -> Result<Estimate> {
            Ok(Estimate {
                pose: None,
                inliers: 0,
                correspondences: 0,
                times: StageTimes::default(),
                message: "3 inliers".into(),
            })
        };
        let failing = |_: &Pair| -> Result<Estimate> {
            Err(Error::InvalidInput { what: "no matches".into() })
        };
        let panicking = |_: &Pair| -> Result<Estimate> { panic!("index out of bounds") };
        let models = vec![
            model("shifted", shifted),
            model("nothing", nothing),
            model("failing", failing),
            model("panicking", panicking),
            model("oracle", OracleRegistrar::default()),
        ];
        let recs = evaluate_frame(&job(), 0, Ok(street_frame()), 7.0, &models);
        assert_eq!(
            recs.iter().map(|r| r.status).collect::<Vec<_>>(),
            [Status::Posed, Status::NoPose, Status::Error, Status::Error, Status::Posed]
        );
        let e = recs[0].pose_error.unwrap();
        assert!((e.rte_m - 0.5).abs() < 1e-9 && e.rre_deg < 1e-9, "{e:?}");
        // The protocol's time is charged as preprocess and is in the total; load is not.
        let t = recs[0].times;
        assert!(t.preprocess_ms > 0.0 && t.load_ms == 7.0);
        assert!((t.total_ms - (t.preprocess_ms + 3.0)).abs() < 1e-9);
        // The pair is made once for models sharing its options.
        assert!(recs.iter().all(|r| r.times.preprocess_ms == t.preprocess_ms));
        assert_eq!(recs[1].message, "3 inliers");
        assert_eq!(recs[2].message, "invalid input: no matches");
        assert!(recs[3].message.contains("panicked: index out of bounds"), "{}", recs[3].message);
        assert!(recs[4].success(), "{:?}", recs[4]);
        assert!(recs[4].correspondences > 100 && recs[4].inliers > 0);
    }

    #[test]
    fn a_frame_that_fails_to_load_is_recorded_for_every_model() {
        let models =
            vec![model("a", OracleRegistrar::default()), model("b", OracleRegistrar::default())];
        let err = Error::EmptyCloud { path: "x/000000.bin".into() };
        let recs = evaluate_frame(&job(), 0, Err(err), 1.0, &models);
        assert_eq!(recs.len(), 2);
        assert!(recs
            .iter()
            .all(|r| r.status == Status::Error && r.message.contains("x/000000.bin")));
        // A frame the protocol rejects (no ground truth): an error record, not an abort.
        let mut f = street_frame();
        f.cam_from_lidar = None;
        let recs = evaluate_frame(&job(), 0, Ok(f), 1.0, &models);
        assert!(recs
            .iter()
            .all(|r| r.status == Status::Error && r.message.contains("no ground-truth extrinsic")));
    }

    #[test]
    fn the_same_seed_gives_the_same_records() {
        let models = vec![model("oracle", OracleRegistrar::default())];
        let a = evaluate_frame(&job(), 3, Ok(street_frame()), 0.0, &models);
        let b = evaluate_frame(&job(), 3, Ok(street_frame()), 0.0, &models);
        assert_eq!(a[0].pose_error, b[0].pose_error);
        let c = evaluate_frame(&job(), 4, Ok(street_frame()), 0.0, &models);
        assert_ne!(a[0].pose_error, c[0].pose_error);
    }
}
