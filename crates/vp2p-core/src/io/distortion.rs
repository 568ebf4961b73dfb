//! Lens distortion, and images undistorted to the pinhole camera the pipeline works with.
//!
//! The models are ROS's (`sensor_msgs/CameraInfo.distortion_model`) and OpenCV's, on
//! normalised coordinates `(x, y) = ((u - cx) / fx, (v - cy) / fy)` of the ideal pinhole:
//!
//! - `plumb_bob` (Brown-Conrady, OpenCV's default): `k1, k2, p1, p2, k3`;
//!   `r2 = x^2 + y^2`, `x_d = x (1 + k1 r2 + k2 r2^2 + k3 r2^3) + 2 p1 x y + p2 (r2 + 2 x^2)`,
//!   `y_d = y (...) + p1 (r2 + 2 y^2) + 2 p2 x y`.
//! - `equidistant` (OpenCV's fisheye): `k1..k4`; `theta = atan(r)`,
//!   `theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`, the point
//!   scaled by `theta_d / r`.
//!
//! vp2p undistorts each image once, when it is read, to a pinhole image of the same size and
//! the same `K` ([`Undistorter`]): the network then sees the kind of input it was trained on
//! (KITTI's rectified, distortion-free images), and every later stage (the pair protocol's
//! crop and scaling, the projection of points, PnP, the fine stage's edges) stays the pinhole
//! model it is. Projecting points through the distortion instead would hand the network a
//! distorted image, which it never saw in training.

use serde::Serialize;

use crate::error::{Error, Result};

/// A camera's lens distortion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum Distortion {
    /// None: an ideal pinhole (or an image already rectified).
    None,
    PlumbBob {
        k1: f64,
        k2: f64,
        p1: f64,
        p2: f64,
        k3: f64,
    },
    Equidistant {
        k1: f64,
        k2: f64,
        k3: f64,
        k4: f64,
    },
}

/// Coefficients whose magnitude exceeds this are refused (a unit or layout error).
pub const MAX_COEFFICIENT: f64 = 1e3;

impl Distortion {
    /// The model named `model` (ROS's names; OpenCV's `fisheye` and `radtan` too) with
    /// coefficients `d`; all-zero coefficients are [`Distortion::None`] whatever the name.
    pub fn from_coefficients(model: &str, d: &[f64]) -> std::result::Result<Self, String> {
        if let Some(x) = d.iter().find(|x| !x.is_finite() || x.abs() > MAX_COEFFICIENT) {
            return Err(format!("distortion coefficient {x} is not a finite number of magnitude at most {MAX_COEFFICIENT}"));
        }
        if d.iter().all(|&x| x == 0.0) {
            return Ok(Self::None);
        }
        let get = |i: usize| d.get(i).copied().unwrap_or(0.0);
        match model.to_ascii_lowercase().as_str() {
            "plumb_bob" | "radtan" | "opencv" | "" | "rational_polynomial" => {
                if d.len() > 5 && d[5..].iter().any(|&x| x != 0.0) {
                    return Err(format!(
                        "{} coefficients with k4.. non-zero (the rational model); vp2p reads plumb_bob's five",
                        d.len()
                    ));
                }
                if d.len() < 4 {
                    return Err(format!("plumb_bob needs 4 or 5 coefficients, got {}", d.len()));
                }
                Ok(Self::PlumbBob { k1: get(0), k2: get(1), p1: get(2), p2: get(3), k3: get(4) })
            }
            "equidistant" | "fisheye" | "kannala_brandt" => {
                if d.len() != 4 {
                    return Err(format!("equidistant needs 4 coefficients, got {}", d.len()));
                }
                Ok(Self::Equidistant { k1: get(0), k2: get(1), k3: get(2), k4: get(3) })
            }
            other => Err(format!("distortion model '{other}' (known: plumb_bob, equidistant)")),
        }
    }

    pub fn is_none(&self) -> bool {
        matches!(self, Self::None)
    }

    /// The model's name, ROS's.
    pub fn name(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::PlumbBob { .. } => "plumb_bob",
            Self::Equidistant { .. } => "equidistant",
        }
    }

    /// The distorted normalised coordinates of the ideal `(x, y)`.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        match *self {
            Self::None => (x, y),
            Self::PlumbBob { k1, k2, p1, p2, k3 } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                (
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                )
            }
            Self::Equidistant { k1, k2, k3, k4 } => {
                let r = (x * x + y * y).sqrt();
                if r < 1e-12 {
                    return (x, y);
                }
                let t = r.atan();
                let t2 = t * t;
                let td = t * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
                (x * td / r, y * td / r)
            }
        }
    }

    /// The ideal coordinates whose distortion is `(xd, yd)` (Newton's method on
    /// [`Self::distort`]); `None` where it does not converge (outside the lens's field).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        if self.is_none() {
            return Some((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-12 && ey.abs() < 1e-12 {
                return Some((x, y));
            }
            let h = 1e-7;
            let (ax, ay) = self.distort(x + h, y);
            let (bx, by) = self.distort(x, y + h);
            let (j00, j10, j01, j11) = ((ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h);
            let det = j00 * j11 - j01 * j10;
            if !det.is_finite() || det.abs() < 1e-12 {
                return None;
            }
            x -= (j11 * ex - j01 * ey) / det;
            y -= (-j10 * ex + j00 * ey) / det;
            if !(x.is_finite() && y.is_finite()) {
                return None;
            }
        }
        let (fx, fy) = self.distort(x, y);
        ((fx - xd).abs() < 1e-9 && (fy - yd).abs() < 1e-9).then_some((x, y))
    }
}

/// A pinhole `K` (row-major 3x3) read from a file or a message, checked: finite, the last row
/// `0 0 s` with `s > 0` (the matrix divided by `s`), the lower triangle zero, focal lengths
/// positive (a positive definite upper-triangular K) and no skew. Returns `fx, fy, cx, cy`.
pub fn pinhole_from_k(k: &[f64; 9]) -> std::result::Result<[f64; 4], String> {
    if k.iter().any(|x| !x.is_finite()) {
        return Err(format!("K holds a non-finite value ({k:?})"));
    }
    let s = k[8];
    if !(s > 0.0) || k[6] != 0.0 || k[7] != 0.0 || k[3] != 0.0 {
        return Err(format!(
            "K is not a camera matrix (its last row must be 0 0 s with s > 0 and K[1][0] = 0; got {k:?})"
        ));
    }
    let [fx, skew, cx, _, fy, cy] = [k[0] / s, k[1] / s, k[2] / s, 0.0, k[4] / s, k[5] / s];
    if !(fx > 0.0 && fy > 0.0) {
        return Err(format!("K is not positive definite (fx = {fx}, fy = {fy})"));
    }
    if skew != 0.0 {
        return Err(format!("K has skew {skew}; vp2p's camera model has none"));
    }
    Ok([fx, fy, cx, cy])
}

/// A camera as a calibration with distortion gives it: pinhole `fx, fy, cx, cy`, the image size
/// when the source states it, the lens distortion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LensCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub image_size: Option<(u32, u32)>,
    pub distortion: Distortion,
}

impl LensCamera {
    /// The pinhole part, `[fx, fy, cx, cy]`.
    pub fn k(&self) -> [f64; 4] {
        [self.fx, self.fy, self.cx, self.cy]
    }

    /// The pinhole part as the data layer's camera (no extrinsic): what the pipeline sees once
    /// the images are undistorted.
    pub fn pinhole(&self, name: &str) -> super::calib::CameraCalib {
        super::calib::CameraCalib {
            name: name.to_string(),
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            image_size: self.image_size,
            cam_from_lidar: None,
        }
    }
}

/// The map from an undistorted pinhole image to the distorted one it is resampled from, for one
/// camera: made once, applied to each of its images. Pixel `(i, j)` covers `[i, i + 1) x
/// [j, j + 1)` of the image plane (its centre at `i + 0.5`), as [`crate::geometry::Intrinsics`]
/// has it.
pub struct Undistorter {
    width: u32,
    height: u32,
    /// For each output pixel, the source pixel's coordinates (NaN: outside the source).
    map: Vec<[f32; 2]>,
}

impl Undistorter {
    /// The map of a camera with pinhole `fx, fy, cx, cy`, distortion `d`, images `width x
    /// height`; the output keeps the same `K` and size.
    pub fn new(k: [f64; 4], d: &Distortion, width: u32, height: u32) -> Result<Self> {
        let [fx, fy, cx, cy] = k;
        if width == 0 || height == 0 {
            return Err(Error::InvalidIntrinsics {
                what: format!("image size {width} x {height}"),
            });
        }
        let mut map = Vec::with_capacity(width as usize * height as usize);
        for v in 0..height {
            for u in 0..width {
                let (x, y) = ((u as f64 + 0.5 - cx) / fx, (v as f64 + 0.5 - cy) / fy);
                let (xd, yd) = d.distort(x, y);
                // The source position in pixel indices (centres at whole numbers).
                let (ud, vd) = (fx * xd + cx - 0.5, fy * yd + cy - 0.5);
                let inside = ud > -0.5
                    && vd > -0.5
                    && ud < width as f64 - 0.5
                    && vd < height as f64 - 0.5
                    && ud.is_finite()
                    && vd.is_finite();
                map.push(if inside { [ud as f32, vd as f32] } else { [f32::NAN; 2] });
            }
        }
        Ok(Self { width, height, map })
    }

    /// Share of output pixels that have a source pixel.
    pub fn coverage(&self) -> f64 {
        self.map.iter().filter(|p| !p[0].is_nan()).count() as f64 / self.map.len() as f64
    }

    /// `image` (distorted, of the size the map was made for) undistorted: bilinear samples,
    /// black where the lens saw nothing.
    pub fn apply(&self, image: &image::RgbImage) -> Result<image::RgbImage> {
        if image.dimensions() != (self.width, self.height) {
            return Err(Error::InvalidInput {
                what: format!(
                    "image is {}x{}, the undistortion map is for {}x{}",
                    image.width(),
                    image.height(),
                    self.width,
                    self.height
                ),
            });
        }
        let (w, h) = (self.width as usize, self.height as usize);
        let src: &[u8] = image.as_raw();
        let mut out = image::RgbImage::new(self.width, self.height);
        let dst: &mut [u8] = &mut out;
        for (i, &[x, y]) in self.map.iter().enumerate() {
            if x.is_nan() {
                continue;
            }
            let (x, y) = (x.clamp(0.0, (w - 1) as f32), y.clamp(0.0, (h - 1) as f32));
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let (ax, ay) = (x - x0 as f32, y - y0 as f32);
            for c in 0..3 {
                let p = |xx: usize, yy: usize| src[(yy * w + xx) * 3 + c] as f32;
                let top = p(x0, y0) * (1.0 - ax) + p(x1, y0) * ax;
                let bottom = p(x0, y1) * (1.0 - ax) + p(x1, y1) * ax;
                dst[i * 3 + c] = (top * (1.0 - ay) + bottom * ay).round().clamp(0.0, 255.0) as u8;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plumb_bob_matches_the_formula_at_a_point_worked_by_hand() {
        let d = Distortion::PlumbBob { k1: -0.3, k2: 0.1, p1: 0.001, p2: -0.002, k3: 0.01 };
        let (x, y) = (0.2, -0.1);
        // r2 = 0.05; radial = 1 - 0.015 + 0.00025 + 0.00000125 = 0.98525125
        let (xd, yd) = d.distort(x, y);
        let xe = 0.2 * 0.98525125 + 2.0 * 0.001 * 0.2 * -0.1 + -0.002 * (0.05 + 0.08);
        let ye = -0.1 * 0.98525125 + 0.001 * (0.05 + 0.02) + 2.0 * -0.002 * 0.2 * -0.1;
        assert!((xd - xe).abs() < 1e-15 && (yd - ye).abs() < 1e-15);
    }

    #[test]
    fn equidistant_bends_by_the_angle() {
        let d = Distortion::Equidistant { k1: 0.0, k2: 0.0, k3: 0.0, k4: 0.0 };
        // With zero coefficients the fisheye model maps r to atan(r).
        let (xd, _) = d.distort(1.0, 0.0);
        assert!((xd - std::f64::consts::FRAC_PI_4).abs() < 1e-15);
    }

    #[test]
    fn undistort_inverts_distort_over_the_image() {
        for d in [
            Distortion::PlumbBob { k1: -0.28, k2: 0.07, p1: 0.0008, p2: -0.0011, k3: 0.0 },
            Distortion::Equidistant { k1: -0.01, k2: 0.003, k3: -0.001, k4: 0.0002 },
        ] {
            for i in -8..=8 {
                for j in -3..=3 {
                    let (x, y) = (i as f64 * 0.1, j as f64 * 0.1);
                    let (xd, yd) = d.distort(x, y);
                    let (xu, yu) = d.undistort(xd, yd).expect("converges");
                    assert!((xu - x).abs() < 1e-9 && (yu - y).abs() < 1e-9, "{d:?} at {x},{y}");
                }
            }
        }
    }

    #[test]
    fn coefficients_and_k_are_checked() {
        assert_eq!(Distortion::from_coefficients("plumb_bob", &[0.0; 5]), Ok(Distortion::None));
        assert!(matches!(
            Distortion::from_coefficients("plumb_bob", &[0.1, 0.0, 0.0, 0.0, 0.0]),
            Ok(Distortion::PlumbBob { .. })
        ));
        assert!(Distortion::from_coefficients("equidistant", &[0.1, 0.0, 0.0]).is_err());
        assert!(Distortion::from_coefficients("plumb_bob", &[f64::NAN; 5]).is_err());
        assert!(Distortion::from_coefficients(
            "rational_polynomial",
            &[0.1, 0., 0., 0., 0., 0.2, 0., 0.]
        )
        .is_err());
        assert!(Distortion::from_coefficients("unified", &[0.1]).unwrap_err().contains("unified"));
        let k = [700.0, 0.0, 600.0, 0.0, 710.0, 180.0, 0.0, 0.0, 1.0];
        assert_eq!(pinhole_from_k(&k), Ok([700.0, 710.0, 600.0, 180.0]));
        let mut neg = k;
        neg[4] = -710.0;
        assert!(pinhole_from_k(&neg).unwrap_err().contains("positive definite"));
        assert!(pinhole_from_k(&[0.0; 9]).is_err());
        let mut skew = k;
        skew[1] = 1.0;
        assert!(pinhole_from_k(&skew).unwrap_err().contains("skew"));
    }

    /// A pattern rendered through the lens (each distorted pixel sampling the ideal pattern at
    /// its undistorted place) comes back, undistorted, as the ideal pattern.
    #[test]
    fn an_image_seen_through_the_lens_undistorts_to_the_pinhole_image() {
        let (w, h) = (160u32, 120u32);
        let k = [100.0, 100.0, 80.0, 60.0];
        let d = Distortion::PlumbBob { k1: -0.25, k2: 0.05, p1: 0.001, p2: 0.0005, k3: 0.0 };
        // A smooth pattern of the ideal image plane.
        let ideal = |x: f64, y: f64| (127.5 + 120.0 * (3.0 * x).sin() * (2.0 * y).cos()) as u8;
        let mut distorted = image::RgbImage::new(w, h);
        for (u, v, p) in distorted.enumerate_pixels_mut() {
            let (xd, yd) = ((u as f64 + 0.5 - k[2]) / k[0], (v as f64 + 0.5 - k[3]) / k[1]);
            let (x, y) = d.undistort(xd, yd).unwrap();
            p.0 = [ideal(x, y); 3];
        }
        let und = Undistorter::new(k, &d, w, h).unwrap();
        assert!(und.coverage() > 0.9, "{}", und.coverage());
        let out = und.apply(&distorted).unwrap();
        let (mut worst, mut sum, mut n) = (0i32, 0i64, 0i64);
        for (u, v, p) in out.enumerate_pixels() {
            if und.map[(v * w + u) as usize][0].is_nan() {
                continue;
            }
            let want = ideal((u as f64 + 0.5 - k[2]) / k[0], (v as f64 + 0.5 - k[3]) / k[1]) as i32;
            let e = (p.0[0] as i32 - want).abs();
            worst = worst.max(e);
            sum += e as i64;
            n += 1;
        }
        let mean = sum as f64 / n as f64;
        assert!(mean < 1.5 && worst < 12, "mean {mean}, worst {worst}");
        assert!(und.apply(&image::RgbImage::new(4, 4)).is_err());
    }
}
