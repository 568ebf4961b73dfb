//! # Robust pose refinement on SE(3): Gauss-Newton / Levenberg-Marquardt with IRLS weights
//!
//! **Minimises** `C(T) = sum_i rho(|pi(T p_i) - u_i|^2)` over `T = cam_from_world`, where
//! `pi` is the pinhole projection in pixels and `rho` a robust loss ([`RobustLoss`]: trivial,
//! Huber, Cauchy, truncated). Each step solves the IRLS normal equations
//! `(H + lambda diag(H)) delta = -g` with `H = sum w_i J_i^T J_i`, `g = sum w_i J_i^T r_i`,
//! `w_i = rho'(|r_i|^2)` (Triggs et al., "Bundle Adjustment - A Modern Synthesis", 2000, sec.
//! 4.3 and 6), and updates by the left increment `delta = (omega, nu)`:
//! `R <- Exp(omega) R`, `t <- Exp(omega) t + nu`, so `d p_cam / d omega = -[p_cam]_x`,
//! `d p_cam / d nu = I` at `delta = 0` ([`reprojection_residual`]).
//!
//! The problem ([`PoseProblem`], here [`ReprojectionProblem`]) is separate from the optimiser
//! ([`levenberg_marquardt`]). Stopping rules: the gradient's max-norm below `gradient_tol`, the
//! step's norm below `step_tol`, the relative cost change of a step below `cost_rel_tol`,
//! `max_iterations` steps, or the damping beyond `1e12`.
//!
//! **Covariance.** At the returned pose, `Sigma = sigma_px^2 H^-1` (6x6, order
//! `(omega [rad], nu [m])`, tangent at the left of the pose), the Gauss-Newton approximation of
//! the inverse Hessian scaled by the pixel noise `sigma_px` ([`RefineOptions::pixel_sigma_px`]).
//! `None` when `H` is singular (fewer than 3 well-spread points).
//!
//! - **Minimum points:** 3 for a unique optimum; any count runs.
//! - **Preconditions:** a pose with the points in front of the camera; points that fall behind
//!   cost `rho(BEHIND_CAMERA_SQ_PX)` and give no gradient.
//! - **Linear algebra:** the normal equations and the covariance on faer ([`crate::pose::dense`]:
//!   LL^T solve and inverse, workspace on the stack); nalgebra holds the pose and the 6x6 blocks.
//! - **Cost:** O(n) per iteration (one pass computes residuals, cost and normal equations),
//!   one 6x6 Cholesky; no allocation. The pass is serial on purpose: a few thousand points take
//!   tens of microseconds, less than a parallel fold/reduce costs to start, and callers run one
//!   problem per thread (benchmarks compare single-threaded solvers).

use nalgebra::{
    Matrix2x6, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3, Vector6,
};

use crate::geometry::Rigid3;
use crate::pose::dense::{self, DenseError};
use crate::pose::PnpData;

/// Squared pixel residual charged for a point behind the camera.
pub const BEHIND_CAMERA_SQ_PX: f64 = 1e6;

/// Robust losses on the squared residual `s = |r|^2` (px^2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobustLoss {
    /// `rho(s) = s`.
    Trivial,
    /// `rho(s) = s` for `s <= c^2`, `2 c sqrt(s) - c^2` beyond.
    Huber { scale_px: f64 },
    /// `rho(s) = c^2 ln(1 + s / c^2)`.
    Cauchy { scale_px: f64 },
    /// `rho(s) = min(s, c^2)` (the MSAC score).
    Truncated { threshold_px: f64 },
}

impl RobustLoss {
    /// `rho(s)`.
    pub fn rho(&self, s: f64) -> f64 {
        match *self {
            RobustLoss::Trivial => s,
            RobustLoss::Huber { scale_px: c } => {
                if s <= c * c {
                    s
                } else {
                    2.0 * c * s.sqrt() - c * c
                }
            }
            RobustLoss::Cauchy { scale_px: c } => c * c * (s / (c * c)).ln_1p(),
            RobustLoss::Truncated { threshold_px: c } => s.min(c * c),
        }
    }

    /// The IRLS weight `rho'(s)`.
    pub fn weight(&self, s: f64) -> f64 {
        match *self {
            RobustLoss::Trivial => 1.0,
            RobustLoss::Huber { scale_px: c } => {
                if s <= c * c {
                    1.0
                } else {
                    c / s.sqrt()
                }
            }
            RobustLoss::Cauchy { scale_px: c } => 1.0 / (1.0 + s / (c * c)),
            RobustLoss::Truncated { threshold_px: c } => {
                if s < c * c {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// Options of [`refine_pose`] / [`levenberg_marquardt`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineOptions {
    /// Robust loss. Default Cauchy with a 1 px scale.
    pub loss: RobustLoss,
    /// Most steps. Default 25.
    pub max_iterations: usize,
    /// Levenberg-Marquardt damping (true) or plain Gauss-Newton (false). Default true.
    pub damped: bool,
    /// Initial damping `lambda`. Default 1e-3.
    pub initial_lambda: f64,
    /// Stop when the gradient's max-norm falls below this. Default 1e-8.
    pub gradient_tol: f64,
    /// Stop when the step's norm (rad and m) falls below this. Default 1e-8.
    pub step_tol: f64,
    /// Stop when a step changes the cost by less than this fraction (accepted or not: a
    /// rejected step that close to the current cost means round-off). Default 1e-8.
    pub cost_rel_tol: f64,
    /// Pixel noise standard deviation scaling the covariance. Default 1 px.
    pub pixel_sigma_px: f64,
}

impl RefineOptions {
    /// The defaults with a Cauchy loss of scale `scale_px` (the inlier threshold, as a rule).
    pub fn cauchy(scale_px: f64) -> Self {
        Self { loss: RobustLoss::Cauchy { scale_px }, ..Default::default() }
    }
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            loss: RobustLoss::Cauchy { scale_px: 1.0 },
            max_iterations: 25,
            damped: true,
            initial_lambda: 1e-3,
            gradient_tol: 1e-8,
            step_tol: 1e-8,
            cost_rel_tol: 1e-8,
            pixel_sigma_px: 1.0,
        }
    }
}

/// What the refinement did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefineStats {
    /// Steps tried (accepted or not).
    pub iterations: usize,
    pub accepted_steps: usize,
    pub initial_cost: f64,
    pub final_cost: f64,
    /// A tolerance was met (rather than the iteration cap or the damping limit).
    pub converged: bool,
}

/// A pose as the optimiser holds it: rotation matrix and translation of `cam_from_world`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseRt {
    pub rot: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl PoseRt {
    pub fn from_rigid(pose: &Rigid3) -> Self {
        Self { rot: *pose.rotation.to_rotation_matrix().matrix(), t: pose.translation.vector }
    }
    pub fn to_rigid(&self) -> Rigid3 {
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.rot));
        Rigid3::from_parts(Translation3::from(self.t), q)
    }
    /// The left increment `(Exp(omega), nu) * self`, `delta = (omega, nu)`.
    pub fn retract(&self, delta: &Vector6<f64>) -> Self {
        let omega = Vector3::new(delta[0], delta[1], delta[2]);
        let nu = Vector3::new(delta[3], delta[4], delta[5]);
        let exp = Rotation3::new(omega);
        Self { rot: exp * self.rot, t: exp * self.t + nu }
    }
}

/// Pixel residual `r = pi(R p + t) - uv` and its Jacobian `dr / d(omega, nu)` (2x6) for the left
/// increment of [`PoseRt::retract`]; `None` when the point is not in front of the camera.
#[allow(clippy::too_many_arguments)]
pub fn reprojection_residual(
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    pose: &PoseRt,
    p_world: &Vector3<f64>,
    uv: &Vector2<f64>,
) -> Option<(Vector2<f64>, Matrix2x6<f64>)> {
    let p = pose.rot * p_world + pose.t;
    if !(p.z > 0.0) {
        return None;
    }
    let iz = 1.0 / p.z;
    let (x, y) = (p.x * iz, p.y * iz);
    let r = Vector2::new(fx * x + cx - uv.x, fy * y + cy - uv.y);
    // d pi / d p = [[fx/z, 0, -fx x/z], [0, fy/z, -fy y/z]];  d p / d omega = -[p]_x.
    let (a, b) = (fx * iz, fy * iz);
    let (px, py, pz) = (p.x, p.y, p.z);
    // Row u: (a, 0, -a x) times [-[p]_x | I].
    let ju = [a * (-x * py), a * (pz + x * px), a * (-py), a, 0.0, -a * x];
    let jv = [b * (-pz - y * py), b * (y * px), b * px, 0.0, b, -b * y];
    let j = Matrix2x6::new(
        ju[0], ju[1], ju[2], ju[3], ju[4], ju[5], jv[0], jv[1], jv[2], jv[3], jv[4], jv[5],
    );
    Some((r, j))
}

/// A least-squares problem on a pose: the cost, and the cost with the IRLS normal equations.
pub trait PoseProblem {
    fn cost(&self, pose: &PoseRt) -> f64;
    /// Returns the cost and fills `h = sum w J^T J`, `g = sum w J^T r`.
    fn linearize(&self, pose: &PoseRt, h: &mut Matrix6<f64>, g: &mut Vector6<f64>) -> f64;
}

/// Reprojection errors of a set of correspondences (all, or the listed indices) under a loss.
pub struct ReprojectionProblem<'a> {
    pub data: &'a PnpData,
    pub indices: Option<&'a [usize]>,
    pub loss: RobustLoss,
}

impl ReprojectionProblem<'_> {
    #[inline(always)]
    fn for_each(&self, mut f: impl FnMut(usize)) {
        match self.indices {
            Some(ix) => ix.iter().for_each(|&i| f(i)),
            None => (0..self.data.len()).for_each(f),
        }
    }
}

impl PoseProblem for ReprojectionProblem<'_> {
    fn cost(&self, pose: &PoseRt) -> f64 {
        let d = self.data;
        let r = &pose.rot;
        let mut cost = 0.0;
        self.for_each(|i| {
            let (x, y, z) = (d.px[i], d.py[i], d.pz[i]);
            let pz = r[(2, 0)] * x + r[(2, 1)] * y + r[(2, 2)] * z + pose.t.z;
            if !(pz > 0.0) {
                cost += self.loss.rho(BEHIND_CAMERA_SQ_PX);
                return;
            }
            let px = r[(0, 0)] * x + r[(0, 1)] * y + r[(0, 2)] * z + pose.t.x;
            let py = r[(1, 0)] * x + r[(1, 1)] * y + r[(1, 2)] * z + pose.t.y;
            let iz = 1.0 / pz;
            let eu = d.fx * (px * iz - d.xn[i]);
            let ev = d.fy * (py * iz - d.yn[i]);
            cost += self.loss.rho(eu * eu + ev * ev);
        });
        cost
    }

    fn linearize(&self, pose: &PoseRt, h: &mut Matrix6<f64>, g: &mut Vector6<f64>) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (just checked).
            return unsafe { self.linearize_avx2(pose, h, g) };
        }
        self.linearize_impl(pose, h, g)
    }
}

impl ReprojectionProblem<'_> {
    /// [`PoseProblem::linearize`] compiled for AVX2 + FMA (same arithmetic, wider registers).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn linearize_avx2(
        &self,
        pose: &PoseRt,
        h: &mut Matrix6<f64>,
        g: &mut Vector6<f64>,
    ) -> f64 {
        self.linearize_impl(pose, h, g)
    }

    #[inline(always)]
    fn linearize_impl(&self, pose: &PoseRt, h: &mut Matrix6<f64>, g: &mut Vector6<f64>) -> f64 {
        let d = self.data;
        let r = &pose.rot;
        let mut cost = 0.0;
        let mut hh = [[0.0f64; 6]; 6];
        let mut gg = [0.0f64; 6];
        self.for_each(|i| {
            let (x, y, z) = (d.px[i], d.py[i], d.pz[i]);
            let pz = r[(2, 0)] * x + r[(2, 1)] * y + r[(2, 2)] * z + pose.t.z;
            if !(pz > 0.0) {
                cost += self.loss.rho(BEHIND_CAMERA_SQ_PX);
                return;
            }
            let px = r[(0, 0)] * x + r[(0, 1)] * y + r[(0, 2)] * z + pose.t.x;
            let py = r[(1, 0)] * x + r[(1, 1)] * y + r[(1, 2)] * z + pose.t.y;
            let iz = 1.0 / pz;
            let (xc, yc) = (px * iz, py * iz);
            let eu = d.fx * (xc - d.xn[i]);
            let ev = d.fy * (yc - d.yn[i]);
            let s = eu * eu + ev * ev;
            cost += self.loss.rho(s);
            let w = self.loss.weight(s);
            if w == 0.0 {
                return;
            }
            let (a, b) = (d.fx * iz, d.fy * iz);
            let ju = [a * (-xc * py), a * (pz + xc * px), a * (-py), a, 0.0, -a * xc];
            let jv = [b * (-pz - yc * py), b * (yc * px), b * px, 0.0, b, -b * yc];
            // Full 6x6 with constant bounds: unrolled and vectorised by the compiler.
            for p in 0..6 {
                let (wu, wv) = (w * ju[p], w * jv[p]);
                gg[p] += wu * eu + wv * ev;
                for q in 0..6 {
                    hh[p][q] += wu * ju[q] + wv * jv[q];
                }
            }
        });
        for p in 0..6 {
            g[p] = gg[p];
            for q in 0..6 {
                h[(p, q)] = 0.5 * (hh[p][q] + hh[q][p]);
            }
        }
        cost
    }
}

/// `x` with `A x = b` for a symmetric positive definite 6x6 `A`, by faer's LL^T.
fn solve_spd6(a: &Matrix6<f64>, b: &Vector6<f64>) -> Result<Vector6<f64>, DenseError> {
    let (mut a, mut x) = (*a, *b);
    dense::cholesky_solve(a.as_mut_slice(), 6, x.as_mut_slice())?;
    Ok(x)
}

/// Levenberg-Marquardt (or Gauss-Newton) on a [`PoseProblem`]; returns the pose, what the loop
/// did, and the Gauss-Newton Hessian `H` at the returned pose.
pub fn levenberg_marquardt<P: PoseProblem>(
    problem: &P,
    initial: &PoseRt,
    opts: &RefineOptions,
) -> (PoseRt, RefineStats, Matrix6<f64>) {
    levenberg_marquardt_with(problem, initial, opts, solve_spd6)
}

/// [`levenberg_marquardt`] with the normal-equation solver given (the tests swap in a reference).
fn levenberg_marquardt_with<P: PoseProblem>(
    problem: &P,
    initial: &PoseRt,
    opts: &RefineOptions,
    solve: impl Fn(&Matrix6<f64>, &Vector6<f64>) -> Result<Vector6<f64>, DenseError>,
) -> (PoseRt, RefineStats, Matrix6<f64>) {
    let mut pose = *initial;
    let mut h = Matrix6::zeros();
    let mut g = Vector6::zeros();
    let mut cost = problem.linearize(&pose, &mut h, &mut g);
    let mut stats = RefineStats { initial_cost: cost, final_cost: cost, ..Default::default() };
    if !cost.is_finite() {
        return (pose, stats, h);
    }
    let mut lambda = if opts.damped { opts.initial_lambda } else { 0.0 };
    let mut h_new = Matrix6::zeros();
    let mut g_new = Vector6::zeros();
    while stats.iterations < opts.max_iterations {
        if g.amax() < opts.gradient_tol {
            stats.converged = true;
            break;
        }
        stats.iterations += 1;
        let mut a = h;
        for k in 0..6 {
            a[(k, k)] += lambda * h[(k, k)].max(1e-12);
        }
        let delta = match solve(&a, &g) {
            Ok(x) => -x,
            Err(DenseError::NotPositiveDefinite) => {
                if !opts.damped {
                    break;
                }
                lambda = (lambda * 10.0).max(1e-6);
                if lambda > 1e12 {
                    break;
                }
                continue;
            }
            Err(_) => break,
        };
        if delta.norm() < opts.step_tol {
            stats.converged = true;
            break;
        }
        let cand = pose.retract(&delta);
        let c = problem.linearize(&cand, &mut h_new, &mut g_new);
        if c.is_finite() && (c < cost || !opts.damped) {
            let rel = (cost - c) / cost.max(f64::MIN_POSITIVE);
            pose = cand;
            std::mem::swap(&mut h, &mut h_new);
            std::mem::swap(&mut g, &mut g_new);
            cost = c;
            stats.accepted_steps += 1;
            lambda = (lambda * 0.1).max(1e-10) * (opts.damped as u8 as f64);
            if rel.abs() < opts.cost_rel_tol {
                stats.converged = true;
                break;
            }
        } else {
            if c.is_finite() && (c - cost).abs() <= opts.cost_rel_tol * cost {
                stats.converged = true;
                break;
            }
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    stats.final_cost = cost;
    (pose, stats, h)
}

/// Refines `cam_from_world` on the correspondences (all, or `indices`) of `data`; returns the
/// refined pose, the statistics and the 6x6 covariance (see the module header).
pub fn refine_pose(
    data: &PnpData,
    indices: Option<&[usize]>,
    cam_from_world: &Rigid3,
    opts: &RefineOptions,
) -> (Rigid3, RefineStats, Option<Matrix6<f64>>) {
    let problem = ReprojectionProblem { data, indices, loss: opts.loss };
    let (pose, stats, h) = levenberg_marquardt(&problem, &PoseRt::from_rigid(cam_from_world), opts);
    let cov = covariance_from_hessian(&h, opts.pixel_sigma_px);
    (pose.to_rigid(), stats, cov)
}

/// `sigma^2 H^-1` (faer's LL^T inverse), when `H` is positive definite and the result finite.
pub fn covariance_from_hessian(h: &Matrix6<f64>, sigma_px: f64) -> Option<Matrix6<f64>> {
    let (mut a, mut inv) = (*h, Matrix6::zeros());
    dense::spd_inverse(a.as_mut_slice(), 6, inv.as_mut_slice()).ok()?;
    let cov = inv * (sigma_px * sigma_px);
    cov.iter().all(|v| v.is_finite()).then_some(cov)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Intrinsics;
    use crate::pose::PnpProblem;
    use crate::rng::Rng;
    use nalgebra::{Point2, Point3};

    fn random_pose(rng: &mut Rng) -> Rigid3 {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
        let q = UnitQuaternion::from_scaled_axis(axis * rng.uniform_in(-3.0, 3.0));
        Rigid3::from_parts(
            Translation3::new(
                rng.uniform_in(-2.0, 2.0),
                rng.uniform_in(-2.0, 2.0),
                rng.uniform_in(-2.0, 2.0),
            ),
            q,
        )
    }

    fn scene(rng: &mut Rng, n: usize, noise_px: f64, outliers: usize) -> (Rigid3, PnpData) {
        let k = Intrinsics::new(500.0, 480.0, 320.0, 240.0, 640, 480).unwrap();
        let gt = random_pose(rng);
        let inv = gt.inverse();
        let mut pix = Vec::new();
        let mut pts = Vec::new();
        for i in 0..n {
            let p_cam = Point3::new(
                rng.uniform_in(-4.0, 4.0),
                rng.uniform_in(-3.0, 3.0),
                rng.uniform_in(4.0, 20.0),
            );
            let mut uv = k.project(&p_cam).unwrap();
            uv.x += noise_px * rng.normal();
            uv.y += noise_px * rng.normal();
            if i < outliers {
                uv = Point2::new(rng.uniform_in(0.0, 640.0), rng.uniform_in(0.0, 480.0));
            }
            pix.push(uv);
            pts.push(inv * p_cam);
        }
        (gt, PnpData::new(&PnpProblem::new(k, pix, pts).unwrap()))
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut rng = Rng::new(3);
        for _ in 0..20 {
            let (gt, data) = scene(&mut rng, 10, 1.0, 0);
            let pose = PoseRt::from_rigid(&gt);
            for i in 0..data.len() {
                let pw = data.point(i).coords;
                let uv = Vector2::new(data.u[i], data.v[i]);
                let (r0, j) =
                    reprojection_residual(data.fx, data.fy, data.cx, data.cy, &pose, &pw, &uv)
                        .unwrap();
                for k in 0..6 {
                    let h = 1e-6;
                    let mut d = Vector6::zeros();
                    d[k] = h;
                    let (rp, _) = reprojection_residual(
                        data.fx,
                        data.fy,
                        data.cx,
                        data.cy,
                        &pose.retract(&d),
                        &pw,
                        &uv,
                    )
                    .unwrap();
                    d[k] = -h;
                    let (rm, _) = reprojection_residual(
                        data.fx,
                        data.fy,
                        data.cx,
                        data.cy,
                        &pose.retract(&d),
                        &pw,
                        &uv,
                    )
                    .unwrap();
                    let fd = (rp - rm) / (2.0 * h);
                    let an = j.column(k);
                    assert!(
                        (fd - an).norm() < 1e-4 * (1.0 + an.norm()),
                        "column {k}: fd {fd:?} analytic {an:?}"
                    );
                }
                let _ = r0;
            }
        }
    }

    #[test]
    fn normal_equations_match_finite_difference_gradient() {
        // g = 1/2 dC/d delta for every loss (C = sum rho(|r|^2)).
        let mut rng = Rng::new(4);
        let losses = [
            RobustLoss::Trivial,
            RobustLoss::Huber { scale_px: 1.5 },
            RobustLoss::Cauchy { scale_px: 2.0 },
            RobustLoss::Truncated { threshold_px: 4.0 },
        ];
        for loss in losses {
            let (gt, data) = scene(&mut rng, 40, 2.0, 5);
            let problem = ReprojectionProblem { data: &data, indices: None, loss };
            let pose = PoseRt::from_rigid(&gt);
            let mut h = Matrix6::zeros();
            let mut g = Vector6::zeros();
            let c = problem.linearize(&pose, &mut h, &mut g);
            assert!((c - problem.cost(&pose)).abs() < 1e-9 * c.max(1.0));
            for k in 0..6 {
                let e = 1e-7;
                let mut d = Vector6::zeros();
                d[k] = e;
                let cp = problem.cost(&pose.retract(&d));
                d[k] = -e;
                let cm = problem.cost(&pose.retract(&d));
                let fd = (cp - cm) / (2.0 * e) * 0.5;
                assert!(
                    (fd - g[k]).abs() < 1e-3 * (1.0 + g[k].abs()),
                    "{loss:?} k={k}: fd {fd} g {}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn loss_weights_are_derivatives() {
        let losses = [
            RobustLoss::Trivial,
            RobustLoss::Huber { scale_px: 1.5 },
            RobustLoss::Cauchy { scale_px: 2.0 },
            RobustLoss::Truncated { threshold_px: 4.0 },
        ];
        for loss in losses {
            for s in [0.1, 1.0, 2.0, 3.0, 10.0, 50.0] {
                let e = 1e-6;
                let fd = (loss.rho(s + e) - loss.rho(s - e)) / (2.0 * e);
                assert!((fd - loss.weight(s)).abs() < 1e-5, "{loss:?} s={s}");
            }
        }
    }

    #[test]
    fn converges_from_perturbed_start_and_covariance_shrinks_with_points() {
        let mut rng = Rng::new(8);
        let mut cov_traces = Vec::new();
        for n in [20, 200] {
            let (gt, data) = scene(&mut rng, n, 0.5, n / 10);
            let start = Rigid3::from_parts(
                Translation3::from(gt.translation.vector + Vector3::new(0.2, -0.1, 0.3)),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.03, -0.02, 0.04)) * gt.rotation,
            );
            for loss in [RobustLoss::Huber { scale_px: 1.0 }, RobustLoss::Cauchy { scale_px: 1.0 }]
            {
                let opts = RefineOptions { loss, max_iterations: 50, ..Default::default() };
                let (est, stats, cov) = refine_pose(&data, None, &start, &opts);
                assert!(stats.final_cost < stats.initial_cost);
                let rot = (est.rotation.inverse() * gt.rotation).angle().to_degrees();
                let tr = (est.translation.vector - gt.translation.vector).norm();
                assert!(rot < 0.5 && tr < 0.1, "n={n} {loss:?}: {rot} deg {tr} m");
                let cov = cov.expect("covariance");
                assert!(cov.symmetric_eigenvalues().iter().all(|&e| e > 0.0));
                if matches!(loss, RobustLoss::Cauchy { .. }) {
                    cov_traces.push(cov.trace());
                }
            }
        }
        assert!(cov_traces[1] < cov_traces[0]);
    }

    #[test]
    fn covariance_matches_monte_carlo_spread() {
        // The covariance predicts the spread of the estimate under resampled pixel noise.
        let mut rng = Rng::new(21);
        let (gt, data0) = scene(&mut rng, 100, 0.0, 0);
        let sigma = 0.5;
        let opts = RefineOptions {
            loss: RobustLoss::Trivial,
            pixel_sigma_px: sigma,
            max_iterations: 30,
            ..Default::default()
        };
        let (_, _, cov) = refine_pose(&data0, None, &gt, &opts);
        let cov = cov.unwrap();
        let runs = 300;
        let mut var_tz = 0.0;
        for _ in 0..runs {
            let mut d = data0.clone();
            for i in 0..d.len() {
                d.u[i] += sigma * rng.normal();
                d.v[i] += sigma * rng.normal();
                d.xn[i] = (d.u[i] - d.cx) / d.fx;
                d.yn[i] = (d.v[i] - d.cy) / d.fy;
            }
            let (est, _, _) = refine_pose(&d, None, &gt, &opts);
            // Left increment: nu = t_est - Exp(omega) t_gt ~ t_est - t_gt for small omega.
            let omega = (est.rotation * gt.rotation.inverse()).scaled_axis();
            let nu = est.translation.vector
                - UnitQuaternion::from_scaled_axis(omega) * gt.translation.vector;
            var_tz += nu.z * nu.z;
        }
        let var_tz = var_tz / runs as f64;
        let ratio = var_tz / cov[(5, 5)];
        assert!(
            (0.7..1.4).contains(&ratio),
            "empirical {var_tz} predicted {} ratio {ratio}",
            cov[(5, 5)]
        );
    }

    /// The normal-equation solve before faer: nalgebra's Cholesky.
    fn nalgebra_solve(a: &Matrix6<f64>, b: &Vector6<f64>) -> Result<Vector6<f64>, DenseError> {
        let x = a.cholesky().ok_or(DenseError::NotPositiveDefinite)?.solve(b);
        if x.iter().all(|v| v.is_finite()) {
            Ok(x)
        } else {
            Err(DenseError::NonFinite)
        }
    }

    #[test]
    fn faer_solves_match_the_nalgebra_reference() {
        // Seeded random problems, well-posed and near-degenerate (all points but one within
        // 1e-6 m of a line: H nearly singular): the same LM path and covariance.
        let mut rng = Rng::new(22);
        let mut worst = (0.0f64, 0.0f64);
        let mut compared = 0;
        for case in 0..40 {
            let (gt, mut data) = scene(&mut rng, 60, 0.7, 6);
            if case % 4 == 3 {
                for i in 1..data.len() {
                    let s = rng.uniform_in(-3.0, 3.0);
                    let p = data.point(0).coords
                        + Vector3::new(1.0, 0.3, 0.5) * s
                        + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 1e-6;
                    (data.px[i], data.py[i], data.pz[i]) = (p.x, p.y, p.z);
                }
            }
            let start = PoseRt::from_rigid(&Rigid3::from_parts(
                Translation3::from(gt.translation.vector + Vector3::new(0.1, -0.05, 0.2)),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.02, 0.01, -0.03)) * gt.rotation,
            ));
            for loss in
                [RobustLoss::Cauchy { scale_px: 1.0 }, RobustLoss::Truncated { threshold_px: 2.0 }]
            {
                let problem = ReprojectionProblem { data: &data, indices: None, loss };
                let opts = RefineOptions { loss, ..Default::default() };
                let (pf, sf, hf) = levenberg_marquardt(&problem, &start, &opts);
                let (pr, sr, hr) =
                    levenberg_marquardt_with(&problem, &start, &opts, nalgebra_solve);
                assert_eq!(
                    (sf.iterations, sf.accepted_steps),
                    (sr.iterations, sr.accepted_steps),
                    "case {case} {loss:?}"
                );
                let scale = 1.0 + pr.t.norm();
                if case % 4 != 3 {
                    worst.0 = worst.0.max((pf.rot - pr.rot).norm() + (pf.t - pr.t).norm() / scale);
                }
                let cf = covariance_from_hessian(&hf, 1.0);
                let cr = hr.cholesky().map(|c| c.inverse());
                if case % 4 == 3 {
                    // H is singular to round-off: the pose along the unobservable direction is
                    // round-off too, so the paths agree in cost; either may or may not factor H,
                    // and a covariance it gives must show that direction.
                    assert!(
                        (sf.final_cost - sr.final_cost).abs() <= 1e-9 * sr.final_cost,
                        "case {case}: cost {} vs {}",
                        sf.final_cost,
                        sr.final_cost
                    );
                    for cov in [cf, cr].into_iter().flatten() {
                        assert!(
                            cov.diagonal().max() > 1e3,
                            "case {case}: degenerate covariance {cov}"
                        );
                    }
                    continue;
                }
                // (None for both where the truncated loss keeps no point at the start.)
                assert_eq!(cf.is_some(), cr.is_some(), "case {case} {loss:?}");
                if let (Some(cf), Some(cr)) = (cf, cr) {
                    worst.1 = worst.1.max((cf - cr).norm() / cr.norm());
                    compared += 1;
                }
            }
        }
        assert!(compared >= 30, "{compared} covariances compared");
        assert!(
            worst.0 < 1e-9 && worst.1 < 1e-6,
            "largest difference: pose {:e}, covariance (relative) {:e}",
            worst.0,
            worst.1
        );
    }

    #[test]
    fn gauss_newton_undamped_and_degenerate() {
        let mut rng = Rng::new(9);
        let (gt, data) = scene(&mut rng, 50, 0.0, 0);
        let opts = RefineOptions { damped: false, loss: RobustLoss::Trivial, ..Default::default() };
        let start = Rigid3::from_parts(
            Translation3::from(gt.translation.vector + Vector3::new(0.05, 0.0, 0.0)),
            gt.rotation,
        );
        let (est, _, _) = refine_pose(&data, None, &start, &opts);
        assert!((est.translation.vector - gt.translation.vector).norm() < 1e-8);
        // No points: nothing to do, no covariance, no NaN.
        let (est, stats, cov) = refine_pose(&data, Some(&[]), &start, &opts);
        assert!(cov.is_none());
        assert_eq!(stats.final_cost, 0.0);
        assert!(est.translation.vector.iter().all(|v| v.is_finite()));
    }
}
