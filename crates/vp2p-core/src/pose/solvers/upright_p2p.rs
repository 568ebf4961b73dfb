//! # Upright P2P: the pose from two points when the rotation is about the camera's y axis
//!
//! **Solves** `cam_from_world = [R_y(theta) | t]` from two 2D-3D correspondences, when the
//! world's y axis is the camera's y axis (gravity-aligned frames: the benchmark's pairs, whose
//! mis-registration is a yaw about y plus a shift, and clouds through the nominal LiDAR axis
//! change, which differ from it by the rig's small tilt). With `R_y = [[c, 0, s], [0, 1, 0],
//! [-s, 0, c]]` and a point `X` seen at normalised coordinates `(a, b)`, the projection
//! equations are linear in `z = (c, s, tx, ty, tz)`:
//! ```text
//!   c (X1 - a X3) + s (X3 + a X1) + tx - a tz = 0
//!   c (-b X3)     + s (b X1)      + ty - b tz = -X2
//! ```
//! Two points give four equations. The left null vector `w` of their translation columns
//! (`w = (b2 - b1, a1 - a2, b1 - b2, a2 - a1)`) eliminates `t`: one line `p c + q s = g` in
//! `(c, s)`, cut with the unit circle (0 or 2 solutions, 1 when tangent); `t` then follows by
//! least squares from the remaining equations.
//!
//! - **Minimum points:** exactly 2.
//! - **Solutions:** at most 2 ([`MAX_SOLUTIONS`]); points behind the camera are not rejected
//!   here (the scoring does that).
//! - **Preconditions:** finite inputs; the two points must not project to the same
//!   normalised coordinates (then no solution). Never panics, never a non-finite pose.
//! - **Exact for** poses of the family; for a camera tilted by a small angle from it, the
//!   solution is near and the 6-DoF local optimisation and refinement take it the rest of the
//!   way. Cost: a handful of flops, no allocation.

use nalgebra::{Matrix3, Point2, Point3, Vector3};

/// The most solutions [`upright_p2p`] can return.
pub const MAX_SOLUTIONS: usize = 2;

/// Poses `(R, t)` with `R` a rotation about y consistent with two (normalised coordinates,
/// world point) pairs, written to `out`; returns how many (0..=2).
pub fn upright_p2p(
    n: &[Point2<f64>; 2],
    x: &[Point3<f64>; 2],
    out: &mut [(Matrix3<f64>, Vector3<f64>); MAX_SOLUTIONS],
) -> usize {
    let (a1, b1, a2, b2) = (n[0].x, n[0].y, n[1].x, n[1].y);
    // Coefficients of (c, s) per equation, and the right-hand sides.
    let m = [
        [x[0].x - a1 * x[0].z, x[0].z + a1 * x[0].x],
        [-b1 * x[0].z, b1 * x[0].x],
        [x[1].x - a2 * x[1].z, x[1].z + a2 * x[1].x],
        [-b2 * x[1].z, b2 * x[1].x],
    ];
    let r = [0.0, -x[0].y, 0.0, -x[1].y];
    let w = [b2 - b1, a1 - a2, b1 - b2, a2 - a1];
    let (mut p, mut q, mut g) = (0.0, 0.0, 0.0);
    for k in 0..4 {
        p += w[k] * m[k][0];
        q += w[k] * m[k][1];
        g += w[k] * r[k];
    }
    let rho = (p * p + q * q).sqrt();
    if !(rho > 1e-12) || !g.is_finite() {
        return 0;
    }
    let ratio = g / rho;
    if !(ratio.abs() <= 1.0) {
        return 0;
    }
    let phi = q.atan2(p);
    let delta = ratio.acos();
    let angles = if delta < 1e-12 { [phi, f64::NAN] } else { [phi + delta, phi - delta] };
    let (da, db) = (a2 - a1, b2 - b1);
    let den = da * da + db * db;
    if !(den > 1e-24) {
        return 0;
    }
    let mut count = 0;
    for theta in angles.into_iter().filter(|t| t.is_finite()) {
        let (s, c) = theta.sin_cos();
        // e_k = r_k - m_k . (c, s): the translation part of each equation.
        let e: [f64; 4] = std::array::from_fn(|k| r[k] - m[k][0] * c - m[k][1] * s);
        // tx - a_i tz = e_{2i}, ty - b_i tz = e_{2i+1}: differences give tz (least squares).
        let tz = -(da * (e[2] - e[0]) + db * (e[3] - e[1])) / den;
        let t = Vector3::new(
            0.5 * (e[0] + a1 * tz + e[2] + a2 * tz),
            0.5 * (e[1] + b1 * tz + e[3] + b2 * tz),
            tz,
        );
        let rot = Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
        if t.iter().all(|v| v.is_finite()) {
            out[count] = (rot, t);
            count += 1;
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn project(rot: &Matrix3<f64>, t: &Vector3<f64>, x: &Point3<f64>) -> Point2<f64> {
        let p = rot * x.coords + t;
        Point2::new(p.x / p.z, p.y / p.z)
    }

    #[test]
    fn recovers_random_upright_poses_exactly() {
        let mut rng = Rng::new(7);
        let mut found = 0;
        for _ in 0..500 {
            let theta = rng.uniform_in(-3.1, 3.1);
            let (s, c) = theta.sin_cos();
            let rot = Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
            let t = Vector3::new(
                rng.uniform_in(-10.0, 10.0),
                rng.uniform_in(-2.0, 2.0),
                rng.uniform_in(-10.0, 10.0),
            );
            // Two world points in front of the camera.
            let x: [Point3<f64>; 2] = std::array::from_fn(|_| {
                let cam = Vector3::new(
                    rng.uniform_in(-8.0, 8.0),
                    rng.uniform_in(-2.0, 2.0),
                    rng.uniform_in(3.0, 40.0),
                );
                Point3::from(rot.transpose() * (cam - t))
            });
            let n = [project(&rot, &t, &x[0]), project(&rot, &t, &x[1])];
            let mut out = [(Matrix3::zeros(), Vector3::zeros()); MAX_SOLUTIONS];
            let k = upright_p2p(&n, &x, &mut out);
            assert!(k >= 1, "no solution for theta {theta}, t {t:?}");
            // Every solution reprojects both points; one of them is the pose.
            for (r, tt) in &out[..k] {
                for i in 0..2 {
                    let q = r * x[i].coords + tt;
                    assert!(
                        ((q.x / q.z - n[i].x).abs() + (q.y / q.z - n[i].y).abs()) < 1e-7
                            || q.z.abs() < 1e-9
                    );
                }
            }
            found +=
                out[..k].iter().any(|(r, tt)| (r - rot).norm() < 1e-8 && (tt - t).norm() < 1e-7)
                    as usize;
        }
        assert_eq!(found, 500);
    }

    #[test]
    fn degenerate_samples_give_no_solution_and_no_panic() {
        let mut out = [(Matrix3::zeros(), Vector3::zeros()); MAX_SOLUTIONS];
        let same = [Point2::new(0.1, 0.2), Point2::new(0.1, 0.2)];
        assert_eq!(
            upright_p2p(&same, &[Point3::new(1.0, 2.0, 5.0), Point3::new(2.0, 1.0, 7.0)], &mut out),
            0
        );
        let nan = [Point2::new(f64::NAN, 0.2), Point2::new(0.3, 0.2)];
        assert_eq!(
            upright_p2p(&nan, &[Point3::new(1.0, 2.0, 5.0), Point3::new(2.0, 1.0, 7.0)], &mut out),
            0
        );
    }
}
