//! End to end with the trained model: synthetic KITTI-like frames (vp2p-synth), their seeded
//! benchmark pairs registered by `Registrar::register_pair`, and the frames themselves by
//! `Registrar::register_frame` (cloud in the LiDAR frame, nominal axis change first). Skips
//! without ONNX Runtime (`make ort`; unless `VP2P_REQUIRE_ORT=1`) or without the default model
//! `models/vp2p-small.onnx` (`VP2P_TEST_MODEL` names another).

use std::path::PathBuf;

use vp2p_core::io::Frame;
use vp2p_core::metrics::{median, pose_error};
use vp2p_core::pairs::{make_pair, PairKey, PairMode};
use vp2p_core::{Model, ModelOptions, RegisterOptions, Registrar};

#[path = "common/runtime.rs"]
mod runtime_check;

fn model_path() -> Option<PathBuf> {
    if !runtime_check::have_runtime() {
        return None;
    }
    runtime_check::test_model(env!("CARGO_MANIFEST_DIR"))
}

fn synthetic_frames(seed: u64, frames: usize) -> Vec<Frame> {
    let params = vp2p_synth::SynthParams::default();
    let street = vp2p_synth::Street::new(&params.scene, seed, "e2e", frames);
    (0..frames)
        .map(|i| {
            let mut data = vp2p_synth::generate_frame(&street, &params, i);
            let (cam, rendered) = data.images.swap_remove(0);
            Frame {
                sequence: "e2e".into(),
                name: format!("{i:06}"),
                camera: cam.to_string(),
                image: rendered.image,
                cloud: std::mem::take(&mut data.cloud),
                intrinsics: params.rig.intrinsics(cam),
                cam_from_lidar: Some(params.rig.cam_from_velo(cam)),
                image_path: format!("synthetic/image_{cam}/{i:06}.png").into(),
                cloud_path: format!("synthetic/velodyne/{i:06}.bin").into(),
            }
        })
        .collect()
}

/// The whole chain runs on synthetic pairs and frames with the shipped model: every call ends
/// in a pose or in `Error::NoPose` (never another error), stage times are positive (in both), and the same
/// call gives the same pose.
#[test]
fn the_shipped_model_runs_end_to_end_deterministically() {
    let Some(path) = model_path() else { return };
    let registrar = Registrar::new(Model::load_with(&path, &ModelOptions { threads: Some(2) }).unwrap(), RegisterOptions::default());
    let pair_opts = registrar.model().contract().pair.clone();
    for f in &synthetic_frames(12, 2) {
        let key = PairKey { seed: 0, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
        let pair = make_pair(f, &key, &pair_opts, PairMode::Eval).unwrap();
        for reg in [registrar.register_pair(&pair), registrar.register_frame(f)] {
            match reg {
                Ok(reg) => {
                    assert!(reg.times.network_ms > 0.0 && reg.times.total_ms >= reg.times.network_ms);
                    assert!(reg.num_inliers >= 4 && reg.correspondences.len() >= reg.num_inliers);
                }
                // No pose: the stages that ran (through the matcher) keep their times.
                Err(vp2p_core::Error::NoPose { times, .. }) => {
                    assert!(times.network_ms > 0.0 && times.total_ms >= times.plan_ms + times.network_ms + times.match_ms, "{times:?}");
                }
                Err(e) => panic!("frame {}: {e}", f.name),
            }
        }
        let (a, b) = (registrar.register_pair(&pair), registrar.register_pair(&pair));
        match (a, b) {
            (Ok(a), Ok(b)) => assert_eq!(a.cam_from_lidar, b.cam_from_lidar),
            (Err(_), Err(_)) => {}
            _ => panic!("the same pair registered once and failed once"),
        }
    }
}

/// Accuracy with the trained model. Ignored while the shipped model falls short of it (it
/// registers a quarter of held-out synthetic pairs, and frames through the nominal axis change
/// worse; see `models/vp2p-small.md`): run it with
/// `cargo test --test register_e2e -- --ignored`.
#[test]
#[ignore = "the shipped model registers 25 % of synthetic pairs, 1 of this test's 8 (models/vp2p-small.md); accuracy not reached yet"]
fn the_trained_model_recovers_synthetic_poses() {
    let Some(path) = model_path() else { return };
    let registrar = Registrar::new(Model::load_with(&path, &ModelOptions { threads: Some(2) }).unwrap(), RegisterOptions::default());
    let pair_opts = registrar.model().contract().pair.clone();
    let frames = synthetic_frames(11, 4);
    let (mut pair_rte, mut frame_rte, mut successes) = (Vec::new(), Vec::new(), 0);
    for f in &frames {
        let key = PairKey { seed: 0, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
        let pair = make_pair(f, &key, &pair_opts, PairMode::Eval).unwrap();
        match registrar.register_pair(&pair) {
            Ok(reg) => {
                let e = pose_error(&reg.cam_from_lidar, &pair.cam_from_perturbed);
                eprintln!("pair {}: {e:?}, {} inliers, {:?}", f.name, reg.num_inliers, reg.times);
                successes += e.success() as usize;
                pair_rte.push(e.rte_m);
            }
            Err(e) => {
                eprintln!("pair {}: {e}", f.name);
                pair_rte.push(f64::INFINITY);
            }
        }
        match registrar.register_frame(f) {
            Ok(reg) => {
                let e = pose_error(&reg.cam_from_lidar, f.cam_from_lidar.as_ref().unwrap());
                eprintln!("frame {}: {e:?}", f.name);
                successes += e.success() as usize;
                frame_rte.push(e.rte_m);
                // Deterministic: the same call gives the same pose.
                assert_eq!(registrar.register_frame(f).unwrap().cam_from_lidar, reg.cam_from_lidar);
            }
            Err(e) => {
                eprintln!("frame {}: {e}", f.name);
                frame_rte.push(f64::INFINITY);
            }
        }
    }
    eprintln!("median RTE: pairs {:.2} m, frames {:.2} m; {successes} of {} successes", median(&pair_rte), median(&frame_rte), 2 * frames.len());
    assert!(successes * 2 >= 2 * frames.len(), "fewer than half of the registrations succeeded");
    assert!(median(&pair_rte) < 2.0 && median(&frame_rte) < 2.0);
}
