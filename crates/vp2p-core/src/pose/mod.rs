//! # Pose solvers: 2D-3D correspondences -> `cam_from_world`
//!
//! Three layers, as in PoseLib's `robust/` (see [`ransac`]):
//! 1. minimal and non-minimal solvers, pure functions: [`p3p::p3p`] (Lambda Twist),
//!    [`epnp::epnp`] (EPnP, planar and non-planar) and [`upright_p2p::upright_p2p`] (two
//!    points, rotation about the camera's y axis);
//! 2. the PnP estimator ([`pnp_estimator::PnpEstimator`]): sampling into a solver, MSAC
//!    scoring in pixels (kernels in `pnp_scoring`), local optimisation;
//! 3. a generic RANSAC loop ([`ransac::ransac`]) that knows no geometry.
//!
//! [`refine`] holds the reprojection problem (residuals, Jacobians, robust losses) and one
//! Levenberg-Marquardt loop on SE(3) that also returns the 6x6 pose covariance; [`dense`] the
//! solvers' small dense linear algebra on faer (EPnP's eigen-decomposition, the normal
//! equations, the covariance).
//!
//! The entry point is [`estimate_pose`] ([`pnp_pipeline`]: the search and what runs after it):
//! a validated [`PnpProblem`] and [`PnpRansacOptions`] in, a [`PnpOutcome`] out (the pose, when one was found, and what the search did). "No pose" is a
//! normal outcome (`pose: None`), not an error; only malformed input is an error.
//!
//! Conventions: a pose `cam_from_world` maps world (LiDAR) points into the camera frame
//! (x right, y down, z forward); pixels follow [`crate::geometry::Intrinsics`].
//!
//! ```
//! use nalgebra::{Point2, Point3, Vector3};
//! use vp2p_core::geometry::{yaw_about_y, Intrinsics};
//! use vp2p_core::pose::{estimate_pose, PnpProblem, PnpRansacOptions};
//!
//! let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
//! let cam_from_world = yaw_about_y(0.3, Vector3::new(0.5, -0.2, 4.0));
//! let mut pixels = Vec::new();
//! let mut points = Vec::new();
//! for i in 0..30 {
//!     let p = Point3::new((i % 5) as f64 - 2.0, (i / 5) as f64 - 3.0, 2.0 + (i % 7) as f64 * 0.5);
//!     pixels.push(k.project(&(cam_from_world * p)).unwrap());
//!     points.push(p);
//! }
//! let problem = PnpProblem::new(k, pixels, points).unwrap();
//! let outcome = estimate_pose(&problem, &PnpRansacOptions::default()).unwrap();
//! let pose = outcome.pose.unwrap();
//! assert!((pose.cam_from_world.translation.vector - cam_from_world.translation.vector).norm() < 1e-6);
//! ```

// `!(x > 0.0)` is meant: it rejects NaN along with the non-positive values.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]

pub mod dense;
pub mod epnp;
pub mod p3p;
pub mod pnp_estimator;
pub mod pnp_pipeline;
mod pnp_scoring;
pub mod ransac;
pub mod refine;
mod settings;
#[cfg(test)]
mod test_scene;
pub mod upright_p2p;

pub use pnp_estimator::{PnpEstimator, PnpRansacOptions, PnpSolver};
pub use pnp_pipeline::{estimate_pose, refine_found_pose, PnpOutcome, PoseEstimate};
pub use ransac::{ransac, Estimator, RansacOptions, RansacStats, Score};
pub use refine::{refine_pose, RefineOptions, RefineStats, RobustLoss};
pub use settings::PnpSettings;

use nalgebra::{Point2, Point3, Vector3};

use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Rigid3};

/// A validated PnP problem: pixel coordinates (`u`, `v` as in [`Intrinsics::project`]) and the
/// world points they observe, pairwise, with the camera's intrinsics.
///
/// Invariants (checked by [`PnpProblem::new`]): as many pixels as points, every coordinate
/// finite. The solvers can rely on them.
#[derive(Clone, Debug)]
pub struct PnpProblem {
    intrinsics: Intrinsics,
    pixels: Vec<Point2<f64>>,
    points_world: Vec<Point3<f64>>,
}

impl PnpProblem {
    /// Builds a problem; `Err(InvalidInput)` when the lengths differ or a coordinate is not
    /// finite. Any count is accepted here: [`estimate_pose`] needs at least 4.
    pub fn new(
        intrinsics: Intrinsics,
        pixels: Vec<Point2<f64>>,
        points_world: Vec<Point3<f64>>,
    ) -> Result<Self> {
        if pixels.len() != points_world.len() {
            return Err(Error::InvalidInput {
                what: format!("{} pixels but {} points", pixels.len(), points_world.len()),
            });
        }
        if let Some(i) = pixels.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(Error::InvalidInput {
                what: format!("pixel {i} is not finite ({:?})", pixels[i]),
            });
        }
        if let Some(i) = points_world.iter().position(|p| !p.coords.iter().all(|c| c.is_finite())) {
            return Err(Error::InvalidInput {
                what: format!("point {i} is not finite ({:?})", points_world[i]),
            });
        }
        Ok(Self { intrinsics, pixels, points_world })
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }
    pub fn pixels(&self) -> &[Point2<f64>] {
        &self.pixels
    }
    pub fn points_world(&self) -> &[Point3<f64>] {
        &self.points_world
    }
    pub fn len(&self) -> usize {
        self.pixels.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Per correspondence: in front of the camera at `cam_from_world` and reprojected within
    /// `threshold_px` of its pixel.
    pub fn inliers_at(&self, cam_from_world: &Rigid3, threshold_px: f64) -> Vec<bool> {
        let k = &self.intrinsics;
        self.pixels
            .iter()
            .zip(&self.points_world)
            .map(|(uv, p)| {
                k.project(&(cam_from_world * p)).is_some_and(|q| (q - uv).norm() <= threshold_px)
            })
            .collect()
    }
}

/// The problem laid out for the hot loops: structure of arrays, normalised image coordinates
/// (`x_n = (u - cx) / fx`, `y_n = (v - cy) / fy`) precomputed next to the pixels.
#[derive(Clone, Debug)]
pub struct PnpData {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    pub xn: Vec<f64>,
    pub yn: Vec<f64>,
    pub px: Vec<f64>,
    pub py: Vec<f64>,
    pub pz: Vec<f64>,
}

impl PnpData {
    pub fn new(problem: &PnpProblem) -> Self {
        let k = problem.intrinsics();
        let n = problem.len();
        let mut d = PnpData {
            fx: k.fx(),
            fy: k.fy(),
            cx: k.cx(),
            cy: k.cy(),
            u: Vec::with_capacity(n),
            v: Vec::with_capacity(n),
            xn: Vec::with_capacity(n),
            yn: Vec::with_capacity(n),
            px: Vec::with_capacity(n),
            py: Vec::with_capacity(n),
            pz: Vec::with_capacity(n),
        };
        for (uv, p) in problem.pixels().iter().zip(problem.points_world()) {
            d.u.push(uv.x);
            d.v.push(uv.y);
            d.xn.push((uv.x - k.cx()) / k.fx());
            d.yn.push((uv.y - k.cy()) / k.fy());
            d.px.push(p.x);
            d.py.push(p.y);
            d.pz.push(p.z);
        }
        d
    }

    pub fn len(&self) -> usize {
        self.u.len()
    }
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }
    pub fn point(&self, i: usize) -> Point3<f64> {
        Point3::new(self.px[i], self.py[i], self.pz[i])
    }
    pub fn normalized(&self, i: usize) -> Point2<f64> {
        Point2::new(self.xn[i], self.yn[i])
    }
    /// The unit bearing of correspondence `i`.
    pub fn bearing(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.xn[i], self.yn[i], 1.0).normalize()
    }
}
