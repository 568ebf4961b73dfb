//! Criterion benchmarks of `vp2p calibrate`'s fine stage on real frames:
//! - `calibrate/prepare_frame`: one frame's image edges and scan depth edges;
//! - `calibrate/score_51_frames`: one evaluation of the pooled score over 51 frames (the
//!   search makes a few thousand);
//! - `calibrate/kernel_51_frames/{dispatched,portable}`: the same sums on one thread, by the
//!   kernel this CPU gets and by the portable one (their ratio is the intrinsics' gain);
//! - `calibrate/blur_51_frames`: the 51 edge fields blurred for one level.
//!
//! The frames are the first 51 of `../shared/data/kitti-raw` (camera 2); without them the
//! benches say so and do nothing. The whole command on 51 frames is timed by
//! `docs/benchmarks.md`'s `vp2p calibrate` line.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;
use vp2p_core::calibrate::lidar_edges::RangeImageOptions;
use vp2p_core::calibrate::score::{score, FrameData};
use vp2p_core::calibrate::{blurred_fields, select_samples};
use vp2p_core::io::Dataset;

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti-raw/2011_09_26");
    if !root.is_dir() {
        eprintln!("calibrate benches skipped: ../shared/data is absent");
        return;
    }
    let ds = Dataset::open(&root).unwrap();
    let frames: Vec<_> = ds.frames().iter().take(51).map(|r| ds.load(r, "2").unwrap()).collect();
    let truth = frames[0].cam_from_lidar.unwrap();
    let f0 = &frames[0];
    c.bench_function("calibrate/prepare_frame", |b| {
        b.iter(|| {
            black_box(FrameData::new(
                &f0.name,
                &f0.image,
                &f0.intrinsics,
                &f0.cloud,
                &RangeImageOptions::default(),
            ))
        })
    });
    let data: Vec<FrameData> = frames
        .iter()
        .map(|f| {
            FrameData::new(
                &f.name,
                &f.image,
                &f.intrinsics,
                &f.cloud,
                &RangeImageOptions::default(),
            )
        })
        .collect();
    let samples = select_samples(&data, &truth, &Default::default(), 0);
    let fields = blurred_fields(&data, 2.0);
    let intr: Vec<_> = data.iter().map(|d| d.intrinsics).collect();
    c.bench_function("calibrate/score_51_frames", |b| {
        b.iter(|| black_box(score(&samples, &fields, &intr, &truth).0))
    });
    use vp2p_core::calibrate::score_kernel::{moments, moments_portable_kernel};
    let mut k = c.benchmark_group("calibrate/kernel_51_frames");
    k.bench_function("dispatched", |b| {
        b.iter(|| {
            (0..data.len())
                .map(|i| moments(&samples[i], &fields[i], &intr[i], &truth).ed)
                .sum::<f64>()
        })
    });
    k.bench_function("portable", |b| {
        b.iter(|| {
            (0..data.len())
                .map(|i| moments_portable_kernel(&samples[i], &fields[i], &intr[i], &truth).ed)
                .sum::<f64>()
        })
    });
    k.finish();
    let mut g = c.benchmark_group("calibrate");
    g.sample_size(10);
    g.bench_function("blur_51_frames", |b| b.iter(|| black_box(blurred_fields(&data, 4.0))));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
