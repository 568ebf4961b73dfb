//! Depth discontinuities of a scan: how strongly each point is the near side of an edge.
//!
//! Contract: [`depth_edges`] takes a scan in the sensor's frame (any spinning or solid-state
//! LiDAR; the points' storage order is not used) and returns one weight per point, 0 for a
//! point that is not on the near side of a depth edge. The scan is binned into a spherical
//! range image ([`RangeImageOptions`]: azimuth and elevation steps); each point is compared with
//! the nearest occupied cell left, right, above and below (at most [`MAX_GAP_CELLS`] cells
//! away), and its weight is `sqrt(min(jump, max_jump_m))` for the largest jump to a farther
//! neighbour above `min_jump_m + relative_jump * range` along the ring, above a much larger
//! threshold across rings (Levinson and Thrun's edge strength), then divided by the local mean
//! weight (`clutter_window`).
//! Cost: O(n) time and memory bounded by the image size, whatever the geometry.

/// How far to look for an occupied neighbour cell.
pub const MAX_GAP_CELLS: usize = 2;

/// The range image and the jump thresholds.
#[derive(Clone, Debug, PartialEq)]
pub struct RangeImageOptions {
    /// Azimuth step, degrees (a 64-beam Velodyne at 10 Hz: about 0.17).
    pub azimuth_step_deg: f64,
    /// Elevation step, degrees (about the beams' spacing).
    pub elevation_step_deg: f64,
    /// A jump counts when larger than `min_jump_m + relative_jump * range`.
    pub min_jump_m: f64,
    pub relative_jump: f64,
    /// Across rings: a jump counts when larger than `vertical_min_jump_m +
    /// vertical_relative_jump * range` (on flat ground at 1.7 m, rings 0.4 deg apart are
    /// `range^2 * 0.004` m apart: 0.4 m at 10 m, 1.6 m at 20 m).
    pub vertical_min_jump_m: f64,
    pub vertical_relative_jump: f64,
    /// Jumps are clipped here before the square root.
    pub max_jump_m: f64,
    /// Points nearer than this (the vehicle itself) are ignored.
    pub min_range_m: f64,
    /// Half-width, in columns, of the window over which edge weights are damped by their local
    /// mean (0: no damping).
    pub clutter_window: usize,
}

impl Default for RangeImageOptions {
    fn default() -> Self {
        Self {
            azimuth_step_deg: 0.2,
            elevation_step_deg: 0.4,
            min_jump_m: 0.3,
            relative_jump: 0.03,
            vertical_min_jump_m: 1.0,
            vertical_relative_jump: 0.5,
            max_jump_m: 10.0,
            min_range_m: 1.5,
            clutter_window: 10,
        }
    }
}

/// One weight per point of `xyz` (module header).
pub fn depth_edges(xyz: &[[f32; 3]], opts: &RangeImageOptions) -> Vec<f32> {
    let n = xyz.len();
    let mut weights = vec![0.0f32; n];
    if n == 0 {
        return weights;
    }
    let az_step = opts.azimuth_step_deg.to_radians();
    let el_step = opts.elevation_step_deg.to_radians();
    let cols = ((std::f64::consts::TAU / az_step).ceil() as usize).max(1);
    // Elevations of the scan, in cells; the image spans only the rows that are used.
    let mut cell_of = vec![usize::MAX; n];
    let mut range = vec![0.0f64; n];
    let (mut el_min, mut el_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for (i, p) in xyz.iter().enumerate() {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        let r = (x * x + y * y + z * z).sqrt();
        if !r.is_finite() || r < opts.min_range_m {
            continue;
        }
        range[i] = r;
        let el = z.atan2((x * x + y * y).sqrt());
        el_min = el_min.min(el);
        el_max = el_max.max(el);
    }
    if !el_min.is_finite() {
        return weights;
    }
    // At most 180 degrees of elevation: the row count is bounded whatever the points.
    let rows = (((el_max - el_min) / el_step).floor() as usize + 1)
        .min((std::f64::consts::PI / el_step).ceil() as usize + 1);
    // Nearest point of each cell.
    let mut nearest = vec![u32::MAX; rows * cols];
    for (i, p) in xyz.iter().enumerate() {
        let r = range[i];
        if r == 0.0 {
            continue;
        }
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        let az = y.atan2(x) + std::f64::consts::PI;
        let el = z.atan2((x * x + y * y).sqrt());
        let col = ((az / az_step) as usize).min(cols - 1);
        let row = (((el - el_min) / el_step) as usize).min(rows - 1);
        let c = row * cols + col;
        cell_of[i] = c;
        if nearest[c] == u32::MAX || range[nearest[c] as usize] > r {
            nearest[c] = i as u32;
        }
    }
    let neighbour_range = |row: usize, col: usize, dr: isize, dc: isize| -> Option<f64> {
        for k in 1..=MAX_GAP_CELLS as isize {
            let r = row as isize + dr * k;
            if r < 0 || r >= rows as isize {
                return None;
            }
            // Azimuth wraps around.
            let c = (col as isize + dc * k).rem_euclid(cols as isize) as usize;
            let idx = nearest[r as usize * cols + c];
            if idx != u32::MAX {
                return Some(range[idx as usize]);
            }
        }
        None
    };
    for i in 0..n {
        let c = cell_of[i];
        if c == usize::MAX {
            continue;
        }
        let (row, col) = (c / cols, c % cols);
        let r = range[i];
        let threshold = opts.min_jump_m + opts.relative_jump * r;
        let mut jump = 0.0f64;
        // Along the rings; across them (above and below) only a jump far larger than the
        // ground's ring spacing counts, so that the road does not read as steps.
        let vertical = opts.vertical_min_jump_m + opts.vertical_relative_jump * r;
        for (dr, dc, t) in
            [(0, -1, threshold), (0, 1, threshold), (-1, 0, vertical), (1, 0, vertical)]
        {
            if let Some(rn) = neighbour_range(row, col, dr, dc) {
                let d = rn - r;
                if d > t {
                    jump = jump.max(d);
                }
            }
        }
        if jump > 0.0 {
            weights[i] = jump.min(opts.max_jump_m).sqrt() as f32;
        }
    }
    if opts.clutter_window > 0 {
        damp_clutter(&mut weights, &cell_of, rows, cols, opts.clutter_window);
    }
    weights
}

/// Divides each edge weight by the mean edge weight of the cells around it (a window of
/// `2r+1` columns and 3 rows; empty cells count as 0): an edge among many (foliage) counts less
/// than a lone silhouette, as the image side damps texture.
fn damp_clutter(weights: &mut [f32], cell_of: &[usize], rows: usize, cols: usize, r: usize) {
    let mut cell_w = vec![0.0f32; rows * cols];
    for (i, &c) in cell_of.iter().enumerate() {
        if c != usize::MAX {
            cell_w[c] = cell_w[c].max(weights[i]);
        }
    }
    // Row-wise running sums over the window (azimuth wraps), then three rows.
    let mut row_sum = vec![0.0f32; rows * cols];
    for row in 0..rows {
        let line = &cell_w[row * cols..(row + 1) * cols];
        let mut acc: f32 = (0..=2 * r).map(|k| line[(k + cols - r % cols) % cols]).sum();
        for col in 0..cols {
            row_sum[row * cols + col] = acc;
            acc += line[(col + r + 1) % cols] - line[(col + cols - r % cols) % cols];
        }
    }
    let total: f32 = cell_w.iter().sum();
    let occupied = cell_w.iter().filter(|&&w| w > 0.0).count().max(1);
    let eps = total / occupied as f32 * 0.1;
    let n = (3 * (2 * r + 1)) as f32;
    for (i, &c) in cell_of.iter().enumerate() {
        if c == usize::MAX || weights[i] == 0.0 {
            continue;
        }
        let (row, col) = (c / cols, c % cols);
        let mut s = 0.0;
        for rr in row.saturating_sub(1)..=(row + 1).min(rows - 1) {
            s += row_sum[rr * cols + col];
        }
        weights[i] /= s / n + eps;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall at 20 m with a pole at 8 m in front of it: the pole's points, and only they, are
    /// on the near side of an edge; the wall behind is not.
    #[test]
    fn a_pole_before_a_wall_is_an_edge_and_the_wall_is_not() {
        let mut xyz = Vec::new();
        let mut is_pole = Vec::new();
        for row in 0..30 {
            let el = (row as f64 * 0.4 - 6.0).to_radians();
            for col in 0..400 {
                let az = (col as f64 * 0.2 - 40.0).to_radians();
                let on_pole = (-1.0..1.0).contains(&(col as f64 * 0.2 - 40.0));
                let r = if on_pole { 8.0 } else { 20.0 };
                xyz.push([
                    (r * el.cos() * az.cos()) as f32,
                    (r * el.cos() * az.sin()) as f32,
                    (r * el.sin()) as f32,
                ]);
                is_pole.push(on_pole);
            }
        }
        let undamped = RangeImageOptions { clutter_window: 0, ..RangeImageOptions::default() };
        let damped = depth_edges(&xyz, &RangeImageOptions::default());
        assert!(damped.iter().zip(&is_pole).all(|(w, p)| *p || *w == 0.0));
        assert!(damped.iter().filter(|w| **w > 0.0).count() >= 55);
        let w = depth_edges(&xyz, &undamped);
        let pole_edges = w.iter().zip(&is_pole).filter(|(w, p)| **p && **w > 0.0).count();
        let wall_edges = w.iter().zip(&is_pole).filter(|(w, p)| !**p && **w > 0.0).count();
        assert_eq!(wall_edges, 0);
        // The pole's silhouette columns over its 30 rows (two, or more where binning splits a row).
        assert!((55..=100).contains(&pole_edges), "{pole_edges}");
        let expected = (12.0f32).sqrt().min((10.0f32).sqrt());
        assert!(w.iter().all(|&x| x == 0.0 || (x - expected).abs() < 1e-4));
    }

    #[test]
    fn degenerate_scans_cost_little_and_give_no_edges_without_jumps() {
        // Every point the same, a line of collinear points, empty and non-finite points.
        assert!(depth_edges(&[], &RangeImageOptions::default()).is_empty());
        let same = vec![[5.0f32, 0.0, 0.0]; 100_000];
        assert!(depth_edges(&same, &RangeImageOptions::default()).iter().all(|&w| w == 0.0));
        let line: Vec<[f32; 3]> = (0..100_000).map(|i| [2.0 + i as f32 * 0.1, 0.0, 0.0]).collect();
        assert_eq!(depth_edges(&line, &RangeImageOptions::default()).len(), 100_000);
        let bad = vec![[f32::NAN, 0.0, 0.0], [f32::INFINITY, 1.0, 0.0], [0.0, 0.0, 0.0]];
        assert!(depth_edges(&bad, &RangeImageOptions::default()).iter().all(|&w| w == 0.0));
    }
}
