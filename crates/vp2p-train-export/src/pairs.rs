//! Pairs and geometry plans: `make_pair`, `build_plan`, `plan_array_names`,
//! `resolve_plan_options`.

use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vp2p_core::io::Frame;
use vp2p_core::pairs::{make_pair as core_make_pair, Pair, PairKey, PairMode};
use vp2p_core::plan::{build_plan as core_build_plan, GeometryPlan};

use crate::convert::*;
use crate::errors::{err, invalid};
use crate::frames::PyFrame;
use crate::options::*;

/// The pair of `frame` under the protocol, seeded by `(seed, sequence, frame name, camera)`.
/// `mode` is "eval" (centred crop) or "train" (random crop, colour jitter). With
/// `plan_options_json` (a JSON object, "{}" for the defaults) the geometry plan of the pair's
/// points is built too, in the same call, and returned under "plan".
#[pyfunction]
#[pyo3(signature = (frame, seed, mode="eval", pair_options_json=None, plan_options_json=None))]
pub(crate) fn make_pair<'py>(
    py: Python<'py>,
    frame: &Bound<'py, PyFrame>,
    seed: u64,
    mode: &str,
    pair_options_json: Option<&str>,
    plan_options_json: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let mode = match mode {
        "eval" => PairMode::Eval,
        "train" => PairMode::Train,
        m => return Err(invalid(format!("mode must be 'eval' or 'train', not {m:?}"))),
    };
    let popts = pair_options(pair_options_json)?;
    let plan_opts = plan_options_json.map(|t| plan_options(Some(t))).transpose()?;
    let f: &Frame = &frame.get().inner;
    let (pair, plan) = py
        .allow_threads(|| -> vp2p_core::Result<(Pair, Option<GeometryPlan>)> {
            let key = PairKey { seed, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
            let pair = core_make_pair(f, &key, &popts, mode)?;
            let plan = plan_opts.as_ref().map(|o| core_build_plan(&pair.points, o)).transpose()?;
            Ok((pair, plan))
        })
        .map_err(err)?;
    let d = pair_to_dict(py, &pair)?;
    if let Some(plan) = plan {
        d.set_item("plan", plan_to_dict(py, &plan)?)?;
    }
    Ok(d)
}

/// The geometry plan of `points` (`float32 [N x 3]`) as a dict `name -> array`.
#[pyfunction]
#[pyo3(signature = (points, plan_options_json=None))]
pub(crate) fn build_plan<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    plan_options_json: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = plan_options(plan_options_json)?;
    let pts = points_from_numpy(&points)?;
    let plan = py.allow_threads(|| core_build_plan(&pts, &opts)).map_err(err)?;
    plan_to_dict(py, &plan)
}

/// The names of the plan arrays for these options, in `GeometryPlan::arrays()` order.
#[pyfunction]
#[pyo3(signature = (plan_options_json=None))]
pub(crate) fn plan_array_names(plan_options_json: Option<&str>) -> PyResult<Vec<String>> {
    Ok(GeometryPlan::array_names(&plan_options(plan_options_json)?))
}

/// The resolved plan options (defaults overlaid with the given keys) as JSON.
#[pyfunction]
#[pyo3(signature = (plan_options_json=None))]
pub(crate) fn resolve_plan_options(plan_options_json: Option<&str>) -> PyResult<String> {
    Ok(serde_json::to_string(&plan_options(plan_options_json)?).expect("serialisable"))
}
