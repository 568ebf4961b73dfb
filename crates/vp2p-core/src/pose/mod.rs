//! # Pose solvers: 2D-3D correspondences -> `cam_from_world`
//!
//! The problem type ([`PnpProblem`], and [`PnpData`] for the hot loops) is `problem`'s; the
//! rest in three layers, as in PoseLib's `robust/` (see [`robust::ransac`]):
//! 1. [`solvers`]: minimal and non-minimal solvers, pure functions:
//!    [`solvers::p3p::p3p`] (Lambda Twist), [`solvers::epnp::epnp`] (EPnP, planar and
//!    non-planar) and [`solvers::upright_p2p::upright_p2p`] (two points, rotation about the
//!    camera's y axis);
//! 2. [`robust`]: the PnP estimator ([`robust::estimator::PnpEstimator`]): sampling into a
//!    solver, MSAC scoring in pixels (kernels in `robust::scoring`), local optimisation;
//! 3. a generic RANSAC loop ([`robust::ransac::ransac`]) that knows no geometry.
//!
//! [`robust::refine`] holds the reprojection problem (residuals, Jacobians, robust losses) and
//! one Levenberg-Marquardt loop on SE(3) that also returns the 6x6 pose covariance;
//! [`dense`] the solvers' small dense linear algebra on faer (EPnP's eigen-decomposition, the
//! normal equations, the covariance). `settings` holds the inference settings' PnP section.
//!
//! The entry point is [`estimate_pose`] ([`robust::estimate`]: the search and what runs after
//! it):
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
mod problem;
pub mod robust;
mod settings;
pub mod solvers;
#[cfg(test)]
mod test_scene;

pub use problem::{PnpData, PnpProblem};
pub use robust::estimate::{estimate_pose, refine_found_pose, PnpOutcome, PoseEstimate};
pub use robust::estimator::{PnpEstimator, PnpRansacOptions, PnpSolver};
pub use robust::ransac::{ransac, Estimator, RansacOptions, RansacStats, Score};
pub use robust::refine::{refine_pose, RefineOptions, RefineStats, RobustLoss};
pub use settings::PnpSettings;
