//! Core geometric types: pinhole intrinsics and rigid transforms.
//!
//! # Frames and axes
//! - **Camera frame**: x right, y down, z forward (optical axis). Pixels: u right, v down,
//!   `u = fx * x / z + cx`; pixel (or feature-grid cell) `(col, row)` is the one whose square
//!   `[col, col+1) x [row, row+1)` holds `(u, v)` (floor), as in the published pair protocol.
//!   Under this convention resizing an image by `s` scales K exactly by `s`.
//! - **LiDAR frame** (KITTI Velodyne): x forward, y left, z up.
//!
//! Transforms carry their frames in their names: `p_cam = cam_from_lidar * p_lidar`.

use nalgebra::{
    Isometry3, Matrix3, Matrix3x4, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use crate::error::{Error, Result};

/// A rigid transform `a_from_b`: maps points expressed in frame `b` into frame `a`.
pub type Rigid3 = Isometry3<f64>;

/// Validated pinhole intrinsics of an image of `width x height` pixels.
///
/// Projection of a camera-frame point (x right, y down, z forward):
/// `u = fx * x / z + cx`, `v = fy * y / z + cy`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: u32,
    height: u32,
}

impl Intrinsics {
    /// Builds intrinsics; focal lengths must be finite and positive, the principal point finite,
    /// the image size non-zero.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Result<Self> {
        let bad = |what: String| Err(Error::InvalidIntrinsics { what });
        if !(fx.is_finite() && fx > 0.0 && fy.is_finite() && fy > 0.0) {
            return bad(format!(
                "focal lengths must be finite and positive (fx = {fx}, fy = {fy})"
            ));
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return bad(format!("principal point must be finite (cx = {cx}, cy = {cy})"));
        }
        if width == 0 || height == 0 {
            return bad(format!("image size must be non-zero ({width} x {height})"));
        }
        Ok(Self { fx, fy, cx, cy, width, height })
    }

    pub fn fx(&self) -> f64 {
        self.fx
    }
    pub fn fy(&self) -> f64 {
        self.fy
    }
    pub fn cx(&self) -> f64 {
        self.cx
    }
    pub fn cy(&self) -> f64 {
        self.cy
    }
    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The 3x3 camera matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Projects a camera-frame point; `None` when it is not strictly in front of the camera.
    /// The result may lie outside the image: see [`Intrinsics::contains`].
    pub fn project(&self, p_cam: &Point3<f64>) -> Option<Point2<f64>> {
        if !(p_cam.z > 0.0) {
            return None;
        }
        Some(Point2::new(
            self.fx * p_cam.x / p_cam.z + self.cx,
            self.fy * p_cam.y / p_cam.z + self.cy,
        ))
    }

    /// The integer pixel `(col, row)` that contains `uv`, if inside the image.
    pub fn pixel_of(&self, uv: &Point2<f64>) -> Option<(u32, u32)> {
        let (u, v) = (uv.x.floor(), uv.y.floor());
        (u >= 0.0 && v >= 0.0 && u < self.width as f64 && v < self.height as f64)
            .then_some((u as u32, v as u32))
    }

    /// Whether `uv` falls inside the image (`0 <= u < width`, `0 <= v < height`).
    pub fn contains(&self, uv: &Point2<f64>) -> bool {
        self.pixel_of(uv).is_some()
    }

    /// The back-projected ray direction (z = 1) of pixel coordinates `uv`.
    pub fn unproject(&self, uv: &Point2<f64>) -> Vector3<f64> {
        Vector3::new((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy, 1.0)
    }

    /// Intrinsics of the image resampled to `width x height`: K's rows scaled by the exact size
    /// ratios (`width / self.width`, `height / self.height`), which is exact for a resampling that
    /// maps continuous coordinates linearly (see [`crate::pairs::image_ops::resize_bilinear`]).
    pub fn resized(&self, width: u32, height: u32) -> Result<Self> {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Self::new(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height)
    }

    /// Intrinsics of the `width x height` crop whose top-left pixel is `(x0, y0)`.
    pub fn cropped(&self, x0: u32, y0: u32, width: u32, height: u32) -> Result<Self> {
        if x0 + width > self.width || y0 + height > self.height {
            return Err(Error::InvalidIntrinsics {
                what: format!(
                    "crop {width}x{height} at ({x0}, {y0}) exceeds the {}x{} image",
                    self.width, self.height
                ),
            });
        }
        Self::new(self.fx, self.fy, self.cx - x0 as f64, self.cy - y0 as f64, width, height)
    }

    /// Intrinsics of a feature grid at `1/stride` resolution: K divided by `stride`
    /// (last row kept), grid size `width/stride x height/stride` (rounded down).
    pub fn downsampled(&self, stride: u32) -> Result<Self> {
        let s = 1.0 / stride as f64;
        Self::new(
            self.fx * s,
            self.fy * s,
            self.cx * s,
            self.cy * s,
            self.width / stride,
            self.height / stride,
        )
    }
}

/// A rigid transform from a 3x4 row-major `[R | t]` (12 numbers), the rotation projected onto
/// SO(3) (calibration files print rotations with a few digits only).
pub fn rigid_from_3x4(m: &[f64; 12]) -> Rigid3 {
    let rot = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    rigid_from_parts(&rot, &Vector3::new(m[3], m[7], m[11]))
}

/// A rigid transform from a (nearly orthonormal) rotation matrix and a translation.
pub fn rigid_from_parts(rot: &Matrix3<f64>, t: &Vector3<f64>) -> Rigid3 {
    let r = Rotation3::from_matrix_eps(rot, 1e-12, 100, Rotation3::identity());
    Isometry3::from_parts(Translation3::from(*t), UnitQuaternion::from_rotation_matrix(&r))
}

/// The 3x4 row-major matrix `[R | t]` of a transform.
pub fn rigid_to_3x4(t: &Rigid3) -> Matrix3x4<f64> {
    t.to_homogeneous().fixed_view::<3, 4>(0, 0).into_owned()
}

/// The transform as a 4x4 row-major nested array, as the JSON outputs carry it.
pub fn rigid_to_rows(t: &Rigid3) -> [[f64; 4]; 4] {
    let h = t.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = h[(r, c)];
        }
    }
    rows
}

/// A pure rotation by `angle_rad` about the camera y axis (down), plus a translation.
pub fn yaw_about_y(angle_rad: f64, t: Vector3<f64>) -> Rigid3 {
    Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle_rad),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_intrinsics() {
        assert!(Intrinsics::new(0.0, 1.0, 0.0, 0.0, 10, 10).is_err());
        assert!(Intrinsics::new(1.0, f64::NAN, 0.0, 0.0, 10, 10).is_err());
        assert!(Intrinsics::new(1.0, 1.0, f64::INFINITY, 0.0, 10, 10).is_err());
        assert!(Intrinsics::new(1.0, 1.0, 0.0, 0.0, 0, 10).is_err());
        assert!(Intrinsics::new(700.0, 700.0, 600.0, 180.0, 1242, 375).is_ok());
    }

    #[test]
    fn project_unproject_roundtrip_and_behind_camera() {
        let k = Intrinsics::new(720.0, 710.0, 610.0, 172.0, 1242, 375).unwrap();
        let p = Point3::new(1.5, -0.7, 12.0);
        let uv = k.project(&p).unwrap();
        let ray = k.unproject(&uv) * p.z;
        assert!((ray - p.coords).norm() < 1e-9);
        assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(k.project(&Point3::new(0.0, 0.0, 0.0)).is_none());
    }

    #[test]
    fn scale_crop_downsample_compose() {
        let k = Intrinsics::new(720.0, 720.0, 610.0, 172.0, 1242, 375).unwrap();
        let s = k.resized(621, 188).unwrap();
        let c = s.cropped(54, 14, 512, 160).unwrap();
        assert_eq!((c.width(), c.height()), (512, 160));
        assert!((c.cx() - (305.0 - 54.0)).abs() < 1e-12);
        assert!((s.fy() - 720.0 * 188.0 / 375.0).abs() < 1e-12);
        let g = c.downsampled(4).unwrap();
        assert_eq!((g.width(), g.height()), (128, 40));
        assert!((g.fx() - 90.0).abs() < 1e-12);
        // A point projects to the same place through the chain as through scaling by hand.
        let p = Point3::new(2.0, 0.5, 20.0);
        let full = k.project(&p).unwrap();
        let crop = c.project(&p).unwrap();
        assert!((crop.x - (full.x * 0.5 - 54.0)).abs() < 1e-9);
        assert!((crop.y - (full.y * 188.0 / 375.0 - 14.0)).abs() < 1e-9);
        assert!(s.cropped(200, 0, 512, 160).is_err());
    }

    #[test]
    fn rigid_roundtrip_3x4() {
        let t = yaw_about_y(0.7, Vector3::new(1.0, 0.0, -3.0));
        let m = rigid_to_3x4(&t);
        let mut a = [0.0; 12];
        for r in 0..3 {
            for c in 0..4 {
                a[r * 4 + c] = m[(r, c)];
            }
        }
        let back = rigid_from_3x4(&a);
        assert!((back.to_homogeneous() - t.to_homogeneous()).norm() < 1e-12);
    }
}
