//! Exact k-nearest-neighbour queries over a small point set, by a uniform grid over the two
//! horizontal axes (camera frame: x and z; y points down and street scenes are flat in it).
//!
//! Contract: [`GridKnn::nearest`] returns the `k` nearest points (Euclidean, in 3D) of a query,
//! nearest first, ties to the lower index; exact for any input, whatever its orientation: the
//! search visits rings of cells around the query's cell and stops once the nearest possible
//! point of the next ring (by horizontal distance, a lower bound of the 3D distance) is no
//! nearer than the current k-th. Fast when the set is spread over the horizontal plane.

/// A grid index over a point set.
pub struct GridKnn<'a> {
    points: &'a [[f32; 3]],
    cell_m: f32,
    min: [f32; 2],
    dims: [usize; 2],
    /// Items of cell `c` are `items[starts[c]..starts[c + 1]]`.
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl<'a> GridKnn<'a> {
    /// An index with about `per_cell` points per occupied cell for a set spread over its bounds.
    pub fn new(points: &'a [[f32; 3]], per_cell: f32) -> Self {
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for p in points {
            for (a, c) in [0usize, 2].iter().enumerate() {
                lo[a] = lo[a].min(p[*c]);
                hi[a] = hi[a].max(p[*c]);
            }
        }
        if points.is_empty() {
            lo = [0.0; 2];
            hi = [0.0; 2];
        }
        let area = ((hi[0] - lo[0]) * (hi[1] - lo[1])).max(1e-6);
        let cell_m = (area * per_cell / points.len().max(1) as f32).sqrt().max(1e-3);
        let dims = [((hi[0] - lo[0]) / cell_m) as usize + 1, ((hi[1] - lo[1]) / cell_m) as usize + 1];
        let cell_of = |p: &[f32; 3]| -> usize {
            let cx = (((p[0] - lo[0]) / cell_m) as usize).min(dims[0] - 1);
            let cz = (((p[2] - lo[1]) / cell_m) as usize).min(dims[1] - 1);
            cz * dims[0] + cx
        };
        let mut starts = vec![0u32; dims[0] * dims[1] + 1];
        for p in points {
            starts[cell_of(p) + 1] += 1;
        }
        for c in 0..dims[0] * dims[1] {
            starts[c + 1] += starts[c];
        }
        let mut cursor = starts.clone();
        let mut items = vec![0u32; points.len()];
        for (i, p) in points.iter().enumerate() {
            let c = cell_of(p);
            items[cursor[c] as usize] = i as u32;
            cursor[c] += 1;
        }
        Self { points, cell_m, min: lo, dims, starts, items }
    }

    /// The `k` nearest points of `q`: `(index, squared distance)`, nearest first. Fewer when the
    /// set has fewer than `k` points.
    pub fn nearest(&self, q: &[f32; 3], k: usize, out: &mut Vec<(u32, f32)>) {
        out.clear();
        if k > 0 {
            let mut found = SelectK { k, kept: std::mem::take(out), worst: None };
            self.search(q, &mut found);
            *out = found.finish();
        }
    }

    /// The 3 nearest points of `q` (as [`GridKnn::nearest`] with `k = 3`, in a fixed-size
    /// buffer) and how many there are (fewer when the set has fewer than 3 points).
    pub fn nearest3(&self, q: &[f32; 3]) -> ([(u32, f32); 3], usize) {
        let mut top = Top3 { best: [(u32::MAX, f32::INFINITY); 3], len: 0 };
        self.search(q, &mut top);
        (top.best, top.len)
    }

    /// Visits the cells ring by ring around `q`'s cell, offering every point to `found`, until
    /// the next ring cannot hold a point nearer than `found`'s current worst.
    fn search(&self, q: &[f32; 3], found: &mut impl Candidates) {
        if self.points.is_empty() {
            return;
        }
        let fx = (q[0] - self.min[0]) / self.cell_m;
        let fz = (q[2] - self.min[1]) / self.cell_m;
        let cx = (fx.max(0.0) as usize).min(self.dims[0] - 1) as isize;
        let cz = (fz.max(0.0) as usize).min(self.dims[1] - 1) as isize;
        let max_ring = self.dims[0].max(self.dims[1]) as isize;
        for r in 0..=max_ring {
            // The ring's nearest possible point: at least (r - 1) whole cells away horizontally,
            // plus the query's distance to its own cell's border.
            if r > 0 {
                if let Some(worst) = found.worst_if_full() {
                    let inner = [fx - cx as f32, (cx + 1) as f32 - fx, fz - cz as f32, (cz + 1) as f32 - fz];
                    let gap = (r - 1) as f32 + inner.iter().fold(f32::INFINITY, |a, &b| a.min(b.max(0.0)));
                    let bound = gap * self.cell_m;
                    if bound * bound > worst {
                        break;
                    }
                }
            }
            for dz in -r..=r {
                let z = cz + dz;
                if z < 0 || z >= self.dims[1] as isize {
                    continue;
                }
                let step = if dz == -r || dz == r { 1 } else { (2 * r).max(1) };
                let mut dx = -r;
                while dx <= r {
                    let x = cx + dx;
                    if x >= 0 && x < self.dims[0] as isize {
                        self.scan_cell(z as usize * self.dims[0] + x as usize, q, found);
                    }
                    dx += step;
                }
            }
        }
    }
}

impl GridKnn<'_> {
    #[inline(always)]
    fn scan_cell(&self, c: usize, q: &[f32; 3], found: &mut impl Candidates) {
        for &i in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
            let p = &self.points[i as usize];
            let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
            found.offer(i, d);
        }
    }
}

/// The nearest points found so far, ordered by `(distance, index)`.
trait Candidates {
    /// The worst kept distance, once as many points are kept as asked for.
    fn worst_if_full(&mut self) -> Option<f32>;
    fn offer(&mut self, i: u32, d: f32);
}

/// Any `k`: every candidate is kept until a ring ends, when the `k` best are selected (a linear
/// selection, not an insertion per candidate) and the rest dropped.
struct SelectK {
    k: usize,
    kept: Vec<(u32, f32)>,
    /// The `k`-th best distance at the last selection.
    worst: Option<f32>,
}

fn by_distance(a: &(u32, f32), b: &(u32, f32)) -> std::cmp::Ordering {
    a.1.total_cmp(&b.1).then(a.0.cmp(&b.0))
}

impl SelectK {
    fn select(&mut self) {
        if self.kept.len() >= self.k {
            if self.kept.len() > self.k {
                self.kept.select_nth_unstable_by(self.k - 1, by_distance);
                self.kept.truncate(self.k);
            }
            self.worst = Some(self.kept.iter().fold(f32::NEG_INFINITY, |a, x| a.max(x.1)));
        }
    }

    /// The `k` best (fewer when the set is smaller), nearest first, ties to the lower index.
    fn finish(mut self) -> Vec<(u32, f32)> {
        self.select();
        self.kept.sort_unstable_by(by_distance);
        self.kept
    }
}

impl Candidates for SelectK {
    fn worst_if_full(&mut self) -> Option<f32> {
        self.select();
        self.worst
    }
    #[inline]
    fn offer(&mut self, i: u32, d: f32) {
        // Beyond the k-th best of an earlier selection it can never be kept (a tie may be).
        if self.worst.is_none_or(|w| d <= w) {
            self.kept.push((i, d));
        }
    }
}

/// `k = 3`, in registers.
struct Top3 {
    best: [(u32, f32); 3],
    len: usize,
}

impl Candidates for Top3 {
    fn worst_if_full(&mut self) -> Option<f32> {
        (self.len == 3).then_some(self.best[2].1)
    }
    #[inline]
    fn offer(&mut self, i: u32, d: f32) {
        // (d, i) before (a.1, a.0) lexicographically; distances are never NaN.
        let before = |a: (u32, f32)| d < a.1 || (d == a.1 && i < a.0);
        if self.len == 3 && !before(self.best[2]) {
            return;
        }
        let mut pos = self.len.min(2);
        while pos > 0 && before(self.best[pos - 1]) {
            self.best[pos] = self.best[pos - 1];
            pos -= 1;
        }
        self.best[pos] = (i, d);
        self.len = (self.len + 1).min(3);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn exact_against_brute_force() {
        let mut rng = Rng::new(4);
        // A flat street-like set plus a tall column (not flat), and queries inside and outside.
        let mut pts: Vec<[f32; 3]> =
            (0..800).map(|_| [rng.uniform_in(-40.0, 40.0) as f32, rng.uniform_in(-3.0, 2.0) as f32, rng.uniform_in(-40.0, 40.0) as f32]).collect();
        pts.extend((0..50).map(|i| [5.0, -(i as f32), 5.0]));
        let grid = GridKnn::new(&pts, 2.0);
        let mut out = Vec::new();
        for qi in 0..300 {
            let q = if qi < 200 {
                pts[qi * 4]
            } else {
                [rng.uniform_in(-80.0, 80.0) as f32, rng.uniform_in(-30.0, 5.0) as f32, rng.uniform_in(-80.0, 80.0) as f32]
            };
            grid.nearest(&q, 5, &mut out);
            let mut all: Vec<(f32, u32)> =
                pts.iter().enumerate().map(|(i, p)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2), i as u32)).collect();
            all.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let want: Vec<u32> = all[..5].iter().map(|x| x.1).collect();
            let got: Vec<u32> = out.iter().map(|x| x.0).collect();
            assert_eq!(got, want, "query {qi}");
        }
        for qi in 0..300 {
            let q = pts[(qi * 7) % pts.len()];
            grid.nearest(&q, 3, &mut out);
            let (top, len) = grid.nearest3(&q);
            assert_eq!(&top[..len], &out[..], "query {qi}");
        }
        let few = GridKnn::new(&pts[..2], 2.0);
        let (top, len) = few.nearest3(&[0.0, 0.0, 0.0]);
        assert_eq!(len, 2);
        few.nearest(&[0.0, 0.0, 0.0], 3, &mut out);
        assert_eq!(&top[..len], &out[..]);
        few.nearest(&[0.0, 0.0, 0.0], 3, &mut out);
        assert_eq!(out.len(), 2);
    }
}
