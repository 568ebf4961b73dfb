//! The PnP section of the inference settings ([`PnpSettings`], part of
//! [`crate::settings::InferenceSettings`]) and the PnP-RANSAC options it gives.

use serde::{Deserialize, Serialize};

use super::robust::estimator::{PnpRansacOptions, PnpSolver};

/// PnP-RANSAC on the feature grid, then the optional refinement.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PnpSettings {
    pub solver: PnpSolver,
    /// At most this many RANSAC iterations (fewer when the confidence, 0.99, is reached).
    pub max_iterations: usize,
    /// Inlier threshold on the reprojection error, pixels of the feature grid.
    pub threshold_px: f64,
    /// Local optimisation (6-DoF, truncated loss) whenever the best model improves.
    pub local_optimization: bool,
    /// Robust Levenberg-Marquardt on the inliers after RANSAC, with the covariance.
    pub refine: bool,
}

impl PnpSettings {
    /// The options of [`super::estimate_pose`] for these settings, seeded with `seed`: the
    /// solver, iterations, threshold and local optimisation as given (EPnP as in OpenCV's
    /// `solvePnPRansac`: 5-point samples, a refit on the inliers, [`PnpRansacOptions::published_epnp`]);
    /// confidence 0.99 and at least 6 inliers. No final refinement: `refine` is the caller's
    /// stage after RANSAC (the registration's stage 6).
    pub fn ransac_options(&self, seed: u64) -> PnpRansacOptions {
        let base = match self.solver {
            PnpSolver::Epnp => PnpRansacOptions::published_epnp(),
            solver => PnpRansacOptions { solver, ..PnpRansacOptions::default() },
        };
        let mut o = base.with_threshold_px(self.threshold_px);
        o.ransac.max_iterations = self.max_iterations;
        o.ransac.local_optimization = self.local_optimization;
        o.lo_max_iterations =
            if self.local_optimization { PnpRansacOptions::default().lo_max_iterations } else { 0 };
        o.final_refinement = None;
        o.ransac.seed = seed;
        o
    }
}
