//! Farthest point sampling.
//!
//! Contract: picks `m` indices of `points`, the first being index 0 (the pair protocol's points
//! arrive shuffled, so that is a random point), each next one the point farthest (Euclidean)
//! from those already picked; ties go to the lowest index. Deterministic. When `m >= n` every
//! index is returned in FPS order, then the sequence repeats from index 0 to reach `m`.
//! Cost: O(n * m), one vectorised pass over `n` points per pick.

const LANES: usize = 8;

/// Indices of `m` farthest-point samples of `points`.
pub fn farthest_point_sampling(points: &[[f32; 3]], m: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 || m == 0 {
        return Vec::new();
    }
    // Structure of arrays, padded to whole lanes with copies of point 0 (distance 0 once point 0
    // is picked, which it is first, so the padding is never picked).
    let padded = n.div_ceil(LANES) * LANES;
    let col = |a: usize| -> Vec<f32> { (0..padded).map(|i| points[if i < n { i } else { 0 }][a]).collect() };
    let (xs, ys, zs) = (col(0), col(1), col(2));
    let mut dist_sq = vec![f32::INFINITY; padded];
    let mut picked = Vec::with_capacity(m);
    let mut last = 0usize;
    for _ in 0..m.min(n) {
        picked.push(last);
        let (px, py, pz) = (xs[last], ys[last], zs[last]);
        let (best_val, best_chunk) = update_pass(&mut dist_sq, &xs, &ys, &zs, [px, py, pz]);
        // Across lanes: the largest value, ties to the lowest point index.
        let mut best = (f32::NEG_INFINITY, usize::MAX);
        for l in 0..LANES {
            let idx = best_chunk[l] as usize * LANES + l;
            if best_val[l] > best.0 || (best_val[l] == best.0 && idx < best.1) {
                best = (best_val[l], idx);
            }
        }
        last = best.1.min(n - 1);
    }
    let k = picked.len();
    for i in k..m {
        picked.push(picked[i % k]);
    }
    picked
}

/// One pick's pass: folds the distances to `p` into `dist_sq` and returns, per lane, the largest
/// distance and the first chunk holding it. Uses AVX2 where the CPU has it (the same
/// arithmetic, no fused multiply-add: results are identical on every machine).
fn update_pass(dist_sq: &mut [f32], xs: &[f32], ys: &[f32], zs: &[f32], p: [f32; 3]) -> ([f32; LANES], [u32; LANES]) {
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
unsafe fn update_pass_avx2(dist_sq: &mut [f32], xs: &[f32], ys: &[f32], zs: &[f32], p: [f32; 3]) -> ([f32; LANES], [u32; LANES]) {
    update_pass_portable(dist_sq, xs, ys, zs, p)
}

/// Written with plain comparisons on fixed-size arrays so that the loop vectorises.
#[inline(always)]
fn update_pass_portable(dist_sq: &mut [f32], xs: &[f32], ys: &[f32], zs: &[f32], p: [f32; 3]) -> ([f32; LANES], [u32; LANES]) {
    let [px, py, pz] = p;
    let mut best_val = [f32::NEG_INFINITY; LANES];
    let mut best_chunk = [0u32; LANES];
    for (ci, (((d, x), y), z)) in
        dist_sq.chunks_exact_mut(LANES).zip(xs.chunks_exact(LANES)).zip(ys.chunks_exact(LANES)).zip(zs.chunks_exact(LANES)).enumerate()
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
        let pts: Vec<[f32; 3]> = (0..300).map(|_| [rng.uniform() as f32 * 10.0, rng.uniform() as f32 * 10.0, rng.uniform() as f32]).collect();
        assert_eq!(farthest_point_sampling(&pts, 40), brute(&pts, 40));
        let small = farthest_point_sampling(&pts[..5], 8);
        assert_eq!(small.len(), 8);
        assert_eq!(&small[5..], &small[..3]);
    }
}
