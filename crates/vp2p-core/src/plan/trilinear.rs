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
/// Points are visited in input order, so the outputs are written in order (scattering them
/// instead costs a cache miss per row); the neighbour rows read at the coarse levels stay in
/// cache. Sequential per level: the plan runs its levels side by side.
pub(crate) fn trilinear_weights(
    points: &[[f32; 3]],
    level: &SparseLevel,
    point_index: &[i64],
) -> (Vec<i64>, Vec<f32>) {
    let num_voxels = level.len();
    let size = level.voxel_size_m;
    let n = points.len();
    let mut index = vec![num_voxels as i64; n * 8];
    let mut weight = vec![0f32; n * 8];
    // Points arrive in random voxel order: the neighbour row of the point PREFETCH ahead is
    // requested early, so its cache misses overlap this point's work.
    const PREFETCH: usize = 16;
    index
        .chunks_exact_mut(8)
        .zip(weight.chunks_exact_mut(8))
        .zip(points.iter().zip(point_index))
        .enumerate()
        .for_each(|(n_i, ((idx, w), (p, &own)))| {
            #[cfg(target_arch = "x86_64")]
            if let Some(&ahead) = point_index.get(n_i + PREFETCH) {
                let row = level.neighbors[ahead as usize * 27..].as_ptr() as *const i8;
                // SAFETY: prefetching has no architectural effect; every address is inside the
                // row (216 bytes, four cache lines at most) of an existing voxel.
                unsafe {
                    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
                    _mm_prefetch(row, _MM_HINT_T0);
                    _mm_prefetch(row.add(64), _MM_HINT_T0);
                    _mm_prefetch(row.add(128), _MM_HINT_T0);
                    _mm_prefetch(row.add(208), _MM_HINT_T0);
                }
            }
            let own_key = level.coords[own as usize];
            // Per axis: the lower corner's offset from the own voxel (-1 or 0) and the weights
            // of the lower and upper corner.
            let mut lo = [0i32; 3];
            let mut wa = [[0f32; 2]; 3];
            for a in 0..3 {
                let f = p[a] / size - 0.5;
                let b = super::voxel_key::floor_i32(f);
                lo[a] = b - own_key[a];
                let t = f - b as f32;
                wa[a] = [1.0 - t, t];
            }
            if lo.iter().any(|&x| !(-1..=0).contains(&x)) {
                // Rounding put the corners out of the own voxel's reach (it cannot happen for
                // a point inside its voxel): take the own voxel's feature.
                idx[0] = own;
                w[0] = 1.0;
                return;
            }
            let row = &level.neighbors[own as usize * 27..own as usize * 27 + 27];
            let k0 = ((lo[0] + 1) * 9 + (lo[1] + 1) * 3 + (lo[2] + 1)) as usize;
            let mut sum = 0.0f32;
            for j in 0..8 {
                let (i, k, l) = ((j >> 2) & 1, (j >> 1) & 1, j & 1);
                let v = row[k0 + i * 9 + k * 3 + l];
                if v != num_voxels as i64 {
                    let wj = wa[0][i] * wa[1][k] * wa[2][l];
                    idx[j] = v;
                    w[j] = wj;
                    sum += wj;
                }
            }
            // The own voxel is a corner, so the sum is positive (zero only for a point exactly on
            // a far face, where its own corner's weight vanishes: then the own voxel alone).
            if sum > 0.0 {
                let inv = 1.0 / sum;
                w.iter_mut().for_each(|x| *x *= inv);
            } else {
                idx.fill(num_voxels as i64);
                w.fill(0.0);
                idx[0] = own;
                w[0] = 1.0;
            }
        });
    (index, weight)
}
