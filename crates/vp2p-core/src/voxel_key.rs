//! Voxel keys: integer voxel coordinates packed into one `u64` whose order is lexicographic in
//! (x, y, z), so sorting packed keys sorts voxels, and a neighbour at offset `(dx, dy, dz)` has
//! the key `key + dx * 2^42 + dy * 2^21 + dz` (no carries while every coordinate stays within
//! [`MAX_COORD`], which [`pack`] and the plan's input check guarantee).
//!
//! Layout: 21 bits per axis, each coordinate offset by 2^20.
//!
//! Shared by the pair protocol's voxel downsampling ([`crate::pairs`]) and the geometry plan's
//! sparse levels ([`crate::plan`]); it imports nothing of the pipeline.

/// Largest magnitude of a voxel coordinate that [`pack`] accepts.
pub const MAX_COORD: i32 = (1 << 20) - 2;

/// Packs a voxel key; `None` when a coordinate is out of range.
#[inline]
pub fn pack(k: [i32; 3]) -> Option<u64> {
    if k.iter().any(|c| c.abs() > MAX_COORD) {
        return None;
    }
    let f = |c: i32| (c + (1 << 20)) as u64;
    Some(f(k[0]) << 42 | f(k[1]) << 21 | f(k[2]))
}

/// Unpacks a key made by [`pack`].
#[inline]
pub fn unpack(p: u64) -> [i32; 3] {
    let f = |v: u64| (v & ((1 << 21) - 1)) as i32 - (1 << 20);
    [f(p >> 42), f(p >> 21), f(p)]
}

/// The packed difference of an offset, to add with `wrapping_add`.
#[inline]
pub fn packed_delta(d: [i32; 3]) -> u64 {
    ((d[0] as i64) << 42).wrapping_add((d[1] as i64) << 21).wrapping_add(d[2] as i64) as u64
}

/// `floor(x)` as an integer without a libm call (baseline x86-64 has no rounding instruction).
#[inline]
pub fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

/// The voxel key of a point, `floor(p / size)` per axis.
#[inline]
pub fn voxel_of(p: &[f32; 3], size: f32) -> [i32; 3] {
    [floor_i32(p[0] / size), floor_i32(p[1] / size), floor_i32(p[2] / size)]
}

/// Sorts `(key, item)` pairs by key, stably (so pairs whose items ascend come out ordered by
/// `(key, item)`): a least-significant-digit radix sort on 11-bit digits, skipping the digits
/// on which every key agrees (most of them for packed voxel keys). O(n) per digit.
pub fn radix_sort_pairs(v: &mut Vec<(u64, u32)>) {
    const BITS: u32 = 11;
    const BUCKETS: usize = 1 << BITS;
    let n = v.len();
    if n < 2 {
        return;
    }
    let (mut all_or, mut all_and) = (0u64, u64::MAX);
    for &(k, _) in v.iter() {
        all_or |= k;
        all_and &= k;
    }
    let varying = all_or ^ all_and; // bits on which the keys differ
    let mut tmp = vec![(0u64, 0u32); n];
    let mut shift = 0;
    while shift < 64 {
        let mask = ((BUCKETS as u64) - 1) << shift;
        if varying & mask != 0 {
            let mut count = [0usize; BUCKETS];
            for &(k, _) in v.iter() {
                count[((k >> shift) as usize) & (BUCKETS - 1)] += 1;
            }
            let mut sum = 0;
            for c in count.iter_mut() {
                let here = *c;
                *c = sum;
                sum += here;
            }
            for &e in v.iter() {
                let d = ((e.0 >> shift) as usize) & (BUCKETS - 1);
                tmp[count[d]] = e;
                count[d] += 1;
            }
            std::mem::swap(v, &mut tmp);
        }
        shift += BITS;
    }
}

/// Sorted distinct keys of `keys`, and for each input its position among them.
pub fn sorted_unique(keys: &[u64]) -> (Vec<u64>, Vec<i64>) {
    let mut order: Vec<(u64, u32)> = keys.iter().enumerate().map(|(i, &k)| (k, i as u32)).collect();
    radix_sort_pairs(&mut order);
    let mut unique = Vec::with_capacity(keys.len());
    let mut index = vec![0i64; keys.len()];
    for &(k, i) in &order {
        if unique.last() != Some(&k) {
            unique.push(k);
        }
        index[i as usize] = unique.len() as i64 - 1;
    }
    (unique, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_roundtrip_order_and_deltas() {
        for k in [[0, 0, 0], [-1, 2, -3], [MAX_COORD, -MAX_COORD, 7]] {
            assert_eq!(unpack(pack(k).unwrap()), k);
        }
        assert!(pack([MAX_COORD + 1, 0, 0]).is_none());
        assert!(pack([-2, 5, 5]).unwrap() < pack([-1, -9, -9]).unwrap());
        assert!(pack([0, -1, 9]).unwrap() < pack([0, 0, -9]).unwrap());
        let k = pack([3, -4, 5]).unwrap();
        for d in [[1, 1, 1], [-1, 0, 1], [0, -1, -1], [1, -1, 0]] {
            assert_eq!(unpack(k.wrapping_add(packed_delta(d))), [3 + d[0], -4 + d[1], 5 + d[2]]);
        }
    }

    #[test]
    fn radix_sort_equals_a_comparison_sort() {
        let mut rng = crate::rng::Rng::new(2);
        for n in [0usize, 1, 2, 100, 5000] {
            let mut v: Vec<(u64, u32)> = (0..n)
                .map(|i| {
                    let k = [
                        rng.below(300) as i32 - 150,
                        rng.below(20) as i32 - 10,
                        rng.below(300) as i32 - 150,
                    ];
                    (pack(k).unwrap(), i as u32)
                })
                .collect();
            let mut want = v.clone();
            want.sort_unstable();
            radix_sort_pairs(&mut v);
            assert_eq!(v, want, "n = {n}");
        }
        let mut wide = vec![(u64::MAX, 0), (0, 1), (1 << 63, 2), (7, 3), (0, 4)];
        radix_sort_pairs(&mut wide);
        assert_eq!(wide, vec![(0, 1), (0, 4), (7, 3), (1 << 63, 2), (u64::MAX, 0)]);
    }

    #[test]
    fn floor_matches_std() {
        for x in [-2.5f32, -2.0, -0.1, -0.0, 0.0, 0.3, 1.0, 7.99, -1e6, 1e6] {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
        }
    }

    #[test]
    fn sorted_unique_indexes_every_input() {
        let keys = [7u64, 3, 7, 1, 3];
        let (u, idx) = sorted_unique(&keys);
        assert_eq!(u, vec![1, 3, 7]);
        assert_eq!(idx, vec![2, 1, 2, 0, 1]);
    }
}
