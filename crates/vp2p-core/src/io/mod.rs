//! Readers: clouds, images, calibrations and dataset layouts.
//!
//! Every reader returns a typed [`crate::Error`] naming the file and the problem (truncated
//! file, record size, non-finite value, empty cloud, bad header, unreadable image); none panics.
//! Every one reads its file through [`file::read_file`]: regular files only, within the bounds
//! of [`Limits`] (file size, points per cloud, image size), checked before memory is reserved.

pub mod bag;
pub mod calib;
pub mod cloud;
pub mod dataset;
pub mod distortion;
pub mod file;
pub mod image;
pub mod lens_calib;
pub mod pcd;
mod pcd_compressed;
pub mod ply;
mod point_checks;
mod scalar;
mod text;

pub use self::image::{read_image, read_image_with};
pub use calib::{Calibration, CameraCalib};
pub use cloud::{read_cloud, read_cloud_with};
pub use dataset::{Dataset, DatasetKind, Frame, FrameRef};
pub use file::{write_atomic, Limits};
