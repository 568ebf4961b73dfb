//! Metrics, matching and PnP: `pose_error`, `match_descriptors`, `estimate_pose`.

use nalgebra::{Point2, Point3};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vp2p_core::matcher::MatchOptions;
use vp2p_core::pose::{estimate_pose as core_estimate_pose, PnpProblem, PnpRansacOptions};
use vp2p_core::settings::InferenceSettings;
use vp2p_core::Intrinsics;

use crate::convert::*;
use crate::errors::{err, invalid};

/// RTE (m), RRE (published Euler-sum form, degrees), geodesic RRE and success of `pred`
/// against `gt` (4x4 matrices, both `a_from_b` of the same frames).
#[pyfunction]
pub(crate) fn pose_error<'py>(
    py: Python<'py>,
    pred: PyReadonlyArray2<'py, f64>,
    gt: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let e = vp2p_core::metrics::pose_error(
        &rigid_from_numpy(&pred, "pred")?,
        &rigid_from_numpy(&gt, "gt")?,
    );
    let d = PyDict::new(py);
    d.set_item("rte_m", e.rte_m)?;
    d.set_item("rre_deg", e.rre_deg)?;
    d.set_item("rre_geodesic_deg", e.rre_geodesic_deg)?;
    d.set_item("success", e.success())?;
    Ok(d)
}

/// The matcher of the `vp2p` pipeline ([`vp2p_core::matcher::match_pixels_to_points`]):
/// `pixel_desc` `[T x C]` and `pixel_scores` `[T]` on a grid `grid_width` cells wide,
/// `point_desc` `[N x C]`, `point_scores` `[N]`, `points` `[N x 3]`; options as JSON
/// (`score_threshold`, `max_pixels`, `max_points`, `selection` "TopScore"/"FirstInOrder",
/// `mutual`, `min_kept`; missing keys take the defaults), or instead `settings`, the inference
/// settings' JSON (`vp2p_core::settings::InferenceSettings::from_json`, what an export records),
/// whose matcher is then the one the pipeline runs. Returns a dict: pixel_xy `[M x 2]` (cell
/// centres), pixel_index `[M]`, point_index `[M]`, points `[M x 3]`, similarity `[M]`.
#[pyfunction]
#[pyo3(signature = (pixel_desc, pixel_scores, grid_width, point_desc, point_scores, points, options=None, settings=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn match_descriptors<'py>(
    py: Python<'py>,
    pixel_desc: PyReadonlyArray2<'py, f32>,
    pixel_scores: numpy::PyReadonlyArray1<'py, f32>,
    grid_width: usize,
    point_desc: PyReadonlyArray2<'py, f32>,
    point_scores: numpy::PyReadonlyArray1<'py, f32>,
    points: PyReadonlyArray2<'py, f32>,
    options: Option<&str>,
    settings: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = match settings {
        Some(_) if options.is_some() => {
            return Err(invalid("match options or inference settings, not both"))
        }
        Some(text) => InferenceSettings::from_json(text).map_err(err)?.matcher,
        None => match_options(options)?,
    };
    let (pd, pdd) = (pixel_desc.as_array(), point_desc.as_array());
    let c = pd.shape()[1];
    if pdd.shape()[1] != c || points.as_array().shape()[1] != 3 {
        return Err(invalid(format!(
            "descriptor widths {} and {} must agree and points be [N x 3]",
            c,
            pdd.shape()[1]
        )));
    }
    let owned = |a: numpy::ndarray::ArrayView2<f32>| a.iter().copied().collect::<Vec<f32>>();
    let (pd, pdd) = (owned(pd), owned(pdd));
    let (ps, qs) = (pixel_scores.as_array().to_vec(), point_scores.as_array().to_vec());
    let xyz: Vec<[f32; 3]> = points.as_array().outer_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let m = py
        .allow_threads(|| {
            vp2p_core::matcher::match_pixels_to_points(
                &pd, &ps, grid_width, &pdd, &qs, &xyz, c, &opts,
            )
        })
        .map_err(err)?;
    let d = PyDict::new(py);
    let n = m.len();
    let flat2: Vec<f32> = m.pixel_xy.iter().flatten().copied().collect();
    let flat3: Vec<f32> = m.points.iter().flatten().copied().collect();
    d.set_item("pixel_xy", Array2::from_shape_vec((n, 2), flat2).expect("shape").into_pyarray(py))?;
    d.set_item(
        "pixel_index",
        Array1::from_vec(m.pixel_index.iter().map(|&i| i as i64).collect()).into_pyarray(py),
    )?;
    d.set_item(
        "point_index",
        Array1::from_vec(m.point_index.iter().map(|&i| i as i64).collect()).into_pyarray(py),
    )?;
    d.set_item("points", Array2::from_shape_vec((n, 3), flat3).expect("shape").into_pyarray(py))?;
    d.set_item("similarity", Array1::from_vec(m.similarity).into_pyarray(py))?;
    Ok(d)
}

/// [`MatchOptions`]: the defaults overlaid with the keys of the JSON object `options`.
fn match_options(options: Option<&str>) -> PyResult<MatchOptions> {
    let mut given =
        serde_json::to_value(MatchOptions::default()).map_err(|e| invalid(e.to_string()))?;
    if let Some(text) = options {
        let over: serde_json::Value =
            serde_json::from_str(text).map_err(|e| invalid(format!("match options: {e}")))?;
        let (Some(base), Some(over)) = (given.as_object_mut(), over.as_object()) else {
            return Err(invalid("match options must be a JSON object"));
        };
        for (k, v) in over {
            if !base.contains_key(k) {
                return Err(invalid(format!(
                    "unknown match option {k:?}; known: {:?}",
                    base.keys().collect::<Vec<_>>()
                )));
            }
            base.insert(k.clone(), v.clone());
        }
    }
    serde_json::from_value(given).map_err(|e| invalid(format!("match options: {e}")))
}

/// PnP inside LO-RANSAC: `pixels` `[M x 2]` (u, v) observe `points` `[M x 3]`; `intrinsics` is
/// `(fx, fy, cx, cy, width, height)`. `preset` is "published_epnp" (OpenCV's solvePnPRansac
/// setting of the published evaluation) or "default" (P3P, LO, robust refinement).
/// Returns a dict: found, cam_from_world (4x4 or None), num_inliers, inliers (bool [M]),
/// iterations.
#[pyfunction]
#[pyo3(signature = (pixels, points, intrinsics, threshold_px=1.0, preset="published_epnp", seed=0))]
pub(crate) fn estimate_pose<'py>(
    py: Python<'py>,
    pixels: PyReadonlyArray2<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    intrinsics: (f64, f64, f64, f64, u32, u32),
    threshold_px: f64,
    preset: &str,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let (px, pt) = (pixels.as_array(), points.as_array());
    if px.shape()[1] != 2 || pt.shape()[1] != 3 || px.shape()[0] != pt.shape()[0] {
        return Err(invalid(format!(
            "pixels must be [M x 2] and points [M x 3], not {:?} and {:?}",
            px.shape(),
            pt.shape()
        )));
    }
    let (fx, fy, cx, cy, w, h) = intrinsics;
    let k = Intrinsics::new(fx, fy, cx, cy, w, h).map_err(err)?;
    let uv: Vec<Point2<f64>> = px.outer_iter().map(|r| Point2::new(r[0], r[1])).collect();
    let xyz: Vec<Point3<f64>> = pt.outer_iter().map(|r| Point3::new(r[0], r[1], r[2])).collect();
    let mut opts = match preset {
        "published_epnp" => PnpRansacOptions::published_epnp(),
        "default" => PnpRansacOptions::default(),
        p => {
            return Err(invalid(format!("preset must be 'published_epnp' or 'default', not {p:?}")))
        }
    }
    .with_threshold_px(threshold_px);
    opts.ransac.seed = seed;
    let m = uv.len();
    let outcome = py
        .allow_threads(|| -> vp2p_core::Result<_> {
            let problem = PnpProblem::new(k, uv, xyz)?;
            core_estimate_pose(&problem, &opts)
        })
        .map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("iterations", outcome.ransac.iterations)?;
    match outcome.pose {
        Some(p) => {
            d.set_item("found", true)?;
            d.set_item("cam_from_world", rigid_to_numpy(py, &p.cam_from_world))?;
            d.set_item("num_inliers", p.num_inliers)?;
            d.set_item("inliers", Array1::from_vec(p.inliers).into_pyarray(py))?;
        }
        None => {
            d.set_item("found", false)?;
            d.set_item("cam_from_world", py.None())?;
            d.set_item("num_inliers", 0)?;
            d.set_item("inliers", Array1::from_elem(m, false).into_pyarray(py))?;
        }
    }
    Ok(d)
}
