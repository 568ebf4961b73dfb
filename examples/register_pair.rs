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

const USAGE: &str = "usage: cargo run --release --example register_pair -- IMAGE CLOUD CALIB [MODEL.onnx]
  IMAGE  the camera image (PNG or JPEG)
  CLOUD  the LiDAR scan in the LiDAR frame (.bin, .pcd.bin, .pcd, .ply)
  CALIB  its calibration (a KITTI raw date folder, calib.txt, calib.json, ...)
  MODEL  the ONNX model (default models/vp2p-small.onnx)
e.g. from the repository's root, with the KITTI raw drive DATE/DRIVE_sync:
  cargo run --release --example register_pair -- \\
    DATE/DRIVE_sync/image_02/data/0000000000.png DATE/DRIVE_sync/velodyne_points/data/0000000000.bin DATE";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let [image, cloud, calib, rest @ ..] = args.as_slice() else {
        eprintln!("{USAGE}");
        std::process::exit(2);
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
                let e = metrics::pose_error(&reg.cam_from_lidar, gt);
                println!("against the calibration: RTE {:.3} m, RRE {:.3} deg", e.rte_m, e.rre_deg);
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
        RegisterOutcome::Registered(reg) => {
            let e = metrics::pose_error(&reg.cam_from_lidar, &pair.cam_from_perturbed);
            println!("seeded pair: RTE {:.3} m, RRE {:.3} deg", e.rte_m, e.rre_deg)
        }
        RegisterOutcome::NoPose { reason, .. } => println!("seeded pair: no pose: {reason}"),
    }
    Ok(())
}
