//! The plan's cost on any geometry: a cloud of up to 50,000 points drawn from the input in one
//! of five shapes (as given, on a line along x, on a vertical line, on a plane, in one spot)
//! builds its plan within 20 times the time of an ordinary cloud of as many points, and its
//! neighbour grids hold at most about one cell per `per_cell` points (a line 10 km long once
//! made millions of cells and hung the plan).
//!
//! Input: one byte (the shape), a little-endian u16 (the point count, at most 50,000), then
//! little-endian f32 values, three per point, cycled (non-finite values read as 0, the rest
//! clamped to +-4,000 m).
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::plan::{build_plan, grid_knn::GridKnn, PlanOptions};

/// The most a plan may cost, as a multiple of the plan of an ordinary cloud of as many points
/// (uniform in a 50 m box) timed in the same process: the fuzz build's debug assertions and
/// instrumentation make every plan tens of times slower than a release build's (20,000
/// points in one spot: 6.3 s here, 107 ms in release), so an absolute bound would measure
/// the build, not the geometry.
const MAX_COST_RATIO: f64 = 20.0;
/// Plans faster than this are not judged (timer noise).
const MIN_JUDGED_MS: f64 = 50.0;

/// The reference plan's time for `n` points (rounded up to a thousand), cached.
fn reference_ms(n: usize) -> f64 {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static CACHE: OnceLock<Mutex<HashMap<usize, f64>>> = OnceLock::new();
    let key = n.div_ceil(1000) * 1000;
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(ms) = cache.lock().unwrap().get(&key) {
        return *ms;
    }
    let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ key as u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let pts: Vec<[f32; 3]> =
        (0..key).map(|_| [50.0 * next(), 50.0 * next() - 25.0, 5.0 * next() - 2.0]).collect();
    let start = std::time::Instant::now();
    build_plan(&pts, &PlanOptions::default()).expect("an ordinary cloud");
    let ms = start.elapsed().as_secs_f64() * 1e3;
    cache.lock().unwrap().insert(key, ms);
    ms
}

fn cloud(data: &[u8]) -> Option<Vec<[f32; 3]>> {
    let (&shape, rest) = data.split_first()?;
    let n = u16::from_le_bytes(rest.get(..2)?.try_into().ok()?) as usize % 50_001;
    let vals: Vec<f32> = rest[2..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .map(|v| if v.is_finite() { v.clamp(-4000.0, 4000.0) } else { 0.0 })
        .collect();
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
        assert!(
            grid.cell_count() as f32 <= 2.0 * n as f32 / per_cell + 4.0,
            "{} cells for {n} points at {per_cell} per cell",
            grid.cell_count()
        );
    }
    let start = std::time::Instant::now();
    let plan =
        build_plan(&points, &PlanOptions::default()).expect("points within the voxel bounds");
    let ms = start.elapsed().as_secs_f64() * 1e3;
    let budget = (MAX_COST_RATIO * reference_ms(n)).max(MIN_JUDGED_MS);
    assert!(ms <= budget, "the plan of {n} points took {ms:.0} ms, more than {MAX_COST_RATIO} times an ordinary cloud's ({budget:.0} ms)");
    assert_eq!(plan.num_points, n);
});
