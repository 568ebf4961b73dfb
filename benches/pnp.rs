//! Criterion micro-benchmarks of the pose solvers on generated instances: P3P, EPnP (minimal,
//! 5 points and 2,800 points, planar and not), one LM refinement, and the RANSAC presets on the
//! `make bench-pnp` scenarios (2,800 points on the 40x128 grid at 30 / 50 / 70 / 90 % outliers,
//! 200 generic points at 20 %). The side-by-side comparison with OpenCV and PoseLib is
//! `make bench-pnp`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::{Point2, Point3, Translation3, UnitQuaternion, Vector3};
use std::hint::black_box;
use vp2p_core::geometry::{Intrinsics, Rigid3};
use vp2p_core::pose::solvers::epnp::epnp;
use vp2p_core::pose::solvers::p3p::p3p;
use vp2p_core::pose::{
    estimate_pose, refine_pose, PnpData, PnpProblem, PnpRansacOptions, RansacOptions, RefineOptions,
};
use vp2p_core::rng::Rng;

/// Three bearings and their world points.
type P3pInput = ([Vector3<f64>; 3], [Point3<f64>; 3]);

/// A RANSAC scenario: name, intrinsics, points, outlier ratio, noise (px), depth range (m),
/// threshold (px).
type Scenario = (String, Intrinsics, usize, f64, f64, (f64, f64), f64);

fn grid_intrinsics() -> Intrinsics {
    let (fx, cx, cy) = (721.5377, 609.5593, 172.854);
    Intrinsics::new(fx / 8.0, fx / 8.0, (cx / 2.0 - 54.0) / 4.0, (cy / 2.0 - 14.0) / 4.0, 128, 40)
        .unwrap()
}

fn pose(rng: &mut Rng) -> Rigid3 {
    let yaw = rng.uniform_in(-3.1, 3.1);
    Rigid3::from_parts(
        Translation3::new(rng.uniform_in(-10.0, 10.0), 0.0, rng.uniform_in(-10.0, 10.0)),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw),
    )
}

/// `n` correspondences, `outliers` of them unrelated pixels; planar puts points on a plane.
fn problem(
    rng: &mut Rng,
    k: &Intrinsics,
    n: usize,
    outlier_ratio: f64,
    noise_px: f64,
    depth: (f64, f64),
    planar: bool,
) -> (Rigid3, PnpProblem) {
    let gt = pose(rng);
    let inv = gt.inverse();
    let (w, h) = (k.width() as f64, k.height() as f64);
    let n_out = (n as f64 * outlier_ratio).round() as usize;
    let mut pix = Vec::with_capacity(n);
    let mut pts = Vec::with_capacity(n);
    for i in 0..n {
        let uv = Point2::new(rng.uniform_in(0.0, w), rng.uniform_in(0.0, h));
        let ray = k.unproject(&uv);
        let d = if planar { 10.0 / (1.0 + 0.2 * ray.x) } else { rng.uniform_in(depth.0, depth.1) };
        pts.push(inv * Point3::from(ray * d));
        pix.push(if i < n_out {
            Point2::new(rng.uniform_in(0.0, w), rng.uniform_in(0.0, h))
        } else {
            Point2::new(uv.x + noise_px * rng.normal(), uv.y + noise_px * rng.normal())
        });
    }
    (gt, PnpProblem::new(*k, pix, pts).unwrap())
}

fn bench_minimal(c: &mut Criterion) {
    let mut rng = Rng::new(1);
    let k = grid_intrinsics();
    let sets: Vec<P3pInput> = (0..64)
        .map(|_| {
            let (_, p) = problem(&mut rng, &k, 3, 0.0, 0.0, (2.0, 80.0), false);
            let b = [0, 1, 2].map(|i| k.unproject(&p.pixels()[i]).normalize());
            let x = [0, 1, 2].map(|i| p.points_world()[i]);
            (b, x)
        })
        .collect();
    let mut out = Vec::with_capacity(4);
    let mut i = 0;
    c.bench_function("p3p_lambda_twist", |b| {
        b.iter(|| {
            out.clear();
            let (bb, xx) = &sets[i % sets.len()];
            i += 1;
            black_box(p3p(bb, xx, &mut out))
        })
    });

    let mut g = c.benchmark_group("epnp");
    for (n, planar) in [(5, false), (5, true), (2800, false), (2800, true)] {
        let (_, p) = problem(&mut rng, &k, n, 0.0, 0.3, (2.0, 80.0), planar);
        let norm: Vec<Point2<f64>> =
            p.pixels().iter().map(|uv| Point2::from(k.unproject(uv).xy())).collect();
        let pts = p.points_world().to_vec();
        let id = BenchmarkId::new(if planar { "planar" } else { "general" }, n);
        g.bench_with_input(id, &n, |b, _| b.iter(|| black_box(epnp(&norm, &pts))));
    }
    g.finish();

    let (gt, p) = problem(&mut rng, &k, 2800, 0.0, 0.3, (2.0, 80.0), false);
    let data = PnpData::new(&p);
    let start = Rigid3::from_parts(
        Translation3::from(gt.translation.vector + Vector3::new(0.05, 0.02, -0.1)),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.002, -0.003, 0.001)) * gt.rotation,
    );
    c.bench_function("refine_lm_cauchy_2800", |b| {
        b.iter(|| black_box(refine_pose(&data, None, &start, &RefineOptions::default())))
    });
}

fn bench_ransac(c: &mut Criterion) {
    let mut rng = Rng::new(2);
    let grid = grid_intrinsics();
    let generic = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
    let mut g = c.benchmark_group("ransac");
    g.sample_size(10);
    let mut scen: Vec<Scenario> = [30, 50, 70, 90]
        .iter()
        .map(|&o| (format!("grid2800_out{o}"), grid, 2800, o as f64 / 100.0, 0.3, (2.0, 80.0), 1.0))
        .collect();
    scen.push(("generic200_out20".into(), generic, 200, 0.2, 1.0, (2.0, 30.0), 4.0));
    for (name, k, n, out, noise, depth, thr) in scen {
        let problems: Vec<PnpProblem> =
            (0..8).map(|_| problem(&mut rng, &k, n, out, noise, depth, false).1).collect();
        for (method, base) in [
            ("p3p_lo", PnpRansacOptions::default()),
            ("epnp_published", PnpRansacOptions::published_epnp()),
        ] {
            let base = base.with_threshold_px(thr);
            let mut i = 0u64;
            g.bench_function(BenchmarkId::new(method, &name), |b| {
                b.iter(|| {
                    let p = &problems[(i % 8) as usize];
                    let opts = PnpRansacOptions {
                        ransac: RansacOptions { seed: i, ..base.ransac.clone() },
                        ..base.clone()
                    };
                    i += 1;
                    black_box(estimate_pose(p, &opts).unwrap())
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_minimal, bench_ransac);
criterion_main!(benches);
