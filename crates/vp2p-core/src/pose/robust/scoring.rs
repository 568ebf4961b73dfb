//! # MSAC scoring kernels of the PnP estimator
//!
//! **Computes** the MSAC score `sum_i min(e_i^2, tau^2)` and the inlier count of one pose over
//! all correspondences, `e_i` the reprojection error in pixels (points not in front of the camera
//! score `tau^2`), and the squared error of one point ([`sq_error`]).
//!
//! - **Layout:** one pass over [`PnpData`]'s structure of arrays with the projection matrix
//!   `K [R | t]` folded in ([`projection`]): about 25 flops per point.
//! - **Kernels:** a portable one (blocks of `LANES` independent accumulators, so the compiler
//!   vectorises it) and, when the CPU has AVX2 and FMA, an intrinsic one; [`MsacKernels`] picks
//!   one at construction. Both agree to round-off (a test checks them against a scalar loop).
//! - **Early exit:** the sum is checked against `bound` after each block of `BLOCK` points and
//!   the score given up (`None`) once it reaches it; this changes no result of the search,
//!   whose best score is the bound.
//! - **Cost:** O(n), no allocation.

use crate::pose::robust::ransac::Score;
use crate::pose::robust::refine::PoseRt;
use crate::pose::PnpData;

/// The scoring kernel for this CPU: the AVX2 + FMA one when the CPU has both, else the portable one.
#[derive(Clone, Copy, Debug)]
pub(super) struct MsacKernels {
    #[cfg(target_arch = "x86_64")]
    avx2: bool,
}

impl MsacKernels {
    pub(super) fn detect() -> Self {
        Self {
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma"),
        }
    }

    /// MSAC score and inlier count at the projection `p` (threshold `thr_sq` in px^2), `None`
    /// once the partial score reaches `bound`.
    pub(super) fn score(
        &self,
        d: &PnpData,
        p: &[f64; 12],
        thr_sq: f64,
        bound: f64,
    ) -> Option<Score> {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: the CPU supports AVX2 and FMA (checked in `detect`).
            return unsafe { score_avx2(d, p, thr_sq, bound) };
        }
        score_generic(d, p, thr_sq, bound)
    }
}

/// `K [R | t]` row-major: pixel `(P0 . X, P1 . X) / (P2 . X)`, `P2 . X` the camera depth.
#[inline]
pub(super) fn projection(d: &PnpData, pose: &PoseRt) -> [f64; 12] {
    let r = &pose.rot;
    let t = &pose.t;
    let mut p = [0.0; 12];
    for c in 0..3 {
        p[c] = d.fx * r[(0, c)] + d.cx * r[(2, c)];
        p[4 + c] = d.fy * r[(1, c)] + d.cy * r[(2, c)];
        p[8 + c] = r[(2, c)];
    }
    p[3] = d.fx * t.x + d.cx * t.z;
    p[7] = d.fy * t.y + d.cy * t.z;
    p[11] = t.z;
    p
}

/// Squared pixel error of one point, `None` when it is not in front of the camera.
#[inline(always)]
pub(super) fn sq_error(p: &[f64; 12], x: f64, y: f64, z: f64, u: f64, v: f64) -> Option<f64> {
    let w = p[8] * x + p[9] * y + p[10] * z + p[11];
    if !(w > 0.0) {
        return None;
    }
    let pu = p[0] * x + p[1] * y + p[2] * z + p[3];
    let pv = p[4] * x + p[5] * y + p[6] * z + p[7];
    let du = pu - u * w;
    let dv = pv - v * w;
    Some((du * du + dv * dv) / (w * w))
}

const LANES: usize = 8;
const BLOCK: usize = 128;

/// The scoring kernel: blocks of `BLOCK` points in `LANES` independent accumulators (so the
/// compiler vectorises it), the bound checked after each block.
#[inline(always)]
fn score_kernel(d: &PnpData, p: &[f64; 12], thr_sq: f64, bound: f64) -> Option<Score> {
    let n = d.len();
    let (xs, ys, zs, us, vs) = (&d.px[..n], &d.py[..n], &d.pz[..n], &d.u[..n], &d.v[..n]);
    let mut msac = 0.0;
    let mut inl = 0usize;
    let mut start = 0;
    while start < n {
        let end = (start + BLOCK).min(n);
        let mut acc = [0.0f64; LANES];
        let mut cnt = [0.0f64; LANES];
        let full = start + (end - start) / LANES * LANES;
        let mut i = start;
        while i < full {
            for l in 0..LANES {
                let (x, y, z) = (xs[i + l], ys[i + l], zs[i + l]);
                let w = p[8] * x + p[9] * y + p[10] * z + p[11];
                let pu = p[0] * x + p[1] * y + p[2] * z + p[3];
                let pv = p[4] * x + p[5] * y + p[6] * z + p[7];
                let du = pu - us[i + l] * w;
                let dv = pv - vs[i + l] * w;
                let r2 = (du * du + dv * dv) / (w * w);
                let ok = (w > 0.0) & (r2 < thr_sq);
                acc[l] += if ok { r2 } else { thr_sq };
                cnt[l] += if ok { 1.0 } else { 0.0 };
            }
            i += LANES;
        }
        for i in full..end {
            match sq_error(p, xs[i], ys[i], zs[i], us[i], vs[i]) {
                Some(r2) if r2 < thr_sq => {
                    acc[0] += r2;
                    cnt[0] += 1.0;
                }
                _ => acc[0] += thr_sq,
            }
        }
        msac += acc.iter().sum::<f64>();
        inl += cnt.iter().sum::<f64>() as usize;
        if msac >= bound {
            return None;
        }
        start = end;
    }
    Some(Score { msac, num_inliers: inl })
}

fn score_generic(d: &PnpData, p: &[f64; 12], thr_sq: f64, bound: f64) -> Option<Score> {
    score_kernel(d, p, thr_sq, bound)
}

/// The AVX2 + FMA kernel: four points per step; the inlier test `num < tau^2 w^2` needs no
/// division, which runs only for steps with an inlier (rare for the wrong models that dominate
/// the search). Same blocks and bound as [`score_kernel`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn score_avx2(d: &PnpData, p: &[f64; 12], thr_sq: f64, bound: f64) -> Option<Score> {
    use std::arch::x86_64::*;
    let n = d.len();
    let (xs, ys, zs, us, vs) = (&d.px[..n], &d.py[..n], &d.pz[..n], &d.u[..n], &d.v[..n]);
    let c: [__m256d; 12] = std::array::from_fn(|k| _mm256_set1_pd(p[k]));
    let thr = _mm256_set1_pd(thr_sq);
    let zero = _mm256_setzero_pd();
    let n4 = n / 4 * 4;
    let mut msac = 0.0;
    let mut inl = 0usize;
    let mut i = 0;
    while i < n4 {
        let end = (i + BLOCK).min(n4);
        let mut acc = zero;
        while i < end {
            // SAFETY: i + 4 <= n4 <= n, the length of every slice.
            let x = _mm256_loadu_pd(xs.as_ptr().add(i));
            let y = _mm256_loadu_pd(ys.as_ptr().add(i));
            let z = _mm256_loadu_pd(zs.as_ptr().add(i));
            let w = _mm256_fmadd_pd(
                c[8],
                x,
                _mm256_fmadd_pd(c[9], y, _mm256_fmadd_pd(c[10], z, c[11])),
            );
            let pu =
                _mm256_fmadd_pd(c[0], x, _mm256_fmadd_pd(c[1], y, _mm256_fmadd_pd(c[2], z, c[3])));
            let pv =
                _mm256_fmadd_pd(c[4], x, _mm256_fmadd_pd(c[5], y, _mm256_fmadd_pd(c[6], z, c[7])));
            let du = _mm256_fnmadd_pd(_mm256_loadu_pd(us.as_ptr().add(i)), w, pu);
            let dv = _mm256_fnmadd_pd(_mm256_loadu_pd(vs.as_ptr().add(i)), w, pv);
            let num = _mm256_fmadd_pd(du, du, _mm256_mul_pd(dv, dv));
            let w2 = _mm256_mul_pd(w, w);
            let ok = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LT_OQ>(num, _mm256_mul_pd(thr, w2)),
                _mm256_cmp_pd::<_CMP_GT_OQ>(w, zero),
            );
            let mask = _mm256_movemask_pd(ok);
            if mask == 0 {
                acc = _mm256_add_pd(acc, thr);
            } else {
                let r2 = _mm256_div_pd(num, w2);
                acc = _mm256_add_pd(acc, _mm256_blendv_pd(thr, r2, ok));
                inl += mask.count_ones() as usize;
            }
            i += 4;
        }
        let mut lanes = [0.0f64; 4];
        _mm256_storeu_pd(lanes.as_mut_ptr(), acc);
        msac += (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
        if msac >= bound {
            return None;
        }
    }
    for k in n4..n {
        match sq_error(p, xs[k], ys[k], zs[k], us[k], vs[k]) {
            Some(r2) if r2 < thr_sq => {
                msac += r2;
                inl += 1;
            }
            _ => msac += thr_sq,
        }
    }
    if msac >= bound {
        return None;
    }
    Some(Score { msac, num_inliers: inl })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::test_scene::scene;
    use crate::rng::Rng;

    #[test]
    fn scoring_paths_agree_and_early_exit_is_exact() {
        let mut rng = Rng::new(103);
        let sc = scene(&mut rng, 1001, 1.0, 0.5);
        let data = PnpData::new(&sc.problem);
        let kernels = MsacKernels::detect();
        let p = projection(&data, &PoseRt::from_rigid(&sc.gt));
        let full = kernels.score(&data, &p, 4.0, f64::INFINITY).unwrap();
        let g = score_generic(&data, &p, 4.0, f64::INFINITY).unwrap();
        assert!((g.msac - full.msac).abs() < 1e-9 * full.msac && g.num_inliers == full.num_inliers);
        // Scalar reference.
        let mut msac = 0.0;
        let mut inl = 0;
        for i in 0..data.len() {
            match sq_error(&p, data.px[i], data.py[i], data.pz[i], data.u[i], data.v[i]) {
                Some(r2) if r2 < 4.0 => {
                    msac += r2;
                    inl += 1;
                }
                _ => msac += 4.0,
            }
        }
        assert!((msac - full.msac).abs() < 1e-9 * msac && inl == full.num_inliers);
        assert!(kernels.score(&data, &p, 4.0, full.msac * 1.0001).is_some());
        assert!(kernels.score(&data, &p, 4.0, full.msac * 0.5).is_none());
    }
}
