//! `vp2p register --initial CALIB` and `--fine`: one frame through `vp2p calibrate`'s fine
//! stage (depth edges against image edges), from a given guess or from the network's
//! estimate; prints the pose, the score and the error against the calibration when it holds
//! one, writes the JSON (which says where the start came from) and the overlay.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde_json::json;
use vp2p_core::calibrate::lidar_edges::RangeImageOptions;
use vp2p_core::calibrate::score::FrameData;
use vp2p_core::calibrate::{self, FineOptions};
use vp2p_core::geometry::rigid_to_rows;
use vp2p_core::io::Frame;
use vp2p_core::metrics::pose_error;
use vp2p_core::names::{path_json, Shown};
use vp2p_core::Rigid3;

/// What `vp2p register --initial` (or `--fine`) asks of the fine stage: the outputs, the
/// search box and the seed.
pub struct FineRequest<'a> {
    pub json: Option<&'a Path>,
    pub overlay: Option<&'a Path>,
    pub prior_deg: f64,
    pub prior_m: f64,
    pub seed: u64,
}

/// Where the fine stage started.
pub enum FineStart {
    Given(PathBuf),
    Network,
}

pub fn run(args: &FineRequest, frame: &Frame, start: Rigid3, source: FineStart) -> Result<()> {
    let data = [FrameData::new(
        &frame.name,
        &frame.image,
        &frame.intrinsics,
        &frame.cloud,
        &RangeImageOptions::default(),
    )];
    let opts =
        FineOptions { seed: args.seed, ..FineOptions::for_prior(args.prior_deg, args.prior_m) };
    let t = std::time::Instant::now();
    let starts = match source {
        FineStart::Given(_) => vec![start],
        FineStart::Network => calibrate::network_starts(&start).to_vec(),
    };
    let result = calibrate::refine_from(&data, &starts, &opts).with_context(|| {
        format!("aligning {} with {}", frame.cloud_path.shown(), frame.image_path.shown())
    })?;
    let secs = t.elapsed().as_secs_f64();
    let mut text = String::new();
    let from = match &source {
        FineStart::Given(p) => format!("the guess {}", p.shown()),
        FineStart::Network => "the network's estimate".to_string(),
    };
    let _ = writeln!(
        text,
        "cam_from_lidar ({}), depth edges aligned with image edges from {from}:",
        crate::registration_report::camera_label(&frame.camera)
    );
    for r in rigid_to_rows(&result.cam_from_lidar) {
        let _ = writeln!(
            text,
            "  [{}]",
            r.iter().map(|x| format!("{x:10.5}")).collect::<Vec<_>>().join(" ")
        );
    }
    let _ = writeln!(
        text,
        "score (edge correlation): {:.4} at the start, {:.4} at the result; {secs:.1} s",
        result.initial_score, result.score
    );
    let error = frame
        .cam_from_lidar
        .map(|gt| (pose_error(&start, &gt), pose_error(&result.cam_from_lidar, &gt)));
    if let Some((e0, e)) = &error {
        let _ = writeln!(
            text,
            "error against the calibration: RTE {:.3} m, RRE {:.3} deg (geodesic {:.3} deg); the start: RTE {:.3} m, RRE geodesic {:.3} deg",
            e.rte_m, e.rre_deg, e.rre_geodesic_deg, e0.rte_m, e0.rre_geodesic_deg
        );
    }
    crate::output::print(&text)?;
    if let Some(p) = args.json {
        let mut v = json!({
            "image": path_json(&frame.image_path), "cloud": path_json(&frame.cloud_path), "camera": frame.camera,
            "cam_from_lidar": rigid_to_rows(&result.cam_from_lidar),
            "start": match &source { FineStart::Given(p) => json!({ "kind": "given", "path": path_json(p) }), FineStart::Network => json!({ "kind": "network", "start_scores": result.start_scores, "chosen": if result.start_index == 0 { "its estimate" } else { "its rotation, the LiDAR at the camera" } }) },
            "start_cam_from_lidar": rigid_to_rows(&start),
            "fine": { "score_start": result.initial_score, "score": result.score, "prior_deg": args.prior_deg, "prior_m": args.prior_m, "evaluations": result.evaluations, "seconds": secs },
        });
        if let Some((e0, e)) = &error {
            v["error"] = json!({ "rte_m": e.rte_m, "rre_deg": e.rre_deg, "rre_geodesic_deg": e.rre_geodesic_deg, "success": e.success() });
            v["start_error"] =
                json!({ "rte_m": e0.rte_m, "rre_geodesic_deg": e0.rre_geodesic_deg });
        }
        crate::registration_report::write_json(p, &v)?;
    }
    if let Some(p) = args.overlay {
        let title = format!("estimate: depth edges aligned with image edges from {from}");
        let panels =
            crate::registration_report::write_overlay(p, &result.cam_from_lidar, &title, frame)?;
        crate::output::print(&format!("wrote the overlay {}: {panels}\n", p.shown()))?;
    }
    Ok(())
}
