//! PnP-RANSAC options from the inference settings' PnP section ([`crate::settings::PnpSettings`]).

use super::pnp_estimator::{MinimalSolver, PnpRansacOptions};
use crate::settings::{PnpSettings, PnpSolver};

impl From<PnpSolver> for MinimalSolver {
    fn from(s: PnpSolver) -> Self {
        match s {
            PnpSolver::Upright => MinimalSolver::UprightP2p,
            PnpSolver::P3p => MinimalSolver::P3p,
            PnpSolver::Epnp => MinimalSolver::Epnp { sample_size: 5 },
        }
    }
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
            solver => PnpRansacOptions { solver: solver.into(), ..PnpRansacOptions::default() },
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::{GroundSettings, InferenceSettings};

    #[test]
    fn published_settings_give_the_published_ransac() {
        let published = InferenceSettings::published(GroundSettings { level: true, band_m: 0.03 });
        assert_eq!(published.pnp.ransac_options(0), PnpRansacOptions::published_epnp());
        let legacy = InferenceSettings::default().pnp.ransac_options(7);
        assert_eq!(
            (
                legacy.solver,
                legacy.ransac.local_optimization,
                legacy.lo_max_iterations,
                legacy.ransac.seed
            ),
            (MinimalSolver::UprightP2p, false, 0, 7)
        );
        assert_eq!(
            (
                legacy.ransac.max_iterations,
                legacy.final_refinement.is_none(),
                legacy.min_num_inliers
            ),
            (10_000, true, 6)
        );
    }
}
