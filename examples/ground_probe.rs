//! Probe: does levelling the cloud's ground plane to where the training pairs see it make
//! frames register like pairs? Synthetic frames (the e2e test's), registered through the nominal
//! axis change, and through the nominal change followed by a levelling that moves the fitted ground
//! plane onto the plane fitted in the true camera frame.
//!
//! `cargo run --release --example ground_probe -- [MODEL.onnx] [FRAMES]`

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use vp2p_core::geometry::Rigid3;
use vp2p_core::metrics::pose_error;
use vp2p_core::{LidarAxes, Model, RegisterOptions, Registrar};

/// RANSAC plane `n . p = d` (n unit, pointing down: +y) among points below the sensor with a
/// normal within 15 deg of y; least-squares refit on the inliers.
fn fit_ground(points: &[[f32; 3]]) -> Option<(Vector3<f64>, f64)> {
    let cand: Vec<Vector3<f64>> = points
        .iter()
        .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .filter(|p| p.y > 0.5 && (p.x * p.x + p.z * p.z).sqrt() < 40.0)
        .collect();
    if cand.len() < 50 {
        return None;
    }
    let mut state = 12345u64;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 33) as usize
    };
    let (mut best, mut best_n, mut best_d) = (0usize, Vector3::y(), 0.0);
    for _ in 0..300 {
        let (a, b, c) = (cand[next() % cand.len()], cand[next() % cand.len()], cand[next() % cand.len()]);
        let Some(mut n) = (b - a).cross(&(c - a)).try_normalize(1e-9) else { continue };
        if n.y < 0.0 {
            n = -n;
        }
        if n.y < 15f64.to_radians().cos() {
            continue;
        }
        let d = n.dot(&a);
        let count = cand.iter().filter(|p| (n.dot(p) - d).abs() < 0.1).count();
        if count > best {
            (best, best_n, best_d) = (count, n, d);
        }
    }
    // Least squares on the inliers: the smallest eigenvector of their covariance.
    let inl: Vec<Vector3<f64>> = cand.iter().copied().filter(|p| (best_n.dot(p) - best_d).abs() < 0.1).collect();
    let mean = inl.iter().sum::<Vector3<f64>>() / inl.len() as f64;
    let cov = inl.iter().fold(nalgebra::Matrix3::zeros(), |m, p| m + (p - mean) * (p - mean).transpose());
    let eig = cov.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let mut n: Vector3<f64> = eig.eigenvectors.column(k).into();
    if n.y < 0.0 {
        n = -n;
    }
    Some((n, n.dot(&mean)))
}

/// The transform moving plane (ns, ds) onto (nt, dt): minimal rotation, then a shift along nt.
fn levelling(ns: &Vector3<f64>, ds: f64, nt: &Vector3<f64>, dt: f64) -> Rigid3 {
    let rot = UnitQuaternion::rotation_between(ns, nt).unwrap_or_else(UnitQuaternion::identity);
    Rigid3::from_parts(Translation3::from(nt * (dt - ds)), rot)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let model_path = std::path::PathBuf::from(args.first().map_or("models/vp2p-small.onnx", String::as_str));
    let count: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(4);
    let params = vp2p_synth::SynthParams::default();
    let mut tally = [0usize; 3];
    let mut total = 0;
    for (street_seed, name) in [(11u64, "e2e"), (12, "e2e"), (13, "e2e"), (1, "b00"), (1, "b01"), (1, "b02")] {
        let street = vp2p_synth::Street::new(&params.scene, street_seed, name, count);
        for i in 0..count {
            let mut data = vp2p_synth::generate_frame(&street, &params, i);
            let (cam, rendered) = data.images.swap_remove(0);
            let k = params.rig.intrinsics(cam);
            let truth = params.rig.cam_from_velo(cam);
            let cloud = std::mem::take(&mut data.cloud);
            let nominal = LidarAxes::ForwardLeftUp.nominal_from_lidar();
            let to = |t: &Rigid3| -> Vec<[f32; 3]> {
                cloud
                    .xyz
                    .iter()
                    .map(|p| {
                        let q = t * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                        [q.x as f32, q.y as f32, q.z as f32]
                    })
                    .collect()
            };
            let (Some((ns, ds)), Some((nt, dt))) = (fit_ground(&to(&nominal)), fit_ground(&to(&truth))) else {
                println!("{name}/{i}: no ground");
                continue;
            };
            let lev = levelling(&ns, ds, &nt, dt);
            let mut line = format!("{name}/{i}: ground tilt {:.2} deg, height {:.2} m;", ns.angle(&nt).to_degrees(), dt - ds);
            let base = vp2p_core::pose::PnpRansacOptions { solver: vp2p_core::pose::MinimalSolver::UprightP2p, ..Default::default() };
            let mut no_lo_refined = base.clone();
            no_lo_refined.ransac.local_optimization = false;
            let mut no_lo = no_lo_refined.clone();
            no_lo.final_refinement = None;
            let _ = lev;
            for (label, pnp) in [("no LO", Some(no_lo)), ("no LO + refined", Some(no_lo_refined)), ("LO4 + refined", Some(base))] {
                let r = Registrar::new(Model::load(&model_path)?, RegisterOptions { pnp, ..Default::default() });
                match r.register(&rendered.image, &k, &cloud) {
                    Ok(reg) => {
                        let e = pose_error(&reg.cam_from_lidar, &truth);
                        line += &format!(" {label} {:.2} m {:.2} deg{} |", e.rte_m, e.rre_deg, if e.success() { " ok" } else { "" });
                        if e.success() {
                            tally[["no LO", "no LO + refined", "LO4 + refined"].iter().position(|l| *l == label).unwrap()] += 1;
                        }
                    }
                    Err(e) => line += &format!(" {label} {e} |"),
                }
            }
            println!("{line}");
            total += 1;
        }
    }
    println!("successes of {total}: no LO {}, no LO + refined {}, LO4 + refined {}", tally[0], tally[1], tally[2]);
    Ok(())
}
