//! Stage times of a registration: milliseconds per stage of the pipeline, in pipeline order.
//!
//! A module of its own, importing nothing of the pipeline, so that every layer can speak of
//! them: the pipeline ([`crate::register`], feature `onnx`) fills them whether or not it finds
//! a pose, and the benchmark ([`crate::benchmark`]) records them per pair.

/// Milliseconds per stage (wall clock); `total_ms` covers the whole call. Stages that did not
/// run (the refinement when not asked for, the stages after the one that found no pose) are 0.
///
/// `load_ms` (reading and decoding files, or rendering a synthetic frame) is not a pipeline
/// stage: the pipeline's inputs arrive loaded and it leaves it 0; the benchmark fills it and
/// keeps it out of the total.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageTimes {
    pub load_ms: f64,
    pub preprocess_ms: f64,
    pub plan_ms: f64,
    pub network_ms: f64,
    pub match_ms: f64,
    pub pnp_ms: f64,
    pub refine_ms: f64,
    pub total_ms: f64,
}

impl StageTimes {
    /// Stage names, in pipeline order, as they appear in the CSV (with `_ms`) and the summary.
    pub const NAMES: [&'static str; 8] =
        ["load", "preprocess", "plan", "network", "match", "pnp", "refine", "total"];

    /// The stages as an array in [`Self::NAMES`] order.
    pub fn to_array(&self) -> [f64; 8] {
        [
            self.load_ms,
            self.preprocess_ms,
            self.plan_ms,
            self.network_ms,
            self.match_ms,
            self.pnp_ms,
            self.refine_ms,
            self.total_ms,
        ]
    }

    /// The inverse of [`Self::to_array`].
    pub fn from_array(a: [f64; 8]) -> Self {
        let [load_ms, preprocess_ms, plan_ms, network_ms, match_ms, pnp_ms, refine_ms, total_ms] =
            a;
        Self { load_ms, preprocess_ms, plan_ms, network_ms, match_ms, pnp_ms, refine_ms, total_ms }
    }
}

#[cfg(test)]
mod tests {
    use super::StageTimes;

    #[test]
    fn array_roundtrip_in_name_order() {
        let t = StageTimes {
            load_ms: 1.0,
            preprocess_ms: 2.0,
            plan_ms: 3.0,
            network_ms: 4.0,
            match_ms: 5.0,
            pnp_ms: 6.0,
            refine_ms: 7.0,
            total_ms: 8.0,
        };
        assert_eq!(t.to_array(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        assert_eq!(StageTimes::from_array(t.to_array()), t);
        assert_eq!(StageTimes::NAMES.len(), t.to_array().len());
    }
}
