//! Registering through the library: a frame from files, its seeded benchmark pair, and the
//! registration of both (the pair's mis-registration, and the frame as a user would give it).
//!
//! `cargo run --release --example register_pair -- IMAGE CLOUD CALIB [MODEL.onnx]`
//! (MODEL defaults to models/vp2p-small.onnx), e.g. with the shared KITTI raw drive:
//! `D=../shared/data/kitti-raw/2011_09_26; cargo run --release --example register_pair --
//! $D/2011_09_26_drive_unknown_sync/image_02/data/0000000000.png
//! $D/2011_09_26_drive_unknown_sync/velodyne_points/data/0000000000.bin $D`

use std::path::PathBuf;

use vp2p_core::io::dataset::load_frame_files;
use vp2p_core::pairs::{make_pair, PairKey, PairMode};
use vp2p_core::{metrics, Model, RegisterOptions, RegisterOutcome, Registrar};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let [image, cloud, calib, rest @ ..] = args.as_slice() else {
        return Err("usage: register_pair IMAGE CLOUD CALIB [MODEL.onnx]".into());
    };
    let model_path = rest.first().cloned().unwrap_or_else(|| "models/vp2p-small.onnx".into());

    // The model carries the pair protocol's and the plan's options it was trained with.
    let registrar = Registrar::new(Model::load(&model_path)?, RegisterOptions::default());
    let frame = load_frame_files(image, cloud, calib, None)?;

    // 1. The user's view: image + cloud in the LiDAR frame -> cam_from_lidar.
    match registrar.register_frame(&frame)? {
        RegisterOutcome::Registered(reg) => {
            println!("cam_from_lidar:\n{}", reg.cam_from_lidar.to_homogeneous());
            println!(
                "{} inliers of {} matches, {:.0} ms",
                reg.num_inliers,
                reg.correspondences.len(),
                reg.times.total_ms
            );
            if let Some(gt) = &frame.cam_from_lidar {
                println!(
                    "against the calibration: {:?}",
                    metrics::pose_error(&reg.cam_from_lidar, gt)
                );
            }
        }
        // The inputs were fine but no pose was found: why, and the stages' times.
        RegisterOutcome::NoPose { reason, times } => {
            println!("no pose: {reason} ({:.0} ms)", times.total_ms)
        }
    }

    // 2. The benchmark's view: the seeded pair (yaw + shift) -> cam_from_perturbed.
    let key =
        PairKey { seed: 0, sequence: &frame.sequence, frame: &frame.name, camera: &frame.camera };
    let pair = make_pair(&frame, &key, &registrar.model().contract().pair, PairMode::Eval)?;
    match registrar.register_pair(&pair)? {
        RegisterOutcome::Registered(reg) => println!(
            "seeded pair: {:?}",
            metrics::pose_error(&reg.cam_from_lidar, &pair.cam_from_perturbed)
        ),
        RegisterOutcome::NoPose { reason, .. } => println!("seeded pair: no pose: {reason}"),
    }
    Ok(())
}
