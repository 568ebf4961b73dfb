//! The registration's stages for the trainer: stages 4-6 on a network's outputs at given
//! inference settings (the trainer's validation), and stages 2-6 of `vp2p register` with an
//! exported model at the settings of its metadata (what the validation must agree with).

use std::path::PathBuf;

use image::RgbImage;
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vp2p_core::network::NetworkOutput;
use vp2p_core::register::{register_network_output, RegisterOptions, RegisterOutcome, Registrar};
use vp2p_core::settings::InferenceSettings;
use vp2p_core::{Intrinsics, Model};

use crate::convert::rigid_to_numpy;
use crate::errors::{err, invalid};

/// The outcome as a dict: found, cam_from_world (4x4, None without a pose), num_inliers,
/// num_matches and reason (why no pose, or None).
fn outcome_dict<'py>(py: Python<'py>, outcome: &RegisterOutcome) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match outcome.registration() {
        Some(reg) => {
            d.set_item("found", true)?;
            d.set_item("cam_from_world", rigid_to_numpy(py, &reg.cam_from_lidar))?;
            d.set_item("num_inliers", reg.num_inliers)?;
            d.set_item("num_matches", reg.correspondences.len())?;
            d.set_item("reason", py.None())?;
        }
        None => {
            d.set_item("found", false)?;
            d.set_item("cam_from_world", py.None())?;
            d.set_item("num_inliers", 0)?;
            d.set_item("num_matches", 0)?;
            d.set_item("reason", outcome.no_pose().map(|r| r.to_string()))?;
        }
    }
    Ok(d)
}

fn grid_intrinsics(intrinsics: (f64, f64, f64, f64, u32, u32)) -> PyResult<Intrinsics> {
    let (fx, fy, cx, cy, w, h) = intrinsics;
    Intrinsics::new(fx, fy, cx, cy, w, h).map_err(err)
}

/// Stages 4-6 of `vp2p register` (`vp2p_core::register::register_network_output`) on a
/// network's outputs: selection and matching, PnP-RANSAC and the refinement at the inference
/// `settings` (JSON, `vp2p_core::settings::InferenceSettings::from_json`: what an export writes
/// into `vp2p.inference`), seeded like `vp2p register --seed`. The trainer's validation runs
/// it, so that it scores a checkpoint with the pipeline the exported model will run.
#[pyfunction]
#[pyo3(signature = (pixel_desc, pixel_scores, point_desc, point_scores, points, intrinsics, settings, seed=0))]
#[allow(clippy::too_many_arguments)]
pub fn register_outputs<'py>(
    py: Python<'py>,
    pixel_desc: PyReadonlyArray2<'py, f32>,
    pixel_scores: PyReadonlyArray1<'py, f32>,
    point_desc: PyReadonlyArray2<'py, f32>,
    point_scores: PyReadonlyArray1<'py, f32>,
    points: PyReadonlyArray2<'py, f32>,
    intrinsics: (f64, f64, f64, f64, u32, u32),
    settings: &str,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let settings = InferenceSettings::from_json(settings).map_err(err)?;
    let k = grid_intrinsics(intrinsics)?;
    let (pd, qd) = (pixel_desc.as_array(), point_desc.as_array());
    let pts = points.as_array();
    if pts.shape()[1] != 3 || pd.shape()[1] != qd.shape()[1] {
        return Err(invalid(format!(
            "points must be [N x 3] and the descriptors of one width, not {:?}, {:?} and {:?}",
            pts.shape(),
            pd.shape(),
            qd.shape()
        )));
    }
    let out = NetworkOutput {
        pixel_descriptors: pd.iter().copied().collect(),
        pixel_scores: pixel_scores.as_array().iter().copied().collect(),
        point_descriptors: qd.iter().copied().collect(),
        point_scores: point_scores.as_array().iter().copied().collect(),
        descriptor_dim: pd.shape()[1],
    };
    let pts: Vec<[f32; 3]> = pts.outer_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let opts = RegisterOptions { seed, ..Default::default() };
    let outcome = py
        .allow_threads(|| {
            register_network_output(out, &pts, &k, &settings, &opts, Default::default())
        })
        .map_err(err)?;
    outcome_dict(py, &outcome)
}

/// Stages 2-6 of `vp2p register` on a prepared pair with the ONNX model at `model`, through
/// the registrar `vp2p register` builds (`Registrar::new(model, RegisterOptions { seed, .. })`:
/// the inference settings of the model's metadata): `image` float32 `[1 x 3 x H x W]` or
/// `[3 x H x W]` RGB in [0, 1] (the network's input, rounded back to 8 bits), `point_features`
/// `[N x 7]` (x, y, z, intensity, normal), `intrinsics` the feature grid's. Returns the dict of
/// `register_outputs`.
#[pyfunction]
#[pyo3(signature = (model, image, point_features, intrinsics, seed=0))]
pub fn register_prepared<'py>(
    py: Python<'py>,
    model: PathBuf,
    image: PyReadonlyArrayDyn<'py, f32>,
    point_features: PyReadonlyArray2<'py, f32>,
    intrinsics: (f64, f64, f64, f64, u32, u32),
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let k = grid_intrinsics(intrinsics)?;
    let img = image.as_array();
    let shape = img.shape().to_vec();
    let (h, w) = match shape.as_slice() {
        [1, 3, h, w] | [3, h, w] => (*h, *w),
        _ => {
            return Err(invalid(format!(
                "image must be [1 x 3 x H x W] or [3 x H x W], not {shape:?}"
            )))
        }
    };
    let flat: Vec<f32> = img.iter().copied().collect();
    let plane = h * w;
    let rgb = RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let i = y as usize * w + x as usize;
        image::Rgb([0, 1, 2].map(|c| (flat[c * plane + i] * 255.0).round().clamp(0.0, 255.0) as u8))
    });
    let f = point_features.as_array();
    if f.shape()[1] != 7 {
        return Err(invalid(format!("point_features must be [N x 7], not {:?}", f.shape())));
    }
    let points: Vec<[f32; 3]> = f.outer_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let intensity: Vec<f32> = f.outer_iter().map(|r| r[3]).collect();
    let normals: Vec<[f32; 3]> = f.outer_iter().map(|r| [r[4], r[5], r[6]]).collect();
    let outcome = py
        .allow_threads(|| -> vp2p_core::Result<RegisterOutcome> {
            let registrar = Registrar::new(
                Model::load(&model)?,
                RegisterOptions { seed, ..Default::default() },
            );
            registrar.register_prepared(&rgb, &k, &points, &intensity, &normals)
        })
        .map_err(err)?;
    outcome_dict(py, &outcome)
}
