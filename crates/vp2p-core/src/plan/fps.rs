//! Farthest point sampling.
//!
//! Contract: picks `m` indices of `points`, the first being index 0 (the pair protocol's points
//! arrive shuffled, so that is a random point), each next one the point farthest (Euclidean)
//! from those already picked; ties go to the lowest index. Deterministic. When `m >= n` every
//! index is returned in FPS order, then the sequence repeats from index 0 to reach `m`.
//!
//! Method: the points are sorted into spatially compact blocks (by 1 m cells); each block keeps
//! its bounding box and its largest distance. A pick skips every block whose box is no nearer to
//! the new centre than that block's largest distance (no distance in it can shrink), which after
//! the first picks is most of them; the result is exactly that of the plain algorithm. The
//! per-pick scans over the blocks (which to update, which holds the farthest point) run on
//! struct-of-arrays lanes.
//! Cost: at worst O(n * m); in practice a small share of the blocks is visited per pick.

const LANES: usize = 8;
const BLOCK: usize = 64;

/// Indices of `m` farthest-point samples of `points`.
pub fn farthest_point_sampling(points: &[[f32; 3]], m: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 || m == 0 {
        return Vec::new();
    }
    // Blocks of BLOCK points in spatial order, padded with copies of point 0 (whose original
    // index u32::MAX loses every tie, and whose distance is 0 once point 0 is picked first).
    let mut order: Vec<u32> = super::grouping::spatial_order(points, 1.0);
    let blocks = n.div_ceil(BLOCK);
    order.resize(blocks * BLOCK, u32::MAX);
    let coord = |i: u32, a: usize| points[if i == u32::MAX { 0 } else { i as usize }][a];
    let xs: Vec<f32> = order.iter().map(|&i| coord(i, 0)).collect();
    let ys: Vec<f32> = order.iter().map(|&i| coord(i, 1)).collect();
    let zs: Vec<f32> = order.iter().map(|&i| coord(i, 2)).collect();
    // Block boxes and largest distances, struct-of-arrays and padded to whole lanes with empty
    // boxes (infinitely far, so never visited) whose largest distance never wins.
    let padded = blocks.div_ceil(LANES) * LANES;
    let mut lo: [Vec<f32>; 3] = std::array::from_fn(|_| vec![f32::INFINITY; padded]);
    let mut hi: [Vec<f32>; 3] = std::array::from_fn(|_| vec![f32::NEG_INFINITY; padded]);
    for j in 0..order.len() {
        let b = j / BLOCK;
        for (a, v) in [xs[j], ys[j], zs[j]].into_iter().enumerate() {
            lo[a][b] = lo[a][b].min(v);
            hi[a][b] = hi[a][b].max(v);
        }
    }
    let mut dist_sq = vec![f32::INFINITY; blocks * BLOCK];
    // Per block: its largest distance and the position (in `order`) holding it.
    let mut block_max = vec![f32::INFINITY; padded];
    block_max[blocks..].fill(f32::NEG_INFINITY);
    let mut block_arg: Vec<usize> = (0..padded).map(|b| b.min(blocks - 1) * BLOCK).collect();
    let mut stale = vec![false; padded];
    let mut picked = Vec::with_capacity(m);
    let mut last = order.iter().position(|&i| i == 0).unwrap();
    for _ in 0..m.min(n) {
        picked.push(order[last] as usize);
        let c = [xs[last], ys[last], zs[last]];
        // Only a block whose box is nearer to the new centre than its largest distance can
        // change; the others are skipped.
        stale_blocks(&lo, &hi, &block_max, c, &mut stale);
        for b in (0..blocks).filter(|&b| stale[b]) {
            let r = b * BLOCK..(b + 1) * BLOCK;
            let (vals, chunks) =
                update_pass(&mut dist_sq[r.clone()], &xs[r.clone()], &ys[r.clone()], &zs[r], c);
            let m = lane_max(&vals);
            // The lowest original index among the block's positions holding the maximum.
            let mut arg = usize::MAX;
            for l in 0..LANES {
                if vals[l] == m {
                    for ci in chunks[l] as usize..BLOCK / LANES {
                        let pos = b * BLOCK + ci * LANES + l;
                        if dist_sq[pos] == m && (arg == usize::MAX || order[pos] < order[arg]) {
                            arg = pos;
                        }
                    }
                }
            }
            block_max[b] = m;
            block_arg[b] = arg;
        }
        // The largest distance over the blocks, ties to the lowest original index.
        let top = lane_max(&block_max);
        let mut best = usize::MAX;
        for b in (0..blocks).filter(|&b| block_max[b] == top) {
            if best == usize::MAX || order[block_arg[b]] < order[block_arg[best]] {
                best = b;
            }
        }
        last = block_arg[best];
    }
    let k = picked.len();
    for i in k..m {
        picked.push(picked[i % k]);
    }
    picked
}

/// `stale[b]`: whether block `b`'s box is nearer to `c` than its largest distance (squared
/// gaps, summed x, y, z). Written on whole lanes with plain comparisons so that it vectorises.
fn stale_blocks(
    lo: &[Vec<f32>; 3],
    hi: &[Vec<f32>; 3],
    block_max: &[f32],
    c: [f32; 3],
    stale: &mut [bool],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { stale_blocks_avx2(lo, hi, block_max, c, stale) };
        }
    }
    stale_blocks_portable(lo, hi, block_max, c, stale)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn stale_blocks_avx2(
    lo: &[Vec<f32>; 3],
    hi: &[Vec<f32>; 3],
    block_max: &[f32],
    c: [f32; 3],
    stale: &mut [bool],
) {
    stale_blocks_portable(lo, hi, block_max, c, stale)
}

#[inline(always)]
fn stale_blocks_portable(
    lo: &[Vec<f32>; 3],
    hi: &[Vec<f32>; 3],
    block_max: &[f32],
    c: [f32; 3],
    stale: &mut [bool],
) {
    let n = stale.len();
    let (lx, ly, lz) = (&lo[0][..n], &lo[1][..n], &lo[2][..n]);
    let (hx, hy, hz) = (&hi[0][..n], &hi[1][..n], &hi[2][..n]);
    let bm = &block_max[..n];
    let gap = |l: f32, h: f32, c: f32| {
        let (below, above) = (l - c, c - h);
        let g = if below > above { below } else { above };
        if g > 0.0 {
            g
        } else {
            0.0
        }
    };
    for b in 0..n {
        let (gx, gy, gz) =
            (gap(lx[b], hx[b], c[0]), gap(ly[b], hy[b], c[1]), gap(lz[b], hz[b], c[2]));
        stale[b] = gx * gx + gy * gy + gz * gz < bm[b];
    }
}

/// The largest of `v` (a whole number of lanes long), lane by lane so that it vectorises.
fn lane_max(v: &[f32]) -> f32 {
    let mut lanes = [f32::NEG_INFINITY; LANES];
    for chunk in v.chunks_exact(LANES) {
        for l in 0..LANES {
            lanes[l] = if chunk[l] > lanes[l] { chunk[l] } else { lanes[l] };
        }
    }
    lanes.iter().fold(f32::NEG_INFINITY, |x, &y| if y > x { y } else { x })
}

/// One pick's pass: folds the distances to `p` into `dist_sq` and returns, per lane, the largest
/// distance and the first chunk holding it. Uses AVX2 where the CPU has it (the same
/// arithmetic, no fused multiply-add: results are identical on every machine).
fn update_pass(
    dist_sq: &mut [f32],
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    p: [f32; 3],
) -> ([f32; LANES], [u32; LANES]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { update_pass_avx2(dist_sq, xs, ys, zs, p) };
        }
    }
    update_pass_portable(dist_sq, xs, ys, zs, p)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_pass_avx2(
    dist_sq: &mut [f32],
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    p: [f32; 3],
) -> ([f32; LANES], [u32; LANES]) {
    update_pass_portable(dist_sq, xs, ys, zs, p)
}

/// Written with plain comparisons on fixed-size arrays so that the loop vectorises.
#[inline(always)]
fn update_pass_portable(
    dist_sq: &mut [f32],
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    p: [f32; 3],
) -> ([f32; LANES], [u32; LANES]) {
    let [px, py, pz] = p;
    let mut best_val = [f32::NEG_INFINITY; LANES];
    let mut best_chunk = [0u32; LANES];
    for (ci, (((d, x), y), z)) in dist_sq
        .chunks_exact_mut(LANES)
        .zip(xs.chunks_exact(LANES))
        .zip(ys.chunks_exact(LANES))
        .zip(zs.chunks_exact(LANES))
        .enumerate()
    {
        for l in 0..LANES {
            let (dx, dy, dz) = (x[l] - px, y[l] - py, z[l] - pz);
            let e = dx * dx + dy * dy + dz * dz;
            let nd = if e < d[l] { e } else { d[l] };
            d[l] = nd;
            let better = nd > best_val[l];
            best_val[l] = if better { nd } else { best_val[l] };
            best_chunk[l] = if better { ci as u32 } else { best_chunk[l] };
        }
    }
    (best_val, best_chunk)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(points: &[[f32; 3]], m: usize) -> Vec<usize> {
        let d = |a: &[f32; 3], b: &[f32; 3]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>();
        let mut picked = vec![0];
        while picked.len() < m {
            let mut best = (0, -1.0f32);
            for (i, p) in points.iter().enumerate() {
                let md = picked.iter().map(|&j| d(p, &points[j])).fold(f32::INFINITY, f32::min);
                if md > best.1 {
                    best = (i, md);
                }
            }
            picked.push(best.0);
        }
        picked
    }

    #[test]
    fn agrees_with_brute_force() {
        let mut rng = crate::rng::Rng::new(5);
        let pts: Vec<[f32; 3]> = (0..300)
            .map(|_| {
                [rng.uniform() as f32 * 10.0, rng.uniform() as f32 * 10.0, rng.uniform() as f32]
            })
            .collect();
        assert_eq!(farthest_point_sampling(&pts, 40), brute(&pts, 40));
        // A larger, clustered cloud: many blocks, most of them skipped per pick.
        let street: Vec<[f32; 3]> = (0..3000)
            .map(|i| {
                let c = (i % 7) as f32 * 9.0;
                [
                    c + rng.uniform() as f32,
                    rng.uniform() as f32 * 0.2,
                    (i % 3) as f32 * 15.0 + rng.uniform() as f32 * 4.0,
                ]
            })
            .collect();
        assert_eq!(farthest_point_sampling(&street, 120), brute(&street, 120));
        let small = farthest_point_sampling(&pts[..5], 8);
        assert_eq!(small.len(), 8);
        assert_eq!(&small[5..], &small[..3]);
    }
}
