//! The fine stage's score on real streets: on the shared KITTI raw drive, it peaks at the
//! day's calibration along every axis (skips when `../shared/data` is absent).

use std::path::Path;

use vp2p_core::calibrate::lidar_edges::RangeImageOptions;
use vp2p_core::calibrate::score::{score, FrameData};
use vp2p_core::calibrate::search::pose_at;
use vp2p_core::calibrate::{blurred_fields, select_samples};
use vp2p_core::io::Dataset;

/// Every `step`-th frame of the shared drive, prepared, and the day's calibration; `None`
/// (with a message) when `../shared/data` is absent.
fn shared_drive(step: usize) -> Option<(Vec<FrameData>, vp2p_core::Rigid3)> {
    let root =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti-raw/2011_09_26");
    if !root.is_dir() {
        eprintln!("skipped: ../shared/data is absent");
        return None;
    }
    let ds = Dataset::open(&root).unwrap();
    let frames: Vec<_> =
        ds.frames().iter().step_by(step).map(|r| ds.load(r, "2").unwrap()).collect();
    let truth = frames[0].cam_from_lidar.unwrap();
    let data = frames
        .iter()
        .map(|f| {
            FrameData::new(
                &f.name,
                &f.image,
                &f.intrinsics,
                &f.cloud,
                &RangeImageOptions::default(),
            )
        })
        .collect();
    Some((data, truth))
}

#[test]
fn the_score_peaks_at_the_true_extrinsic_on_the_shared_drive() {
    let Some((data, truth)) = shared_drive(8) else { return };
    let samples = select_samples(&data, &truth, &Default::default(), 0);
    let fields = blurred_fields(&data, 2.0);
    let intr: Vec<_> = data.iter().map(|d| d.intrinsics).collect();
    let at_truth = score(&samples, &fields, &intr, &truth).0;
    assert!(at_truth > 0.1, "{at_truth}");
    for axis in 0..6 {
        for step in [-1.0, -0.5, 0.5, 1.0] {
            let mut x = [0.0; 6];
            x[axis] = if axis < 3 { step } else { step * 0.1 };
            let off = score(&samples, &fields, &intr, &pose_at(&truth, &x)).0;
            assert!(
                off < at_truth - 0.002,
                "axis {axis}, step {step}: {off} against {at_truth} at the truth"
            );
        }
    }
}

/// Two starts, as a network's estimate gives them: its translation 1.2 m off along the optical
/// axis (as on a day it never saw), and its rotation with the LiDAR at the camera. The grids'
/// scores choose the second, whose box holds the truth, and the search reaches it.
#[test]
fn of_two_starts_the_one_near_the_truth_is_chosen() {
    use vp2p_core::calibrate::{network_starts, refine_from, FineOptions};
    use vp2p_core::metrics::pose_error;
    let Some((data, truth)) = shared_drive(6) else { return };
    let estimate = pose_at(&truth, &[0.0, 0.0, 0.0, 0.0, 0.0, 1.2]);
    let starts = network_starts(&estimate);
    let r = refine_from(&data, &starts, &FineOptions::for_prior(2.0, 0.5)).unwrap();
    assert_eq!(r.start_index, 1, "the starts' scores {:?}", r.start_scores);
    let e = pose_error(&r.cam_from_lidar, &truth);
    assert!(e.rre_deg < 0.5 && e.rte_m < 0.15, "{e:?}");
}
