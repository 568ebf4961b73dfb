//! Random PnP problems with known poses, for the tests of the pose module.

use nalgebra::{Point2, Point3, Translation3, UnitQuaternion, Vector3};

use super::PnpProblem;
use crate::geometry::{Intrinsics, Rigid3};
use crate::rng::Rng;

pub(crate) struct Scene {
    pub(crate) gt: Rigid3,
    pub(crate) problem: PnpProblem,
}

pub(crate) fn random_pose(rng: &mut Rng) -> Rigid3 {
    let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
    let q = UnitQuaternion::from_scaled_axis(axis * rng.uniform_in(-3.0, 3.0));
    Rigid3::from_parts(
        Translation3::new(
            rng.uniform_in(-5.0, 5.0),
            rng.uniform_in(-5.0, 5.0),
            rng.uniform_in(-5.0, 5.0),
        ),
        q,
    )
}

/// `n` correspondences on a 640x480 camera, depths 2-30 m, pixel noise, a share of outliers
/// (uniform random pixels).
pub(crate) fn scene(rng: &mut Rng, n: usize, noise_px: f64, outlier_ratio: f64) -> Scene {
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
