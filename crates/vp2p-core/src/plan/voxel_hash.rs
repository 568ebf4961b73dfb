//! A small open-addressing hash table from voxel keys to dense indices.
//!
//! Keys are integer voxel coordinates packed into 63 bits (21 bits per axis, offset by 2^20),
//! so `|coordinate| < 2^20` voxels; [`pack`] refuses others. Linear probing, capacity a power of
//! two at least twice the number of keys, a multiplicative (Fibonacci) hash. Indices are handed
//! out in insertion order, so the result is deterministic.

/// Largest magnitude of a voxel coordinate that [`pack`] accepts.
pub const MAX_COORD: i32 = (1 << 20) - 1;

const EMPTY: u64 = u64::MAX;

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

/// Map from packed keys to `u32` indices `0..len` in insertion order.
#[derive(Clone, Debug)]
pub struct VoxelHash {
    keys: Vec<u64>,
    vals: Vec<u32>,
    mask: usize,
    len: usize,
}

impl VoxelHash {
    /// A table for up to `n` keys.
    pub fn with_capacity(n: usize) -> Self {
        let cap = (2 * n.max(8)).next_power_of_two();
        Self { keys: vec![EMPTY; cap], vals: vec![0; cap], mask: cap - 1, len: 0 }
    }

    #[inline]
    fn slot(&self, key: u64) -> usize {
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 20) as usize & self.mask
    }

    /// The index of `key`, inserting it (with the next index) when new. The table must have
    /// been sized for all keys inserted.
    #[inline]
    pub fn insert(&mut self, key: u64) -> u32 {
        let mut s = self.slot(key);
        loop {
            let k = self.keys[s];
            if k == key {
                return self.vals[s];
            }
            if k == EMPTY {
                assert!(self.len < self.mask, "VoxelHash sized too small");
                self.keys[s] = key;
                self.vals[s] = self.len as u32;
                self.len += 1;
                return self.vals[s];
            }
            s = (s + 1) & self.mask;
        }
    }

    /// The index of `key`, if present.
    #[inline]
    pub fn get(&self, key: u64) -> Option<u32> {
        let mut s = self.slot(key);
        loop {
            let k = self.keys[s];
            if k == key {
                return Some(self.vals[s]);
            }
            if k == EMPTY {
                return None;
            }
            s = (s + 1) & self.mask;
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_roundtrip_and_range() {
        for k in [[0, 0, 0], [-1, 2, -3], [MAX_COORD, -MAX_COORD, 7]] {
            assert_eq!(unpack(pack(k).unwrap()), k);
        }
        assert!(pack([MAX_COORD + 1, 0, 0]).is_none());
    }

    #[test]
    fn insert_get_in_order() {
        let mut h = VoxelHash::with_capacity(1000);
        let keys: Vec<u64> = (0..1000).map(|i| pack([i % 10 - 5, i / 10 - 50, (i * 7) % 13]).unwrap()).collect();
        let idx: Vec<u32> = keys.iter().map(|&k| h.insert(k)).collect();
        let mut distinct = keys.clone();
        distinct.sort();
        distinct.dedup();
        assert_eq!(h.len(), distinct.len());
        for (k, i) in keys.iter().zip(&idx) {
            assert_eq!(h.get(*k), Some(*i));
        }
        assert_eq!(idx[0], 0);
        assert!(h.get(pack([100, 100, 100]).unwrap()).is_none());
    }
}
