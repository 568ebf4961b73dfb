//! The exact arg-max of dot products, screened on the AMX tile unit.
//!
//! Contract of [`argmax_dot_amx`]: for each row `a_i` of `a` (`[ta x c]`), the `j` maximising
//! [`exact_dot`]`(a_i, b_j)` over all rows of `b` (`[tb x c]`), ties to the lower `j`, and that
//! value: bit for bit what a brute-force loop of [`exact_dot`] gives. `None` when the tile unit
//! is not available ([`amx_available`]) or an input is not finite or beyond `1e30` in
//! magnitude (the caller then takes the GEMM path).
//!
//! How: every entry is approximated on the tile unit from the descriptors rounded to
//! bfloat16, accumulated in f32. Its error `E` is at most `(2u + u^2 + 2c 2^-24) |a_i| |b_j|`
//! with `u = 2^-8` (the rounding of both sides; the tile unit's f32 sums, counted twice as a
//! margin), and [`exact_dot`]'s own rounding `e` at most `2 (c + 16) 2^-24 |a_i| |b_j|`. The
//! winner `j'` of [`exact_dot`] has an approximation within `2 (E + e)` of the row's best
//! approximation, so keeping, per row, every `j` within the window `w_i = 1.25 * 2 (E + e)`
//! taken at `max_j |b_j|` (about `0.02 |a_i|` for unit rows) and re-scoring those exactly
//! gives the exact result. A row whose window holds more than [`CANDIDATES`] entries at once
//! (near-equal descriptors) is re-scored over all of `b` by [`exact_dot`]: the worst case
//! costs about what the GEMM path does, the usual case a fraction of it.
//!
//! Blocking: rows in tasks of [`ROW_TASK`] (in parallel, rayon), each task walks the points
//! in chunks of [`POINT_CHUNK`] (the packed chunk stays in L2) and, per chunk, its row blocks
//! of 32 against the chunk's column blocks of 32.

use rayon::prelude::*;

use super::amx_tiles::{self, Tiles};

/// Candidates kept per row at once.
pub const CANDIDATES: usize = 32;
/// Rows per parallel task (a multiple of 32).
pub const ROW_TASK: usize = 256;
/// Points per chunk (a multiple of 32).
pub const POINT_CHUNK: usize = 1024;
/// The window for depth `c`, relative to `|a_i| max_j |b_j|` (module header).
fn window(c: usize) -> f32 {
    let (u, ulp) = (2f32.powi(-8), 2f32.powi(-24));
    let approx = 2.0 * u + u * u + 2.0 * c as f32 * ulp;
    let rescore = 2.0 * (c + 16) as f32 * ulp;
    1.25 * 2.0 * (approx + rescore)
}

/// Whether [`argmax_dot_amx`] can run on this machine.
pub fn amx_available() -> bool {
    amx_tiles::available()
}

/// The reference dot product: 16 running f32 partial sums over `a[k] * b[k]` (`k` by 16s, no
/// fused multiply-add), added in lane order, then the tail. Same value on every CPU.
#[inline(always)]
pub fn exact_dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = 0f32;
    for v in acc {
        s += v;
    }
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[inline]
fn to_bf16(x: f32) -> u16 {
    let b = x.to_bits();
    ((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// `a`'s rows in bfloat16, `[rows_pad x 32 chunks]`, zero-padded.
pub(super) fn pack_rows(a: &[f32], c: usize, rows_pad: usize, chunks: usize) -> Vec<u16> {
    let k = chunks * 32;
    let mut out = vec![0u16; rows_pad * k];
    out.par_chunks_mut(k).zip(a.par_chunks(c)).for_each(|(dst, row)| {
        for (d, &x) in dst.iter_mut().zip(row) {
            *d = to_bf16(x);
        }
    });
    out
}

/// `b`'s rows in bfloat16 as packed tiles, 16 points per group (module header of
/// `amx_tiles`), `cols_pad / 16` groups, zero-padded.
pub(super) fn pack_columns(b: &[f32], c: usize, cols_pad: usize, chunks: usize) -> Vec<u16> {
    let group = chunks * 512;
    let mut out = vec![0u16; cols_pad / 16 * group];
    out.par_chunks_mut(group).enumerate().for_each(|(g, dst)| {
        for n in 0..16 {
            let j = g * 16 + n;
            let Some(row) = b.get(j * c..(j + 1) * c) else { break };
            for (k, &x) in row.iter().enumerate() {
                let (kc, kk) = (k / 32, k % 32);
                dst[kc * 512 + (kk / 2) * 32 + n * 2 + kk % 2] = to_bf16(x);
            }
        }
    });
    out
}

fn norm(v: &[f32]) -> f32 {
    v.iter().map(|x| x * x).sum::<f32>().sqrt()
}

/// One row's screening state.
#[derive(Clone, Copy)]
struct Row {
    best: f32,
    window: f32,
    len: usize,
    overflow: bool,
    index: [u32; CANDIDATES],
    approx: [f32; CANDIDATES],
}

impl Row {
    fn new(window: f32) -> Self {
        Self {
            best: f32::NEG_INFINITY,
            window,
            len: 0,
            overflow: false,
            index: [0; CANDIDATES],
            approx: [0.0; CANDIDATES],
        }
    }

    /// Folds one block row of approximations (`j0 + n` for `n < vals.len()`).
    #[inline(always)]
    fn fold(&mut self, vals: &[f32], j0: usize) {
        // The usual case, nothing within the window: one vectorised comparison per block row.
        let thr = self.best - self.window;
        if let Ok(v) = <&[f32; 32]>::try_from(vals) {
            let mut hit = false;
            for &x in v {
                hit |= x >= thr;
            }
            if !hit {
                return;
            }
        }
        let mut m = f32::NEG_INFINITY;
        for &v in vals {
            m = if v > m { v } else { m };
        }
        if self.overflow || m < self.best - self.window {
            return;
        }
        if m > self.best {
            self.best = m;
        }
        let thr = self.best - self.window;
        for (n, &v) in vals.iter().enumerate() {
            if v >= thr {
                self.push((j0 + n) as u32, v, thr);
            }
        }
    }

    fn push(&mut self, j: u32, v: f32, thr: f32) {
        if self.len == CANDIDATES {
            let mut keep = 0;
            for s in 0..self.len {
                if self.approx[s] >= thr {
                    self.index[keep] = self.index[s];
                    self.approx[keep] = self.approx[s];
                    keep += 1;
                }
            }
            self.len = keep;
            if keep == CANDIDATES {
                self.overflow = true;
                return;
            }
        }
        self.index[self.len] = j;
        self.approx[self.len] = v;
        self.len += 1;
    }

    /// The exact winner among the candidates, or over all of `b` after an overflow.
    #[inline(always)]
    fn resolve(&self, a_row: &[f32], b: &[f32], c: usize) -> (u32, f32) {
        let mut best = (0u32, f32::NEG_INFINITY);
        let mut consider = |j: u32| {
            let v = exact_dot(a_row, &b[j as usize * c..(j as usize + 1) * c]);
            if v > best.1 {
                best = (j, v);
            }
        };
        if self.overflow {
            (0..(b.len() / c) as u32).for_each(&mut consider);
        } else {
            let thr = self.best - self.window;
            (0..self.len).filter(|&s| self.approx[s] >= thr).for_each(|s| consider(self.index[s]));
        }
        best
    }
}

/// The packed operands of one call.
struct Packed<'a> {
    a: &'a [u16],
    b: &'a [u16],
    chunks: usize,
    /// u16 per packed row of `a`.
    row_stride: usize,
    cols_pad: usize,
    tb: usize,
}

/// Screens rows `r_start..r_start + windows.len()` against all of `b` and resolves them into
/// `bi`, `bv` (module header). AVX-512 for the folds and the exact re-scoring.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx512f"))]
#[allow(clippy::too_many_arguments)]
unsafe fn screen_rows(
    p: &Packed,
    a: &[f32],
    b: &[f32],
    c: usize,
    r_start: usize,
    windows: &[f32],
    bi: &mut [u32],
    bv: &mut [f32],
) {
    let rows = windows.len();
    let mut state: Vec<Row> = windows.iter().map(|&w| Row::new(w)).collect();
    {
        let tiles = Tiles::new().expect("the tile unit is available");
        let mut out = [0f32; 1024];
        for q0 in (0..p.cols_pad).step_by(POINT_CHUNK) {
            let q1 = (q0 + POINT_CHUNK).min(p.cols_pad);
            for r0 in (0..rows).step_by(32) {
                let a_blk = &p.a[(r_start + r0) * p.row_stride..(r_start + r0 + 32) * p.row_stride];
                for g0 in (q0..q1).step_by(32) {
                    tiles.block_32x32(
                        a_blk,
                        p.row_stride * 2,
                        p.chunks,
                        &p.b[g0 / 16 * p.chunks * 512..],
                        &mut out,
                    );
                    let cols = 32.min(p.tb.saturating_sub(g0));
                    for (r, st) in state[r0..(r0 + 32).min(rows)].iter_mut().enumerate() {
                        st.fold(&out[r * 32..r * 32 + cols], g0);
                    }
                }
            }
        }
    }
    for (r, st) in state.iter().enumerate() {
        let i = r_start + r;
        (bi[r], bv[r]) = st.resolve(&a[i * c..(i + 1) * c], b, c);
    }
}

/// See the module header.
pub fn argmax_dot_amx(a: &[f32], b: &[f32], c: usize) -> Option<(Vec<u32>, Vec<f32>)> {
    if !amx_available() || c == 0 {
        return None;
    }
    let (ta, tb) = (a.len() / c, b.len() / c);
    if ta == 0 || tb == 0 {
        return Some((vec![0; ta], vec![f32::NEG_INFINITY; ta]));
    }
    if !a.iter().chain(b).all(|x| x.is_finite() && x.abs() < 1e30) {
        return None;
    }
    let chunks = c.div_ceil(32);
    let (rows_pad, cols_pad) = (ta.div_ceil(32) * 32, tb.div_ceil(32) * 32);
    let ap = pack_rows(a, c, rows_pad, chunks);
    let bp = pack_columns(b, c, cols_pad, chunks);
    let b_max = b.par_chunks(c).map(norm).reduce(|| 0.0, f32::max);
    let w_rel = window(c);
    let row_stride = chunks * 32; // u16 per packed row
    let mut best_idx = vec![0u32; ta];
    let mut best_val = vec![f32::NEG_INFINITY; ta];
    let packed = Packed { a: &ap, b: &bp, chunks, row_stride, cols_pad, tb };
    best_idx.par_chunks_mut(ROW_TASK).zip(best_val.par_chunks_mut(ROW_TASK)).enumerate().for_each(
        |(task, (bi, bv))| {
            let r_start = task * ROW_TASK;
            let windows: Vec<f32> = (r_start..r_start + bi.len())
                .map(|i| w_rel * norm(&a[i * c..(i + 1) * c]) * b_max + 1e-30)
                .collect();
            // SAFETY: `amx_available` (checked above) implies AVX-512F.
            unsafe { screen_rows(&packed, a, b, c, r_start, &windows, bi, bv) };
        },
    );
    Some((best_idx, best_val))
}

#[cfg(test)]
mod tests {
    use super::super::tests::unit_rows;
    use super::*;
    use crate::rng::Rng;

    fn brute_force(a: &[f32], b: &[f32], c: usize) -> (Vec<u32>, Vec<f32>) {
        a.chunks(c)
            .map(|ar| {
                b.chunks(c).enumerate().fold((0u32, f32::NEG_INFINITY), |best, (j, br)| {
                    let v = exact_dot(ar, br);
                    if v > best.1 {
                        (j as u32, v)
                    } else {
                        best
                    }
                })
            })
            .unzip()
    }

    #[test]
    fn bfloat16_rounds_to_nearest_even() {
        let mut rng = Rng::new(5);
        for _ in 0..1000 {
            let x = rng.normal() as f32 * 10f32.powi(rng.below(8) as i32 - 4);
            let back = f32::from_bits((to_bf16(x) as u32) << 16);
            assert!((back - x).abs() <= x.abs() * 2f32.powi(-8), "{x} {back}");
        }
        assert_eq!(to_bf16(1.0), 0x3f80);
        assert_eq!(to_bf16(f32::from_bits(0x3f80_8000)), 0x3f80, "ties to even");
        assert_eq!(to_bf16(f32::from_bits(0x3f81_8000)), 0x3f82, "ties to even");
        assert_eq!(to_bf16(f32::from_bits(0x3f80_8001)), 0x3f81);
    }

    #[test]
    fn exact_dot_is_a_dot_product() {
        let a: Vec<f32> = (0..37).map(|i| i as f32 * 0.5).collect();
        let b: Vec<f32> = (0..37).map(|i| 1.0 - i as f32 * 0.01).collect();
        let want: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
        assert!((exact_dot(&a, &b) as f64 - want).abs() < 1e-3);
    }

    /// Random unit descriptors, near-ties planted in them, odd shapes and a degenerate row:
    /// bit-identical to the brute force (skips where the CPU has no AMX).
    #[test]
    fn equals_the_brute_force_exactly() {
        if !amx_available() {
            eprintln!("skipped: no AMX tile unit on this CPU");
            return;
        }
        let mut rng = Rng::new(11);
        for (ta, tb, c) in [
            (1usize, 1usize, 64usize),
            (37, 70, 64),
            (300, 1500, 64),
            (33, 1100, 32),
            (20, 90, 5),
            (64, 64, 128),
        ] {
            let a = unit_rows(&mut rng, ta, c);
            let mut b = unit_rows(&mut rng, tb, c);
            // Near-ties: copies of a's rows nudged by less than the bfloat16 resolution.
            for i in 0..ta.min(tb / 2) {
                let j = rng.below(tb as u64) as usize;
                for k in 0..c {
                    b[j * c + k] = a[i * c + k] * (1.0 + 1e-6 * rng.normal() as f32);
                }
            }
            assert_eq!(
                argmax_dot_amx(&a, &b, c).unwrap(),
                brute_force(&a, &b, c),
                "{ta} x {tb} x {c}"
            );
        }
        // Equal columns (every row overflows its candidates) and a zero row.
        let c = 64;
        let one = unit_rows(&mut rng, 1, c);
        let b: Vec<f32> = (0..200).flat_map(|_| one.iter().copied()).collect();
        let mut a = unit_rows(&mut rng, 3, c);
        a[..c].fill(0.0);
        assert_eq!(argmax_dot_amx(&a, &b, c).unwrap(), brute_force(&a, &b, c));
        assert!(argmax_dot_amx(&[f32::NAN; 64], &b, c).is_none());
        assert_eq!(argmax_dot_amx(&a, &[], c).unwrap(), (vec![0; 3], vec![f32::NEG_INFINITY; 3]));
    }
}
