//! # vp2p-core
//!
//! Image-to-LiDAR registration after VP2P-Match (NeurIPS 2023). The library holds every stage
//! of the data path, in pipeline order:
//!
//! 1. [`io`]: readers for clouds, images, calibrations and dataset layouts, yielding
//!    [`io::Frame`]s (image, cloud in the LiDAR frame, intrinsics, ground-truth `cam_from_lidar`).
//! 2. [`pairs`]: the published KITTI pair protocol (camera frame, voxel downsampling, normals,
//!    exactly N points, resize + crop, feature-grid intrinsics, overlap masks, seeded
//!    mis-registration).
//! 3. [`metrics`]: RTE, RRE (published Euler-sum form and geodesic), Acc and summaries.
//!
//! Geometry types live in [`geometry`]; transforms are named `a_from_b`
//! (`p_cam = cam_from_lidar * p_lidar`).

pub mod cloud;
pub mod error;
pub mod geometry;
pub mod pose;
pub mod io;
pub mod matcher;
pub mod metrics;
pub mod pairs;
pub mod plan;
pub mod rng;

pub use cloud::PointCloud;
pub use error::{Error, Result};
pub use geometry::{Intrinsics, Rigid3};
