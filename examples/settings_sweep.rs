//! Which pipeline settings suit a model? On synthetic streets that neither the trainer (`t..`
//! and `v..` streets of its seed), the benchmark (`b..`) nor the end-to-end test (`e2e`) uses:
//!
//! 1. variants of the matcher and PnP-RANSAC on the seeded benchmark pairs (`register_pair`) and
//!    on the whole frames (`register_frame`: LiDAR frame, nominal axis change, levelling); for
//!    the default, also the pairs without their perturbation (the cloud in the true camera frame:
//!    what a perfect levelling would hand the network);
//! 2. variants of the ground fit behind the levelling, on the frames, each levelling onto its
//!    own training plane fitted the trainer's way (`ground::camera_ground_plane`, median over
//!    the first TRAIN training frames), with the fit's median time.
//!
//! Prints Acc (RTE < 2 m and RRE < 5 deg) and the median errors of each variant.
//!
//! `cargo run --release --example settings_sweep -- [MODEL.onnx] [STREETS] [FRAMES] [SEED] [TRAIN]`
//! (defaults 6 streets of 4 frames, seed 31, 16 training frames; the training streets are the
//! trainer's default synthetic seed 1).

use std::time::Instant;

use nalgebra::{Point3, Vector3};
use vp2p_core::ground::{self, GroundOptions, GroundPlane};
use vp2p_core::io::Frame;
use vp2p_core::matcher::MatchOptions;
use vp2p_core::metrics::{median, pose_error, PoseError};
use vp2p_core::pairs::{make_pair, PairKey, PairMode, PairOptions};
use vp2p_core::pose::{PnpRansacOptions, PnpSolver};
use vp2p_core::settings::InferenceSettings;
use vp2p_core::{LidarAxes, Model, RegisterOptions, RegisterOutcome, Registrar};

/// A variant of the matcher and PnP-RANSAC.
struct Variant {
    name: &'static str,
    temperature: f32,
    score_threshold: Option<f32>,
    solver: PnpSolver,
    threshold_px: Option<f64>,
    lo: bool,
}

fn variants() -> Vec<Variant> {
    use PnpSolver::{P3p, Upright};
    let v = |name, solver, lo| Variant {
        name,
        temperature: 0.1,
        score_threshold: None,
        solver,
        threshold_px: None,
        lo,
    };
    vec![
        v("default", Upright, false),
        Variant { threshold_px: Some(0.75), ..v("upright 0.75 px", Upright, false) },
        Variant { threshold_px: Some(1.5), ..v("upright 1.5 px", Upright, false) },
        v("upright LO", Upright, true),
        v("P3P LO", P3p, true),
        Variant { temperature: 0.05, ..v("temperature 0.05", Upright, false) },
        Variant { score_threshold: Some(0.8), ..v("scores > 0.8", Upright, false) },
    ]
}

fn ground_variants() -> Vec<(&'static str, GroundOptions)> {
    let d = GroundOptions::default();
    vec![
        ("default", d.clone()),
        (
            "10 cm band, 300 iterations",
            GroundOptions { inlier_threshold_m: 0.1, iterations: 300, ..d.clone() },
        ),
        ("5 cm band", GroundOptions { inlier_threshold_m: 0.05, ..d.clone() }),
        ("2 cm band", GroundOptions { inlier_threshold_m: 0.02, ..d.clone() }),
    ]
}

fn registrar(model_path: &std::path::Path, var: &Variant) -> Result<Registrar, vp2p_core::Error> {
    let model = Model::load(model_path)?;
    let c = model.contract();
    let mut pnp = PnpRansacOptions {
        solver: var.solver,
        ..PnpRansacOptions::default()
            .with_threshold_px(var.threshold_px.unwrap_or(c.inference.pnp.threshold_px))
    };
    pnp.final_refinement = None;
    if !var.lo {
        pnp.ransac.local_optimization = false;
        pnp.lo_max_iterations = 0;
    }
    let base = c.inference.matcher.clone();
    let matching = MatchOptions {
        dual_softmax: Some(var.temperature),
        score_threshold: var.score_threshold.unwrap_or(base.score_threshold),
        ..base
    };
    let inference = Some(InferenceSettings { matcher: matching, ..c.inference.clone() });
    Ok(Registrar::new(model, RegisterOptions { pnp: Some(pnp), inference, ..Default::default() }))
}

fn street_frames(
    params: &vp2p_synth::SynthOptions,
    seed: u64,
    name: &str,
    count: usize,
) -> Vec<Frame> {
    let street = vp2p_synth::Street::new(&params.scene, seed, name, count);
    (0..count).map(|i| vp2p_synth::generate_core_frame(&street, params, i, 2)).collect()
}

fn transformed(t: &vp2p_core::Rigid3, pts: &[[f32; 3]]) -> Vec<[f32; 3]> {
    pts.iter()
        .map(|p| {
            let q = t * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

fn median_plane(planes: &[GroundPlane]) -> GroundPlane {
    let m = |k: usize| {
        median(
            &planes
                .iter()
                .map(|p| if k < 3 { p.normal[k] } else { p.offset_m })
                .collect::<Vec<_>>(),
        )
    };
    GroundPlane { normal: Vector3::new(m(0), m(1), m(2)).normalize().into(), offset_m: m(3) }
}

fn summary(errs: &[Option<PoseError>]) -> String {
    let rte: Vec<f64> = errs.iter().map(|e| e.map_or(f64::INFINITY, |e| e.rte_m)).collect();
    let rre: Vec<f64> = errs.iter().map(|e| e.map_or(f64::INFINITY, |e| e.rre_deg)).collect();
    let acc = errs.iter().filter(|e| e.is_some_and(|e| e.success())).count();
    format!("Acc {acc:3}/{} median {:5.2} m {:5.2} deg", errs.len(), median(&rte), median(&rre))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: u64| {
        args.get(i).map(|s| s.parse::<u64>()).transpose().map(|v| v.unwrap_or(default))
    };
    let model_path =
        std::path::PathBuf::from(args.first().map_or("models/vp2p-small.onnx", String::as_str));
    let (streets, per_street, seed, train_frames) =
        (arg(1, 6)? as usize, arg(2, 4)? as usize, arg(3, 31)?, arg(4, 16)? as usize);
    let params = vp2p_synth::SynthOptions::default();
    let frames: Vec<Frame> = (0..streets)
        .flat_map(|s| street_frames(&params, seed, &format!("tune{s:02}"), per_street))
        .collect();
    let train: Vec<Frame> = (0..train_frames.div_ceil(4))
        .flat_map(|s| street_frames(&params, 1, &format!("t{s:02}"), 4))
        .take(train_frames)
        .collect();

    let variants = variants();
    let registrars: Vec<Registrar> =
        variants.iter().map(|v| registrar(&model_path, v)).collect::<Result<_, _>>()?;
    let model = registrars[0].model();
    let pair_opts = model.contract().pair.clone();
    let still_opts = PairOptions { max_yaw_rad: 0.0, max_translation_m: 0.0, ..pair_opts.clone() };
    let grounds: Vec<(&str, GroundOptions, GroundPlane)> = ground_variants()
        .into_iter()
        .map(|(name, o)| {
            let target = median_plane(
                &train
                    .iter()
                    .filter_map(|f| {
                        ground::camera_ground_plane(&f.cloud.xyz, f.cam_from_lidar.as_ref()?, &o)
                    })
                    .collect::<Vec<_>>(),
            );
            (name, o, target)
        })
        .collect();
    let axes = LidarAxes::default().nominal_from_lidar();

    let (mut pair_errs, mut frame_errs) =
        (vec![Vec::new(); variants.len()], vec![Vec::new(); variants.len()]);
    let (mut still_errs, mut ground_errs, mut ground_ms) =
        (Vec::new(), vec![Vec::new(); grounds.len()], vec![Vec::new(); grounds.len()]);
    for (k, f) in frames.iter().enumerate() {
        let key = PairKey { seed: 0, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
        let pair = make_pair(f, &key, &pair_opts, PairMode::Eval)?;
        let still = make_pair(f, &key, &still_opts, PairMode::Eval)?;
        let truth = f.cam_from_lidar.ok_or("a synthetic frame has its extrinsic")?;
        for (j, r) in registrars.iter().enumerate() {
            pair_errs[j].push(
                r.register_pair(&pair)
                    .ok()
                    .and_then(RegisterOutcome::into_registration)
                    .map(|reg| pose_error(&reg.cam_from_lidar, &pair.cam_from_perturbed)),
            );
            frame_errs[j].push(
                r.register_frame(f)
                    .ok()
                    .and_then(RegisterOutcome::into_registration)
                    .map(|reg| pose_error(&reg.cam_from_lidar, &truth)),
            );
        }
        still_errs.push(
            registrars[0]
                .register_pair(&still)
                .ok()
                .and_then(RegisterOutcome::into_registration)
                .map(|reg| pose_error(&reg.cam_from_lidar, &still.cam_from_perturbed)),
        );
        // Each ground fit levels the cloud onto its own training plane; the network then runs
        // on the frame with that levelling as its axis change.
        let nominal = transformed(&axes, &f.cloud.xyz);
        let mut line = String::new();
        for (((name, o, target), errs), ms) in
            grounds.iter().zip(&mut ground_errs).zip(&mut ground_ms)
        {
            let t0 = Instant::now();
            let fit = ground::fit_ground_plane(&nominal, o);
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
            let e = fit.and_then(|fit| {
                let levelled_from_lidar = ground::levelling(&fit.plane, target) * axes;
                // What is left for the network: the true cam_from_levelled's tilt.
                let rest = truth * levelled_from_lidar.inverse();
                line += &format!(
                    " {name}: tilt left {:.2} deg;",
                    (rest.rotation * Vector3::y()).angle(&Vector3::y()).to_degrees()
                );
                let mut unlevelled = model.contract().inference.clone();
                unlevelled.ground.level = false;
                let o = RegisterOptions {
                    inference: Some(unlevelled),
                    lidar_axes: LidarAxes::Custom(levelled_from_lidar),
                    ..Default::default()
                };
                vp2p_core::register(model, &f.image, &f.intrinsics, &f.cloud, &o)
                    .ok()
                    .and_then(RegisterOutcome::into_registration)
                    .map(|reg| pose_error(&reg.cam_from_lidar, &truth))
            });
            errs.push(e);
        }
        eprintln!(
            "{}/{} ({} of {}): default pair {}, frame {};{line}",
            f.sequence,
            f.name,
            k + 1,
            frames.len(),
            summary(&pair_errs[0][k..]),
            summary(&frame_errs[0][k..])
        );
    }
    println!("{:>26} | {:^38} | {:^38}", "matcher and PnP", "pairs", "frames");
    for (j, var) in variants.iter().enumerate() {
        println!("{:>26} | {} | {}", var.name, summary(&pair_errs[j]), summary(&frame_errs[j]));
    }
    println!("{:>26} | {} |", "default, unperturbed pairs", summary(&still_errs));
    println!("{:>26} | {:^38} | fit (median)", "ground fit", "frames");
    for (((name, _, _), errs), ms) in grounds.iter().zip(&ground_errs).zip(&ground_ms) {
        println!("{name:>26} | {} | {:.1} ms", summary(errs), median(ms));
    }
    Ok(())
}
