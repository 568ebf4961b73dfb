//! Readers: clouds, images, calibrations and dataset layouts.
//!
//! Every reader returns a typed [`crate::Error`] naming the file and the problem (truncated
//! file, record size, non-finite value, empty cloud, bad header, unreadable image); none panics.

pub mod calib;
pub mod cloud;
pub mod dataset;
pub mod image;
pub mod pcd;
pub mod ply;
mod scalar;
mod text;

pub use calib::{CameraCalib, Calibration};
pub use cloud::read_cloud;
pub use dataset::{Dataset, DatasetKind, Frame, FrameRef};
pub use self::image::read_image;
