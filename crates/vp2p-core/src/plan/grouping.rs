//! Neighbour groups for the point branch (PointNet++ with self-attention).
//!
//! - [`knn_groups`]: for each query, the `k` nearest points within `radius_m`, nearest first
//!   (the query itself first when it belongs to the set); when fewer than `k` lie within the
//!   radius the group is padded with its nearest member, as PointNet++'s ball query pads with its
//!   first. Used for set abstraction (queries: the FPS centres) and for the attention blocks
//!   (queries: the set itself, unlimited radius).
//! - [`three_nn`]: the 3 nearest coarse points of each fine point and inverse-distance weights
//!   `w_j = (1 / (d_j + 1e-8)) / sum_i (1 / (d_i + 1e-8))`, `d` Euclidean, for feature
//!   propagation. With fewer than 3 coarse points the missing slots repeat the nearest one and
//!   the weights still sum to 1.
//!
//! Both come from an exact grid search ([`super::grid_knn`]), equal distances going to the
//! lower index, so the same input gives the same arrays.

use rayon::prelude::*;

/// `[queries x k]` indices into `points`, row-major.
pub fn knn_groups(points: &[[f32; 3]], queries: &[[f32; 3]], k: usize, radius_m: f32) -> Vec<i64> {
    if points.is_empty() || k == 0 {
        return vec![0; queries.len() * k];
    }
    // About k / 8 points per cell: the k nearest sit within a ring or two of cells.
    let grid = super::grid_knn::GridKnn::new(points, (k as f32 / 8.0).max(1.0));
    let r_sq = if radius_m.is_finite() { radius_m * radius_m } else { f32::INFINITY };
    let mut out = vec![0i64; queries.len() * k];
    out.par_chunks_mut(k).zip(queries.par_iter()).with_min_len(16).for_each_init(
        Vec::new,
        |nn, (row, q)| {
            grid.nearest(q, k, nn);
            // Within the radius, padded with the nearest (which is kept even beyond the radius).
            let within = nn.iter().take_while(|&&(_, d)| d <= r_sq).count().max(1);
            for (j, slot) in row.iter_mut().enumerate() {
                *slot = nn[if j < within { j } else { 0 }].0 as i64;
            }
        },
    );
    out
}

/// Indices of `points` sorted by the packed key of their `cell_m` cell (ties by index).
pub(crate) fn spatial_order(points: &[[f32; 3]], cell_m: f32) -> Vec<u32> {
    let mut keyed: Vec<(u64, u32)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let k = super::voxel_key::voxel_of(p, cell_m);
            (super::voxel_key::pack(k).unwrap_or(u64::MAX), i as u32)
        })
        .collect();
    super::voxel_key::radix_sort_pairs(&mut keyed);
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// `[fine x 3]` indices into `coarse` and `[fine x 3]` weights.
pub fn three_nn(coarse: &[[f32; 3]], fine: &[[f32; 3]]) -> (Vec<i64>, Vec<f32>) {
    let mut index = vec![0i64; fine.len() * 3];
    let mut weight = vec![0f32; fine.len() * 3];
    if coarse.is_empty() {
        return (index, weight);
    }
    // About 0.4 points per cell (many cells empty): the fewest distance evaluations per query
    // (measured against 0.25, 0.6 and 1; single-thread 3-NN of 40,960 points: 12 ms, 14.5 at 1).
    let grid = super::grid_knn::GridKnn::new(coarse, 0.4);
    // Queries in a spatially coherent order (by 4 m cells) keep the grid's cells in cache; the
    // results are scattered back to the input order, so the order does not change them.
    let order = spatial_order(fine, 4.0);
    let rows: Vec<([i64; 3], [f32; 3])> = order
        .par_iter()
        .with_min_len(512)
        .map(|&qi| {
            let (nn, found) = grid.nearest3(&fine[qi as usize]);
            let (mut idx, mut w) = ([0i64; 3], [0f32; 3]);
            let mut sum = 0.0f32;
            for j in 0..3 {
                let (i, d_sq) = nn[if j < found { j } else { 0 }];
                idx[j] = i as i64;
                w[j] = 1.0 / (d_sq.sqrt() + 1e-8);
                sum += w[j];
            }
            w.iter_mut().for_each(|x| *x /= sum);
            (idx, w)
        })
        .collect();
    for (&qi, (idx, w)) in order.iter().zip(rows) {
        index[qi as usize * 3..qi as usize * 3 + 3].copy_from_slice(&idx);
        weight[qi as usize * 3..qi as usize * 3 + 3].copy_from_slice(&w);
    }
    (index, weight)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
        (0..3).map(|i| (a[i] - b[i]).powi(2)).sum()
    }

    #[test]
    fn knn_agrees_with_brute_force() {
        let mut rng = crate::rng::Rng::new(9);
        let pts: Vec<[f32; 3]> = (0..500)
            .map(|_| {
                [
                    rng.uniform() as f32 * 20.0,
                    rng.uniform() as f32 * 20.0,
                    rng.uniform() as f32 * 2.0,
                ]
            })
            .collect();
        let queries = &pts[..50];
        let g = knn_groups(&pts, queries, 16, f32::INFINITY);
        for (qi, q) in queries.iter().enumerate() {
            let mut all: Vec<f32> = pts.iter().map(|p| d2(p, q)).collect();
            all.sort_by(|a, b| a.total_cmp(b));
            let got: Vec<f32> =
                g[qi * 16..(qi + 1) * 16].iter().map(|&i| d2(&pts[i as usize], q)).collect();
            for (a, b) in got.iter().zip(&all[..16]) {
                assert!((a - b).abs() < 1e-4, "{got:?} vs {:?}", &all[..16]);
            }
            assert_eq!(g[qi * 16], qi as i64, "the query itself comes first");
        }
        // A tight radius pads with the nearest member.
        let g = knn_groups(&pts, &[[100.0, 100.0, 100.0]], 4, 1.0);
        assert!(g.iter().all(|&i| i == g[0]));
    }

    #[test]
    fn three_nn_weights() {
        let coarse = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [10.0, 10.0, 10.0]];
        let (idx, w) = three_nn(&coarse, &[[0.25, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        assert_eq!(&idx[..3], &[0, 1, 2]);
        let raw = [1.0 / 0.25f32, 1.0 / 0.75, 1.0 / (0.25f32 * 0.25 + 4.0).sqrt()];
        let s: f32 = raw.iter().sum();
        for j in 0..3 {
            assert!((w[j] - raw[j] / s).abs() < 1e-5);
        }
        assert!((w[3] - 1.0).abs() < 1e-5, "a point on a coarse point takes its feature");
        assert!((w[3..].iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
}
