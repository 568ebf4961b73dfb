//! The frame protocol: one frame of a run registered whole by each model, as `vp2p register`
//! registers it (the image, its intrinsics, the cloud in the LiDAR frame: the model's
//! [`FrameRegistrar`] applies the nominal axis change and the ground levelling itself), the
//! estimated `cam_from_lidar` against the frame's ground-truth `cam_from_lidar`. No pair is
//! made: no crop, no point draw and no random mis-registration of the pair protocol.

use std::time::Instant;

use crate::error::Result;
use crate::io::Frame;

use super::evaluate::{guarded, new_record, record_estimate, BenchModel};
use super::record::PairRecord;
use super::select::PairJob;

/// Evaluates the frame of `job` under every model: the frame as loaded (or the error loading it
/// gave, which every model's record then carries) took `load_ms`; each model's registrar
/// measures its own stages (preprocess included). A frame without a ground truth, a model that
/// cannot register whole frames, and errors and panics of a registrar become
/// [`super::Status::Error`] records; nothing here aborts the run.
pub fn evaluate_whole_frame(
    job: &PairJob,
    frame: Result<Frame>,
    load_ms: f64,
    models: &[BenchModel],
) -> Vec<PairRecord> {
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
            let Some(truth) = frame.cam_from_lidar else {
                record.message = format!(
                    "frame {} has no ground-truth extrinsic: the frame protocol needs one",
                    frame.name
                );
                return record;
            };
            let Some(registrar) = &model.frame_registrar else {
                record.message = format!("model '{}' cannot register whole frames", model.label);
                return record;
            };
            let t = Instant::now();
            let est = match guarded(|| registrar.register_frame(frame)) {
                Ok(est) => est,
                Err(msg) => {
                    record.message = msg;
                    record.times.total_ms = t.elapsed().as_secs_f64() * 1e3;
                    return record;
                }
            };
            let mut times = est.times;
            times.load_ms = load_ms;
            if times.total_ms <= 0.0 {
                times.total_ms = times.to_array()[1..7].iter().sum();
            }
            record_estimate(&mut record, times, est, &truth);
            record
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::super::evaluate::tests::{job, street_frame};
    use super::super::oracle::OracleRegistrar;
    use super::super::record::Status;
    use super::super::{Estimate, FrameRegistrar, StageTimes};
    use super::*;
    use crate::error::Error;
    use crate::geometry::Rigid3;
    use crate::pairs::PairOptions;

    /// A registrar of whole frames from a closure (the truth is passed in: the registrar itself
    /// may not read it).
    struct Whole<F>(F);

    impl<F: Fn(&Frame) -> Result<Estimate> + Send + Sync> FrameRegistrar for Whole<F> {
        fn register_frame(&self, frame: &Frame) -> Result<Estimate> {
            (self.0)(frame)
        }
    }

    fn model(label: &str, frames: Option<Arc<dyn FrameRegistrar>>) -> BenchModel {
        BenchModel {
            label: label.into(),
            pair_options: PairOptions::default(),
            registrar: Arc::new(OracleRegistrar::default()),
            frame_registrar: frames,
        }
    }

    #[test]
    fn each_model_registers_the_frame_against_its_cam_from_lidar() {
        let truth = street_frame().cam_from_lidar.unwrap();
        let shifted = Whole(move |_: &Frame| -> Result<Estimate> {
            Ok(Estimate {
                pose: Some(Rigid3::translation(0.0, 0.3, 0.4) * truth),
                inliers: 7,
                correspondences: 20,
                times: StageTimes { preprocess_ms: 1.0, network_ms: 2.0, ..Default::default() },
                message: String::new(),
            })
        });
        let nothing = Whole(|_: &Frame| -> Result<Estimate> {
            Ok(Estimate {
                pose: None,
                inliers: 0,
                correspondences: 0,
                times: StageTimes::default(),
                message: "no pose found: 3 matches".into(),
            })
        });
        let failing = Whole(|_: &Frame| -> Result<Estimate> {
            Err(Error::InvalidInput { what: "a non-finite point".into() })
        });
        let panicking = Whole(|_: &Frame| -> Result<Estimate> { panic!("out of bounds") });
        let models = vec![
            model("shifted", Some(Arc::new(shifted))),
            model("nothing", Some(Arc::new(nothing))),
            model("failing", Some(Arc::new(failing))),
            model("panicking", Some(Arc::new(panicking))),
            model("oracle", None),
        ];
        let recs = evaluate_whole_frame(&job(), Ok(street_frame()), 4.0, &models);
        assert_eq!(
            recs.iter().map(|r| r.status).collect::<Vec<_>>(),
            [Status::Posed, Status::NoPose, Status::Error, Status::Error, Status::Error]
        );
        let e = recs[0].pose_error.unwrap();
        assert!((e.rte_m - 0.5).abs() < 1e-9 && e.rre_deg < 1e-9, "{e:?}");
        // The registrar's own times; load apart, the total their sum when it gave none.
        let t = recs[0].times;
        assert_eq!((t.load_ms, t.preprocess_ms, t.total_ms), (4.0, 1.0, 3.0));
        assert_eq!((recs[0].inliers, recs[0].correspondences), (7, 20));
        assert_eq!(recs[1].message, "no pose found: 3 matches");
        assert_eq!(recs[2].message, "invalid input: a non-finite point");
        assert!(recs[3].message.contains("panicked: out of bounds"), "{}", recs[3].message);
        assert_eq!(recs[4].message, "model 'oracle' cannot register whole frames");
    }

    #[test]
    fn frames_without_truth_or_that_failed_to_load_are_error_records() {
        let models = vec![model("a", None), model("b", None)];
        let err = Error::EmptyCloud { path: "x/000000.bin".into() };
        let recs = evaluate_whole_frame(&job(), Err(err), 1.0, &models);
        assert!(recs
            .iter()
            .all(|r| r.status == Status::Error && r.message.contains("x/000000.bin")));
        let mut f = street_frame();
        f.cam_from_lidar = None;
        let recs = evaluate_whole_frame(&job(), Ok(f), 1.0, &models);
        assert!(recs
            .iter()
            .all(|r| r.status == Status::Error && r.message.contains("no ground-truth extrinsic")));
    }
}
