//! # The PnP estimator for [`super::ransac`], and the robust pose pipeline [`estimate_pose`]
//!
//! **Estimates** `cam_from_world` from 2D-3D correspondences with outliers:
//! minimal samples into [`MinimalSolver::P3p`] ([`super::p3p`], 3 points, up to 4 models) or
//! [`MinimalSolver::Epnp`] ([`super::epnp`], `sample_size >= 4` points, one model); MSAC score
//! `sum_i min(e_i^2, tau^2)` with `e_i` the reprojection error in pixels and
//! `tau = max_reproj_error_px` (points behind the camera score `tau^2`); local optimisation by
//! Levenberg-Marquardt with the truncated loss (the MSAC cost) over all points; then, on the best model's
//! inliers, an optional EPnP refit and an optional robust refinement ([`super::refine`]) that
//! also gives the 6x6 covariance.
//!
//! Two presets:
//! - [`PnpRansacOptions::default`]: P3P, LO-RANSAC, final Cauchy refinement (the better
//!   default, after PoseLib's `estimate_absolute_pose`);
//! - [`PnpRansacOptions::published_epnp`]: EPnP on 5-point samples, 500 iterations, 1 px,
//!   confidence 0.99, no local optimisation, EPnP refit on the inliers and no nonlinear
//!   refinement: the published evaluation's OpenCV `solvePnPRansac` (SOLVEPNP_EPNP) setting.
//!
//! - **Minimum points:** 4 (fewer is `Err(InvalidInput)`).
//! - **Outcome:** `pose: None` when no model reaches [`PnpRansacOptions::min_num_inliers`]
//!   (all outliers, degenerate points, everything behind the camera): a normal outcome.
//! - **Cost:** `iterations x (solver + models x n)` for the search. Scoring is one pass over a
//!   structure of arrays with the projection matrix `K [R | t]` folded in (about 25 flops per
//!   point, vectorised; AVX2 when the CPU has it), stopped early once the partial score reaches
//!   the best score (which changes no result). No allocation in the loop.

use nalgebra::{Matrix3, Matrix6, Vector3};

use super::epnp::epnp_with_raw;
use super::p3p::{p3p_raw, MAX_SOLUTIONS};
use super::upright_p2p;
use super::ransac::{ransac, Estimator, RansacOptions, RansacStats, Score};
use super::refine::{levenberg_marquardt, PoseRt, RefineOptions, RefineStats, ReprojectionProblem, RobustLoss};
use super::{PnpData, PnpProblem};
use crate::error::{Error, Result};
use crate::geometry::Rigid3;

/// The solver that turns a sample into models.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MinimalSolver {
    /// Lambda Twist P3P on 3-point samples (up to 4 models per sample).
    P3p,
    /// EPnP on samples of `sample_size` (>= 4) points, one model per sample.
    Epnp { sample_size: usize },
    /// Upright P2P on 2-point samples (up to 2 models): hypotheses rotate about the camera's
    /// y axis only; the local optimisation and the refinement are 6-DoF (they absorb a small
    /// tilt). For gravity-aligned frames, where it needs far fewer samples than P3P at a low
    /// inlier ratio.
    UprightP2p,
}

/// Options of [`estimate_pose`].
#[derive(Clone, Debug, PartialEq)]
pub struct PnpRansacOptions {
    /// Inlier threshold on the reprojection error, pixels. Default 1 px (the published
    /// threshold on the 40x128 feature grid); scale it with the image.
    pub max_reproj_error_px: f64,
    /// Default P3P.
    pub solver: MinimalSolver,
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
            solver: MinimalSolver::P3p,
            ransac: RansacOptions::default(),
            lo_max_iterations: 10,
            min_num_inliers: 6,
            final_epnp_refit: false,
            final_refinement: Some(RefineOptions { loss: RobustLoss::Cauchy { scale_px: 1.0 }, ..Default::default() }),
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
            solver: MinimalSolver::Epnp { sample_size: 5 },
            ransac: RansacOptions { max_iterations: 500, confidence: 0.99, local_optimization: false, ..Default::default() },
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

/// A pose found by [`estimate_pose`].
#[derive(Clone, Debug)]
pub struct PoseEstimate {
    pub cam_from_world: Rigid3,
    /// Per correspondence: reprojection error below the threshold at `cam_from_world`.
    pub inliers: Vec<bool>,
    pub num_inliers: usize,
    /// 6x6 covariance of the final refinement (see [`super::refine`]), if it ran and `H` was
    /// invertible.
    pub covariance: Option<Matrix6<f64>>,
    /// What the final refinement did, if it ran.
    pub refinement: Option<RefineStats>,
}

/// The outcome of [`estimate_pose`]: the pose when one was found, and what the search did.
#[derive(Clone, Debug)]
pub struct PnpOutcome {
    pub pose: Option<PoseEstimate>,
    pub ransac: RansacStats,
}

/// The estimator of the generic loop (layer 2): samples -> models -> MSAC scores -> LO.
pub struct PnpEstimator<'a> {
    data: &'a PnpData,
    solver: MinimalSolver,
    thr_sq: f64,
    thr: f64,
    lo_max_iterations: usize,
    #[cfg(target_arch = "x86_64")]
    avx2: bool,
}

impl<'a> PnpEstimator<'a> {
    pub fn new(data: &'a PnpData, solver: MinimalSolver, max_reproj_error_px: f64, lo_max_iterations: usize) -> Self {
        Self {
            data,
            solver,
            thr_sq: max_reproj_error_px * max_reproj_error_px,
            thr: max_reproj_error_px,
            lo_max_iterations,
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"),
        }
    }

    /// MSAC score of a pose, stopping once the partial score reaches `bound`.
    pub fn score_pose(&self, pose: &PoseRt, bound: f64) -> Option<Score> {
        let p = projection(self.data, pose);
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: the CPU supports AVX2 and FMA (checked at construction).
            return unsafe { score_avx2(self.data, &p, self.thr_sq, bound) };
        }
        score_generic(self.data, &p, self.thr_sq, bound)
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

/// `K [R | t]` row-major: pixel `(P0 . X, P1 . X) / (P2 . X)`, `P2 . X` the camera depth.
#[inline]
fn projection(d: &PnpData, pose: &PoseRt) -> [f64; 12] {
    let r = &pose.rot;
    let t = &pose.t;
    let mut p = [0.0; 12];
    for c in 0..3 {
        p[c] = d.fx * r[(0, c)] + d.cx * r[(2, c)];
        p[4 + c] = d.fy * r[(1, c)] + d.cy * r[(2, c)];
        p[8 + c] = r[(2, c)];
    }
    p[3] = d.fx * t.x + d.cx * t.z;
    p[7] = d.fy * t.y + d.cy * t.z;
    p[11] = t.z;
    p
}

/// Squared pixel error of one point, `None` when it is not in front of the camera.
#[inline(always)]
fn sq_error(p: &[f64; 12], x: f64, y: f64, z: f64, u: f64, v: f64) -> Option<f64> {
    let w = p[8] * x + p[9] * y + p[10] * z + p[11];
    if !(w > 0.0) {
        return None;
    }
    let pu = p[0] * x + p[1] * y + p[2] * z + p[3];
    let pv = p[4] * x + p[5] * y + p[6] * z + p[7];
    let du = pu - u * w;
    let dv = pv - v * w;
    Some((du * du + dv * dv) / (w * w))
}

const LANES: usize = 8;
const BLOCK: usize = 128;

/// The scoring kernel: blocks of `BLOCK` points in `LANES` independent accumulators (so the
/// compiler vectorises it), the bound checked after each block.
#[inline(always)]
fn score_kernel(d: &PnpData, p: &[f64; 12], thr_sq: f64, bound: f64) -> Option<Score> {
    let n = d.len();
    let (xs, ys, zs, us, vs) = (&d.px[..n], &d.py[..n], &d.pz[..n], &d.u[..n], &d.v[..n]);
    let mut msac = 0.0;
    let mut inl = 0usize;
    let mut start = 0;
    while start < n {
        let end = (start + BLOCK).min(n);
        let mut acc = [0.0f64; LANES];
        let mut cnt = [0.0f64; LANES];
        let full = start + (end - start) / LANES * LANES;
        let mut i = start;
        while i < full {
            for l in 0..LANES {
                let (x, y, z) = (xs[i + l], ys[i + l], zs[i + l]);
                let w = p[8] * x + p[9] * y + p[10] * z + p[11];
                let pu = p[0] * x + p[1] * y + p[2] * z + p[3];
                let pv = p[4] * x + p[5] * y + p[6] * z + p[7];
                let du = pu - us[i + l] * w;
                let dv = pv - vs[i + l] * w;
                let r2 = (du * du + dv * dv) / (w * w);
                let ok = (w > 0.0) & (r2 < thr_sq);
                acc[l] += if ok { r2 } else { thr_sq };
                cnt[l] += if ok { 1.0 } else { 0.0 };
            }
            i += LANES;
        }
        for i in full..end {
            match sq_error(p, xs[i], ys[i], zs[i], us[i], vs[i]) {
                Some(r2) if r2 < thr_sq => {
                    acc[0] += r2;
                    cnt[0] += 1.0;
                }
                _ => acc[0] += thr_sq,
            }
        }
        msac += acc.iter().sum::<f64>();
        inl += cnt.iter().sum::<f64>() as usize;
        if msac >= bound {
            return None;
        }
        start = end;
    }
    Some(Score { msac, num_inliers: inl })
}

fn score_generic(d: &PnpData, p: &[f64; 12], thr_sq: f64, bound: f64) -> Option<Score> {
    score_kernel(d, p, thr_sq, bound)
}

/// The AVX2 + FMA kernel: four points per step; the inlier test `num < tau^2 w^2` needs no
/// division, which runs only for steps with an inlier (rare for the wrong models that dominate
/// the search). Same blocks and bound as [`score_kernel`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn score_avx2(d: &PnpData, p: &[f64; 12], thr_sq: f64, bound: f64) -> Option<Score> {
    use std::arch::x86_64::*;
    let n = d.len();
    let (xs, ys, zs, us, vs) = (&d.px[..n], &d.py[..n], &d.pz[..n], &d.u[..n], &d.v[..n]);
    let c: [__m256d; 12] = std::array::from_fn(|k| _mm256_set1_pd(p[k]));
    let thr = _mm256_set1_pd(thr_sq);
    let zero = _mm256_setzero_pd();
    let n4 = n / 4 * 4;
    let mut msac = 0.0;
    let mut inl = 0usize;
    let mut i = 0;
    while i < n4 {
        let end = (i + BLOCK).min(n4);
        let mut acc = zero;
        while i < end {
            // SAFETY: i + 4 <= n4 <= n, the length of every slice.
            let x = _mm256_loadu_pd(xs.as_ptr().add(i));
            let y = _mm256_loadu_pd(ys.as_ptr().add(i));
            let z = _mm256_loadu_pd(zs.as_ptr().add(i));
            let w = _mm256_fmadd_pd(c[8], x, _mm256_fmadd_pd(c[9], y, _mm256_fmadd_pd(c[10], z, c[11])));
            let pu = _mm256_fmadd_pd(c[0], x, _mm256_fmadd_pd(c[1], y, _mm256_fmadd_pd(c[2], z, c[3])));
            let pv = _mm256_fmadd_pd(c[4], x, _mm256_fmadd_pd(c[5], y, _mm256_fmadd_pd(c[6], z, c[7])));
            let du = _mm256_fnmadd_pd(_mm256_loadu_pd(us.as_ptr().add(i)), w, pu);
            let dv = _mm256_fnmadd_pd(_mm256_loadu_pd(vs.as_ptr().add(i)), w, pv);
            let num = _mm256_fmadd_pd(du, du, _mm256_mul_pd(dv, dv));
            let w2 = _mm256_mul_pd(w, w);
            let ok = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(num, _mm256_mul_pd(thr, w2)), _mm256_cmp_pd::<_CMP_GT_OQ>(w, zero));
            let mask = _mm256_movemask_pd(ok);
            if mask == 0 {
                acc = _mm256_add_pd(acc, thr);
            } else {
                let r2 = _mm256_div_pd(num, w2);
                acc = _mm256_add_pd(acc, _mm256_blendv_pd(thr, r2, ok));
                inl += mask.count_ones() as usize;
            }
            i += 4;
        }
        let mut lanes = [0.0f64; 4];
        _mm256_storeu_pd(lanes.as_mut_ptr(), acc);
        msac += (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
        if msac >= bound {
            return None;
        }
    }
    for k in n4..n {
        match sq_error(p, xs[k], ys[k], zs[k], us[k], vs[k]) {
            Some(r2) if r2 < thr_sq => {
                msac += r2;
                inl += 1;
            }
            _ => msac += thr_sq,
        }
    }
    if msac >= bound {
        return None;
    }
    Some(Score { msac, num_inliers: inl })
}

impl Estimator for PnpEstimator<'_> {
    type Model = PoseRt;

    fn sample_size(&self) -> usize {
        match self.solver {
            MinimalSolver::P3p => 3,
            MinimalSolver::Epnp { sample_size } => sample_size,
            MinimalSolver::UprightP2p => 2,
        }
    }

    fn num_data(&self) -> usize {
        self.data.len()
    }

    fn generate(&mut self, sample: &[usize], models: &mut Vec<PoseRt>) {
        let d = self.data;
        match self.solver {
            MinimalSolver::P3p => {
                let b = [d.bearing(sample[0]), d.bearing(sample[1]), d.bearing(sample[2])];
                let x = [d.point(sample[0]), d.point(sample[1]), d.point(sample[2])];
                let mut sols = [(Matrix3::zeros(), Vector3::zeros()); MAX_SOLUTIONS];
                let n = p3p_raw(&b, &x, &mut sols);
                models.extend(sols[..n].iter().map(|&(rot, t)| PoseRt { rot, t }));
            }
            MinimalSolver::Epnp { .. } => {
                if let Some((rot, t)) = epnp_with_raw(sample.len(), |k| (d.normalized(sample[k]), d.point(sample[k]))) {
                    models.push(PoseRt { rot, t });
                }
            }
            MinimalSolver::UprightP2p => {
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
        let problem = ReprojectionProblem { data: self.data, indices: None, loss: RobustLoss::Truncated { threshold_px: self.thr } };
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

/// Robust PnP: LO-RANSAC with the chosen minimal solver, then the final steps (module header).
/// `Err(InvalidInput)` for fewer than 4 correspondences or invalid options; otherwise the
/// outcome, whose `pose` is `None` when no pose was found.
pub fn estimate_pose(problem: &PnpProblem, opts: &PnpRansacOptions) -> Result<PnpOutcome> {
    let bad = |what: String| Err(Error::InvalidInput { what });
    if problem.len() < 4 {
        return bad(format!("PnP needs at least 4 correspondences, got {}", problem.len()));
    }
    if !(opts.max_reproj_error_px.is_finite() && opts.max_reproj_error_px > 0.0) {
        return bad(format!("max_reproj_error_px must be finite and positive ({})", opts.max_reproj_error_px));
    }
    if !(opts.ransac.confidence > 0.0 && opts.ransac.confidence < 1.0) {
        return bad(format!("confidence must lie in (0, 1) ({})", opts.ransac.confidence));
    }
    if let MinimalSolver::Epnp { sample_size } = opts.solver {
        if sample_size < 4 {
            return bad(format!("EPnP samples need at least 4 points ({sample_size})"));
        }
    }
    let data = PnpData::new(problem);
    Ok(estimate_pose_data(&data, opts))
}

/// [`estimate_pose`] on prepared data (validated by the caller).
pub fn estimate_pose_data(data: &PnpData, opts: &PnpRansacOptions) -> PnpOutcome {
    let mut est = PnpEstimator::new(data, opts.solver, opts.max_reproj_error_px, opts.lo_max_iterations);
    let (best, stats) = ransac(&mut est, &opts.ransac);
    let Some((mut pose, score)) = best else { return PnpOutcome { pose: None, ransac: stats } };
    if score.num_inliers < opts.min_num_inliers.max(est.sample_size()) {
        return PnpOutcome { pose: None, ransac: stats };
    }
    let mut inliers = Vec::with_capacity(score.num_inliers);
    est.collect_inliers(&pose, &mut inliers);

    if opts.final_epnp_refit && inliers.len() >= 4 {
        if let Some((rot, t)) = epnp_with_raw(inliers.len(), |k| (data.normalized(inliers[k]), data.point(inliers[k]))) {
            pose = PoseRt { rot, t };
        }
    }
    let mut covariance = None;
    let mut refinement = None;
    if let Some(ref_opts) = &opts.final_refinement {
        // Refine on the inliers, re-select them at the refined pose, refine once more.
        let mut total = RefineStats::default();
        for round in 0..2 {
            let problem = ReprojectionProblem { data, indices: Some(&inliers), loss: ref_opts.loss };
            let (p, s, h) = levenberg_marquardt(&problem, &pose, ref_opts);
            if round == 0 {
                total.initial_cost = s.initial_cost;
            }
            total.iterations += s.iterations;
            total.accepted_steps += s.accepted_steps;
            total.final_cost = s.final_cost;
            total.converged = s.converged;
            pose = p;
            covariance = super::refine::covariance_from_hessian(&h, ref_opts.pixel_sigma_px);
            let before = inliers.len();
            est.collect_inliers(&pose, &mut inliers);
            if inliers.len() == before || inliers.len() < 4 {
                break;
            }
        }
        refinement = Some(total);
    } else {
        est.collect_inliers(&pose, &mut inliers);
    }
    if !(pose.rot.iter().all(|v| v.is_finite()) && pose.t.iter().all(|v| v.is_finite())) || inliers.len() < opts.min_num_inliers {
        return PnpOutcome { pose: None, ransac: stats };
    }
    let mut mask = vec![false; data.len()];
    for &i in &inliers {
        mask[i] = true;
    }
    let estimate = PoseEstimate { cam_from_world: pose.to_rigid(), inliers: mask, num_inliers: inliers.len(), covariance, refinement };
    PnpOutcome { pose: Some(estimate), ransac: stats }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Intrinsics;
    use crate::rng::Rng;
    use nalgebra::{Point2, Point3, Translation3, UnitQuaternion};

    struct Scene {
        gt: Rigid3,
        problem: PnpProblem,
    }

    fn random_pose(rng: &mut Rng) -> Rigid3 {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
        let q = UnitQuaternion::from_scaled_axis(axis * rng.uniform_in(-3.0, 3.0));
        Rigid3::from_parts(Translation3::new(rng.uniform_in(-5.0, 5.0), rng.uniform_in(-5.0, 5.0), rng.uniform_in(-5.0, 5.0)), q)
    }

    /// `n` correspondences on a 640x480 camera, depths 2-30 m, pixel noise, a share of outliers
    /// (uniform random pixels).
    fn scene(rng: &mut Rng, n: usize, noise_px: f64, outlier_ratio: f64) -> Scene {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let gt = random_pose(rng);
        let inv = gt.inverse();
        let mut pix = Vec::new();
        let mut pts = Vec::new();
        let n_out = (n as f64 * outlier_ratio).round() as usize;
        for i in 0..n {
            let uv = Point2::new(rng.uniform_in(0.0, 640.0), rng.uniform_in(0.0, 480.0));
            let depth = rng.uniform_in(2.0, 30.0);
            let p_cam = Point3::from(k.unproject(&uv) * depth);
            let obs = if i < n_out {
                Point2::new(rng.uniform_in(0.0, 640.0), rng.uniform_in(0.0, 480.0))
            } else {
                Point2::new(uv.x + noise_px * rng.normal(), uv.y + noise_px * rng.normal())
            };
            pix.push(obs);
            pts.push(inv * p_cam);
        }
        Scene { gt, problem: PnpProblem::new(k, pix, pts).unwrap() }
    }

    fn errors(a: &Rigid3, b: &Rigid3) -> (f64, f64) {
        ((a.rotation.inverse() * b.rotation).angle().to_degrees(), (a.translation.vector - b.translation.vector).norm())
    }

    #[test]
    fn outlier_sweep_p3p_lo() {
        let mut rng = Rng::new(100);
        for ratio in [0.0, 0.3, 0.5, 0.7, 0.9] {
            let mut ok = 0;
            let trials = 20;
            for s in 0..trials {
                let sc = scene(&mut rng, 400, 0.5, ratio);
                let opts = PnpRansacOptions { ransac: RansacOptions { seed: s, max_iterations: 100_000, ..Default::default() }, ..Default::default() }
                    .with_threshold_px(2.0);
                let out = estimate_pose(&sc.problem, &opts).unwrap();
                if let Some(p) = out.pose {
                    let (r, t) = errors(&p.cam_from_world, &sc.gt);
                    if r < 0.5 && t < 0.1 {
                        ok += 1;
                    }
                    assert!(p.covariance.is_some());
                    let expect = ((1.0 - ratio) * 400.0) as usize;
                    assert!(p.num_inliers + 20 >= expect && p.num_inliers <= expect + 10, "{} vs {expect}", p.num_inliers);
                }
            }
            assert!(ok >= trials - 1, "ratio {ratio}: {ok}/{trials}");
        }
    }

    /// An upright scene: the pose a yaw about y plus a shift, then tilted by `tilt_deg` about x.
    fn upright_scene(rng: &mut Rng, n: usize, noise_px: f64, outlier_ratio: f64, tilt_deg: f64) -> Scene {
        let mut sc = scene(rng, n, noise_px, outlier_ratio);
        let yaw = crate::geometry::yaw_about_y(rng.uniform_in(-3.1, 3.1), Vector3::new(rng.uniform_in(-5.0, 5.0), rng.uniform_in(-1.0, 1.0), rng.uniform_in(-5.0, 5.0)));
        let tilt = Rigid3::from_parts(Translation3::identity(), UnitQuaternion::from_scaled_axis(Vector3::x() * tilt_deg.to_radians()));
        let gt = tilt * yaw;
        // The same observations, the points moved so that `gt` maps them to the same camera points.
        let cam: Vec<Point3<f64>> = sc.problem.points_world().iter().map(|p| sc.gt * p).collect();
        let world = cam.iter().map(|p| gt.inverse() * p).collect();
        sc.problem = PnpProblem::new(*sc.problem.intrinsics(), sc.problem.pixels().to_vec(), world).unwrap();
        sc.gt = gt;
        sc
    }

    #[test]
    fn upright_p2p_finds_upright_and_slightly_tilted_poses_among_many_outliers() {
        let mut rng = Rng::new(104);
        for tilt_deg in [0.0, 1.0] {
            let (mut ok, mut iterations) = (0, Vec::new());
            for s in 0..20 {
                // 5 % inliers: P3P's stopping rule asks for ~37,000 samples, upright P2P's ~1,800.
                let sc = upright_scene(&mut rng, 1000, 0.3, 0.95, tilt_deg);
                let opts = PnpRansacOptions { solver: MinimalSolver::UprightP2p, ransac: RansacOptions { seed: s, ..Default::default() }, ..Default::default() }
                    .with_threshold_px(2.0);
                let out = estimate_pose(&sc.problem, &opts).unwrap();
                iterations.push(out.ransac.iterations);
                if let Some(p) = out.pose {
                    let (r, t) = errors(&p.cam_from_world, &sc.gt);
                    ok += (r < 0.3 && t < 0.1) as usize;
                }
            }
            iterations.sort();
            assert!(ok >= 19, "tilt {tilt_deg}: {ok}/20");
            assert!(iterations[10] < 5_000, "tilt {tilt_deg}: median {} iterations", iterations[10]);
        }
    }

    #[test]
    fn noise_sweep_error_grows_with_noise() {
        let mut rng = Rng::new(101);
        let mut medians = Vec::new();
        for noise in [0.0, 0.5, 1.0, 2.0] {
            let mut rot = Vec::new();
            for s in 0..15 {
                let sc = scene(&mut rng, 200, noise, 0.2);
                let opts = PnpRansacOptions { ransac: RansacOptions { seed: s, ..Default::default() }, ..Default::default() }
                    .with_threshold_px(3.0 * noise.max(0.3));
                let p = estimate_pose(&sc.problem, &opts).unwrap().pose.expect("pose");
                rot.push(errors(&p.cam_from_world, &sc.gt).0);
            }
            rot.sort_by(f64::total_cmp);
            medians.push(rot[7]);
        }
        assert!(medians[0] < 1e-6, "{medians:?}");
        assert!(medians[3] < 0.5, "{medians:?}");
        assert!(medians[1] < medians[3], "{medians:?}");
    }

    #[test]
    fn published_epnp_preset_finds_pose_at_moderate_outliers() {
        let mut rng = Rng::new(102);
        let mut ok = 0;
        for s in 0..20 {
            let sc = scene(&mut rng, 300, 0.5, 0.3);
            let opts = PnpRansacOptions { ransac: RansacOptions { seed: s, ..PnpRansacOptions::published_epnp().ransac }, ..PnpRansacOptions::published_epnp() }
                .with_threshold_px(2.0);
            let out = estimate_pose(&sc.problem, &opts).unwrap();
            assert!(out.ransac.iterations <= 500);
            assert_eq!(out.ransac.local_optimizations, 0);
            if let Some(p) = out.pose {
                assert!(p.refinement.is_none() && p.covariance.is_none());
                let (r, t) = errors(&p.cam_from_world, &sc.gt);
                if r < 1.0 && t < 0.2 {
                    ok += 1;
                }
            }
        }
        assert!(ok >= 18, "{ok}/20");
    }

    #[test]
    fn scoring_paths_agree_and_early_exit_is_exact() {
        let mut rng = Rng::new(103);
        let sc = scene(&mut rng, 1001, 1.0, 0.5);
        let data = PnpData::new(&sc.problem);
        let est = PnpEstimator::new(&data, MinimalSolver::P3p, 2.0, 4);
        let pose = PoseRt::from_rigid(&sc.gt);
        let full = est.score_pose(&pose, f64::INFINITY).unwrap();
        let p = projection(&data, &pose);
        let g = score_generic(&data, &p, 4.0, f64::INFINITY).unwrap();
        assert!((g.msac - full.msac).abs() < 1e-9 * full.msac && g.num_inliers == full.num_inliers);
        // Scalar reference.
        let mut msac = 0.0;
        let mut inl = 0;
        for i in 0..data.len() {
            match sq_error(&p, data.px[i], data.py[i], data.pz[i], data.u[i], data.v[i]) {
                Some(r2) if r2 < 4.0 => {
                    msac += r2;
                    inl += 1;
                }
                _ => msac += 4.0,
            }
        }
        assert!((msac - full.msac).abs() < 1e-9 * msac && inl == full.num_inliers);
        assert!(est.score_pose(&pose, full.msac * 1.0001).is_some());
        assert!(est.score_pose(&pose, full.msac * 0.5).is_none());
    }

    #[test]
    fn fewer_than_four_points_is_an_error() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let pix = vec![Point2::new(1.0, 2.0); 3];
        let pts = vec![Point3::new(1.0, 2.0, 3.0); 3];
        let pr = PnpProblem::new(k, pix, pts).unwrap();
        assert!(matches!(estimate_pose(&pr, &PnpRansacOptions::default()), Err(Error::InvalidInput { .. })));
        let pr0 = PnpProblem::new(k, vec![], vec![]).unwrap();
        assert!(estimate_pose(&pr0, &PnpRansacOptions::default()).is_err());
    }

    #[test]
    fn nan_input_is_an_error() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let mut pix = vec![Point2::new(1.0, 2.0); 5];
        let pts = vec![Point3::new(1.0, 2.0, 3.0); 5];
        pix[3].y = f64::NAN;
        assert!(matches!(PnpProblem::new(k, pix, pts.clone()), Err(Error::InvalidInput { .. })));
        let mut pts2 = pts.clone();
        pts2[0].z = f64::INFINITY;
        assert!(PnpProblem::new(k, vec![Point2::new(1.0, 2.0); 5], pts2).is_err());
        assert!(PnpProblem::new(k, vec![Point2::new(1.0, 2.0); 4], pts).is_err());
    }

    #[test]
    fn bad_options_are_errors() {
        let mut rng = Rng::new(104);
        let sc = scene(&mut rng, 20, 0.0, 0.0);
        let bad_thr = PnpRansacOptions { max_reproj_error_px: -1.0, ..Default::default() };
        assert!(estimate_pose(&sc.problem, &bad_thr).is_err());
        let bad_conf = PnpRansacOptions { ransac: RansacOptions { confidence: 1.0, ..Default::default() }, ..Default::default() };
        assert!(estimate_pose(&sc.problem, &bad_conf).is_err());
        let bad_sample = PnpRansacOptions { solver: MinimalSolver::Epnp { sample_size: 3 }, ..Default::default() };
        assert!(estimate_pose(&sc.problem, &bad_sample).is_err());
    }

    #[test]
    fn all_outliers_give_no_pose() {
        let mut rng = Rng::new(105);
        for s in 0..5 {
            let sc = scene(&mut rng, 100, 0.0, 1.0);
            for opts in [PnpRansacOptions::default(), PnpRansacOptions::published_epnp()] {
                let opts = PnpRansacOptions { ransac: RansacOptions { seed: s, max_iterations: 2000, ..opts.ransac }, ..opts };
                let out = estimate_pose(&sc.problem, &opts).unwrap();
                assert!(out.pose.is_none(), "seed {s}: {:?}", out.ransac);
            }
        }
    }

    #[test]
    fn collinear_and_coincident_points_give_no_pose() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let gt = Rigid3::from_parts(Translation3::new(0.1, 0.2, 3.0), UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.2, 0.3)));
        let line: Vec<Point3<f64>> = (0..50).map(|i| Point3::new(i as f64 * 0.1, i as f64 * 0.05, i as f64 * 0.02)).collect();
        let pix: Vec<Point2<f64>> = line.iter().map(|p| k.project(&(gt * p)).unwrap()).collect();
        let pr = PnpProblem::new(k, pix, line).unwrap();
        for opts in [PnpRansacOptions::default(), PnpRansacOptions::published_epnp()] {
            let out = estimate_pose(&pr, &opts).unwrap();
            assert!(out.pose.is_none());
            assert_eq!(out.ransac.models_generated, 0);
        }
        let same = vec![Point3::new(1.0, 1.0, 1.0); 10];
        let pix = vec![k.project(&(gt * same[0])).unwrap(); 10];
        let pr = PnpProblem::new(k, pix, same).unwrap();
        assert!(estimate_pose(&pr, &PnpRansacOptions::default()).unwrap().pose.is_none());
    }

    #[test]
    fn coplanar_points_work_with_both_solvers() {
        let mut rng = Rng::new(106);
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        for s in 0..10 {
            let gt = random_pose(&mut rng);
            let inv = gt.inverse();
            // A world plane z = 0 seen by the camera: build camera points on a plane.
            let normal = Vector3::new(rng.uniform_in(-0.4, 0.4), rng.uniform_in(-0.4, 0.4), -1.0).normalize();
            let mut pix = Vec::new();
            let mut pts = Vec::new();
            for _ in 0..100 {
                let uv = Point2::new(rng.uniform_in(0.0, 640.0), rng.uniform_in(0.0, 480.0));
                let ray = k.unproject(&uv);
                let depth = Vector3::new(0.0, 0.0, 10.0).dot(&normal) / ray.dot(&normal);
                pix.push(Point2::new(uv.x + 0.3 * rng.normal(), uv.y + 0.3 * rng.normal()));
                pts.push(inv * Point3::from(ray * depth));
            }
            let pr = PnpProblem::new(k, pix, pts).unwrap();
            for base in [PnpRansacOptions::default(), PnpRansacOptions::published_epnp()] {
                let opts = PnpRansacOptions { ransac: RansacOptions { seed: s, ..base.ransac.clone() }, ..base }.with_threshold_px(1.5);
                let p = estimate_pose(&pr, &opts).unwrap().pose.expect("pose");
                let (r, t) = errors(&p.cam_from_world, &gt);
                assert!(r < 1.0 && t < 0.3, "{r} deg {t} m");
            }
        }
    }

    #[test]
    fn points_behind_the_camera() {
        let mut rng = Rng::new(107);
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let gt = random_pose(&mut rng);
        let inv = gt.inverse();
        // All points behind the camera: their pixels are those of the mirrored points.
        let mut pix = Vec::new();
        let mut pts = Vec::new();
        for _ in 0..100 {
            let p_cam = Point3::new(rng.uniform_in(-3.0, 3.0), rng.uniform_in(-2.0, 2.0), -rng.uniform_in(2.0, 20.0));
            pix.push(Point2::new(k.fx() * p_cam.x / p_cam.z + k.cx(), k.fy() * p_cam.y / p_cam.z + k.cy()));
            pts.push(inv * p_cam);
        }
        let pr = PnpProblem::new(k, pix.clone(), pts.clone()).unwrap();
        let out = estimate_pose(&pr, &PnpRansacOptions::default()).unwrap();
        if let Some(p) = &out.pose {
            // Whatever is returned must have its inliers in front of the camera, never the
            // mirrored ground truth.
            assert!(errors(&p.cam_from_world, &gt).0 > 1.0);
        }
        // Half behind: those are outliers, the pose is still found.
        for i in 0..50 {
            let p_cam = Point3::new(rng.uniform_in(-3.0, 3.0), rng.uniform_in(-2.0, 2.0), rng.uniform_in(2.0, 20.0));
            pix[i] = k.project(&p_cam).unwrap();
            pts[i] = inv * p_cam;
        }
        let pr = PnpProblem::new(k, pix, pts).unwrap();
        let p = estimate_pose(&pr, &PnpRansacOptions::default()).unwrap().pose.expect("pose");
        assert!(errors(&p.cam_from_world, &gt).0 < 1e-6);
        assert_eq!(p.num_inliers, 50);
        assert!(p.inliers[..50].iter().all(|&b| b) && p.inliers[50..].iter().all(|&b| !b));
    }

    #[test]
    fn seeded_runs_are_deterministic() {
        let mut rng = Rng::new(108);
        let sc = scene(&mut rng, 300, 1.0, 0.6);
        let opts = PnpRansacOptions::default().with_threshold_px(3.0);
        let a = estimate_pose(&sc.problem, &opts).unwrap();
        let b = estimate_pose(&sc.problem, &opts).unwrap();
        assert_eq!(a.ransac, b.ransac);
        assert_eq!(a.pose.unwrap().cam_from_world, b.pose.unwrap().cam_from_world);
    }
}
