//! What every calibration is checked for: rotations that are rotations, plausible focal
//! lengths and principal points.

use std::path::Path;

use nalgebra::Matrix3;

use crate::error::{Error, Result};
use crate::geometry::{rigid_from_3x4, Rigid3};

/// Largest entry of `R^T R - I`, and largest difference of the determinant from 1, that a
/// calibration's rotation may show.
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// Focal lengths a calibration may state, in pixels.
pub const FOCAL_RANGE_PX: (f64, f64) = (1.0, 1e6);

/// Largest magnitude of a principal point coordinate, in pixels.
pub const MAX_PRINCIPAL_POINT_PX: f64 = 1e6;

/// Refuses a matrix that is not a rotation: finite, orthonormal within [`ROTATION_TOLERANCE`]
/// and of determinant +1. `path` is the file it came from, `what` names it in the error.
pub fn check_rotation(path: &Path, what: &str, r: &Matrix3<f64>) -> Result<()> {
    if r.iter().any(|v| !v.is_finite()) {
        return Err(Error::calib(path, format!("{what}: the rotation is not finite")));
    }
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off > ROTATION_TOLERANCE {
        return Err(Error::calib(
            path,
            format!("{what} is not a rotation: R^T R differs from the identity by {off:.3e} (tolerance {ROTATION_TOLERANCE:e})"),
        ));
    }
    let det = r.determinant();
    if (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(Error::calib(
            path,
            format!("{what} is not a rotation: its determinant is {det:.6}, not +1 (a reflection)"),
        ));
    }
    Ok(())
}

/// The rigid transform of a row-major `[R | t]`, its rotation checked first.
pub(super) fn checked_rigid_3x4(path: &Path, what: &str, m: &[f64; 12]) -> Result<Rigid3> {
    let rot = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    check_rotation(path, what, &rot)?;
    Ok(rigid_from_3x4(m))
}

/// A number as an error message shows it: in exponent form when very small or very large.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-3..1e7).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Refuses intrinsics that are not finite or not plausible (module header); `what` names the
/// camera or key.
pub(super) fn check_intrinsics(
    path: &Path,
    what: &str,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
) -> Result<()> {
    let (lo, hi) = FOCAL_RANGE_PX;
    for (name, f) in [("fx", fx), ("fy", fy)] {
        if !(f.is_finite() && (lo..=hi).contains(&f)) {
            return Err(Error::calib(
                path,
                format!(
                    "{what}: focal length {name} = {} pixels is outside [{lo}, {hi:e}]",
                    num(f)
                ),
            ));
        }
    }
    for (name, c) in [("cx", cx), ("cy", cy)] {
        if !(c.is_finite() && c.abs() <= MAX_PRINCIPAL_POINT_PX) {
            return Err(Error::calib(path, format!("{what}: principal point {name} = {} pixels is not within +-{MAX_PRINCIPAL_POINT_PX:e}", num(c))));
        }
    }
    Ok(())
}
