//! What `vp2p register` and `vp2p demo` print and write: the pose, the errors against the
//! ground truth when known, per-stage times, the JSON and the overlay picture.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use serde_json::{json, Value};
use vp2p_core::geometry::rigid_to_rows;
use vp2p_core::io::Frame;
use vp2p_core::metrics::{pose_error, PoseError};
use vp2p_core::names::path_json;
use vp2p_core::overlay::OVERLAY_MAX_DEPTH_M;
use vp2p_core::settings::InferenceSettings;
use vp2p_core::{RegisterOutcome, Registration, Rigid3, StageTimes};

/// The error of the estimate against the frame's ground truth, when it has one.
pub fn error_of(reg: &Registration, frame: &Frame) -> Option<PoseError> {
    frame.cam_from_lidar.as_ref().map(|gt| pose_error(&reg.cam_from_lidar, gt))
}

/// The JSON document (`cam_from_lidar`, `inliers`, `correspondences`, `support` (the inliers'
/// share) and `low_support`, `time_ms`, `error`, and `inference`: the settings it ran with).
pub fn to_json(
    reg: &Registration,
    frame: &Frame,
    model: &str,
    settings: &InferenceSettings,
) -> Value {
    let t = &reg.times;
    let correspondences: Vec<Value> = reg
        .correspondences
        .iter()
        .zip(&reg.inliers)
        .map(|(c, &inlier)| json!({ "grid_pixel": c.grid_pixel, "point": c.point, "similarity": c.similarity, "inlier": inlier }))
        .collect();
    let g = &reg.grid_intrinsics;
    let mut v = json!({
        "image": path_json(&frame.image_path), "cloud": path_json(&frame.cloud_path), "camera": frame.camera, "model": model,
        "inference": settings.to_json(),
        "cam_from_lidar": rigid_to_rows(&reg.cam_from_lidar),
        "inliers": reg.num_inliers,
        "num_correspondences": reg.correspondences.len(),
        "support": reg.support(), "low_support": reg.low_support(),
        "pixels_kept": reg.num_pixels_kept, "points_kept": reg.num_points_kept,
        "grid_intrinsics": { "fx": g.fx(), "fy": g.fy(), "cx": g.cx(), "cy": g.cy(), "width": g.width(), "height": g.height() },
        "correspondences": correspondences,
        "time_ms": {
            "preprocess": t.preprocess_ms, "plan": t.plan_ms, "network": t.network_ms, "match": t.match_ms,
            "pnp": t.pnp_ms, "refine": t.refine_ms, "total": t.total_ms,
        },
        "covariance": reg.covariance.map(|c| (0..6).map(|r| (0..6).map(|k| c[(r, k)]).collect::<Vec<f64>>()).collect::<Vec<_>>()),
        "ground": reg.ground.map(|g| json!({
            "fitted_plane": g.fitted.plane, "inliers": g.fitted.inliers, "candidates": g.fitted.candidates,
            "target_plane": g.target, "tilt_deg": g.tilt_deg(), "height_change_m": g.height_change_m(),
        })),
    });
    if let Some(gt) = &frame.cam_from_lidar {
        let e = pose_error(&reg.cam_from_lidar, gt);
        v["ground_truth"] = json!(rigid_to_rows(gt));
        v["error"] = json!({ "rte_m": e.rte_m, "rre_deg": e.rre_deg, "rre_geodesic_deg": e.rre_geodesic_deg, "success": e.success() });
    }
    v
}

fn rows_text(t: &Rigid3) -> String {
    rigid_to_rows(t)
        .iter()
        .map(|r| {
            format!("  [{}]", r.iter().map(|x| format!("{x:10.5}")).collect::<Vec<_>>().join(" "))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The camera as a reader names it: `camera 2` for KITTI's numbered ones, the name itself
/// otherwise (`CAM_FRONT`, a plain intrinsics file's `camera`).
pub fn camera_label(name: &str) -> String {
    if !name.is_empty() && name.bytes().all(|b| b.is_ascii_digit()) {
        format!("camera {name}")
    } else {
        name.to_string()
    }
}

/// How many feature-grid cells and points scored above the overlap threshold, and what the
/// matcher did when too few did (it keeps the `min_kept` highest on that side instead).
fn kept_text(reg: &Registration, settings: &InferenceSettings) -> String {
    let m = &settings.matcher;
    let cells = reg.grid_intrinsics.width() as usize * reg.grid_intrinsics.height() as usize;
    let mut text = format!(
        "overlap score above {}: {} of the {} cells of the {}x{} feature grid (rows x columns), {} points",
        m.score_threshold,
        reg.num_pixels_kept,
        cells,
        reg.grid_intrinsics.height(),
        reg.grid_intrinsics.width(),
        reg.num_points_kept
    );
    let short: Vec<&str> = [("cells", reg.num_pixels_kept), ("points", reg.num_points_kept)]
        .iter()
        .filter(|(_, n)| *n < m.min_kept)
        .map(|(what, _)| *what)
        .collect();
    if !short.is_empty() {
        let _ = write!(
            text,
            " (under {} {}: the {} highest-scoring were matched instead)",
            m.min_kept,
            short.join(" and "),
            m.min_kept
        );
    }
    text
}

/// The text report.
pub fn to_text(reg: &Registration, frame: &Frame, settings: &InferenceSettings) -> String {
    let mut out = String::new();
    let t = &reg.times;
    let _ = writeln!(
        out,
        "cam_from_lidar ({}):\n{}",
        camera_label(&frame.camera),
        rows_text(&reg.cam_from_lidar)
    );
    let _ = writeln!(
        out,
        "inliers: {} of {} correspondences (pixel-point matches)",
        reg.num_inliers,
        reg.correspondences.len(),
    );
    let _ = writeln!(out, "{}", kept_text(reg, settings));
    let _ = writeln!(
        out,
        "support: {:.1} % of the correspondences are inliers{}",
        100.0 * reg.support(),
        if reg.low_support() { " (low support, see the warning)" } else { "" }
    );
    if let Some(g) = &reg.ground {
        let _ = writeln!(
            out,
            "ground levelled onto the target plane (the model's training plane unless --ground-plane or the demo's synthetic rig): tilt {:.2} deg, height {:+.2} m ({} of {} candidate points on the plane)",
            g.tilt_deg(),
            g.height_change_m(),
            g.fitted.inliers,
            g.fitted.candidates
        );
    }
    if let Some(e) = error_of(reg, frame) {
        let _ = writeln!(
            out,
            "error against the calibration: RTE {:.3} m, RRE {:.3} deg (geodesic {:.3} deg): {}",
            e.rte_m,
            e.rre_deg,
            e.rre_geodesic_deg,
            if e.success() { "success (RTE < 2 m, RRE < 5 deg)" } else { "failure" }
        );
    }
    out += &times_text(t);
    out
}

/// The warning for a low-support pose ([`vp2p_core::support`]), for stderr; `None` otherwise.
pub fn support_warning(reg: &Registration) -> Option<String> {
    reg.low_support().then(|| {
        format!(
            "warning: low support: {} of {} correspondences ({:.1} %) agree with this pose, under the {:.0} % that the model's right registrations of scenes it knows reach; \
             the scene is likely unlike its training data and the pose likely wrong: check the overlay (`--overlay`)",
            reg.num_inliers,
            reg.correspondences.len(),
            100.0 * reg.support(),
            100.0 * vp2p_core::support::LOW_SUPPORT_SHARE
        )
    })
}

/// The line of stage times, as the text report ends (also printed when no pose was found).
pub fn times_text(t: &StageTimes) -> String {
    format!(
        "time: preprocess {:.1} ms, plan {:.1} ms, network {:.1} ms, match {:.1} ms, PnP {:.1} ms, refine {:.1} ms, total {:.1} ms\n",
        t.preprocess_ms, t.plan_ms, t.network_ms, t.match_ms, t.pnp_ms, t.refine_ms, t.total_ms
    )
}

/// The registration of an outcome; when there is none, prints the stage times that ran and
/// returns why as the error (`context` first), which `main` turns into exit code 3.
pub fn registration_of(
    outcome: RegisterOutcome,
    context: impl FnOnce() -> String,
) -> Result<Registration> {
    match outcome {
        RegisterOutcome::Registered(reg) => Ok(reg),
        RegisterOutcome::NoPose { reason, times } => {
            crate::output::print(&times_text(&times))?;
            Err(anyhow::Error::new(reason).context(context()))
        }
    }
}

/// The overlay panels' titles: the estimate, and the ground truth when the frame has one.
pub const ESTIMATE_TITLE: &str = "estimate: cam_from_lidar found by vp2p";
pub const TRUTH_TITLE: &str = "ground truth: cam_from_lidar of the calibration";

/// Writes the overlay ([`crate::overlay_figure`]): the cloud projected with `estimate` (titled
/// `title`), above its projection with the ground truth when the frame has one; returns which
/// panel is which, for the report.
pub fn write_overlay(
    path: &Path,
    estimate: &Rigid3,
    title: &str,
    frame: &Frame,
) -> Result<&'static str> {
    let mut panels = vec![(title, estimate)];
    panels.extend(frame.cam_from_lidar.as_ref().map(|gt| (TRUTH_TITLE, gt)));
    let img = crate::overlay_figure::overlay_figure(frame, &panels, OVERLAY_MAX_DEPTH_M)?;
    crate::output::write_image(path, &img)?;
    Ok(if frame.cam_from_lidar.is_some() {
        "the estimate above, the ground truth of the calibration below"
    } else {
        "the estimate (the calibration holds no ground truth to compare with)"
    })
}

/// Writes `v` as pretty JSON (atomically).
pub fn write_json(path: &Path, v: &Value) -> Result<()> {
    crate::output::write_file(path, (serde_json::to_string_pretty(v)? + "\n").as_bytes())
}
