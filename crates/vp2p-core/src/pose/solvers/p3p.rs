//! # P3P: Lambda Twist (Persson & Nordberg, "Lambda Twist: An Accurate Fast Robust
//! Perspective Three Point (P3P) Solver", ECCV 2018)
//!
//! **Solves** for the depths `lambda_i > 0` along unit bearings `y_i` such that
//! `lambda_i y_i = R x_i + t` for three world points `x_i`, i.e. the three equations
//! (paper eq. 4)
//! ```text
//!   lambda_i^2 + lambda_j^2 + b_ij lambda_i lambda_j = a_ij,   b_ij = -2 y_i.y_j,  a_ij = |x_i - x_j|^2
//! ```
//! written as quadrics `Lambda^T M_ij Lambda = a_ij`. Two homogeneous combinations
//! `D1 = a23 M12 - a12 M23`, `D2 = a23 M13 - a13 M23` (eq. 6) vanish on every solution; a real
//! root `gamma` of the cubic `det(D1 + gamma D2) = 0` (eq. 8) makes `D0 = D1 + gamma D2` a
//! degenerate, indefinite conic, i.e. a pair of planes through the origin (eq. 10-13). On each
//! plane the solutions follow from one quadratic in the plane's parameter and one scale
//! equation (eq. 14-16). The depths are polished by Gauss-Newton on the three equations (sec.
//! 3.5), and the pose is `R = Y X^-1`, `t = lambda_1 y_1 - R x_1` with
//! `X = [x1-x2, x1-x3, (x1-x2)x(x1-x3)]` and `Y` the same on the camera-frame points (eq. 17).
//!
//! Our factorisation of `D0` differs in bookkeeping from the paper's: we take the eigen-pairs of
//! the rank-2 matrix in closed form (null vector as a cross product of rows, the two non-zero
//! eigenvalues from the trace and the principal minors) and try the real roots of the cubic in
//! turn until one gives an indefinite `D0`, which always exists when a real solution does.
//!
//! - **Minimum points:** exactly 3.
//! - **Solutions:** at most 4 ([`MAX_SOLUTIONS`]), every one with all three points strictly in
//!   front of the camera.
//! - **Preconditions:** bearings finite and non-zero (normalised here); world points distinct
//!   and not collinear. Violations give no solution, never a panic or a non-finite pose.
//! - **Cost:** closed form, no allocation: one cubic, two 3x3 rank-2 eigen-problems, at most
//!   four quadratics, 5 Gauss-Newton steps per solution; about a microsecond.

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::geometry::Rigid3;

/// The most solutions [`p3p`] can return.
pub const MAX_SOLUTIONS: usize = 4;

/// Poses `cam_from_world` consistent with three bearing/point pairs, appended to `out` (which is
/// not cleared). Returns how many were appended (0..=4).
pub fn p3p(
    bearings: &[Vector3<f64>; 3],
    points_world: &[Point3<f64>; 3],
    out: &mut Vec<Rigid3>,
) -> usize {
    let mut sols = [(Matrix3::zeros(), Vector3::zeros()); MAX_SOLUTIONS];
    let n = p3p_raw(bearings, points_world, &mut sols);
    for (r, t) in &sols[..n] {
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
        out.push(Rigid3::from_parts(Translation3::from(*t), q));
    }
    n
}

/// As [`p3p`], with rotation matrices: fills `out[..n]` with `(R, t)` and returns `n`.
pub fn p3p_raw(
    bearings: &[Vector3<f64>; 3],
    points_world: &[Point3<f64>; 3],
    out: &mut [(Matrix3<f64>, Vector3<f64>); MAX_SOLUTIONS],
) -> usize {
    let mut y = [Vector3::zeros(); 3];
    for (yi, b) in y.iter_mut().zip(bearings) {
        let norm = b.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return 0;
        }
        *yi = b / norm;
    }
    let (x1, x2, x3) = (points_world[0].coords, points_world[1].coords, points_world[2].coords);
    let d12 = x1 - x2;
    let d13 = x1 - x3;
    let d23 = x2 - x3;
    let (a12, a13, a23) = (d12.norm_squared(), d13.norm_squared(), d23.norm_squared());
    let cross = d12.cross(&d13);
    // Collinear or coincident world points: X is singular, no unique pose.
    if !(cross.norm_squared() > 1e-20 * a12 * a13) || !(a12 > 0.0 && a13 > 0.0 && a23 > 0.0) {
        return 0;
    }
    let x_inv = match Matrix3::from_columns(&[d12, d13, cross]).try_inverse() {
        Some(m) => m,
        None => return 0,
    };

    let b12 = -2.0 * y[0].dot(&y[1]);
    let b13 = -2.0 * y[0].dot(&y[2]);
    let b23 = -2.0 * y[1].dot(&y[2]);
    let m12 = Matrix3::new(1.0, 0.5 * b12, 0.0, 0.5 * b12, 1.0, 0.0, 0.0, 0.0, 0.0);
    let m13 = Matrix3::new(1.0, 0.0, 0.5 * b13, 0.0, 0.0, 0.0, 0.5 * b13, 0.0, 1.0);
    let m23 = Matrix3::new(0.0, 0.0, 0.0, 0.0, 1.0, 0.5 * b23, 0.0, 0.5 * b23, 1.0);
    let d1 = m12 * a23 - m23 * a12;
    let d2 = m13 * a23 - m23 * a13;

    // det(D1 + g D2) = c3 g^3 + c2 g^2 + c1 g + c0, by multilinearity in the columns.
    let c3 = d2.determinant();
    let c0 = d1.determinant();
    let mut c2 = 0.0;
    let mut c1 = 0.0;
    for i in 0..3 {
        let mut a = d1;
        a.set_column(i, &d2.column(i));
        c1 += a.determinant();
        let mut b = d2;
        b.set_column(i, &d1.column(i));
        c2 += b.determinant();
    }
    let (roots, nroots) = solve_cubic(c3, c2, c1, c0);

    // The first root whose D0 is an indefinite rank-2 conic gives the plane pair.
    let mut planes = None;
    for &g in &roots[..nroots] {
        if let Some(p) = factor_degenerate(&(d1 + d2 * g)) {
            planes = Some(p);
            break;
        }
    }
    let Some((e0, w_pair)) = planes else { return 0 };

    // The scale equation: the best-conditioned of the three (largest a_ij).
    let (m_scale, a_scale) = if a12 >= a13 && a12 >= a23 {
        (m12, a12)
    } else if a13 >= a23 {
        (m13, a13)
    } else {
        (m23, a23)
    };

    let mut n = 0;
    for w in &w_pair {
        // Lambda = t e0 + w on this plane; the homogeneous equation Lambda^T D Lambda = 0.
        let mut coeffs = quad_coeffs(&d2, &e0, w);
        let scale = d2.abs().max();
        if coeffs.0.abs().max(coeffs.1.abs()).max(coeffs.2.abs()) < 1e-12 * scale {
            coeffs = quad_coeffs(&d1, &e0, w);
        }
        let (a, b, c) = coeffs;
        let mut cands = [Vector3::zeros(); 2];
        let mut nc = 0;
        let disc = b * b - a * c;
        let tol = 1e-14 * (b * b + (a * c).abs());
        if disc >= -tol {
            let sq = disc.max(0.0).sqrt();
            let q = -(b + b.signum() * sq);
            if a != 0.0 && q != 0.0 {
                cands[nc] = e0 * (q / a) + w;
                nc += 1;
            }
            if q != 0.0 {
                cands[nc] = e0 * (c / q) + w;
                nc += 1;
            } else if a != 0.0 {
                // b = 0 and disc = 0: the double root t = 0.
                cands[nc] = *w;
                nc += 1;
            }
        }
        for cand in &cands[..nc] {
            let den = cand.dot(&(m_scale * cand));
            if !(den > 0.0) {
                continue;
            }
            let mut lam = cand * (a_scale / den).sqrt();
            if lam.x < 0.0 && lam.y < 0.0 && lam.z < 0.0 {
                lam = -lam;
            }
            if !(lam.x > 0.0 && lam.y > 0.0 && lam.z > 0.0) {
                continue;
            }
            refine_depths(&mut lam, b12, b13, b23, a12, a13, a23);
            if !(lam.x > 0.0 && lam.y > 0.0 && lam.z > 0.0) {
                continue;
            }
            let p1 = y[0] * lam.x;
            let p2 = y[1] * lam.y;
            let p3 = y[2] * lam.z;
            let e12 = p1 - p2;
            let e13 = p1 - p3;
            let ymat = Matrix3::from_columns(&[e12, e13, e12.cross(&e13)]);
            let r = ymat * x_inv;
            let t = p1 - r * x1;
            if !(r.iter().all(|v| v.is_finite()) && t.iter().all(|v| v.is_finite())) {
                continue;
            }
            // Reject duplicates (double roots seen from both planes).
            if out[..n].iter().any(|(r0, t0)| {
                (r0 - r).abs().max() < 1e-9 && (t0 - t).abs().max() < 1e-9 * (1.0 + t.norm())
            }) {
                continue;
            }
            if n < MAX_SOLUTIONS {
                out[n] = (r, t);
                n += 1;
            }
        }
    }
    n
}

/// Coefficients `(A, B, C)` of `A t^2 + 2 B t + C = (t e0 + w)^T D (t e0 + w)`.
fn quad_coeffs(d: &Matrix3<f64>, e0: &Vector3<f64>, w: &Vector3<f64>) -> (f64, f64, f64) {
    let de0 = d * e0;
    (e0.dot(&de0), w.dot(&de0), w.dot(&(d * w)))
}

/// For a symmetric rank-2 indefinite `D0 = s1 e1 e1^T + s2 e2 e2^T` (s1 > 0 > s2): its null
/// vector `e0` and, for each of the two planes `(e1 -+ s e2) . Lambda = 0` (s = sqrt(-s2/s1)),
/// a direction `w` in the plane orthogonal to `e0`. `None` when D0 is not indefinite.
fn factor_degenerate(d0: &Matrix3<f64>) -> Option<(Vector3<f64>, [Vector3<f64>; 2])> {
    let scale = d0.abs().max();
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let d0 = d0 / scale;
    let e0 = null_vector(&d0)?;
    let tr = d0.trace();
    let minors = d0[(0, 0)] * d0[(1, 1)] - d0[(0, 1)] * d0[(1, 0)] + d0[(0, 0)] * d0[(2, 2)]
        - d0[(0, 2)] * d0[(2, 0)]
        + d0[(1, 1)] * d0[(2, 2)]
        - d0[(1, 2)] * d0[(2, 1)];
    // s1 s2 = minors, s1 + s2 = tr (the third eigenvalue is ~0).
    if !(minors < 0.0) {
        return None;
    }
    let sq = (tr * tr - 4.0 * minors).sqrt();
    let s1 = 0.5 * (tr + sq);
    let s2 = 0.5 * (tr - sq);
    let e1 = null_vector(&(d0 - Matrix3::identity() * s1))?;
    let e2 = e0.cross(&e1);
    let n2 = e2.norm();
    if !(n2 > 1e-12) {
        return None;
    }
    let e2 = e2 / n2;
    let s = (-s2 / s1).sqrt();
    Some((e0, [e1 * s + e2, e1 * s - e2]))
}

/// The unit null vector of a (numerically) rank-2 symmetric 3x3 matrix: the best-conditioned
/// cross product of two of its rows.
fn null_vector(m: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let r0 = m.row(0).transpose();
    let r1 = m.row(1).transpose();
    let r2 = m.row(2).transpose();
    let c = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = c.iter().max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?;
    let n = best.norm();
    (n > 1e-300 && n.is_finite()).then(|| best / n)
}

/// Residuals of the three depth equations (paper eq. 4) and their Jacobian in the depths.
fn depth_residuals(lam: &Vector3<f64>, b: [f64; 3], a: [f64; 3]) -> (Vector3<f64>, Matrix3<f64>) {
    let (l1, l2, l3) = (lam.x, lam.y, lam.z);
    let [b12, b13, b23] = b;
    let r = Vector3::new(
        l1 * l1 + l2 * l2 + b12 * l1 * l2 - a[0],
        l1 * l1 + l3 * l3 + b13 * l1 * l3 - a[1],
        l2 * l2 + l3 * l3 + b23 * l2 * l3 - a[2],
    );
    #[rustfmt::skip]
    let j = Matrix3::new(
        2.0 * l1 + b12 * l2, 2.0 * l2 + b12 * l1, 0.0,
        2.0 * l1 + b13 * l3, 0.0, 2.0 * l3 + b13 * l1,
        0.0, 2.0 * l2 + b23 * l3, 2.0 * l3 + b23 * l2,
    );
    (r, j)
}

/// Gauss-Newton on the three depth equations (paper sec. 3.5), at most 5 steps.
fn refine_depths(
    lam: &mut Vector3<f64>,
    b12: f64,
    b13: f64,
    b23: f64,
    a12: f64,
    a13: f64,
    a23: f64,
) {
    for _ in 0..5 {
        let (r, j) = depth_residuals(lam, [b12, b13, b23], [a12, a13, a23]);
        if r.abs().max() < 1e-14 * (a12 + a13 + a23) {
            return;
        }
        let Some(ji) = j.try_inverse() else { return };
        let step = ji * r;
        if !step.iter().all(|v| v.is_finite()) {
            return;
        }
        *lam -= step;
    }
}

/// Real roots of `c3 x^3 + c2 x^2 + c1 x + c0`, each polished by Newton steps.
pub(crate) fn solve_cubic(c3: f64, c2: f64, c1: f64, c0: f64) -> ([f64; 3], usize) {
    let mut roots = [0.0; 3];
    let scale = c3.abs().max(c2.abs()).max(c1.abs()).max(c0.abs());
    if !(scale > 0.0 && scale.is_finite()) {
        return (roots, 0);
    }
    if c3.abs() < 1e-12 * scale {
        // Quadratic c2 x^2 + c1 x + c0.
        if c2.abs() < 1e-12 * scale {
            if c1 != 0.0 {
                roots[0] = -c0 / c1;
                return (roots, 1);
            }
            return (roots, 0);
        }
        let disc = c1 * c1 - 4.0 * c2 * c0;
        if disc < 0.0 {
            return (roots, 0);
        }
        let q = -0.5 * (c1 + c1.signum() * disc.sqrt());
        roots[0] = q / c2;
        if q != 0.0 {
            roots[1] = c0 / q;
            return (roots, 2);
        }
        return (roots, 1);
    }
    let (a, b, c) = (c2 / c3, c1 / c3, c0 / c3);
    // Depressed cubic x = z - a/3: z^3 + p z + q = 0.
    let a3 = a / 3.0;
    let p = b - a * a3;
    let q = 2.0 * a3 * a3 * a3 - a3 * b + c;
    let disc = (q * 0.5).powi(2) + (p / 3.0).powi(3);
    let n;
    if disc > 0.0 {
        let sq = disc.sqrt();
        let u = (-0.5 * q + if q <= 0.0 { sq } else { -sq }).cbrt();
        let z = if u != 0.0 { u - p / (3.0 * u) } else { 0.0 };
        roots[0] = z - a3;
        n = 1;
    } else {
        // Three real roots (trigonometric form); p <= 0 here.
        let m = 2.0 * (-p / 3.0).max(0.0).sqrt();
        if m == 0.0 {
            roots[0] = -a3;
            n = 1;
        } else {
            let arg = (3.0 * q / (p * m)).clamp(-1.0, 1.0);
            let theta = arg.acos() / 3.0;
            for (k, r) in roots.iter_mut().enumerate() {
                *r = m * (theta - 2.0 * std::f64::consts::PI * k as f64 / 3.0).cos() - a3;
            }
            n = 3;
        }
    }
    for r in roots[..n].iter_mut() {
        for _ in 0..2 {
            let f = ((*r + a) * *r + b) * *r + c;
            let df = (3.0 * *r + 2.0 * a) * *r + b;
            if df != 0.0 {
                let nr = *r - f / df;
                if nr.is_finite() {
                    *r = nr;
                }
            }
        }
    }
    (roots, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random_rotation(rng: &mut Rng) -> UnitQuaternion<f64> {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        UnitQuaternion::from_scaled_axis(axis.normalize() * rng.uniform_in(-3.1, 3.1))
    }

    /// A random pose and three points in front of it (depths 1-20).
    fn scene(rng: &mut Rng) -> (Rigid3, [Vector3<f64>; 3], [Point3<f64>; 3]) {
        let q = random_rotation(rng);
        let t = Vector3::new(
            rng.uniform_in(-5.0, 5.0),
            rng.uniform_in(-5.0, 5.0),
            rng.uniform_in(-5.0, 5.0),
        );
        let cam_from_world = Rigid3::from_parts(Translation3::from(t), q);
        let world_from_cam = cam_from_world.inverse();
        let mut b = [Vector3::zeros(); 3];
        let mut x = [Point3::origin(); 3];
        for i in 0..3 {
            let dir = Vector3::new(rng.uniform_in(-0.8, 0.8), rng.uniform_in(-0.6, 0.6), 1.0);
            let p_cam = Point3::from(dir * rng.uniform_in(1.0, 20.0));
            b[i] = p_cam.coords.normalize();
            x[i] = world_from_cam * p_cam;
        }
        (cam_from_world, b, x)
    }

    fn pose_close(a: &Rigid3, b: &Rigid3, tol: f64) -> bool {
        (a.to_homogeneous() - b.to_homogeneous()).abs().max() < tol
    }

    #[test]
    fn some_solution_matches_ground_truth() {
        let mut rng = Rng::new(11);
        let mut hits = 0;
        let trials = 2000;
        for _ in 0..trials {
            let (gt, b, x) = scene(&mut rng);
            let mut out = Vec::new();
            let n = p3p(&b, &x, &mut out);
            assert!(n <= MAX_SOLUTIONS && n == out.len());
            for s in &out {
                assert!(s.translation.vector.iter().all(|v| v.is_finite()));
                // Every solution explains the three bearings with points in front.
                for i in 0..3 {
                    let p = s * x[i];
                    assert!(p.z > 0.0);
                    assert!(
                        (p.coords.normalize() - b[i]).norm() < 1e-5,
                        "solution does not fit bearing"
                    );
                }
            }
            if out.iter().any(|s| pose_close(s, &gt, 1e-6)) {
                hits += 1;
            }
        }
        // Near-degenerate random draws may lose a digit; almost all must be exact.
        assert!(hits as f64 >= 0.995 * trials as f64, "{hits} / {trials}");
    }

    #[test]
    fn degenerate_inputs_give_no_solution() {
        let mut out = Vec::new();
        let b =
            [Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.1, 0.0, 1.0), Vector3::new(0.0, 0.1, 1.0)];
        // Collinear world points.
        let x =
            [Point3::new(0.0, 0.0, 5.0), Point3::new(1.0, 1.0, 5.0), Point3::new(2.0, 2.0, 5.0)];
        assert_eq!(p3p(&b, &x, &mut out), 0);
        // Coincident points.
        let x =
            [Point3::new(0.0, 0.0, 5.0), Point3::new(0.0, 0.0, 5.0), Point3::new(2.0, 2.0, 5.0)];
        assert_eq!(p3p(&b, &x, &mut out), 0);
        // NaN bearing or point.
        let x =
            [Point3::new(0.0, 0.0, 5.0), Point3::new(1.0, 0.0, 5.0), Point3::new(0.0, 1.0, 5.0)];
        let bn = [Vector3::new(f64::NAN, 0.0, 1.0), b[1], b[2]];
        assert_eq!(p3p(&bn, &x, &mut out), 0);
        let xn = [Point3::new(f64::NAN, 0.0, 5.0), x[1], x[2]];
        assert_eq!(p3p(&b, &xn, &mut out), 0);
        // Zero bearing.
        let bz = [Vector3::zeros(), b[1], b[2]];
        assert_eq!(p3p(&bz, &x, &mut out), 0);
        assert!(out.is_empty());
    }

    #[test]
    fn depth_jacobian_matches_finite_differences() {
        let mut rng = Rng::new(12);
        for _ in 0..50 {
            let lam = Vector3::new(
                rng.uniform_in(1.0, 20.0),
                rng.uniform_in(1.0, 20.0),
                rng.uniform_in(1.0, 20.0),
            );
            let b =
                [rng.uniform_in(-2.0, 2.0), rng.uniform_in(-2.0, 2.0), rng.uniform_in(-2.0, 2.0)];
            let a =
                [rng.uniform_in(1.0, 50.0), rng.uniform_in(1.0, 50.0), rng.uniform_in(1.0, 50.0)];
            let (_, j) = depth_residuals(&lam, b, a);
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = 1e-6;
                let fd = (depth_residuals(&(lam + d), b, a).0
                    - depth_residuals(&(lam - d), b, a).0)
                    / 2e-6;
                assert!((fd - j.column(k)).norm() < 1e-6 * (1.0 + fd.norm()), "column {k}");
            }
        }
    }

    #[test]
    fn cubic_roots() {
        // (x-1)(x-2)(x+3) = x^3 - 7x + 6
        let (r, n) = solve_cubic(1.0, 0.0, -7.0, 6.0);
        assert_eq!(n, 3);
        let mut r = r.to_vec();
        r.sort_by(f64::total_cmp);
        assert!(
            (r[0] + 3.0).abs() < 1e-12 && (r[1] - 1.0).abs() < 1e-12 && (r[2] - 2.0).abs() < 1e-12
        );
        // x^3 + x + 1: one real root.
        let (r, n) = solve_cubic(2.0, 0.0, 2.0, 2.0);
        assert_eq!(n, 1);
        assert!((r[0] * r[0] * r[0] + r[0] + 1.0).abs() < 1e-12);
        // Degenerate leading coefficient: a quadratic.
        let (_, n) = solve_cubic(0.0, 1.0, 0.0, -4.0);
        assert_eq!(n, 2);
        assert_eq!(solve_cubic(0.0, 0.0, 0.0, 0.0).1, 0);
    }
}
