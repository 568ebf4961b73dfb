//! The plan's cost on any geometry: a cloud of up to 50,000 points drawn from the input in one
//! of five shapes (as given, on a line along x, on a vertical line, on a plane, in one spot)
//! builds its plan within a time bound per 100,000 points, and its neighbour grids hold at most
//! about one cell per `per_cell` points (a line 10 km long once made millions of cells and
//! hung the plan).
//!
//! Input: one byte (the shape), a little-endian u16 (the point count, at most 50,000), then
//! little-endian f32 values, three per point, cycled (non-finite values read as 0, the rest
//! clamped to +-4,000 m).
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::plan::{build_plan, grid_knn::GridKnn, PlanOptions};

/// The most milliseconds a plan may take per 100,000 points (an ordinary scan of that size
/// takes tens; a release build with debug assertions, on one loaded core, a few times that).
const MS_PER_100K_POINTS: f64 = 4_000.0;

fn cloud(data: &[u8]) -> Option<Vec<[f32; 3]>> {
    let (&shape, rest) = data.split_first()?;
    let n = u16::from_le_bytes(rest.get(..2)?.try_into().ok()?) as usize % 50_001;
    let vals: Vec<f32> =
        rest[2..].chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).map(|v| if v.is_finite() { v.clamp(-4000.0, 4000.0) } else { 0.0 }).collect();
    if vals.is_empty() || n == 0 {
        return None;
    }
    let v = |i: usize| vals[i % vals.len()];
    Some(
        (0..n)
            .map(|i| {
                let (a, b, c) = (v(3 * i), v(3 * i + 1), v(3 * i + 2));
                let t = i as f32 / n as f32;
                match shape % 5 {
                    0 => [a, b, c],
                    1 => [a + 4000.0 * t, 0.0, 0.0],
                    2 => [a, b * t, c],
                    3 => [a + 4000.0 * t, 0.0, c],
                    _ => [a, b, c].map(|x| x * 1e-6 + 1.0),
                }
            })
            .collect(),
    )
}

fuzz_target!(|data: &[u8]| {
    let Some(points) = cloud(data) else { return };
    let n = points.len();
    for per_cell in [8.0f32, 2.0, 0.4] {
        let grid = GridKnn::new(&points, per_cell);
        assert!(grid.cell_count() as f32 <= 2.0 * n as f32 / per_cell + 4.0, "{} cells for {n} points at {per_cell} per cell", grid.cell_count());
    }
    let start = std::time::Instant::now();
    let plan = build_plan(&points, &PlanOptions::default()).expect("points within the voxel bounds");
    let ms = start.elapsed().as_secs_f64() * 1e3;
    let budget = MS_PER_100K_POINTS * (n as f64 / 100_000.0).max(1.0);
    assert!(ms <= budget, "the plan of {n} points took {ms:.0} ms, more than {budget:.0} ms");
    assert_eq!(plan.num_points, n);
});
