//! Exact k-nearest-neighbour queries over a small point set, by a uniform grid over the two
//! horizontal axes (camera frame: x and z; y points down and street scenes are flat in it).
//!
//! Contract: [`GridKnn::nearest`] returns the `k` nearest points (Euclidean, in 3D) of a query,
//! nearest first, ties to the lower index; exact for any input, whatever its orientation: the
//! search visits rings of cells around the query's cell and stops once the nearest possible
//! point of the next ring (by horizontal distance, a lower bound of the 3D distance) is no
//! nearer than the current k-th. Fast when the set is spread over the horizontal plane.
//!
//! Cost, whatever the geometry (collinear, coplanar, every point in one spot, a thin strip
//! kilometres long): the grid has at most about `n / per_cell + 2` cells (its cell size is
//! chosen from both extents, not from the area alone), and a query only ever touches cells
//! inside the grid, each at most once, so one query costs at most `O(cells + n)`, never more
//! than a brute-force scan plus the grid's size.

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

/// The cell size giving about `target` cells to a grid over extents `a` by `b` (metres):
/// the positive root of `(a / s + 1) * (b / s + 1) = target` in `1 / s`, so that a thin
/// extent (a line, `b = 0`) does not multiply the cells of the long one. Never below a
/// millimetre; a single cell covering everything when `target <= 1`.
fn cell_size(a: f32, b: f32, target: f64) -> f32 {
    let (a, b) = (a.max(0.0) as f64, b.max(0.0) as f64);
    let whole = (a.max(b) * 2.0).max(1e-3) as f32;
    if target <= 1.0 || a + b == 0.0 {
        return whole;
    }
    let inv = if a * b == 0.0 {
        (target - 1.0) / (a + b)
    } else {
        (-(a + b) + ((a + b).powi(2) + 4.0 * a * b * (target - 1.0)).sqrt()) / (2.0 * a * b)
    };
    if !(inv.is_finite() && inv > 0.0) {
        return whole;
    }
    ((1.0 / inv) as f32).max(1e-3)
}

impl<'a> GridKnn<'a> {
    /// An index with about `per_cell` points per cell (at most about `n / per_cell + 2`
    /// cells, whatever the set's shape).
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
        let target = points.len().max(1) as f64 / per_cell.max(1e-3) as f64;
        let cell_m = cell_size(hi[0] - lo[0], hi[1] - lo[1], target);
        // Rounding (and the millimetre floor) can add a row or column; the product stays
        // within a small multiple of `target`.
        let dim = |a: usize| (((hi[a] - lo[a]) / cell_m) as usize).saturating_add(1);
        let dims = [dim(0), dim(1)];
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

    /// The number of cells of the grid.
    pub fn cell_count(&self) -> usize {
        self.dims[0] * self.dims[1]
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
    /// the next ring cannot hold a point nearer than `found`'s current worst. Returns the
    /// number of cells visited (each cell of the grid at most once).
    fn search(&self, q: &[f32; 3], found: &mut impl Candidates) -> usize {
        if self.points.is_empty() {
            return 0;
        }
        let fx = (q[0] - self.min[0]) / self.cell_m;
        let fz = (q[2] - self.min[1]) / self.cell_m;
        let cx = (fx.max(0.0) as usize).min(self.dims[0] - 1) as isize;
        let cz = (fz.max(0.0) as usize).min(self.dims[1] - 1) as isize;
        let (nx, nz) = (self.dims[0] as isize, self.dims[1] as isize);
        // Past this ring every cell of the grid has been visited.
        let max_ring = cx.max(nx - 1 - cx).max(cz).max(nz - 1 - cz);
        let mut visited = 0usize;
        for r in 0..=max_ring {
            // The ring's nearest possible point: at least (r - 1) whole cells away horizontally,
            // plus the query's distance to its own cell's border.
            if r > 0 {
                if let Some(worst) = found.worst_if_full() {
                    let inner = [
                        fx - cx as f32,
                        (cx + 1) as f32 - fx,
                        fz - cz as f32,
                        (cz + 1) as f32 - fz,
                    ];
                    let gap = (r - 1) as f32
                        + inner.iter().fold(f32::INFINITY, |a, &b| a.min(b.max(0.0)));
                    let bound = gap * self.cell_m;
                    if bound * bound > worst {
                        break;
                    }
                }
            }
            // Only the ring's cells inside the grid: its top and bottom rows (clamped), then its
            // left and right columns (when inside) over the rows between.
            if r == 0 {
                self.scan_cell(cz as usize * self.dims[0] + cx as usize, q, found);
                visited += 1;
                continue;
            }
            let (x0, x1) = ((cx - r).max(0), (cx + r).min(nx - 1));
            for z in [cz - r, cz + r] {
                if (0..nz).contains(&z) {
                    for x in x0..=x1 {
                        self.scan_cell(z as usize * self.dims[0] + x as usize, q, found);
                    }
                    visited += (x1 - x0 + 1) as usize;
                }
            }
            for x in [cx - r, cx + r] {
                if (0..nx).contains(&x) {
                    for z in (cz - r + 1).max(0)..=(cz + r - 1).min(nz - 1) {
                        self.scan_cell(z as usize * self.dims[0] + x as usize, q, found);
                        visited += 1;
                    }
                }
            }
        }
        visited
    }

    /// The number of cells a `k`-nearest query of `q` visits (the work it does over the grid).
    #[cfg(test)]
    fn cells_visited(&self, q: &[f32; 3], k: usize) -> usize {
        let mut found = SelectK { k, kept: Vec::new(), worst: None };
        self.search(q, &mut found)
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
        let mut pts: Vec<[f32; 3]> = (0..800)
            .map(|_| {
                [
                    rng.uniform_in(-40.0, 40.0) as f32,
                    rng.uniform_in(-3.0, 2.0) as f32,
                    rng.uniform_in(-40.0, 40.0) as f32,
                ]
            })
            .collect();
        pts.extend((0..50).map(|i| [5.0, -(i as f32), 5.0]));
        let grid = GridKnn::new(&pts, 2.0);
        let mut out = Vec::new();
        for qi in 0..300 {
            let q = if qi < 200 {
                pts[qi * 4]
            } else {
                [
                    rng.uniform_in(-80.0, 80.0) as f32,
                    rng.uniform_in(-30.0, 5.0) as f32,
                    rng.uniform_in(-80.0, 80.0) as f32,
                ]
            };
            grid.nearest(&q, 5, &mut out);
            let mut all: Vec<(f32, u32)> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    (
                        (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2),
                        i as u32,
                    )
                })
                .collect();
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

    /// Brute-force `k` nearest of `q`, ties to the lower index.
    fn brute(pts: &[[f32; 3]], q: &[f32; 3], k: usize) -> Vec<u32> {
        let mut all: Vec<(f32, u32)> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| {
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2), i as u32)
            })
            .collect();
        all.sort_by(|a, b| a.partial_cmp(b).unwrap());
        all.iter().take(k).map(|x| x.1).collect()
    }

    /// Degenerate sets: a line 10 km long (once hung the plan: millions of empty cells, rings
    /// scanned over rows outside the grid), a vertical column, one spot, a thin strip.
    fn degenerate_sets(n: usize) -> Vec<(&'static str, Vec<[f32; 3]>)> {
        let t = |i: usize| i as f32 / (n - 1) as f32;
        vec![
            ("collinear x 2..9990 m", (0..n).map(|i| [2.0 + 9988.0 * t(i), 0.0, 0.0]).collect()),
            ("collinear z 2..50 m", (0..n).map(|i| [0.0, 1.5, 2.0 + 48.0 * t(i)]).collect()),
            ("vertical column", (0..n).map(|i| [3.0, -50.0 * t(i), 7.0]).collect()),
            ("one spot", vec![[1.0, 2.0, 3.0]; n]),
            (
                "strip 10 km by 1 cm",
                (0..n)
                    .map(|i| {
                        [-5000.0 + 10000.0 * t(i), 0.0, 0.01 * ((i * 7919) % n) as f32 / n as f32]
                    })
                    .collect(),
            ),
        ]
    }

    #[test]
    fn degenerate_clouds_bounded_grid_and_work() {
        let n = 114_000;
        for (name, pts) in degenerate_sets(n) {
            for (per_cell, k) in [(8.0f32, 64usize), (2.0, 16), (0.4, 3)] {
                let grid = GridKnn::new(&pts, per_cell);
                let target = n as f32 / per_cell;
                assert!(
                    grid.cell_count() as f32 <= 2.0 * target + 4.0,
                    "{name}: {} cells for {target}",
                    grid.cell_count()
                );
                // A query visits few cells: about k / per_cell, with a wide margin, never the grid.
                let worst =
                    (0..50).map(|i| grid.cells_visited(&pts[i * (n / 50)], k)).max().unwrap();
                assert!(
                    worst as f32 <= 20.0 * (k as f32 / per_cell + 8.0),
                    "{name}, k {k}: {worst} cells visited"
                );
            }
        }
    }

    #[test]
    fn degenerate_clouds_exact() {
        let n = 2000;
        for (name, pts) in degenerate_sets(n) {
            let grid = GridKnn::new(&pts, 2.0);
            let mut out = Vec::new();
            for qi in 0..40 {
                let q =
                    if qi % 2 == 0 { pts[qi * 37] } else { [qi as f32 * 100.0, 1.0, -(qi as f32)] };
                grid.nearest(&q, 7, &mut out);
                let got: Vec<u32> = out.iter().map(|x| x.0).collect();
                assert_eq!(got, brute(&pts, &q, 7), "{name}, query {qi}");
            }
        }
    }
}
