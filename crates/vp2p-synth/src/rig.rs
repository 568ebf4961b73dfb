//! The sensor rig: KITTI's rectified stereo cameras and the Velodyne-to-camera extrinsic.
//!
//! Camera frames (x right, y down, z forward) are KITTI's rectified ones: camera `i` projects a
//! point of the rectified cam0 frame with `P_i`, i.e. `P_i = K [I | t_i]` with
//! `t_i = K^-1 P_i[:, 3]`, so `cam_i_from_velo = Translation(t_i) * Tr`.

use nalgebra::{Matrix3, Matrix3x4, Translation3, Vector3};
use vp2p_core::geometry::{rigid_from_parts, rigid_to_3x4};
use vp2p_core::{Intrinsics, Rigid3};

/// The four projection matrices, `Tr` and the image size.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// `P0`..`P3`, 3x4 row-major.
    pub p: [[f64; 12]; 4],
    /// `cam0_from_velo` (rectified cam0), its rotation exactly orthonormal.
    pub cam0_from_velo: Rigid3,
    pub width: u32,
    pub height: u32,
}

/// KITTI's rectified camera matrices of 2011-09-26 (the values every odometry sequence of that
/// day carries).
const KITTI_P: [[f64; 12]; 4] = [
    [721.5377, 0.0, 609.5593, 0.0, 0.0, 721.5377, 172.854, 0.0, 0.0, 0.0, 1.0, 0.0],
    [721.5377, 0.0, 609.5593, -387.5744, 0.0, 721.5377, 172.854, 0.0, 0.0, 0.0, 1.0, 0.0],
    [
        721.5377,
        0.0,
        609.5593,
        44.85728,
        0.0,
        721.5377,
        172.854,
        0.2163791,
        0.0,
        0.0,
        1.0,
        0.002745884,
    ],
    [
        721.5377,
        0.0,
        609.5593,
        -339.5242,
        0.0,
        721.5377,
        172.854,
        2.199936,
        0.0,
        0.0,
        1.0,
        0.002729905,
    ],
];

/// KITTI's rectifying rotation `R_rect_00` of 2011-09-26.
const R_RECT_00: [f64; 9] = [
    0.9999239,
    0.00983776,
    -0.007445048,
    -0.009869795,
    0.9999421,
    -0.004278459,
    0.007402527,
    0.004351614,
    0.9999631,
];

/// KITTI's Velodyne-to-camera extrinsic of 2011-09-26: rotation and translation.
const VELO_TO_CAM_R: [f64; 9] = [
    0.007533745,
    -0.9999714,
    -0.000616602,
    0.01480249,
    0.0007280733,
    -0.9998902,
    0.9998621,
    0.00752379,
    0.01480755,
];
const VELO_TO_CAM_T: [f64; 3] = [-0.004069766, -0.07631618, -0.2717806];

impl Rig {
    /// KITTI's geometry: 1242x375 images, `Tr = R_rect_00 * T_velo_to_cam`.
    pub fn kitti() -> Rig {
        let r_rect = Matrix3::from_row_slice(&R_RECT_00);
        let r = Matrix3::from_row_slice(&VELO_TO_CAM_R);
        let t = Vector3::from_row_slice(&VELO_TO_CAM_T);
        let cam0_from_velo = rigid_from_parts(&(r_rect * r), &(r_rect * t));
        Rig { p: KITTI_P, cam0_from_velo, width: 1242, height: 375 }
    }

    /// The same rig with cameras of `factor` times the focal length at `factor` times the
    /// resolution: the same field of view, as another camera would see the same street
    /// (`factor` in [0.25, 4]; the image size rounded).
    pub fn with_focal_scale(mut self, factor: f64) -> Rig {
        assert!((0.25..=4.0).contains(&factor), "focal scale {factor} out of [0.25, 4]");
        for p in &mut self.p {
            for i in [0, 2, 3, 5, 6, 7] {
                p[i] *= factor;
            }
        }
        self.width = (self.width as f64 * factor).round() as u32;
        self.height = (self.height as f64 * factor).round() as u32;
        self
    }

    /// The 3x3 `K` of camera `cam`.
    fn k(&self, cam: usize) -> Matrix3<f64> {
        let p = &self.p[cam];
        Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10])
    }

    /// Intrinsics of camera `cam` (0-3).
    pub fn intrinsics(&self, cam: usize) -> Intrinsics {
        let p = &self.p[cam];
        Intrinsics::new(p[0], p[5], p[2], p[6], self.width, self.height)
            .expect("rig intrinsics are valid")
    }

    /// `cam_from_velo` of camera `cam` (0-3): `Translation(K^-1 P[:, 3]) * Tr`.
    pub fn cam_from_velo(&self, cam: usize) -> Rigid3 {
        let p = &self.p[cam];
        let t =
            self.k(cam).try_inverse().expect("K is invertible") * Vector3::new(p[3], p[7], p[11]);
        Translation3::from(t) * self.cam0_from_velo
    }

    /// `Tr` as 12 row-major numbers.
    pub fn tr(&self) -> [f64; 12] {
        let m: Matrix3x4<f64> = rigid_to_3x4(&self.cam0_from_velo);
        let mut out = [0.0; 12];
        for r in 0..3 {
            for c in 0..4 {
                out[r * 4 + c] = m[(r, c)];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use vp2p_core::geometry::rigid_from_3x4;

    #[test]
    fn a_scaled_camera_sees_the_same_view_at_another_resolution() {
        let (rig, big) = (Rig::kitti(), Rig::kitti().with_focal_scale(2.0));
        assert_eq!((big.width, big.height), (2484, 750));
        assert_eq!(big.intrinsics(2).fx(), 2.0 * rig.intrinsics(2).fx());
        let p_velo = Point3::new(15.0, -3.0, 0.4);
        let uv = rig.intrinsics(2).project(&(rig.cam_from_velo(2) * p_velo)).unwrap();
        let uv2 = big.intrinsics(2).project(&(big.cam_from_velo(2) * p_velo)).unwrap();
        assert!((uv2.coords - uv.coords * 2.0).norm() < 1e-9, "{uv} {uv2}");
    }

    #[test]
    fn camera_2_projection_equals_p2_times_tr() {
        let rig = Rig::kitti();
        let tr = rigid_from_3x4(&rig.tr());
        assert!((tr.to_homogeneous() - rig.cam0_from_velo.to_homogeneous()).norm() < 1e-12);
        let p_velo = Point3::new(12.0, 2.5, -0.8);
        let p0 = rig.cam0_from_velo * p_velo;
        let p2 = &rig.p[2];
        let h = [p0.x, p0.y, p0.z, 1.0];
        let row = |r: usize| (0..4).map(|c| p2[r * 4 + c] * h[c]).sum::<f64>();
        let (u, v) = (row(0) / row(2), row(1) / row(2));
        let uv = rig.intrinsics(2).project(&(rig.cam_from_velo(2) * p_velo)).unwrap();
        assert!((uv.x - u).abs() < 1e-9 && (uv.y - v).abs() < 1e-9);
        // The camera sits about 0.27 m ahead of the Velodyne and looks forward.
        let c = rig.cam0_from_velo.inverse() * Point3::origin();
        assert!((c.x - 0.27).abs() < 0.02 && c.y.abs() < 0.05);
    }
}
