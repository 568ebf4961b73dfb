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

use rayon::prelude::*;

use super::voxel_hash::{pack, VoxelHash};

/// `[N x 8]` corner indices (sentinel `num_voxels`) and `[N x 8]` weights.
pub(crate) fn trilinear_weights(points: &[[f32; 3]], voxel_size_m: f32, hash: &VoxelHash, num_voxels: usize) -> (Vec<i64>, Vec<f32>) {
    let mut index = vec![num_voxels as i64; points.len() * 8];
    let mut weight = vec![0f32; points.len() * 8];
    index.par_chunks_mut(8).zip(weight.par_chunks_mut(8)).zip(points.par_iter()).for_each(|((idx, w), p)| {
        let mut base = [0i32; 3];
        let mut t = [0f32; 3];
        for a in 0..3 {
            let f = p[a] / voxel_size_m - 0.5;
            let b = f.floor();
            base[a] = b as i32;
            t[a] = f - b;
        }
        let mut sum = 0.0f32;
        for j in 0..8 {
            let o = [(j >> 2) & 1, (j >> 1) & 1, j & 1];
            let key = [base[0] + o[0] as i32, base[1] + o[1] as i32, base[2] + o[2] as i32];
            if let Some(i) = pack(key).and_then(|k| hash.get(k)) {
                let wj = (0..3).map(|a| if o[a] == 1 { t[a] } else { 1.0 - t[a] }).product::<f32>();
                idx[j] = i as i64;
                w[j] = wj;
                sum += wj;
            }
        }
        if sum > 0.0 {
            for wj in w.iter_mut() {
                *wj /= sum;
            }
        }
    });
    (index, weight)
}
