//! The published registration metrics.
//!
//! - `T_err = T_pred^-1 * T_gt`.
//! - RTE: the norm of `T_err`'s translation, metres.
//! - RRE, published form: the sum of the absolute Euler angles of `T_err`'s rotation in SciPy's
//!   extrinsic `'xzy'` order (`R = Ry(c) * Rz(b) * Rx(a)`), degrees.
//! - RRE, geodesic: the rotation angle of `T_err`, degrees (what the name suggests).
//! - Acc: the share of pairs with RTE < 2 m and RRE (published form) < 5 degrees.
//!
//! Summaries are over all pairs, nothing filtered out (a pair that failed to register counts as
//! failed); figures over the successful pairs only are reported separately and labelled so.

use serde::Serialize;

use crate::geometry::Rigid3;

/// The success thresholds of Acc.
pub const ACC_MAX_RTE_M: f64 = 2.0;
pub const ACC_MAX_RRE_DEG: f64 = 5.0;

/// Errors of one estimated pose against the truth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PoseError {
    pub rte_m: f64,
    /// Published form: sum of |Euler angles| ('xzy'), degrees.
    pub rre_deg: f64,
    /// Geodesic rotation angle, degrees.
    pub rre_geodesic_deg: f64,
}

impl PoseError {
    pub fn success(&self) -> bool {
        self.rte_m < ACC_MAX_RTE_M && self.rre_deg < ACC_MAX_RRE_DEG
    }
}

/// The errors of `pred` against `gt` (both `a_from_b` of the same frames).
pub fn pose_error(pred: &Rigid3, gt: &Rigid3) -> PoseError {
    let err = pred.inverse() * gt;
    let r = err.rotation.to_rotation_matrix();
    let [a, b, c] = euler_xzy(r.matrix());
    PoseError {
        rte_m: err.translation.vector.norm(),
        rre_deg: (a.abs() + b.abs() + c.abs()).to_degrees(),
        rre_geodesic_deg: err.rotation.angle().to_degrees(),
    }
}

/// Extrinsic 'xzy' Euler angles `[a, b, c]` (radians) with `R = Ry(c) * Rz(b) * Rx(a)`,
/// `b` in `[-pi/2, pi/2]`, as SciPy's `Rotation.as_euler('xzy')` returns them. At gimbal lock
/// (`|b| = pi/2`) the third angle is set to zero, as SciPy does.
pub fn euler_xzy(r: &nalgebra::Matrix3<f64>) -> [f64; 3] {
    // R[1, :] = [sin b, cos b cos a, -cos b sin a]; R[:, 0] = [cos c cos b, sin b, -sin c cos b].
    let sb = r[(1, 0)].clamp(-1.0, 1.0);
    let b = sb.asin();
    if (1.0 - sb.abs()) > 1e-10 {
        let a = (-r[(1, 2)]).atan2(r[(1, 1)]);
        let c = (-r[(2, 0)]).atan2(r[(0, 0)]);
        [a, b, c]
    } else {
        // cos b = 0: only a -/+ c is determined; take c = 0 and read a from the rest.
        // With c = 0, R = Rz(b) Rx(a): R[2, 1] = sin a, R[2, 2] = cos a.
        [r[(2, 1)].atan2(r[(2, 2)]), b, 0.0]
    }
}

/// Mean, standard deviation (population, as NumPy's default) and median.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stats {
    pub mean: f64,
    pub std: f64,
    pub median: f64,
}

impl Stats {
    /// `None` for an empty sample.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        Some(Self { mean, std, median: median(values) })
    }
}

/// The median (mean of the two middle values for an even count); NaN for an empty sample.
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// Error statistics of a set of pairs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ErrorStats {
    pub pairs: usize,
    pub rte_m: Stats,
    pub rre_deg: Stats,
    pub rre_geodesic_deg: Stats,
}

impl ErrorStats {
    fn of(errors: &[PoseError]) -> Option<Self> {
        let col = |f: fn(&PoseError) -> f64| errors.iter().map(f).collect::<Vec<_>>();
        Some(Self {
            pairs: errors.len(),
            rte_m: Stats::of(&col(|e| e.rte_m))?,
            rre_deg: Stats::of(&col(|e| e.rre_deg))?,
            rre_geodesic_deg: Stats::of(&col(|e| e.rre_geodesic_deg))?,
        })
    }
}

/// The published table's figures over a benchmark run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Every pair of the run, registered or not.
    pub pairs: usize,
    /// Pairs that produced no pose (counted as failures in `acc`).
    pub failed: usize,
    /// Acc over all pairs, in [0, 1].
    pub acc: f64,
    /// Statistics over all pairs that produced a pose.
    pub all: Option<ErrorStats>,
    /// Statistics over the successful pairs only (RTE < 2 m and RRE < 5 deg), labelled as such.
    pub successful_only: Option<ErrorStats>,
}

impl Summary {
    /// Summarises one entry per pair: its errors, or `None` when it produced no pose.
    pub fn of(results: &[Option<PoseError>]) -> Self {
        let posed: Vec<PoseError> = results.iter().flatten().copied().collect();
        let good: Vec<PoseError> = posed.iter().filter(|e| e.success()).copied().collect();
        Self {
            pairs: results.len(),
            failed: results.len() - posed.len(),
            acc: if results.is_empty() { 0.0 } else { good.len() as f64 / results.len() as f64 },
            all: ErrorStats::of(&posed),
            successful_only: ErrorStats::of(&good),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, UnitQuaternion, Vector3};

    fn rot(axis: Vector3<f64>, deg: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), deg.to_radians())
    }

    #[test]
    fn euler_xzy_recomposes() {
        for &(a, b, c) in
            &[(10.0, 20.0, 30.0), (-170.0, 5.0, 95.0), (0.0, -89.0, 179.0), (45.0, 0.0, 0.0)]
        {
            let r = rot(Vector3::y(), c) * rot(Vector3::z(), b) * rot(Vector3::x(), a);
            let [a2, b2, c2] = euler_xzy(r.matrix());
            let r2 = rot(Vector3::y(), c2.to_degrees())
                * rot(Vector3::z(), b2.to_degrees())
                * rot(Vector3::x(), a2.to_degrees());
            assert!((r.matrix() - r2.matrix()).norm() < 1e-9, "{a} {b} {c}");
            assert!(
                (a2.to_degrees() - a).abs() < 1e-6
                    && (b2.to_degrees() - b).abs() < 1e-6
                    && (c2.to_degrees() - c).abs() < 1e-6
            );
        }
        // Gimbal lock still recomposes.
        let r = rot(Vector3::y(), 0.0) * rot(Vector3::z(), 90.0) * rot(Vector3::x(), 30.0);
        let [a2, b2, c2] = euler_xzy(r.matrix());
        let r2 = rot(Vector3::y(), c2.to_degrees())
            * rot(Vector3::z(), b2.to_degrees())
            * rot(Vector3::x(), a2.to_degrees());
        assert!((r.matrix() - r2.matrix()).norm() < 1e-6);
    }

    #[test]
    fn pose_error_of_known_offsets() {
        let gt = Rigid3::from_parts(
            Vector3::new(1.0, 2.0, 3.0).into(),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        );
        let e = pose_error(&gt, &gt);
        assert!(e.rte_m < 1e-12 && e.rre_deg < 1e-9 && e.rre_geodesic_deg < 1e-6);
        // A pure yaw of 3 degrees about y: both RRE forms give 3.
        let pred = gt * Rigid3::rotation(Vector3::y() * 3f64.to_radians());
        let e = pose_error(&pred, &gt);
        assert!(
            (e.rre_deg - 3.0).abs() < 1e-9
                && (e.rre_geodesic_deg - 3.0).abs() < 1e-9
                && e.rte_m < 1e-12
        );
        // A translation offset of 1.5 m in the predicted frame.
        let pred = gt * Rigid3::translation(0.0, 0.9, 1.2);
        assert!((pose_error(&pred, &gt).rte_m - 1.5).abs() < 1e-12);
        // Rotation about two axes: the Euler sum exceeds the geodesic angle.
        let pred = gt * Rigid3::rotation(Vector3::new(3.0, 0.0, 3.0).map(f64::to_radians));
        let e = pose_error(&pred, &gt);
        assert!(e.rre_deg > e.rre_geodesic_deg);
    }

    #[test]
    fn summary_counts_failures_and_separates_successes() {
        let ok = PoseError { rte_m: 0.5, rre_deg: 1.0, rre_geodesic_deg: 0.8 };
        let bad = PoseError { rte_m: 5.0, rre_deg: 30.0, rre_geodesic_deg: 25.0 };
        let s = Summary::of(&[Some(ok), Some(bad), None, Some(ok)]);
        assert_eq!((s.pairs, s.failed), (4, 1));
        assert!((s.acc - 0.5).abs() < 1e-12);
        let all = s.all.unwrap();
        assert_eq!(all.pairs, 3);
        assert!((all.rte_m.mean - 2.0).abs() < 1e-12 && (all.rte_m.median - 0.5).abs() < 1e-12);
        assert!((all.rte_m.std - (4.5f64).sqrt()).abs() < 1e-12);
        let good = s.successful_only.unwrap();
        assert_eq!(good.pairs, 2);
        assert!((good.rte_m.mean - 0.5).abs() < 1e-12 && good.rte_m.std == 0.0);
        assert_eq!(Summary::of(&[]).acc, 0.0);
        assert!((median(&[3.0, 1.0, 2.0, 10.0]) - 2.5).abs() < 1e-12);
    }
}
