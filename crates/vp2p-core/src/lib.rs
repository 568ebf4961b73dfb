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
//! 3. [`plan`]: the [`plan::GeometryPlan`], every index structure the network needs, as named
//!    arrays (the ONNX model's inputs and the trainer's, the same).
//! 4. [`network`]: the ONNX model run by ONNX Runtime (feature `onnx`): [`network::Model`]
//!    checks a model against the export contract ([`network::ModelContract`]: the pair, plan
//!    and matcher options it was trained with) and infers pixel and point descriptors and
//!    overlap scores ([`network::NetworkOutput`]).
//! 5. [`matcher`]: overlap threshold, caps, then pixel-to-point matches of cosine similarity:
//!    the dual-softmax (this project's default) or the published arg-max.
//! 6. [`pose`]: the upright two-point solver (the default), P3P or EPnP inside (LO-)RANSAC,
//!    robust refinement with covariance; the linear algebra on faer.
//! 7. [`register`](mod@register) (feature `onnx`): the pipeline of all of these, [`register()`] /
//!    [`Registrar`] with [`RegisterOptions`] (LiDAR axes, seed, and the
//!    [`settings::InferenceSettings`] of matcher, PnP and ground levelling, read from the
//!    model's metadata, with the `default` and `published` presets), returning a
//!    [`RegisterOutcome`]: the [`Registration`] when a pose was found (`cam_from_lidar`,
//!    [`Correspondence`]s, inliers, scores, covariance), why none was otherwise
//!    ([`NoPoseReason`]: too few matches, no RANSAC consensus), and the [`StageTimes`] in either
//!    case; [`overlay`] draws the result.
//! 8. [`metrics`]: RTE, RRE (published Euler-sum form and geodesic), Acc and summaries;
//!    [`benchmark`] runs the protocol's seeded pairs.
//!
//! Each stage imports only the stages before it. Beside them: [`error`] (the [`Error`] of
//! every `Result` here: failures of the input, the model or the environment, never "no pose";
//! it imports nothing of the pipeline), [`times`] (the [`StageTimes`]), [`options`] (options as
//! a model's metadata carries them, the matcher's [`matcher::MatchOptions`] among them),
//! [`ground`], [`voxel_key`], [`support`] (the inliers' share of a pose's matches, and the
//! share under which a registration is flagged low support), [`names`] (paths in messages,
//! escaped on one line, and in JSON, lossless when UTF-8). Without the default feature `onnx` (no ONNX Runtime: the readers,
//! the pair protocol, the plan, the matcher and the solvers alone),
//! `cargo build -p vp2p-core --no-default-features` builds everything but [`network::Model`]
//! and the [`register`](mod@register) module.
//!
//! ## Registering an image to a scan
//!
//! ```no_run
//! use std::path::Path;
//! use vp2p_core::{io::dataset::load_frame_files, metrics, Model, RegisterOptions, RegisterOutcome, Registrar};
//!
//! let registrar = Registrar::new(Model::load(Path::new("models/vp2p-small.onnx"))?, RegisterOptions::default());
//! let frame = load_frame_files(Path::new("0000000000.png"), Path::new("0000000000.bin"), Path::new("2011_09_26"), None)?;
//! match registrar.register_frame(&frame)? {
//!     RegisterOutcome::Registered(reg) => {
//!         println!("{}", reg.cam_from_lidar.to_homogeneous());
//!         println!("{} inliers, {:.0} ms in all", reg.num_inliers, reg.times.total_ms);
//!         if let Some(gt) = &frame.cam_from_lidar {
//!             let e = metrics::pose_error(&reg.cam_from_lidar, gt);
//!             println!("RTE {:.3} m, RRE {:.3} deg", e.rte_m, e.rre_deg);
//!         }
//!     }
//!     // The inputs were fine, but no pose was found: why, and what the stages that ran took.
//!     RegisterOutcome::NoPose { reason, times } => println!("no pose: {reason} ({:.0} ms)", times.total_ms),
//! }
//! # Ok::<(), vp2p_core::Error>(())
//! ```
//!
//! `examples/register_pair.rs` does this and registers the frame's seeded benchmark pair.
//!
//! Geometry types live in [`geometry`]; transforms are named `a_from_b`
//! (`p_cam = cam_from_lidar * p_lidar`). Random draws come from [`rng`], seeded.
//!
//! ## End to end, with the network replaced by the ground truth
//!
//! ```
//! use nalgebra::{Matrix3, Point2, Point3, Vector3};
//! use vp2p_core::{geometry, io::Frame, metrics, pairs, plan, pose, PointCloud, Intrinsics};
//!
//! // A scan in the LiDAR frame (x forward, y left, z up): a ground plane and two walls.
//! let mut cloud = PointCloud::default();
//! for i in 0..120 {
//!     for j in 0..60 {
//!         let (x, y) = (i as f32 * 0.4 - 4.0, j as f32 * 0.4 - 12.0);
//!         cloud.xyz.push([x, y, -1.7]);
//!         cloud.xyz.push([x, 6.0, j as f32 * 0.1 - 1.7]);
//!         cloud.xyz.push([x, -6.0, j as f32 * 0.1 - 1.7]);
//!         cloud.intensity.extend([0.3, 0.5, 0.5]);
//!     }
//! }
//! let lidar_to_cam = Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
//! let frame = Frame {
//!     sequence: "00".into(),
//!     name: "000000".into(),
//!     camera: "2".into(),
//!     image: image::RgbImage::new(1242, 375),
//!     cloud,
//!     intrinsics: Intrinsics::new(721.5, 721.5, 609.6, 172.9, 1242, 375)?,
//!     cam_from_lidar: Some(geometry::rigid_from_parts(&lidar_to_cam, &Vector3::new(0.06, -0.08, -0.27))),
//!     image_path: "frame.png".into(),
//!     cloud_path: "frame.bin".into(),
//! };
//!
//! // The seeded pair: the cloud mis-registered by a yaw and a shift, 8,192 points.
//! let key = pairs::PairKey { seed: 0, sequence: "00", frame: "000000", camera: "2" };
//! let opts = pairs::PairOptions { num_points: 8192, ..Default::default() };
//! let pair = pairs::make_pair(&frame, &key, &opts, pairs::PairMode::Eval)?;
//!
//! // What the network would be given, besides the image and the point features.
//! let plan = plan::build_plan(&pair.points, &plan::PlanOptions::default())?;
//! assert_eq!(plan.arrays().len(), plan::GeometryPlan::array_names(&Default::default()).len());
//!
//! // Perfect matches stand in for the network: each overlapping point and its cell's centre.
//! let g = pair.grid_intrinsics;
//! let (mut px, mut pts) = (Vec::new(), Vec::new());
//! for (i, p) in pair.points.iter().enumerate() {
//!     if let Ok(cell) = u32::try_from(pair.point_cell[i]) {
//!         px.push(Point2::new((cell % g.width()) as f64 + 0.5, (cell / g.width()) as f64 + 0.5));
//!         pts.push(Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
//!     }
//! }
//! let problem = pose::PnpProblem::new(g, px, pts)?;
//! let found = pose::estimate_pose(&problem, &pose::PnpRansacOptions::default())?.pose.expect("a pose");
//! let err = metrics::pose_error(&found.cam_from_world, &pair.cam_from_perturbed);
//! assert!(err.success(), "{err:?}");
//! # Ok::<(), vp2p_core::Error>(())
//! ```

pub mod benchmark;
pub mod calibrate;
pub mod cloud;
pub mod error;
pub mod geometry;
pub mod ground;
pub mod io;
pub mod matcher;
pub mod memory;
pub mod metrics;
pub mod names;
pub mod network;
pub mod options;
pub mod overlay;
pub mod pairs;
pub mod plan;
pub mod pose;
#[cfg(feature = "onnx")]
pub mod register;
pub mod rng;
pub mod settings;
pub mod support;
pub mod times;
pub mod voxel_key;

#[cfg(test)]
mod layering;

pub use cloud::PointCloud;
pub use error::{Error, Result};
pub use geometry::{Intrinsics, Rigid3};
#[cfg(feature = "onnx")]
pub use network::{Model, ModelOptions};
#[cfg(feature = "onnx")]
pub use register::{
    register, Correspondence, GroundLevelling, LidarAxes, NoPoseReason, RegisterOptions,
    RegisterOutcome, Registrar, Registration,
};
pub use times::StageTimes;
