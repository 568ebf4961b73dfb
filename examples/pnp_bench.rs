//! The Rust half of `make bench-pnp`: generates the PnP benchmark scenarios, writes them for the
//! Python half (`benches/pnp_compare.py`, OpenCV and PoseLib), and runs vp2p's solvers on the
//! very same correspondences, one thread, timing each problem.
//!
//! ```text
//! cargo run --release --example pnp_bench -- [--out target/bench/pnp] [--problems 300] [--seed 1] [--only NAME]
//! ```
//! Writes into `--out`:
//! - `scenarios.json`: per scenario its name, size, intrinsics, threshold, data file and the
//!   ground-truth `cam_from_world` of every problem (3x4 row-major);
//! - `<scenario>.bin`: per problem and correspondence `u, v, X, Y, Z` as little-endian f64;
//! - `vp2p.json`: per scenario and method (`vp2p`: the default P3P LO-RANSAC + refinement,
//!   `vp2p_epnp`: the published EPnP preset) the estimated poses (`null` when none) and the
//!   milliseconds per problem.

use std::fs;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use nalgebra::{Point2, Point3, Translation3, UnitQuaternion, Vector3};
use serde_json::json;
use vp2p_core::geometry::{rigid_to_3x4, Intrinsics, Rigid3};
use vp2p_core::pose::{estimate_pose, PnpProblem, PnpRansacOptions, RansacOptions};
use vp2p_core::rng::Rng;

/// One benchmark scenario.
struct Scenario {
    name: String,
    k: Intrinsics,
    n_points: usize,
    outlier_ratio: f64,
    noise_px: f64,
    depth_m: (f64, f64),
    threshold_px: f64,
    /// Rotation about the camera y axis only with x/z translation (the pair protocol's
    /// mis-registration), or a generic random pose.
    protocol_pose: bool,
}

fn scenarios() -> Vec<Scenario> {
    // KITTI P2 at half resolution, cropped 512x160 around the centre, then the 1/4 feature grid.
    let (fx, cx, cy) = (721.5377, 609.5593, 172.854);
    let grid = Intrinsics::new(
        fx / 2.0 / 4.0,
        fx / 2.0 / 4.0,
        (cx / 2.0 - 54.0) / 4.0,
        (cy / 2.0 - 14.0) / 4.0,
        128,
        40,
    )
    .unwrap();
    let mut v: Vec<Scenario> = [0.3, 0.5, 0.7, 0.9]
        .iter()
        .map(|&r| Scenario {
            name: format!("grid2800_out{}", (r * 100.0) as u32),
            k: grid,
            n_points: 2800,
            outlier_ratio: r,
            noise_px: 0.3,
            depth_m: (2.0, 80.0),
            threshold_px: 1.0,
            protocol_pose: true,
        })
        .collect();
    v.push(Scenario {
        name: "generic200_out20".into(),
        k: Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap(),
        n_points: 200,
        outlier_ratio: 0.2,
        noise_px: 1.0,
        depth_m: (2.0, 30.0),
        threshold_px: 4.0,
        protocol_pose: false,
    });
    v
}

fn random_pose(rng: &mut Rng, protocol: bool) -> Rigid3 {
    if protocol {
        let yaw = rng.uniform_in(-std::f64::consts::PI, std::f64::consts::PI);
        let t = Vector3::new(rng.uniform_in(-10.0, 10.0), 0.0, rng.uniform_in(-10.0, 10.0));
        Rigid3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw),
        )
    } else {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
        let q = UnitQuaternion::from_scaled_axis(
            axis * rng.uniform_in(-std::f64::consts::PI, std::f64::consts::PI),
        );
        Rigid3::from_parts(
            Translation3::new(
                rng.uniform_in(-5.0, 5.0),
                rng.uniform_in(-5.0, 5.0),
                rng.uniform_in(-5.0, 5.0),
            ),
            q,
        )
    }
}

/// One problem: inliers are grid pixels back-projected to a uniform depth, observed with
/// Gaussian pixel noise; outliers pair a point with an unrelated uniform pixel. Shuffled.
fn problem(rng: &mut Rng, s: &Scenario) -> (Rigid3, Vec<Point2<f64>>, Vec<Point3<f64>>) {
    let gt = random_pose(rng, s.protocol_pose);
    let world_from_cam = gt.inverse();
    let (w, h) = (s.k.width() as f64, s.k.height() as f64);
    let n_out = (s.n_points as f64 * s.outlier_ratio).round() as usize;
    let mut items = Vec::with_capacity(s.n_points);
    for i in 0..s.n_points {
        let uv = Point2::new(rng.uniform_in(0.0, w), rng.uniform_in(0.0, h));
        let depth = rng.uniform_in(s.depth_m.0, s.depth_m.1);
        let p_world = world_from_cam * Point3::from(s.k.unproject(&uv) * depth);
        let obs = if i < n_out {
            Point2::new(rng.uniform_in(0.0, w), rng.uniform_in(0.0, h))
        } else {
            Point2::new(uv.x + s.noise_px * rng.normal(), uv.y + s.noise_px * rng.normal())
        };
        items.push((obs, p_world));
    }
    rng.shuffle(&mut items);
    let (pix, pts) = items.into_iter().unzip();
    (gt, pix, pts)
}

fn rows(t: &Rigid3) -> Vec<f64> {
    let m = rigid_to_3x4(t);
    (0..3).flat_map(|r| (0..4).map(move |c| m[(r, c)])).collect()
}

fn main() {
    let mut out = PathBuf::from("target/bench/pnp");
    let mut n_problems = 300usize;
    let mut seed = 1u64;
    let mut only: Option<String> = None;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let val = args.get(i + 1).cloned().unwrap_or_default();
        match args[i].as_str() {
            "--out" => out = PathBuf::from(val),
            "--problems" => n_problems = val.parse().expect("--problems N"),
            "--seed" => seed = val.parse().expect("--seed N"),
            "--only" => only = Some(val),
            other => panic!("unknown argument {other}"),
        }
        i += 2;
    }
    fs::create_dir_all(&out).expect("create output folder");

    let mut meta = Vec::new();
    let mut results = serde_json::Map::new();
    for s in scenarios()
        .into_iter()
        .filter(|s| only.as_ref().is_none_or(|o| s.name.contains(o.as_str())))
    {
        let mut rng = Rng::from_parts(&[&seed.to_le_bytes(), s.name.as_bytes()]);
        let mut problems = Vec::with_capacity(n_problems);
        let mut bytes = Vec::with_capacity(n_problems * s.n_points * 40);
        for _ in 0..n_problems {
            let (gt, pix, pts) = problem(&mut rng, &s);
            for (uv, p) in pix.iter().zip(&pts) {
                for v in [uv.x, uv.y, p.x, p.y, p.z] {
                    bytes.extend_from_slice(&v.to_le_bytes());
                }
            }
            problems.push((gt, pix, pts));
        }
        let file = format!("{}.bin", s.name);
        fs::File::create(out.join(&file))
            .and_then(|mut f| f.write_all(&bytes))
            .expect("write data");
        meta.push(json!({
            "name": s.name, "n_problems": n_problems, "n_points": s.n_points,
            "width": s.k.width(), "height": s.k.height(),
            "fx": s.k.fx(), "fy": s.k.fy(), "cx": s.k.cx(), "cy": s.k.cy(),
            "threshold_px": s.threshold_px, "outlier_ratio": s.outlier_ratio, "noise_px": s.noise_px,
            "file": file,
            "gt_cam_from_world": problems.iter().map(|p| rows(&p.0)).collect::<Vec<_>>(),
        }));

        let methods = [
            ("vp2p", PnpRansacOptions::default().with_threshold_px(s.threshold_px)),
            ("vp2p_epnp", PnpRansacOptions::published_epnp().with_threshold_px(s.threshold_px)),
        ];
        let mut per_method = serde_json::Map::new();
        for (name, base) in methods {
            let mut poses = Vec::with_capacity(n_problems);
            let mut ms = Vec::with_capacity(n_problems);
            let mut iterations = Vec::with_capacity(n_problems);
            for (k, (_, pix, pts)) in problems.iter().enumerate() {
                let opts = PnpRansacOptions {
                    ransac: RansacOptions { seed: k as u64, ..base.ransac.clone() },
                    ..base.clone()
                };
                let t0 = Instant::now();
                let problem =
                    PnpProblem::new(s.k, pix.clone(), pts.clone()).expect("valid problem");
                let outcome = estimate_pose(&problem, &opts).expect("valid options");
                ms.push(t0.elapsed().as_secs_f64() * 1e3);
                iterations.push(outcome.ransac.iterations);
                poses.push(outcome.pose.map(|p| rows(&p.cam_from_world)));
            }
            let mut sorted = ms.clone();
            sorted.sort_by(f64::total_cmp);
            eprintln!("{:>18} {:>10}: median {:.3} ms", s.name, name, sorted[sorted.len() / 2]);
            per_method
                .insert(name.into(), json!({ "poses": poses, "ms": ms, "iterations": iterations }));
        }
        results.insert(s.name.clone(), serde_json::Value::Object(per_method));
    }
    fs::write(out.join("scenarios.json"), serde_json::to_string(&meta).unwrap())
        .expect("write scenarios.json");
    fs::write(out.join("vp2p.json"), serde_json::to_string(&results).unwrap())
        .expect("write vp2p.json");
}
