//! Options from JSON objects: the Python side passes `json.dumps(dict)`; unknown keys are
//! errors.

use pyo3::prelude::*;

use vp2p_core::pairs::PairOptions;
use vp2p_core::plan::PlanOptions;

use crate::errors::err;

/// [`PlanOptions`] from the defaults overlaid with the given keys ([`vp2p_core::options`]).
pub(crate) fn plan_options(text: Option<&str>) -> PyResult<PlanOptions> {
    vp2p_core::options::plan_options_from_json(
        &vp2p_core::options::json_object(text, "plan options").map_err(err)?,
    )
    .map_err(err)
}

/// [`PairOptions`] from the defaults overlaid with the given keys ([`vp2p_core::options`]).
pub(crate) fn pair_options(text: Option<&str>) -> PyResult<PairOptions> {
    vp2p_core::options::pair_options_from_json(
        &vp2p_core::options::json_object(text, "pair options").map_err(err)?,
    )
    .map_err(err)
}

/// The default options as JSON (`{"pair": ..., "plan": ...}`), for configs and model metadata.
#[pyfunction]
pub(crate) fn default_options_json() -> String {
    let pair = vp2p_core::options::pair_options_to_json(&PairOptions::default());
    serde_json::json!({ "pair": pair, "plan": PlanOptions::default() }).to_string()
}
