//! The arg-max of dot products by blocked GEMM: blocks of rows of `a` against blocks of rows
//! of `b` go through faer's f32 GEMM into a small buffer whose row maxima are folded in place,
//! the row blocks in parallel (rayon). The product matrix is never stored.
//!
//! Contract: for each row of `a` (`[ta x c]`), the index and value of its largest dot product
//! with the rows of `b` (`[tb x c]`), as the GEMM computes them; ties (equal GEMM values) to
//! the lower index. Values agree with [`super::exact_dot`] to f32 rounding, so two rows of `b`
//! within about `1e-6 * |a| * |b|` of each other may come out in either order. The portable
//! path of [`super::argmax_dot`] (CPUs without AMX).

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

const PIXEL_BLOCK: usize = 256;
const POINT_BLOCK: usize = 512;

/// See the module header.
pub fn argmax_dot_gemm(a: &[f32], b: &[f32], c: usize) -> (Vec<u32>, Vec<f32>) {
    let ta = a.len().checked_div(c).unwrap_or(0);
    let tb = b.len().checked_div(c).unwrap_or(0);
    let mut best_idx = vec![0u32; ta];
    let mut best_val = vec![f32::NEG_INFINITY; ta];
    if ta == 0 || tb == 0 {
        return (best_idx, best_val);
    }
    best_idx
        .par_chunks_mut(PIXEL_BLOCK)
        .zip(best_val.par_chunks_mut(PIXEL_BLOCK))
        .enumerate()
        .for_each_init(
            || vec![0f32; PIXEL_BLOCK * POINT_BLOCK],
            |buf, (blk, (bi, bv))| {
                let r0 = blk * PIXEL_BLOCK;
                let rows = bi.len();
                let lhs = MatRef::from_row_major_slice(&a[r0 * c..(r0 + rows) * c], rows, c);
                for q0 in (0..tb).step_by(POINT_BLOCK) {
                    let cols = POINT_BLOCK.min(tb - q0);
                    let rhs = MatRef::from_row_major_slice(&b[q0 * c..(q0 + cols) * c], cols, c)
                        .transpose();
                    let out = &mut buf[..rows * cols];
                    matmul(
                        MatMut::from_row_major_slice_mut(out, rows, cols),
                        Accum::Replace,
                        lhs,
                        rhs,
                        1.0f32,
                        Par::Seq,
                    );
                    for (r, row) in out.chunks_exact(cols).enumerate() {
                        // The position is looked for only when the row's maximum beats the best so
                        // far (rarely, after the first blocks): the first position holding it.
                        let m = row_max(row);
                        if m > bv[r] {
                            bv[r] = m;
                            bi[r] = (q0 + row.iter().position(|&v| v == m).unwrap_or(0)) as u32;
                        }
                    }
                }
            },
        );
    (best_idx, best_val)
}

const LANES: usize = 16;

/// The largest value of `row` (NaN ignored; minus infinity when empty): AVX-512 or AVX2
/// where the CPU has it.
fn row_max(row: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { row_max_avx512(row) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { row_max_avx2(row) };
        }
    }
    row_max_portable(row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn row_max_avx512(row: &[f32]) -> f32 {
    row_max_portable(row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn row_max_avx2(row: &[f32]) -> f32 {
    row_max_portable(row)
}

/// Per lane the running maximum (compare-and-select on a fixed-size array, so the loop
/// vectorises), then across lanes and the tail.
#[inline(always)]
fn row_max_portable(row: &[f32]) -> f32 {
    let mut val = [f32::NEG_INFINITY; LANES];
    let chunks = row.chunks_exact(LANES);
    let tail = chunks.remainder();
    for c in chunks {
        for l in 0..LANES {
            val[l] = if c[l] > val[l] { c[l] } else { val[l] };
        }
    }
    let mut m = f32::NEG_INFINITY;
    for v in val.into_iter().chain(tail.iter().copied()) {
        m = if v > m { v } else { m };
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn row_max_is_the_maximum() {
        let mut rng = Rng::new(3);
        for n in [0usize, 1, 5, 16, 17, 100, 512] {
            let mut row: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
            let want = row.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
            assert_eq!(row_max(&row), want, "n = {n}");
            if n > 3 {
                row[2] = f32::NAN;
                assert_eq!(
                    row_max(&row),
                    row.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)),
                    "NaN ignored"
                );
            }
        }
    }
}
