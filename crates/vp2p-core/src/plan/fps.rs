//! Farthest point sampling.
//!
//! Contract: picks `m` indices of `points`, the first being index 0 (the pair protocol's points
//! arrive shuffled, so that is a random point), each next one the point farthest (Euclidean)
//! from those already picked; ties go to the lowest index. Deterministic. When `m >= n` every
//! index is returned in FPS order, then the sequence repeats from index 0 to reach `m`.
//! Cost: O(n * m), two vectorised passes over `n` floats per pick.

/// Indices of `m` farthest-point samples of `points`.
pub fn farthest_point_sampling(points: &[[f32; 3]], m: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 || m == 0 {
        return Vec::new();
    }
    let xs: Vec<f32> = points.iter().map(|p| p[0]).collect();
    let ys: Vec<f32> = points.iter().map(|p| p[1]).collect();
    let zs: Vec<f32> = points.iter().map(|p| p[2]).collect();
    let mut dist_sq = vec![f32::INFINITY; n];
    let mut picked = Vec::with_capacity(m);
    let mut last = 0usize;
    for _ in 0..m.min(n) {
        picked.push(last);
        let (px, py, pz) = (xs[last], ys[last], zs[last]);
        let mut best = f32::NEG_INFINITY;
        for ((d, &x), (&y, &z)) in dist_sq.iter_mut().zip(&xs).zip(ys.iter().zip(&zs)) {
            let (dx, dy, dz) = (x - px, y - py, z - pz);
            let e = dx * dx + dy * dy + dz * dz;
            *d = d.min(e);
            best = best.max(*d);
        }
        last = dist_sq.iter().position(|&d| d == best).unwrap_or(0);
    }
    let k = picked.len();
    for i in k..m {
        picked.push(picked[i % k]);
    }
    picked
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
