//! The levels of a sparse voxel U-Net: voxelisation of the points, coarsening by stride 2,
//! per level the 3x3x3 submanifold neighbour table and its kernel maps, per down step the
//! parent and child slot of each fine voxel and the children of each coarse voxel.
//!
//! Conventions (the network relies on them):
//! - voxel of a point at level `l`: `floor(p / (voxel_size * 2^l))`; coarse key = `floor(fine / 2)`;
//! - voxels are numbered in the order of their packed keys, lexicographic in (x, y, z) (see
//!   [`super::voxel_key`]), so a plan is deterministic and neighbouring voxels sit close in
//!   memory. The "hashing" is a sort: keys are sorted once per level and every neighbour is
//!   found by a linear merge of the sorted keys with themselves shifted by the offset;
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

use super::voxel_key::{packed_delta, sorted_unique, unpack};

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

/// Forward offsets `k = 14..27` in groups of consecutive `dz` (same `dx`, `dy`): the first
/// offset of each group and how many it holds. `(0, 0, +1)` alone, then `(0, 1, *)`,
/// `(1, -1, *)`, `(1, 0, *)`, `(1, 1, *)`.
const FORWARD_GROUPS: [(usize, usize); 5] = [(14, 1), (15, 3), (18, 3), (21, 3), (24, 3)];

/// For the offsets `first..first + count` (consecutive `dz`), the `(o, j)` pairs with
/// `keys[j] = keys[o] + delta(k)`, one list per offset, by one merge walk: both sides sorted,
/// so `o` and `j` both increase, and the keys `key + delta(first) + dz` that exist sit at
/// consecutive positions.
fn merge_matches(keys: &[u64], first: usize, count: usize) -> Vec<Vec<(u32, u32)>> {
    let mut out: Vec<Vec<(u32, u32)>> = (0..count).map(|_| Vec::new()).collect();
    let delta = packed_delta(neighbor_offset(first));
    let n = keys.len();
    let mut j = 0usize;
    for (o, &key) in keys.iter().enumerate() {
        let target = key.wrapping_add(delta);
        while j < n && keys[j] < target {
            j += 1;
        }
        if j == n {
            break;
        }
        if keys[j] - target >= count as u64 {
            continue; // no key in target..target + count (the common case)
        }
        let mut jj = j;
        for (dz, list) in out.iter_mut().enumerate() {
            if jj < n && keys[jj] == target + dz as u64 {
                list.push((o as u32, jj as u32));
                jj += 1;
            }
        }
    }
    out
}

/// Builds one level from its sorted, distinct packed keys: neighbour table and kernel maps.
pub(crate) fn build_level(keys: &[u64], voxel_size_m: f32) -> SparseLevel {
    let v = keys.len();
    let sentinel = v as i64;
    // Forward offsets k = 14..27 by merge walks; offset 26 - k is the same list with the roles
    // swapped, and k = 13 is every voxel itself.
    let forward: Vec<Vec<(u32, u32)>> = FORWARD_GROUPS
        .par_iter()
        .flat_map_iter(|&(first, count)| merge_matches(keys, first, count))
        .collect();
    let pairs_of = |k: usize| -> usize {
        match k {
            13 => v,
            14.. => forward[k - 14].len(),
            _ => forward[26 - k - 14].len(),
        }
    };
    let mut kmap_offsets = vec![0i64; 28];
    for k in 0..27 {
        kmap_offsets[k + 1] = kmap_offsets[k] + pairs_of(k) as i64;
    }
    let total = kmap_offsets[27] as usize;
    let (mut kmap_in, mut kmap_out) = (vec![0i64; total], vec![0i64; total]);
    let mut neighbors = vec![sentinel; v * 27];
    for k in 0..27 {
        let base = kmap_offsets[k] as usize;
        let (ins, outs) =
            (&mut kmap_in[base..base + pairs_of(k)], &mut kmap_out[base..base + pairs_of(k)]);
        match k {
            13 => {
                for o in 0..v {
                    ins[o] = o as i64;
                    outs[o] = o as i64;
                    neighbors[o * 27 + 13] = o as i64;
                }
            }
            // neighbors[o][k] = j: input j, output o (sorted by o).
            14.. => {
                for (p, &(o, j)) in forward[k - 14].iter().enumerate() {
                    ins[p] = j as i64;
                    outs[p] = o as i64;
                    neighbors[o as usize * 27 + k] = j as i64;
                }
            }
            // neighbors[j][26 - (k')] = o for the forward pairs (o, j) of k' = 26 - k: input o,
            // output j (sorted by j, since j increases with o).
            _ => {
                for (p, &(o, j)) in forward[26 - k - 14].iter().enumerate() {
                    ins[p] = o as i64;
                    outs[p] = j as i64;
                    neighbors[j as usize * 27 + k] = o as i64;
                }
            }
        }
    }
    let coords = keys.iter().map(|&k| unpack(k)).collect();
    SparseLevel { voxel_size_m, coords, neighbors, kmap_in, kmap_out, kmap_offsets }
}

/// Coarsens a level (its sorted, distinct packed keys) by stride 2: the coarse level's sorted
/// keys and the down step. Needs no neighbour table, so every level's keys can be known before
/// any level is built.
pub(crate) fn coarsen(fine: &[u64]) -> (Vec<u64>, DownStep) {
    let coords: Vec<[i32; 3]> = fine.iter().map(|&k| unpack(k)).collect();
    let parent_keys: Vec<u64> = coords
        .iter()
        .map(|c| {
            super::voxel_key::pack([c[0] >> 1, c[1] >> 1, c[2] >> 1])
                .expect("coarse keys are in range")
        })
        .collect();
    let (coarse, parent) = sorted_unique(&parent_keys);
    // Arithmetic shift and `& 1` are floor division and its remainder, negatives included.
    let slot: Vec<i64> =
        coords.iter().map(|c| ((c[0] & 1) * 4 + (c[1] & 1) * 2 + (c[2] & 1)) as i64).collect();
    let mut children = vec![fine.len() as i64; coarse.len() * 8];
    for (f, (&p, &s)) in parent.iter().zip(&slot).enumerate() {
        children[p as usize * 8 + s as usize] = f as i64;
    }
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
        use super::super::voxel_key::pack;
        let keys: Vec<u64> =
            [[-1, -2, 3], [0, -1, 2], [1, 1, 1]].iter().map(|&k| pack(k).unwrap()).collect();
        let lvl = build_level(&keys, 0.05);
        let (coarse, down) = coarsen(&keys);
        let coarse: Vec<[i32; 3]> = coarse.iter().map(|&k| unpack(k)).collect();
        assert_eq!(coarse, vec![[-1, -1, 1], [0, -1, 1], [0, 0, 0]]);
        assert_eq!(down.parent, vec![0, 1, 2]);
        assert_eq!(down.slot, vec![4 + 1, 2, 4 + 2 + 1]); // (x&1)*4 + (y&1)*2 + (z&1)
                                                          // [0, -1, 2] and [1, 1, 1] are not neighbours; [-1, -2, 3] and [0, -1, 2] are.
        assert_eq!(lvl.neighbors[24], 1); // voxel 0, offset (1, 1, -1)
        assert_eq!(lvl.neighbors[27 + 2], 0); // voxel 1, offset (-1, -1, 1)
    }
}
