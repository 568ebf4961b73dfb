//! What the three KITTI formats share: cameras 0-3 from rectified projection matrices.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use super::check::{check_intrinsics, check_rotation};
use super::entries::Entries;
use super::CameraCalib;
use crate::error::{Error, Result};
use crate::geometry::Rigid3;

/// Splits a rectified 3x4 projection into its camera intrinsics and hidden translation
/// `K^-1 P[:, 3]`.
fn split_projection(path: &Path, key: &str, p: &[f64; 12]) -> Result<(CameraCalib, Vector3<f64>)> {
    let k = Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]);
    let ok =
        k[(1, 0)] == 0.0 && k[(2, 0)] == 0.0 && k[(2, 1)] == 0.0 && (k[(2, 2)] - 1.0).abs() < 1e-9;
    if !ok {
        return Err(Error::calib(
            path,
            format!("'{key}' is not of the form K [I | t] with K upper triangular"),
        ));
    }
    let kinv =
        k.try_inverse().ok_or_else(|| Error::calib(path, format!("'{key}' has a singular K")))?;
    let t = kinv * Vector3::new(p[3], p[7], p[11]);
    let cam = CameraCalib {
        name: String::new(),
        fx: p[0],
        fy: p[5],
        cx: p[2],
        cy: p[6],
        image_size: None,
        cam_from_lidar: None,
    };
    check_intrinsics(path, &format!("'{key}'"), cam.fx, cam.fy, cam.cx, cam.cy)?;
    cam.intrinsics(1, 1).map_err(|err| Error::calib(path, format!("'{key}': {err}")))?;
    Ok((cam, t))
}

fn translation(t: Vector3<f64>) -> Rigid3 {
    Rigid3::translation(t.x, t.y, t.z)
}

/// KITTI cameras 0-3 from `P{prefix}i` projections and the rectified-cam0-from-LiDAR transform.
pub(super) fn kitti_cameras(
    e: &Entries,
    key_of: impl Fn(usize) -> String,
    cam0_from_lidar: Rigid3,
) -> Result<Vec<CameraCalib>> {
    (0..4)
        .map(|i| {
            let key = key_of(i);
            let (mut cam, t) = split_projection(&e.path, &key, &e.mat3x4(&key)?)?;
            cam.name = i.to_string();
            cam.cam_from_lidar = Some(translation(t) * cam0_from_lidar);
            Ok(cam)
        })
        .collect()
}

/// The rotation of `key`'s 9 numbers (row-major), checked.
pub(super) fn rotation9(e: &Entries, key: &str) -> Result<Matrix3<f64>> {
    let r = Matrix3::from_row_slice(&e.floats(key, 9)?);
    check_rotation(&e.path, &format!("'{key}'"), &r)?;
    Ok(r)
}
