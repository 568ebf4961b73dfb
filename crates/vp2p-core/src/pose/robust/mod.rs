//! Robust estimation over correspondences with outliers: the generic RANSAC loop ([`ransac`]),
//! the PnP estimator it drives ([`estimator`], MSAC kernels in `scoring`), the
//! Levenberg-Marquardt refinement ([`refine`]) and [`estimate`]: the search and what runs after
//! it ([`crate::pose::estimate_pose`], [`crate::pose::refine_found_pose`]).

pub mod estimate;
pub mod estimator;
pub mod ransac;
pub mod refine;
mod scoring;
