//! End to end with the trained model: synthetic KITTI-like frames (vp2p-synth), their seeded
//! benchmark pairs registered by `Registrar::register_pair`, and the frames themselves by
//! `Registrar::register_frame` (cloud in the LiDAR frame, nominal axis change first). Skips
//! without ONNX Runtime (`make ort`; unless `VP2P_REQUIRE_ORT=1`) or without the default model
//! `models/vp2p-small.onnx` (`VP2P_TEST_MODEL` names another).

use std::path::PathBuf;

use vp2p_core::io::Frame;
use vp2p_core::metrics::{median, pose_error};
use vp2p_core::pairs::{make_pair, PairKey, PairMode};
use vp2p_core::{Model, ModelOptions, RegisterOptions, RegisterOutcome, Registrar};

#[path = "common/runtime.rs"]
mod runtime_check;

fn model_path() -> Option<PathBuf> {
    if !runtime_check::have_runtime() {
        return None;
    }
    runtime_check::test_model(env!("CARGO_MANIFEST_DIR"))
}

fn synthetic_frames(seed: u64, frames: usize) -> Vec<Frame> {
    let params = vp2p_synth::SynthOptions::default();
    let street = vp2p_synth::Street::new(&params.scene, seed, "e2e", frames);
    (0..frames).map(|i| vp2p_synth::generate_core_frame(&street, &params, i, 2)).collect()
}

/// The whole chain runs on synthetic pairs and frames with the shipped model: every call ends
/// in a pose or in `RegisterOutcome::NoPose` (never an error), stage times are positive (in
/// both), and the same call gives the same pose.
#[test]
fn the_shipped_model_runs_end_to_end_deterministically() {
    let Some(path) = model_path() else { return };
    let registrar = Registrar::new(
        Model::load_with(&path, &ModelOptions { threads: Some(2) }).unwrap(),
        RegisterOptions::default(),
    );
    let pair_opts = registrar.model().contract().pair.clone();
    for f in &synthetic_frames(12, 2) {
        let key = PairKey { seed: 0, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
        let pair = make_pair(f, &key, &pair_opts, PairMode::Eval).unwrap();
        for outcome in [registrar.register_pair(&pair), registrar.register_frame(f)] {
            let outcome = outcome.unwrap_or_else(|e| panic!("frame {}: {e}", f.name));
            let times = *outcome.times();
            match outcome {
                RegisterOutcome::Registered(reg) => {
                    assert!(times.network_ms > 0.0 && times.total_ms >= times.network_ms);
                    assert!(reg.num_inliers >= 4 && reg.correspondences.len() >= reg.num_inliers);
                }
                // No pose: the stages that ran (through the matcher) keep their times.
                RegisterOutcome::NoPose { reason, times } => {
                    assert!(
                        times.network_ms > 0.0
                            && times.total_ms >= times.plan_ms + times.network_ms + times.match_ms,
                        "{reason}: {times:?}"
                    );
                }
            }
        }
        let (a, b) =
            (registrar.register_pair(&pair).unwrap(), registrar.register_pair(&pair).unwrap());
        match (a.registration(), b.registration()) {
            (Some(a), Some(b)) => assert_eq!(a.cam_from_lidar, b.cam_from_lidar),
            (None, None) => assert_eq!(a.no_pose(), b.no_pose()),
            _ => panic!("the same pair registered once and failed once"),
        }
    }
}

/// Accuracy with the trained model, on 12 synthetic frames of 3 streets never used in training:
/// their seeded benchmark pairs (`register_pair`) and the frames as a user gives them
/// (`register_frame`: the cloud in the LiDAR frame, nominal axis change and ground levelling onto
/// the synthetic rig's ground, `vp2p_synth::rig_ground_plane`).
/// The bar: half of the pairs and half of the frames within 2 m and 5 deg, and the frames'
/// median RTE under 2 m, and none of the right registrations flagged low support (the shipped
/// model's figures: `models/vp2p-small.md`; with `--nocapture` the test prints each error).
#[test]
fn the_trained_model_recovers_synthetic_poses() {
    let Some(path) = model_path() else { return };
    // Synthetic frames level onto the synthetic rig's ground (the model records KITTI's).
    let opts = RegisterOptions {
        ground_target: vp2p_synth::rig_ground_plane(&vp2p_synth::SynthOptions::default()),
        ..Default::default()
    };
    assert!(opts.ground_target.is_some());
    let registrar =
        Registrar::new(Model::load_with(&path, &ModelOptions { threads: Some(2) }).unwrap(), opts);
    let pair_opts = registrar.model().contract().pair.clone();
    let frames: Vec<Frame> = (11..14).flat_map(|seed| synthetic_frames(seed, 4)).collect();
    let (mut pair_ok, mut frame_ok, mut frame_rte, mut pair_rte) = (0, 0, Vec::new(), Vec::new());
    // Right registrations of scenes the model knows are not flagged low support (vp2p_core::support).
    let mut right_but_low = 0;
    for (k, f) in frames.iter().enumerate() {
        let key = PairKey { seed: 0, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
        let pair = make_pair(f, &key, &pair_opts, PairMode::Eval).unwrap();
        match registrar.register_pair(&pair).unwrap() {
            RegisterOutcome::Registered(reg) => {
                let e = pose_error(&reg.cam_from_lidar, &pair.cam_from_perturbed);
                eprintln!(
                    "pair {k}: {:.2} m {:.2} deg, {} inliers ({:.1} %)",
                    e.rte_m,
                    e.rre_deg,
                    reg.num_inliers,
                    100.0 * reg.support()
                );
                pair_ok += e.success() as usize;
                right_but_low += (e.success() && reg.low_support()) as usize;
                pair_rte.push(e.rte_m);
            }
            RegisterOutcome::NoPose { reason, .. } => {
                eprintln!("pair {k}: no pose: {reason}");
                pair_rte.push(f64::INFINITY);
            }
        }
        match registrar.register_frame(f).unwrap() {
            RegisterOutcome::Registered(reg) => {
                let e = pose_error(&reg.cam_from_lidar, f.cam_from_lidar.as_ref().unwrap());
                eprintln!(
                    "frame {k}: {:.2} m {:.2} deg, ground {:?}",
                    e.rte_m,
                    e.rre_deg,
                    reg.ground.map(|g| (g.tilt_deg(), g.height_change_m()))
                );
                assert!(reg.ground.is_some(), "the synthetic street has a ground to level");
                frame_ok += e.success() as usize;
                right_but_low += (e.success() && reg.low_support()) as usize;
                frame_rte.push(e.rte_m);
                // Deterministic: the same call gives the same pose.
                assert_eq!(
                    registrar.register_frame(f).unwrap().registration().map(|r| r.cam_from_lidar),
                    Some(reg.cam_from_lidar)
                );
            }
            RegisterOutcome::NoPose { reason, .. } => {
                eprintln!("frame {k}: no pose: {reason}");
                frame_rte.push(f64::INFINITY);
            }
        }
    }
    let n = frames.len();
    eprintln!("pairs {pair_ok} of {n} (median RTE {:.2} m), frames {frame_ok} of {n} (median RTE {:.2} m)", median(&pair_rte), median(&frame_rte));
    assert!(pair_ok * 2 >= n, "fewer than half of the pairs registered");
    assert!(frame_ok * 2 >= n, "fewer than half of the frames registered");
    assert!(median(&frame_rte) < 2.0);
    assert_eq!(
        right_but_low, 0,
        "right registrations of held-out synthetic streets flagged low support"
    );
}

/// A camera of twice KITTI's focal length at twice its resolution (the same view): the model
/// records its training camera's focal length, so the pair protocol scales these images by a
/// quarter instead of a half and the network sees objects at their trained sizes. Without that
/// (the model's `focal_px` cleared) the halved image is a 2x zoom and the poses are wrong.
#[test]
fn a_camera_of_twice_the_focal_length_registers_as_kittis_does() {
    let Some(path) = model_path() else { return };
    let registrar = Registrar::new(
        Model::load_with(&path, &ModelOptions { threads: Some(2) }).unwrap(),
        RegisterOptions::default(),
    );
    let with = registrar.model().contract().pair.clone();
    assert!(with.focal_px > 0.0, "the shipped model records its training focal length");
    let without = vp2p_core::pairs::PairOptions { focal_px: 0.0, ..with.clone() };
    let mut params = vp2p_synth::SynthOptions::default();
    params.rig = params.rig.with_focal_scale(2.0);
    let frames: Vec<Frame> = (11..13)
        .flat_map(|seed| {
            let street = vp2p_synth::Street::new(&params.scene, seed, "e2e", 3);
            (0..3)
                .map(|i| vp2p_synth::generate_core_frame(&street, &params, i, 2))
                .collect::<Vec<_>>()
        })
        .collect();
    let successes = |opts: &vp2p_core::pairs::PairOptions| {
        frames
            .iter()
            .filter(|f| {
                let key =
                    PairKey { seed: 0, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
                let pair = make_pair(f, &key, opts, PairMode::Eval).unwrap();
                match registrar.register_pair(&pair).unwrap() {
                    RegisterOutcome::Registered(reg) => {
                        pose_error(&reg.cam_from_lidar, &pair.cam_from_perturbed).success()
                    }
                    RegisterOutcome::NoPose { .. } => false,
                }
            })
            .count()
    };
    let (ok_with, ok_without) = (successes(&with), successes(&without));
    eprintln!("twice the focal length: {ok_with} of 6 with focal scaling, {ok_without} without");
    assert!(ok_with >= 4 && ok_without <= 1, "{ok_with} with, {ok_without} without");
}
