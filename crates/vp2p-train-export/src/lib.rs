//! `vp2p_train._native`: vp2p-core and vp2p-synth as a Python extension module.
//!
//! The trainer reads frames, builds pairs and geometry plans, scores poses and runs PnP through
//! this module, with the very code the `vp2p` binary runs, so training and inference cannot
//! drift apart. Nothing geometric is re-implemented in Python.
//!
//! | Python | Rust |
//! |---|---|
//! | `Dataset(path)`, `.kind`, `.frames()`, `.sequences()`, `.load(index, camera)` | [`vp2p_core::io::Dataset`] (every layout the data layer reads) |
//! | `load_frame_files(image, cloud, calib, camera)` | [`vp2p_core::io::dataset::load_frame_files`] |
//! | `SynthSequence(seed, sequence, frames)`, `.frame(i)` | [`vp2p_synth::generate_frame`], in memory, camera 2 |
//! | `make_pair(frame, seed, mode, pair_options_json, plan_options_json)` | [`vp2p_core::pairs::make_pair`] (+ [`vp2p_core::plan::build_plan`]) |
//! | `build_plan(points, plan_options_json)` | [`vp2p_core::plan::build_plan`], `GeometryPlan::arrays()` by name |
//! | `plan_array_names(plan_options_json)` | [`vp2p_core::plan::GeometryPlan::array_names`] |
//! | `pose_error(pred, gt)` | [`vp2p_core::metrics::pose_error`] |
//! | `estimate_pose(pixels, points, intrinsics, ...)` | [`vp2p_core::pose::estimate_pose`] |
//! | `match_descriptors(pixel_desc, pixel_scores, grid_width, point_desc, point_scores, points, options_json, settings_json)` | [`vp2p_core::matcher::match_pixels_to_points`] |
//! | `register_outputs(pixel_desc, pixel_scores, point_desc, point_scores, points, intrinsics, settings_json, seed)` | [`vp2p_core::register::register_network_output`] (stages 4-6) |
//! | `register_prepared(model_path, image, point_features, intrinsics, seed)` | [`vp2p_core::Registrar::register_prepared`] with the model's own settings (stages 2-6 of `vp2p register`) |
//!
//! Arrays come back as NumPy arrays (row-major, the dtypes of the Rust data); transforms as
//! 4x4 float64 matrices. Every call that does real work releases the GIL, so DataLoader
//! workers and Python threads run side by side. Errors raise `Vp2pError` with the error chain.
//!
//! One module per bound area: `frames` (frames, datasets), `synth` (synthetic scenes), `pairs`
//! (pairs, plans), `pose` (metrics, matching, PnP), `register` (the registration's stages);
//! `options` (options from JSON), `convert` (NumPy conversions) and `errors` (`Vp2pError`)
//! serve them.

use pyo3::prelude::*;

use vp2p_core::plan::PLAN_VERSION;

mod convert;
mod errors;
mod frames;
mod options;
mod pairs;
mod pose;
mod register;
mod synth;

use errors::Vp2pError;

/// Sets the number of threads of the Rust side's pool (rayon's global pool). Only the first
/// call of a process takes effect (returns False afterwards or once the pool is running).
#[pyfunction]
fn init_threads(threads: usize) -> bool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().is_ok()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("PLAN_VERSION", PLAN_VERSION)?;
    m.add("Vp2pError", m.py().get_type::<Vp2pError>())?;
    m.add_class::<frames::PyFrame>()?;
    m.add_class::<frames::PyDataset>()?;
    m.add_class::<synth::PySynthSequence>()?;
    m.add_function(wrap_pyfunction!(frames::load_frame_files, m)?)?;
    m.add_function(wrap_pyfunction!(pairs::make_pair, m)?)?;
    m.add_function(wrap_pyfunction!(pairs::build_plan, m)?)?;
    m.add_function(wrap_pyfunction!(pairs::plan_array_names, m)?)?;
    m.add_function(wrap_pyfunction!(pairs::resolve_plan_options, m)?)?;
    m.add_function(wrap_pyfunction!(options::default_options_json, m)?)?;
    m.add_function(wrap_pyfunction!(pose::pose_error, m)?)?;
    m.add_function(wrap_pyfunction!(pose::estimate_pose, m)?)?;
    m.add_function(wrap_pyfunction!(pose::match_descriptors, m)?)?;
    m.add_function(wrap_pyfunction!(register::register_outputs, m)?)?;
    m.add_function(wrap_pyfunction!(register::register_prepared, m)?)?;
    m.add_function(wrap_pyfunction!(init_threads, m)?)?;
    Ok(())
}
