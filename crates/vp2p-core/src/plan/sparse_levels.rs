//! The levels of a sparse voxel U-Net: voxel hashing of the points, coarsening by stride 2,
//! per level the 3x3x3 submanifold neighbour table and its kernel maps, per down step the
//! parent and child slot of each fine voxel and the children of each coarse voxel.
//!
//! Conventions (the network relies on them):
//! - voxel of a point at level `l`: `floor(p / (voxel_size * 2^l))`; coarse key = `floor(fine / 2)`;
//! - voxels are numbered in order of first appearance (points in input order at level 0, fine
//!   voxels in index order above), so a plan is deterministic;
//! - neighbour offset `k = (dx+1)*9 + (dy+1)*3 + (dz+1)` for `dx, dy, dz` in `-1..=1` (`k = 13` is
//!   the voxel itself); `neighbors[o*27 + k]` is the voxel at `o + (dx, dy, dz)`, or the sentinel
//!   `V` (the voxel count: the graph appends a zero row) when that voxel is empty. Symmetric:
//!   `neighbors[o][k] = i` exactly when `neighbors[i][26 - k] = o`;
//! - kernel maps: for each offset `k`, the pairs `(in, out)` with `neighbors[out][k] = in`, sorted
//!   by offset then by `out`; `kmap_offsets[k]..kmap_offsets[k+1]` are offset `k`'s pairs. A
//!   submanifold convolution is `out[o] += W_k^T in[i]` over every pair;
//! - child slot of a fine voxel: `(x & 1) * 4 + (y & 1) * 2 + (z & 1)` of its key;
//!   `children[c*8 + s]` is the fine voxel of coarse voxel `c` in slot `s`, or the sentinel
//!   `V_fine`. The up step from `l+1` to `l` uses the same parent and slot arrays.

use rayon::prelude::*;

use super::voxel_hash::{pack, unpack, VoxelHash};

/// One level of the sparse U-Net.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseLevel {
    pub voxel_size_m: f32,
    /// Integer coordinates of each voxel, `[V]`.
    pub coords: Vec<[i32; 3]>,
    /// `[V x 27]`, sentinel `V`.
    pub neighbors: Vec<i64>,
    /// Kernel map pairs, `[P]` each, and `[28]` segment starts per offset.
    pub kmap_in: Vec<i64>,
    pub kmap_out: Vec<i64>,
    pub kmap_offsets: Vec<i64>,
}

impl SparseLevel {
    pub fn len(&self) -> usize {
        self.coords.len()
    }
    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }
}

/// From level `l` to `l + 1`.
#[derive(Clone, Debug, PartialEq)]
pub struct DownStep {
    /// Coarse voxel of each fine voxel, `[V_l]`.
    pub parent: Vec<i64>,
    /// Child slot (0-7) of each fine voxel, `[V_l]`.
    pub slot: Vec<i64>,
    /// `[V_{l+1} x 8]`, sentinel `V_l`.
    pub children: Vec<i64>,
}

/// Offset `k` of the 27-neighbourhood.
#[inline]
pub fn neighbor_offset(k: usize) -> [i32; 3] {
    [(k / 9) as i32 - 1, ((k / 3) % 3) as i32 - 1, (k % 3) as i32 - 1]
}

/// The hash of a level, kept for trilinear lookups.
pub(crate) struct LevelHash {
    pub hash: VoxelHash,
}

/// Builds one level from its voxel coordinates: neighbour table and kernel maps.
pub(crate) fn build_level(coords: Vec<[i32; 3]>, voxel_size_m: f32) -> (SparseLevel, LevelHash) {
    let v = coords.len();
    let mut hash = VoxelHash::with_capacity(v);
    for c in &coords {
        hash.insert(pack(*c).expect("coordinates were range-checked"));
    }
    let sentinel = v as i64;
    let mut neighbors = vec![sentinel; v * 27];
    neighbors.par_chunks_mut(27).zip(coords.par_iter()).for_each(|(row, c)| {
        for (k, slot) in row.iter_mut().enumerate() {
            let d = neighbor_offset(k);
            let q = [c[0] + d[0], c[1] + d[1], c[2] + d[2]];
            if let Some(i) = pack(q).and_then(|p| hash.get(p)) {
                *slot = i as i64;
            }
        }
    });
    // Kernel maps: counting sort of the existing (in, out) pairs by offset.
    let mut counts = [0usize; 27];
    for row in neighbors.chunks_exact(27) {
        for (k, &i) in row.iter().enumerate() {
            counts[k] += (i != sentinel) as usize;
        }
    }
    let mut kmap_offsets = vec![0i64; 28];
    for k in 0..27 {
        kmap_offsets[k + 1] = kmap_offsets[k] + counts[k] as i64;
    }
    let total = kmap_offsets[27] as usize;
    let (mut kmap_in, mut kmap_out) = (vec![0i64; total], vec![0i64; total]);
    let mut cursor: Vec<usize> = kmap_offsets[..27].iter().map(|&o| o as usize).collect();
    for (o, row) in neighbors.chunks_exact(27).enumerate() {
        for (k, &i) in row.iter().enumerate() {
            if i != sentinel {
                kmap_in[cursor[k]] = i;
                kmap_out[cursor[k]] = o as i64;
                cursor[k] += 1;
            }
        }
    }
    (SparseLevel { voxel_size_m, coords, neighbors, kmap_in, kmap_out, kmap_offsets }, LevelHash { hash })
}

/// Coarsens a level by stride 2: the coarse coordinates and the down step.
pub(crate) fn coarsen(fine: &SparseLevel) -> (Vec<[i32; 3]>, DownStep) {
    let mut hash = VoxelHash::with_capacity(fine.len());
    let mut coarse = Vec::new();
    let mut parent = Vec::with_capacity(fine.len());
    let mut slot = Vec::with_capacity(fine.len());
    for c in &fine.coords {
        let p = [c[0] >> 1, c[1] >> 1, c[2] >> 1]; // arithmetic shift: floor division by 2
        let before = hash.len();
        let idx = hash.insert(pack(p).expect("coarse keys are in range"));
        if hash.len() > before {
            coarse.push(p);
        }
        parent.push(idx as i64);
        slot.push(((c[0] & 1) * 4 + (c[1] & 1) * 2 + (c[2] & 1)) as i64);
    }
    let mut children = vec![fine.len() as i64; coarse.len() * 8];
    for (f, (&p, &s)) in parent.iter().zip(&slot).enumerate() {
        children[p as usize * 8 + s as usize] = f as i64;
    }
    debug_assert!(coarse.iter().all(|c| unpack(pack(*c).unwrap()) == *c));
    (coarse, DownStep { parent, slot, children })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_cover_the_cube_and_pair_up() {
        for k in 0..27 {
            let d = neighbor_offset(k);
            let m = neighbor_offset(26 - k);
            assert_eq!([d[0] + m[0], d[1] + m[1], d[2] + m[2]], [0, 0, 0]);
        }
        assert_eq!(neighbor_offset(13), [0, 0, 0]);
    }

    #[test]
    fn negative_coordinates_coarsen_by_floor() {
        let (lvl, _) = build_level(vec![[-1, -2, 3], [0, -1, 2], [1, 1, 1]], 0.05);
        let (coarse, down) = coarsen(&lvl);
        assert_eq!(coarse, vec![[-1, -1, 1], [0, -1, 1], [0, 0, 0]]);
        assert_eq!(down.parent, vec![0, 1, 2]);
        assert_eq!(down.slot, vec![4 + 0 + 1, 0 + 2 + 0, 4 + 2 + 1]);
    }
}
