//! # The PnP estimator of [`crate::pose::robust::ransac`]: its options and the estimator itself
//!
//! **Turns** samples of 2D-3D correspondences into scored `cam_from_world` models for the
//! generic loop: minimal samples into [`PnpSolver::P3p`] ([`crate::pose::solvers::p3p`], 3 points, up to 4
//! models), [`PnpSolver::Epnp`] ([`crate::pose::solvers::epnp`], `epnp_sample_size >= 4` points, one model) or
//! [`PnpSolver::Upright`] ([`crate::pose::solvers::upright_p2p`], 2 points, up to 2 models); MSAC score
//! `sum_i min(e_i^2, tau^2)` with `e_i` the reprojection error in pixels and
//! `tau = max_reproj_error_px` (points behind the camera score `tau^2`; kernels in
//! `crate::pose::robust::scoring`); local optimisation by Levenberg-Marquardt with the truncated loss (the
//! MSAC cost) over all points. What runs after the search is [`crate::pose::robust::estimate`].
//!
//! [`PnpRansacOptions`] holds the options of the whole pipeline, with two presets:
//! - [`PnpRansacOptions::default`]: P3P, LO-RANSAC, final Cauchy refinement (the better
//!   default, after PoseLib's `estimate_absolute_pose`);
//! - [`PnpRansacOptions::published_epnp`]: EPnP on 5-point samples, 500 iterations, 1 px,
//!   confidence 0.99, no local optimisation, EPnP refit on the inliers and no nonlinear
//!   refinement: the published evaluation's OpenCV `solvePnPRansac` (SOLVEPNP_EPNP) setting.
//!
//! - **Preconditions:** data validated by [`crate::pose::PnpProblem::new`], a positive finite
//!   threshold (checked by [`crate::pose::estimate_pose`]).
//! - **Cost:** `iterations x (solver + models x n)` for the search; no allocation in the loop.

use nalgebra::{Matrix3, Vector3};

use crate::pose::robust::ransac::{Estimator, RansacOptions, Score};
use crate::pose::robust::refine::{
    levenberg_marquardt, PoseRt, RefineOptions, ReprojectionProblem, RobustLoss,
};
use crate::pose::robust::scoring::{projection, sq_error, MsacKernels};
use crate::pose::solvers::epnp::epnp_with_raw;
use crate::pose::solvers::p3p::{p3p_raw, MAX_SOLUTIONS};
use crate::pose::solvers::upright_p2p;
use crate::pose::PnpData;

/// The minimal solver inside RANSAC: the one choice of solver, from the inference settings
/// (`pnp.solver`, named as in their JSON) and the command line (`--solver`) to the estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum PnpSolver {
    /// Two points, the camera's rotation about its y axis in the hypotheses
    ///
    /// Upright P2P, up to 2 models a sample; the local optimisation and the refinement are
    /// 6-DoF and absorb a small tilt. For gravity-aligned frames, where it needs far fewer
    /// samples than P3P at a low inlier ratio.
    Upright,
    /// Three points, no assumption
    ///
    /// Lambda Twist P3P, up to 4 models a sample.
    P3p,
    /// Five-point EPnP samples and a refit on the inliers (the published evaluation)
    ///
    /// Samples of [`PnpRansacOptions::epnp_sample_size`] points, one model each: OpenCV's
    /// `solvePnPRansac` with `SOLVEPNP_EPNP`.
    Epnp,
}

impl PnpSolver {
    /// Its name in the settings' JSON and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PnpSolver::Upright => "upright",
            PnpSolver::P3p => "p3p",
            PnpSolver::Epnp => "epnp",
        }
    }
}

/// Options of [`crate::pose::estimate_pose`].
#[derive(Clone, Debug, PartialEq)]
pub struct PnpRansacOptions {
    /// Inlier threshold on the reprojection error, pixels. Default 1 px (the published
    /// threshold on the 40x128 feature grid); scale it with the image.
    pub max_reproj_error_px: f64,
    /// Default P3P.
    pub solver: PnpSolver,
    /// Points of an EPnP sample (at least 4; default 5), when the solver is EPnP.
    pub epnp_sample_size: usize,
    /// The generic loop's options (iterations, confidence 0.99, LO on, seed).
    pub ransac: RansacOptions,
    /// Levenberg-Marquardt steps of one local optimisation. Default 10.
    pub lo_max_iterations: usize,
    /// A best model with fewer inliers is no pose. Default 6.
    pub min_num_inliers: usize,
    /// Refit EPnP on the final inliers (OpenCV's last step). Default false.
    pub final_epnp_refit: bool,
    /// Robust refinement on the final inliers (twice, re-selecting the inliers in between),
    /// with the covariance; `None` skips it. Default: LM, Cauchy loss with a 1 px scale (kept
    /// equal to the threshold by [`PnpRansacOptions::with_threshold_px`]), 25 steps.
    pub final_refinement: Option<RefineOptions>,
}

impl Default for PnpRansacOptions {
    fn default() -> Self {
        Self {
            max_reproj_error_px: 1.0,
            solver: PnpSolver::P3p,
            epnp_sample_size: 5,
            ransac: RansacOptions::default(),
            lo_max_iterations: 10,
            min_num_inliers: 6,
            final_epnp_refit: false,
            final_refinement: Some(RefineOptions {
                loss: RobustLoss::Cauchy { scale_px: 1.0 },
                ..Default::default()
            }),
        }
    }
}

impl PnpRansacOptions {
    /// The published evaluation's setting (OpenCV `solvePnPRansac`, SOLVEPNP_EPNP): 5-point
    /// EPnP samples, 500 iterations, 1 px, confidence 0.99, no LO, EPnP refit on the inliers,
    /// no nonlinear refinement.
    pub fn published_epnp() -> Self {
        Self {
            max_reproj_error_px: 1.0,
            solver: PnpSolver::Epnp,
            epnp_sample_size: 5,
            ransac: RansacOptions {
                max_iterations: 500,
                confidence: 0.99,
                local_optimization: false,
                ..Default::default()
            },
            lo_max_iterations: 0,
            min_num_inliers: 6,
            final_epnp_refit: true,
            final_refinement: None,
        }
    }

    /// The same options with another inlier threshold (the Cauchy scale follows it).
    pub fn with_threshold_px(mut self, max_reproj_error_px: f64) -> Self {
        self.max_reproj_error_px = max_reproj_error_px;
        if let Some(r) = &mut self.final_refinement {
            if let RobustLoss::Cauchy { scale_px } = &mut r.loss {
                *scale_px = max_reproj_error_px;
            }
        }
        self
    }
}

/// The estimator of the generic loop (layer 2): samples -> models -> MSAC scores -> LO.
pub struct PnpEstimator<'a> {
    data: &'a PnpData,
    solver: PnpSolver,
    epnp_sample_size: usize,
    thr_sq: f64,
    thr: f64,
    lo_max_iterations: usize,
    kernels: MsacKernels,
}

impl<'a> PnpEstimator<'a> {
    pub fn new(
        data: &'a PnpData,
        solver: PnpSolver,
        epnp_sample_size: usize,
        max_reproj_error_px: f64,
        lo_max_iterations: usize,
    ) -> Self {
        Self {
            data,
            solver,
            epnp_sample_size,
            thr_sq: max_reproj_error_px * max_reproj_error_px,
            thr: max_reproj_error_px,
            lo_max_iterations,
            kernels: MsacKernels::detect(),
        }
    }

    /// MSAC score of a pose, stopping once the partial score reaches `bound`.
    pub fn score_pose(&self, pose: &PoseRt, bound: f64) -> Option<Score> {
        self.kernels.score(self.data, &projection(self.data, pose), self.thr_sq, bound)
    }

    /// Indices whose reprojection error at `pose` is below the threshold, into `out`.
    pub fn collect_inliers(&self, pose: &PoseRt, out: &mut Vec<usize>) {
        out.clear();
        let p = projection(self.data, pose);
        let d = self.data;
        for i in 0..d.len() {
            if let Some(r2) = sq_error(&p, d.px[i], d.py[i], d.pz[i], d.u[i], d.v[i]) {
                if r2 < self.thr_sq {
                    out.push(i);
                }
            }
        }
    }
}

impl Estimator for PnpEstimator<'_> {
    type Model = PoseRt;

    fn sample_size(&self) -> usize {
        match self.solver {
            PnpSolver::P3p => 3,
            PnpSolver::Epnp => self.epnp_sample_size,
            PnpSolver::Upright => 2,
        }
    }

    fn num_data(&self) -> usize {
        self.data.len()
    }

    fn generate(&mut self, sample: &[usize], models: &mut Vec<PoseRt>) {
        let d = self.data;
        match self.solver {
            PnpSolver::P3p => {
                let b = [d.bearing(sample[0]), d.bearing(sample[1]), d.bearing(sample[2])];
                let x = [d.point(sample[0]), d.point(sample[1]), d.point(sample[2])];
                let mut sols = [(Matrix3::zeros(), Vector3::zeros()); MAX_SOLUTIONS];
                let n = p3p_raw(&b, &x, &mut sols);
                models.extend(sols[..n].iter().map(|&(rot, t)| PoseRt { rot, t }));
            }
            PnpSolver::Epnp => {
                if let Some((rot, t)) =
                    epnp_with_raw(sample.len(), |k| (d.normalized(sample[k]), d.point(sample[k])))
                {
                    models.push(PoseRt { rot, t });
                }
            }
            PnpSolver::Upright => {
                let n = [d.normalized(sample[0]), d.normalized(sample[1])];
                let x = [d.point(sample[0]), d.point(sample[1])];
                let mut sols = [(Matrix3::zeros(), Vector3::zeros()); upright_p2p::MAX_SOLUTIONS];
                let k = upright_p2p::upright_p2p(&n, &x, &mut sols);
                models.extend(sols[..k].iter().map(|&(rot, t)| PoseRt { rot, t }));
            }
        }
    }

    fn score(&self, model: &PoseRt, bound: f64) -> Option<Score> {
        self.score_pose(model, bound)
    }

    /// LM on the truncated loss over all points: its cost is the MSAC score itself, so the
    /// inlier set follows the pose at every step and an accepted step always lowers the score.
    fn local_optimize(&mut self, model: &PoseRt, score: &Score) -> Option<(PoseRt, Score)> {
        if self.lo_max_iterations == 0 || score.num_inliers < 4 {
            return None;
        }
        let problem = ReprojectionProblem {
            data: self.data,
            indices: None,
            loss: RobustLoss::Truncated { threshold_px: self.thr },
        };
        let opts = RefineOptions {
            loss: problem.loss,
            max_iterations: self.lo_max_iterations,
            gradient_tol: 1e-8,
            step_tol: 1e-8,
            cost_rel_tol: 1e-6,
            ..Default::default()
        };
        let (pose, _, _) = levenberg_marquardt(&problem, model, &opts);
        self.score_pose(&pose, f64::INFINITY).map(|s| (pose, s))
    }
}
