//! Trilinear interpolation from voxel features to points (SPVNAS point-voxel fusion).
//!
//! Voxel `c` of size `s` has its feature at its centre `(c + 0.5) * s`. A point `p` takes the 8
//! voxels around it: with `f = p / s - 0.5`, `b = floor(f)`, `t = f - b`, corner
//! `j = i*4 + k*2 + l` (`i, k, l` in {0, 1} along x, y, z) is voxel `b + (i, k, l)` with weight
//! `(i ? t_x : 1 - t_x) * (k ? t_y : 1 - t_y) * (l ? t_z : 1 - t_z)`.
//!
//! Missing corners (empty voxels) get the sentinel index `V` and weight 0, and the remaining
//! weights are renormalised to sum to 1 (as torchsparse does), so the feature of a point is a
//! convex combination of existing voxels. The point's own voxel is always one of the corners, so
//! the sum is never zero. Where all 8 corners exist, a field that is linear in space is
//! reproduced exactly.

use super::sparse_levels::SparseLevel;

/// `[N x 8]` corner indices (sentinel `V`) and `[N x 8]` weights. The corners of a point are its
/// own voxel and neighbours of it (each corner differs from the own voxel by -1, 0 or +1 per
/// axis), so they are read off the level's neighbour table: no hashing.
///
/// Points are visited in `point_order` (sorted by voxel), so the neighbour table is read in
/// order, and the rows are scattered back to the input order.
pub(crate) fn trilinear_weights(points: &[[f32; 3]], level: &SparseLevel, point_index: &[i64], point_order: &[i64]) -> (Vec<i64>, Vec<f32>) {
    let num_voxels = level.len();
    let size = level.voxel_size_m;
    let n = points.len();
    let mut sorted_index = vec![num_voxels as i64; n * 8];
    let mut sorted_weight = vec![0f32; n * 8];
    // Sequential per level (the plan runs its levels side by side): plain loops compile tight.
    sorted_index.chunks_exact_mut(8).zip(sorted_weight.chunks_exact_mut(8)).zip(point_order.iter()).for_each(
        |((idx, w), &pi)| {
            let (p, own) = (&points[pi as usize], point_index[pi as usize]);
            let own_key = level.coords[own as usize];
            // Per axis: the lower corner's offset from the own voxel (-1 or 0) and the fraction.
            let mut lo = [0i32; 3];
            let mut t = [0f32; 3];
            for a in 0..3 {
                let f = p[a] / size - 0.5;
                let b = super::voxel_key::floor_i32(f);
                lo[a] = b - own_key[a];
                t[a] = f - b as f32;
            }
            let row = &level.neighbors[own as usize * 27..own as usize * 27 + 27];
            let mut sum = 0.0f32;
            for j in 0..8 {
                let o = [(j >> 2) & 1, (j >> 1) & 1, j & 1];
                let d = [lo[0] + o[0] as i32, lo[1] + o[1] as i32, lo[2] + o[2] as i32];
                if d.iter().any(|&x| !(-1..=1).contains(&x)) {
                    continue; // cannot happen for finite input; kept as a guard against rounding
                }
                let k = ((d[0] + 1) * 9 + (d[1] + 1) * 3 + (d[2] + 1)) as usize;
                let i = row[k];
                if i != num_voxels as i64 {
                    let wj = (0..3).map(|a| if o[a] == 1 { t[a] } else { 1.0 - t[a] }).product::<f32>();
                    idx[j] = i;
                    w[j] = wj;
                    sum += wj;
                }
            }
            if sum > 0.0 {
                for wj in w.iter_mut() {
                    *wj /= sum;
                }
            } else {
                // Rounding put every corner out of reach: fall back to the own voxel.
                idx[0] = own;
                w[0] = 1.0;
            }
        },
    );
    let mut index = vec![0i64; n * 8];
    let mut weight = vec![0f32; n * 8];
    for (j, &pi) in point_order.iter().enumerate() {
        let (src, dst) = (j * 8..j * 8 + 8, pi as usize * 8..pi as usize * 8 + 8);
        index[dst.clone()].copy_from_slice(&sorted_index[src.clone()]);
        weight[dst].copy_from_slice(&sorted_weight[src]);
    }
    (index, weight)
}
