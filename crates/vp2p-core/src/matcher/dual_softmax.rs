//! Dual-softmax matching: each pixel's point by `softmax_rows(S / tau) * softmax_columns(S / tau)`
//! rather than by `S` alone (`S` the cosine similarities of the kept pixels and points).
//!
//! Contract of [`dual_softmax_argmax`]: for each row `a_i` of `a` (`[ta x c]`), the `j`
//! maximising `log(softmax_j(S_i. / tau)) + log(softmax_i(S_.j / tau))`, which is the `j`
//! maximising `S_ij - L_j / 2` with `L_j = tau log sum_i exp(S_ij / tau)` (the row's own
//! normaliser does not depend on `j`), and the plain similarity `S_ij` of that `j`. Points that
//! resemble many pixels (the "hubs" a weak network produces, each drawing dozens of pixels to
//! one wrong point) pay through `lse_j`; a point that is some pixel's distinctive match keeps
//! it.
//!
//! How: [`column_logsumexp`] by blocked GEMM (faer, f32) and a vectorised `exp`, point blocks in
//! parallel (rayon); then the arg-max of the bias-shifted similarities is [`super::argmax_dot`] on
//! augmented rows, `[a_i, 1]` against `[b_j, -L_j / 2]`, with the AMX screening where the
//! CPU has it. Exactly as precise as those: `L_j` to about `1e-5`, the arg-max as in
//! [`super::argmax_dot`] on the augmented rows.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::amx_argmax::exact_dot;

const PIXEL_BLOCK: usize = 256;
const POINT_BLOCK: usize = 512;

/// `exp(x)` for `x <= 0` (inputs below -87 give about 0), relative error below `5e-7 + 1.5e-7 |x|` (the
/// polynomial, and the f32 rounding of `x log2 e`), written
/// without branches so that it vectorises.
#[inline(always)]
fn exp_nonpositive(x: f32) -> f32 {
    let t = x.max(-87.0) * std::f32::consts::LOG2_E;
    // Truncation towards zero of t - 1/2 < 0: k = ceil(t - 1/2), so f = t - k lies in [-1/2, 1/2).
    let k = (t - 0.5) as i32;
    let f = t - k as f32;
    // 2^f on [-1/2, 1/2): degree-6 Taylor polynomial of exp(f ln 2) (remainder below 2e-7).
    let y = f * std::f32::consts::LN_2;
    let p = 1.0
        + y * (1.0
            + y * (0.5
                + y * (1.0 / 6.0 + y * (1.0 / 24.0 + y * (1.0 / 120.0 + y * (1.0 / 720.0))))));
    p * f32::from_bits(((k + 127) as u32) << 23)
}

/// `acc[j] += exp((s_j - shift) * inv_tau)` for every `j` and every row `s` of `rows` (rows of
/// `acc.len()` values).
#[inline(always)]
fn accumulate_exp(acc: &mut [f32], rows: &[f32], shift: f32, inv_tau: f32) {
    for row in rows.chunks_exact(acc.len()) {
        for (a, &s) in acc.iter_mut().zip(row) {
            *a += exp_nonpositive((s - shift) * inv_tau);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn accumulate_exp_avx2(acc: &mut [f32], rows: &[f32], shift: f32, inv_tau: f32) {
    accumulate_exp(acc, rows, shift, inv_tau)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn accumulate_exp_avx512(acc: &mut [f32], rows: &[f32], shift: f32, inv_tau: f32) {
    accumulate_exp(acc, rows, shift, inv_tau)
}

fn accumulate(acc: &mut [f32], rows: &[f32], shift: f32, inv_tau: f32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked).
            return unsafe { accumulate_exp_avx512(acc, rows, shift, inv_tau) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked).
            return unsafe { accumulate_exp_avx2(acc, rows, shift, inv_tau) };
        }
    }
    accumulate_exp(acc, rows, shift, inv_tau)
}

fn norm(v: &[f32]) -> f32 {
    v.iter().map(|x| x * x).sum::<f32>().sqrt()
}

/// `L_j = tau log sum_i exp(a_i . b_j / tau)` (in units of similarity) for every row `b_j` of
/// `b` (`[tb x c]`), over the rows of `a` (`[ta x c]`); minus infinity for every `j` when `a`
/// is empty. On the AMX tile unit where [`super::amx_in_use`] (the similarities from bfloat16
/// descriptors: `L_j` within about `4e-3 |a| |b|`, which moves the dual-softmax scores by
/// less than the spread of a point's similarities), else by f32 GEMM.
pub fn column_logsumexp(a: &[f32], b: &[f32], c: usize, tau: f32) -> Vec<f32> {
    let ta = a.len().checked_div(c).unwrap_or(0);
    let tb = b.len().checked_div(c).unwrap_or(0);
    if ta == 0 {
        return vec![f32::NEG_INFINITY; tb];
    }
    if super::amx_in_use() && a.iter().chain(b).all(|x| x.is_finite() && x.abs() < 1e30) {
        if let Some(l) = column_logsumexp_amx(a, b, c, tau) {
            return l;
        }
    }
    column_logsumexp_gemm(a, b, c, tau)
}

/// The tile-unit path of [`column_logsumexp`]: column blocks of 32 points in parallel, each
/// against every 32-row block of pixels.
fn column_logsumexp_amx(a: &[f32], b: &[f32], c: usize, tau: f32) -> Option<Vec<f32>> {
    use super::amx_argmax::{pack_columns, pack_rows};
    let (ta, tb) = (a.len() / c, b.len() / c);
    let chunks = c.div_ceil(32);
    let (rows_pad, cols_pad) = (ta.div_ceil(32) * 32, tb.div_ceil(32) * 32);
    let ap = pack_rows(a, c, rows_pad, chunks);
    let bp = pack_columns(b, c, cols_pad, chunks);
    // The bfloat16 products may exceed |a| |b| by a hair: a margin keeps the exponents <= 0.
    let shift = a.chunks_exact(c).map(norm).fold(0.0, f32::max)
        * b.chunks_exact(c).map(norm).fold(0.0, f32::max)
        * 1.02;
    let inv_tau = 1.0 / tau;
    let row_stride = chunks * 32;
    let mut lse = vec![0f32; cols_pad];
    let ok = lse.par_chunks_mut(32).enumerate().map(|(blk, out)| {
        let Some(tiles) = super::amx_tiles::Tiles::new() else { return false };
        let g0 = blk * 32;
        let mut s = [0f32; 1024];
        for r0 in (0..rows_pad).step_by(32) {
            tiles.block_32x32(
                &ap[r0 * row_stride..(r0 + 32) * row_stride],
                row_stride * 2,
                chunks,
                &bp[g0 / 16 * chunks * 512..],
                &mut s,
            );
            accumulate(out, &s[..32 * 32.min(ta - r0)], shift, inv_tau);
        }
        for v in out.iter_mut() {
            *v = shift + tau * v.ln();
        }
        true
    });
    if !ok.all(|x| x) {
        return None;
    }
    lse.truncate(tb);
    Some(lse)
}

/// The f32 GEMM path of [`column_logsumexp`].
fn column_logsumexp_gemm(a: &[f32], b: &[f32], c: usize, tau: f32) -> Vec<f32> {
    let ta = a.len() / c;
    let tb = b.len() / c;
    // Every similarity is at most |a|max |b|max: shifting by it keeps every exponent <= 0.
    let shift = a.chunks_exact(c).map(norm).fold(0.0, f32::max)
        * b.chunks_exact(c).map(norm).fold(0.0, f32::max);
    let inv_tau = 1.0 / tau;
    let mut lse = vec![0f32; tb];
    lse.par_chunks_mut(POINT_BLOCK).enumerate().for_each_init(
        || vec![0f32; PIXEL_BLOCK * POINT_BLOCK],
        |buf, (blk, out)| {
            let q0 = blk * POINT_BLOCK;
            let cols = out.len();
            let rhs =
                MatRef::from_row_major_slice(&b[q0 * c..(q0 + cols) * c], cols, c).transpose();
            out.iter_mut().for_each(|v| *v = 0.0);
            for r0 in (0..ta).step_by(PIXEL_BLOCK) {
                let rows = PIXEL_BLOCK.min(ta - r0);
                let lhs = MatRef::from_row_major_slice(&a[r0 * c..(r0 + rows) * c], rows, c);
                let s = &mut buf[..rows * cols];
                matmul(
                    MatMut::from_row_major_slice_mut(s, rows, cols),
                    Accum::Replace,
                    lhs,
                    rhs,
                    1.0f32,
                    Par::Seq,
                );
                accumulate(out, s, shift, inv_tau);
            }
            for v in out.iter_mut() {
                *v = shift + tau * v.ln();
            }
        },
    );
    lse
}

/// See the module header: per row of `a`, the chosen row of `b` and its similarity.
pub fn dual_softmax_argmax(a: &[f32], b: &[f32], c: usize, tau: f32) -> (Vec<u32>, Vec<f32>) {
    let ta = a.len().checked_div(c).unwrap_or(0);
    let tb = b.len().checked_div(c).unwrap_or(0);
    if ta == 0 || tb == 0 {
        return (vec![0; ta], vec![f32::NEG_INFINITY; ta]);
    }
    let lse = column_logsumexp(a, b, c, tau);
    let aug = |m: &[f32], n: usize, extra: &dyn Fn(usize) -> f32| -> Vec<f32> {
        let mut v = Vec::with_capacity(n * (c + 1));
        for (i, row) in m.chunks_exact(c).enumerate() {
            v.extend_from_slice(row);
            v.push(extra(i));
        }
        v
    };
    let a1 = aug(a, ta, &|_| 1.0);
    let b1 = aug(b, tb, &|j| -0.5 * lse[j]);
    let (idx, _) = super::argmax_dot(&a1, &b1, c + 1);
    let sim = idx
        .iter()
        .enumerate()
        .map(|(i, &j)| exact_dot(&a[i * c..(i + 1) * c], &b[j as usize * c..(j as usize + 1) * c]))
        .collect();
    (idx, sim)
}

#[cfg(test)]
mod tests {
    use super::super::tests::unit_rows;
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn exp_is_accurate_on_its_range() {
        for i in 0..=20_000 {
            let x = -87.0 * i as f32 / 20_000.0;
            let (got, want) = (exp_nonpositive(x) as f64, (x as f64).exp());
            assert!(
                (got - want).abs() <= (5e-7 + 1.5e-7 * x.abs() as f64) * want,
                "exp({x}) = {got}, want {want}"
            );
        }
        assert!(exp_nonpositive(-1000.0) < 1e-37);
    }

    #[test]
    fn logsumexp_and_argmax_equal_brute_force() {
        let mut rng = Rng::new(3);
        let c = 64;
        let (ta, tb, tau) = (300, 1100, 0.1f32); // several blocks on both sides
        let a = unit_rows(&mut rng, ta, c);
        let b = unit_rows(&mut rng, tb, c);
        let dot = |i: usize, j: usize| {
            (0..c).map(|k| a[i * c + k] as f64 * b[j * c + k] as f64).sum::<f64>()
        };
        let lse: Vec<f64> = (0..tb)
            .map(|j| tau as f64 * (0..ta).map(|i| (dot(i, j) / tau as f64).exp()).sum::<f64>().ln())
            .collect();
        let got = column_logsumexp_gemm(&a, &b, c, tau);
        for j in 0..tb {
            assert!((got[j] as f64 - lse[j]).abs() < 2e-5, "lse {j}: {} vs {}", got[j], lse[j]);
        }
        // The tile unit's, where the CPU has it: bfloat16 descriptors.
        if let Some(amx) = column_logsumexp_amx(&a, &b, c, tau) {
            for j in 0..tb {
                assert!(
                    (amx[j] as f64 - lse[j]).abs() < 4e-3,
                    "AMX lse {j}: {} vs {}",
                    amx[j],
                    lse[j]
                );
            }
        }
        let (idx, sim) = dual_softmax_argmax(&a, &b, c, tau);
        let mut differ = 0;
        for i in 0..ta {
            let score = |j: usize| dot(i, j) - 0.5 * lse[j];
            let best = (0..tb).max_by(|&x, &y| score(x).total_cmp(&score(y))).unwrap();
            if idx[i] as usize != best {
                assert!(
                    (score(idx[i] as usize) - score(best)).abs() < 1e-5,
                    "row {i}: only a near-tie may differ"
                );
                differ += 1;
            }
            assert!((sim[i] as f64 - dot(i, idx[i] as usize)).abs() < 1e-5);
        }
        assert!(differ <= 2, "{differ} near-ties");
    }

    #[test]
    fn a_hub_point_loses_the_pixel_it_only_resembles() {
        // 40 pixels at similarity 0.9 to a hub point; the last pixel also has its own point at
        // 0.889 (which the others see at 0.54). Plain arg-max gives every pixel to the hub; dual
        // softmax gives the last pixel its own point and leaves the others with the hub.
        let (n, c) = (40, 42);
        let mut pix = vec![0f32; n * c];
        for k in 0..n {
            pix[k * c] = 0.9;
            pix[k * c + k + 1] = (1.0f32 - 0.81).sqrt();
        }
        let mut pts = vec![0f32; 2 * c];
        pts[0] = 1.0; // the hub
        pts[c] = 0.6; // the last pixel's own point
        pts[c + n] = 0.8;
        let (plain, _) = super::super::argmax_dot(&pix, &pts, c);
        assert!(plain.iter().all(|&j| j == 0), "{plain:?}");
        let (dual, sim) = dual_softmax_argmax(&pix, &pts, c, 0.1);
        assert!(dual[..n - 1].iter().all(|&j| j == 0) && dual[n - 1] == 1, "{dual:?}");
        assert!((sim[n - 1] - (0.54 + 0.8 * 0.19f32.sqrt())).abs() < 1e-6);
    }
}
