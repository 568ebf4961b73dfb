//! Registers whole frames of a dataset the way `vp2p register` does (cloud in the LiDAR frame,
//! nominal axis change, centred crop) and scores them against the calibration, with the ground
//! levelling on and off: one line per frame, then Acc (RTE < 2 m and RRE < 5 deg) and medians.
//!
//! `cargo run --release --example frame_accuracy -- ROOT [MODEL.onnx] [EVERY]`, e.g.
//! `cargo run --release --example frame_accuracy -- ../shared/data/kitti-raw/2011_09_26 models/vp2p-small.onnx 4`
//! (every 4th frame).

use std::path::PathBuf;

use vp2p_core::io::dataset::Dataset;
use vp2p_core::metrics::{median, pose_error};
use vp2p_core::{Model, RegisterOptions, RegisterOutcome, Registrar};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(root) = args.first().map(PathBuf::from) else {
        eprintln!(
            "usage: cargo run --release --example frame_accuracy -- ROOT [MODEL.onnx] [EVERY]
  ROOT   a dataset folder (KITTI odometry, raw, object, nuScenes sample)
  MODEL  the ONNX model (default models/vp2p-small.onnx)
  EVERY  every EVERY-th frame (default 1)"
        );
        std::process::exit(2);
    };
    let model_path = PathBuf::from(args.get(1).map_or("models/vp2p-small.onnx", String::as_str));
    let every: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(1).max(1);
    let dataset = Dataset::open(&root)?;
    let camera = dataset.kind.default_camera();
    let variants = [("levelled", true), ("not levelled", false)];
    let registrars: Vec<Registrar> = variants
        .iter()
        .map(|&(_, level)| {
            let model = Model::load(&model_path)?;
            let mut inference = model.contract().inference.clone();
            inference.ground.level = level;
            Ok(Registrar::new(
                model,
                RegisterOptions { inference: Some(inference), ..Default::default() },
            ))
        })
        .collect::<Result<_, vp2p_core::Error>>()?;
    let mut results: Vec<Vec<(f64, f64)>> = vec![Vec::new(); variants.len()];
    for f in dataset.frames().iter().step_by(every) {
        let frame = dataset.load(f, camera)?;
        let Some(gt) = frame.cam_from_lidar else { continue };
        let mut line = format!("{}/{}:", frame.sequence, frame.name);
        for ((r, (label, _)), out) in registrars.iter().zip(&variants).zip(&mut results) {
            let e = match r.register_frame(&frame) {
                Ok(RegisterOutcome::Registered(reg)) => {
                    let e = pose_error(&reg.cam_from_lidar, &gt);
                    line += &format!(
                        " {label} {:.2} m {:.2} deg{}",
                        e.rte_m,
                        e.rre_deg,
                        if e.success() { " ok" } else { "" }
                    );
                    (e.rte_m, e.rre_deg)
                }
                Ok(RegisterOutcome::NoPose { reason, .. }) => {
                    line += &format!(" {label}: no pose: {reason}");
                    (f64::INFINITY, f64::INFINITY)
                }
                Err(e) => {
                    line += &format!(" {label}: {e}");
                    (f64::INFINITY, f64::INFINITY)
                }
            };
            out.push(e);
        }
        println!("{line}");
    }
    for ((label, _), v) in variants.iter().zip(&results) {
        let acc = v.iter().filter(|(t, r)| *t < 2.0 && *r < 5.0).count();
        let rte: Vec<f64> = v.iter().map(|e| e.0).collect();
        let rre: Vec<f64> = v.iter().map(|e| e.1).collect();
        println!(
            "{label:>13}: Acc {acc}/{} ({:.0} %), median RTE {:.2} m, median RRE {:.2} deg",
            v.len(),
            100.0 * acc as f64 / v.len().max(1) as f64,
            median(&rte),
            median(&rre)
        );
    }
    Ok(())
}
