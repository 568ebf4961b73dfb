//! How good are a model's correspondences, and what does PnP make of them? On held-out
//! synthetic pairs (the benchmark's `b..` streets), per pair: the share of correspondences within
//! 1, 2 and 4 grid pixels of their true projection, the pose error of the default pipeline, of
//! variants of its matcher and PnP-RANSAC, of PnP on the matches deduplicated by point, and of PnP on the true inliers only (what a perfect RANSAC
//! could reach with these matches). Prints one line per pair and the medians.
//!
//! `cargo run --release --example match_quality -- [MODEL.onnx] [STREETS] [FRAMES]`

use nalgebra::{Point2, Point3};
use vp2p_core::io::Frame;
use vp2p_core::matcher::MatchOptions;
use vp2p_core::metrics::{median, pose_error, PoseError};
use vp2p_core::pairs::{make_pair, PairKey, PairMode};
use vp2p_core::pose::{self, PnpProblem, PnpRansacOptions, PnpSolver};
use vp2p_core::settings::InferenceSettings;
use vp2p_core::{Model, RegisterOptions, RegisterOutcome, Registrar};

fn frames(street: &str, count: usize) -> Vec<Frame> {
    let params = vp2p_synth::SynthOptions::default();
    let s = vp2p_synth::Street::new(&params.scene, 1, street, count);
    (0..count).map(|i| vp2p_synth::generate_core_frame(&s, &params, i, 2)).collect()
}

/// PnP-RANSAC (with the final refinement) on the correspondences `keep` of `reg`.
fn solve(
    reg: &vp2p_core::Registration,
    keep: &[usize],
    threshold: f64,
    solver: PnpSolver,
) -> Result<Option<vp2p_core::geometry::Rigid3>, vp2p_core::Error> {
    if keep.len() < 6 {
        return Ok(None);
    }
    let c = &reg.correspondences;
    let px = keep
        .iter()
        .map(|&i| Point2::new(c[i].grid_pixel[0] as f64, c[i].grid_pixel[1] as f64))
        .collect();
    let w = keep
        .iter()
        .map(|&i| Point3::new(c[i].point[0] as f64, c[i].point[1] as f64, c[i].point[2] as f64))
        .collect();
    let problem = PnpProblem::new(reg.grid_intrinsics, px, w)?;
    Ok(pose::estimate_pose(
        &problem,
        &PnpRansacOptions { solver, ..PnpRansacOptions::default().with_threshold_px(threshold) },
    )?
    .pose
    .map(|p| p.cam_from_world))
}

fn show(e: &Option<PoseError>) -> String {
    match e {
        Some(e) => format!(
            "{:6.2} m {:6.2} deg{}",
            e.rte_m,
            e.rre_deg,
            if e.success() { " ok" } else { "   " }
        ),
        None => "     no pose          ".into(),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let model_path =
        std::path::PathBuf::from(args.first().map_or("models/vp2p-small.onnx", String::as_str));
    let streets: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(4);
    let per_street: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(4);
    let model = Model::load(&model_path)?;
    let pair_opts = model.contract().pair.clone();
    let threshold = model.contract().inference.pnp.threshold_px;
    // The pipeline's default, then variants of its matcher and PnP-RANSAC (name, matcher
    // temperature (None: plain arg-max), solver, threshold, local optimisation).
    let mut variants: Vec<(String, Registrar)> =
        vec![("default".into(), Registrar::new(model, RegisterOptions::default()))];
    let base = variants[0].1.model().contract().inference.clone();
    for (name, dual, solver, t, lo) in [
        ("published matcher, P3P LO 1 px", None, PnpSolver::P3p, 1.0, true),
        ("dual softmax, P3P LO 1 px", Some(0.1), PnpSolver::P3p, 1.0, true),
        ("dual softmax, upright LO 1 px", Some(0.1), PnpSolver::Upright, 1.0, true),
        ("dual softmax, upright 1.5 px", Some(0.1), PnpSolver::Upright, 1.5, false),
        ("dual 0.07, upright 1 px", Some(0.07), PnpSolver::Upright, 1.0, false),
    ] {
        let mut pnp =
            PnpRansacOptions { solver, ..PnpRansacOptions::default().with_threshold_px(t) };
        pnp.final_refinement = None;
        if !lo {
            pnp.ransac.local_optimization = false;
            pnp.lo_max_iterations = 0;
        }
        let inference = Some(InferenceSettings {
            matcher: MatchOptions { dual_softmax: dual, ..base.matcher.clone() },
            ..base.clone()
        });
        variants.push((
            name.to_string(),
            Registrar::new(
                Model::load(&model_path)?,
                RegisterOptions { pnp: Some(pnp), inference, ..Default::default() },
            ),
        ));
    }
    let mut rows: Vec<[f64; 3]> = Vec::new();
    let mut errs: Vec<Vec<Option<PoseError>>> = vec![Vec::new(); variants.len() + 2];
    for s in 0..streets {
        for f in frames(&format!("b{s:02}"), per_street) {
            let key = PairKey { seed: 0, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
            let pair = make_pair(&f, &key, &pair_opts, PairMode::Eval)?;
            let truth = pair.cam_from_perturbed;
            let Some(reg) = variants[0]
                .1
                .register_pair(&pair)
                .ok()
                .and_then(RegisterOutcome::into_registration)
            else {
                println!("{}/{}: no pose", f.sequence, f.name);
                continue;
            };
            let k = &reg.grid_intrinsics;
            let reproj: Vec<f64> = reg
                .correspondences
                .iter()
                .map(|c| {
                    let p = truth
                        * Point3::new(c.point[0] as f64, c.point[1] as f64, c.point[2] as f64);
                    match k.project(&p) {
                        Some(uv) => ((uv.x - c.grid_pixel[0] as f64).powi(2)
                            + (uv.y - c.grid_pixel[1] as f64).powi(2))
                        .sqrt(),
                        None => f64::INFINITY,
                    }
                })
                .collect();
            let n = reproj.len() as f64;
            let distinct_of = |sel: &dyn Fn(usize) -> bool| {
                let mut v: Vec<u32> = (0..reproj.len())
                    .filter(|&i| sel(i))
                    .map(|i| reg.correspondences[i].point_index)
                    .collect();
                v.sort_unstable();
                v.dedup();
                v.len()
            };
            eprintln!(
                "distinct inlier points: found {} of {}, truth {} of {}",
                distinct_of(&|i| reg.inliers[i]),
                reg.num_inliers,
                distinct_of(&|i| reproj[i] <= 1.0),
                reproj.iter().filter(|&&r| r <= 1.0).count()
            );
            let distinct = distinct_of(&|_| true);
            let share = |t: f64| reproj.iter().filter(|&&r| r <= t).count() as f64 / n;
            let row = [share(1.0), share(2.0), share(4.0)];
            let mut e: Vec<Option<PoseError>> = vec![Some(pose_error(&reg.cam_from_lidar, &truth))];
            let mut found_inliers = Vec::new();
            for (_, r) in &variants[1..] {
                let reg = r.register_pair(&pair).ok().and_then(RegisterOutcome::into_registration);
                found_inliers.push(reg.as_ref().map_or(0, |r| r.num_inliers));
                e.push(reg.map(|r| pose_error(&r.cam_from_lidar, &truth)));
            }
            // PnP on the matches deduplicated by point (the most similar pixel of each point).
            let mut best: std::collections::HashMap<u32, usize> = std::collections::HashMap::new();
            for (i, c) in reg.correspondences.iter().enumerate() {
                let e = best.entry(c.point_index).or_insert(i);
                if reg.correspondences[*e].similarity < c.similarity {
                    *e = i;
                }
            }
            let mut keep: Vec<usize> = best.into_values().collect();
            keep.sort_unstable();
            e.push(
                solve(&reg, &keep, threshold, PnpSolver::Upright)?.map(|p| pose_error(&p, &truth)),
            );
            // PnP on the true inliers only.
            let good: Vec<usize> =
                (0..reproj.len()).filter(|&i| reproj[i] <= threshold.max(1.0)).collect();
            e.push(solve(&reg, &good, threshold, PnpSolver::P3p)?.map(|p| pose_error(&p, &truth)));
            println!(
                "{}/{}: {:5} matches ({} points), {:4} inliers (others {:?}); true <=1/2/4 px {:4.1} {:4.1} {:4.1} %; {}",
                f.sequence,
                f.name,
                reproj.len(),
                distinct,
                reg.num_inliers,
                found_inliers,
                100.0 * row[0],
                100.0 * row[1],
                100.0 * row[2],
                e.iter().map(show).collect::<Vec<_>>().join(" | ")
            );
            rows.push(row);
            for (v, e) in errs.iter_mut().zip(e) {
                v.push(e);
            }
        }
    }
    let col = |j: usize| median(&rows.iter().map(|r| 100.0 * r[j]).collect::<Vec<_>>());
    println!("median share within 1/2/4 px: {:.1} {:.1} {:.1} %", col(0), col(1), col(2));
    let names: Vec<String> = variants
        .iter()
        .map(|(n, _)| n.clone())
        .chain(["dedup upright".to_string(), "true inliers".to_string()])
        .collect();
    for (name, v) in names.iter().zip(&errs) {
        let rte: Vec<f64> = v.iter().map(|e| e.map_or(f64::INFINITY, |e| e.rte_m)).collect();
        let rre: Vec<f64> = v.iter().map(|e| e.map_or(f64::INFINITY, |e| e.rre_deg)).collect();
        let acc = v.iter().filter(|e| e.is_some_and(|e| e.success())).count();
        println!(
            "{name:>12}: Acc {acc}/{}, median RTE {:.2} m, RRE {:.2} deg",
            v.len(),
            median(&rte),
            median(&rre)
        );
    }
    Ok(())
}
