//! Criterion benchmarks of the geometry stages, at the published sizes:
//! - `geometry/pair`: the pair protocol on a real KITTI scan (voxels, normals, sampling, image);
//! - `geometry/plan`: the whole GeometryPlan for the pair's 40,960 points;
//! - `geometry/match`: the matcher's arg-max, 2,800 pixels x 8,500 points x 64 channels, as the
//!   pipeline runs it (on the AMX tile unit where the CPU has one);
//! - `geometry/match_gemm`: the same by its portable path (faer's GEMM, fused arg-max);
//! - `geometry/gemm`: faer's plain GEMM of the same shapes (the product alone, stored).
//!
//! The real scan is frame 0 of `../shared/data/kitti-raw`; without it a generated street cloud
//! of the same size is used (and the pair bench is skipped). The descriptor matrices are written
//! to `target/bench/geometry/` so that `benches/geometry_report.py` times NumPy on the very same
//! ones. `make bench-geometry` runs both and writes `target/bench/geometry.json`.

use criterion::{criterion_group, criterion_main, Criterion};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use std::hint::black_box;
use std::path::{Path, PathBuf};
use vp2p_core::io::Dataset;
use vp2p_core::matcher::{
    amx_in_use, argmax_dot, argmax_dot_gemm, match_pixels_to_points, MatchOptions,
};
use vp2p_core::pairs::{make_pair, PairKey, PairMode, PairOptions};
use vp2p_core::plan::{build_plan, PlanOptions};
use vp2p_core::rng::Rng;

fn shared_raw() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti-raw/2011_09_26");
    p.is_dir().then_some(p)
}

fn unit_rows(rng: &mut Rng, n: usize, c: usize) -> Vec<f32> {
    let mut v: Vec<f32> = (0..n * c).map(|_| rng.normal() as f32).collect();
    for row in v.chunks_exact_mut(c) {
        let norm = row.iter().map(|x| x * x).sum::<f32>().sqrt();
        row.iter_mut().for_each(|x| *x /= norm);
    }
    v
}

fn write_f32(path: &Path, v: &[f32]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
}

fn bench_geometry(c: &mut Criterion) {
    // As the `vp2p` binary does: freed plan arrays are reused, not faulted in anew.
    vp2p_core::memory::retain_freed_memory();
    let mut g = c.benchmark_group("geometry");
    let points: Vec<[f32; 3]> = match shared_raw() {
        Some(root) => {
            let ds = Dataset::open(&root).unwrap();
            let f = &ds.frames()[0];
            let frame = ds.load(f, "2").unwrap();
            let key = PairKey { seed: 0, sequence: &f.sequence, frame: &f.name, camera: "2" };
            let opts = PairOptions::default();
            g.sample_size(10);
            g.bench_function("pair", |b| {
                b.iter(|| black_box(make_pair(&frame, &key, &opts, PairMode::Eval).unwrap()))
            });
            make_pair(&frame, &key, &opts, PairMode::Eval).unwrap().points
        }
        None => {
            eprintln!("../shared/data is absent: the plan bench uses a generated cloud, the pair bench is skipped");
            let mut rng = Rng::new(0);
            (0..40_960)
                .map(|_| {
                    [
                        rng.uniform_in(-40.0, 40.0) as f32,
                        rng.uniform_in(-3.0, 1.8) as f32,
                        rng.uniform_in(-40.0, 40.0) as f32,
                    ]
                })
                .collect()
        }
    };
    let popts = PlanOptions::default();
    g.sample_size(20);
    g.bench_function("plan", |b| b.iter(|| black_box(build_plan(&points, &popts).unwrap())));

    let (t, n, ch) = (2800usize, 8500usize, 64usize);
    let mut rng = Rng::new(42);
    let a = unit_rows(&mut rng, t, ch);
    let bm = unit_rows(&mut rng, n, ch);
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench/geometry");
    write_f32(&dir.join("pixels_2800x64.f32"), &a);
    write_f32(&dir.join("points_8500x64.f32"), &bm);
    let (best, _) = argmax_dot(&a, &bm, ch);
    std::fs::write(
        dir.join("argmax_2800.u32"),
        best.iter().flat_map(|i| i.to_le_bytes()).collect::<Vec<u8>>(),
    )
    .unwrap();
    g.bench_function("match", |b| b.iter(|| black_box(argmax_dot(&a, &bm, ch))));
    g.bench_function("match_gemm", |b| b.iter(|| black_box(argmax_dot_gemm(&a, &bm, ch))));
    // The full matcher (selection + gather + arg-max) on the same descriptors, all above threshold.
    let ones_t = vec![1.0f32; t];
    let ones_n = vec![1.0f32; n];
    let xyz = vec![[0.0f32; 3]; n];
    let mopts = MatchOptions::default();
    g.bench_function("match_full", |b| {
        b.iter(|| {
            black_box(
                match_pixels_to_points(&a, &ones_t, 140, &bm, &ones_n, &xyz, ch, &mopts).unwrap(),
            )
        })
    });
    let mut out = vec![0f32; t * n];
    g.bench_function("gemm", |b| {
        b.iter(|| {
            let lhs = MatRef::from_row_major_slice(&a, t, ch);
            let rhs = MatRef::from_row_major_slice(&bm, n, ch).transpose();
            matmul(
                MatMut::from_row_major_slice_mut(&mut out, t, n),
                Accum::Replace,
                lhs,
                rhs,
                1.0f32,
                Par::rayon(0),
            );
            black_box(&out);
        })
    });
    g.finish();

    // The ratios the targets are stated in, measured interleaved (plan, match, match_gemm, gemm, ...)
    // so that the machine's load hits all three alike; medians over the rounds.
    let rounds = 15;
    let (mut tp, mut tm, mut tmg, mut tg) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let ms = |t: std::time::Instant| t.elapsed().as_secs_f64() * 1e3;
    for _ in 0..rounds {
        let start = std::time::Instant::now();
        black_box(build_plan(&points, &popts).unwrap());
        tp.push(ms(start));
        let start = std::time::Instant::now();
        black_box(argmax_dot(&a, &bm, ch));
        tm.push(ms(start));
        let start = std::time::Instant::now();
        black_box(argmax_dot_gemm(&a, &bm, ch));
        tmg.push(ms(start));
        let start = std::time::Instant::now();
        let lhs = MatRef::from_row_major_slice(&a, t, ch);
        let rhs = MatRef::from_row_major_slice(&bm, n, ch).transpose();
        matmul(
            MatMut::from_row_major_slice_mut(&mut out, t, n),
            Accum::Replace,
            lhs,
            rhs,
            1.0f32,
            Par::rayon(0),
        );
        black_box(&out);
        tg.push(ms(start));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|x, y| x.total_cmp(y));
        v[v.len() / 2]
    };
    let json = format!(
        "{{\"rounds\": {rounds}, \"match_path\": \"{}\", \"plan_ms\": {:.3}, \"match_ms\": {:.3}, \"match_gemm_ms\": {:.3}, \"gemm_ms\": {:.3}}}\n",
        if amx_in_use() { "amx" } else { "gemm" },
        median(&mut tp),
        median(&mut tm),
        median(&mut tmg),
        median(&mut tg)
    );
    std::fs::write(dir.join("interleaved.json"), &json).unwrap();
    eprintln!("interleaved medians: {json}");
}

criterion_group!(benches, bench_geometry);
criterion_main!(benches);
