//! The inner loop of the calibration score: one frame's weighted moments at one pose.
//!
//! Contract: [`moments`] projects every sample of a [`Samples`] through `cam_from_lidar` and
//! the intrinsics, keeps those at least 0.5 m in front of the camera whose projection lies
//! inside the grid of pixel centres (pixel centres at `+0.5`), samples the blurred edge field
//! there bilinearly (`d`), and returns the weighted sums of `1, e, d, e^2, d^2, e d` (`e` the
//! sample's depth-edge weight, weights `w`) and the count of samples kept.
//! - **Precision:** the projection and the bilinear sample run in single precision (a
//!   thousandth of a pixel at these ranges); the sums in single precision over blocks of
//!   [`BLOCK`] samples, then in double, so that the result matches a double-precision sum to
//!   about 1e-6 relatively, whatever the number of samples.
//! - **Kernels:** a portable one (lanes the compiler may vectorise) and, when the CPU has AVX2
//!   and FMA, an intrinsic one with gathered field reads; both make the same decisions per
//!   sample and agree to round-off (a test checks them against a scalar loop in double).
//! - **Cost:** O(n), no allocation.

use super::image_edges::EdgeField;
use super::moments::{Moments, Samples};
use crate::geometry::{Intrinsics, Rigid3};

/// Samples summed in single precision before the sums move to double.
pub const BLOCK: usize = 256;
const LANES: usize = 8;

/// The projection folded into one 3x4 matrix and the field's limits.
#[derive(Clone, Copy, Debug)]
struct Projection {
    /// Rows of `[R | t]`, then the intrinsics with the half-pixel shift.
    m: [f32; 12],
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    w_max: f32,
    h_max: f32,
}

impl Projection {
    fn new(field: &EdgeField, k: &Intrinsics, cam_from_lidar: &Rigid3) -> Self {
        let h = cam_from_lidar.to_homogeneous();
        Self {
            m: std::array::from_fn(|i| h[(i / 4, i % 4)] as f32),
            fx: k.fx() as f32,
            fy: k.fy() as f32,
            cx: k.cx() as f32 - 0.5,
            cy: k.cy() as f32 - 0.5,
            w_max: field.width.saturating_sub(1) as f32,
            h_max: field.height.saturating_sub(1) as f32,
        }
    }
}

/// One frame's moments at `cam_from_lidar` against `field` (module header).
pub fn moments(
    samples: &Samples,
    field: &EdgeField,
    k: &Intrinsics,
    cam_from_lidar: &Rigid3,
) -> Moments {
    let p = Projection::new(field, k, cam_from_lidar);
    if field.width < 2 || field.height < 2 || field.data.len() < field.width * field.height {
        return Moments::default();
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports AVX2 and FMA (checked above); the field holds
        // width * height values (checked above).
        return unsafe { moments_avx2(samples, field, &p) };
    }
    moments_portable(samples, field, &p)
}

/// [`moments`] by the portable kernel whatever the CPU (for comparison and tests).
pub fn moments_portable_kernel(
    samples: &Samples,
    field: &EdgeField,
    k: &Intrinsics,
    cam_from_lidar: &Rigid3,
) -> Moments {
    if field.width < 2 || field.height < 2 || field.data.len() < field.width * field.height {
        return Moments::default();
    }
    moments_portable(samples, field, &Projection::new(field, k, cam_from_lidar))
}

/// Adds a block's single-precision lane sums to the double-precision total.
#[inline]
fn flush(acc: &mut Moments, lanes: &mut [[f32; LANES]; 6], count: &mut [u32; LANES]) {
    let sum = |l: &[f32; LANES]| l.iter().map(|&v| v as f64).sum::<f64>();
    acc.w += sum(&lanes[0]);
    acc.e += sum(&lanes[1]);
    acc.d += sum(&lanes[2]);
    acc.ee += sum(&lanes[3]);
    acc.dd += sum(&lanes[4]);
    acc.ed += sum(&lanes[5]);
    acc.count += count.iter().map(|&c| c as usize).sum::<usize>();
    *lanes = [[0.0; LANES]; 6];
    *count = [0; LANES];
}

/// One sample's projection: its field value and whether it counts.
#[inline(always)]
fn sample(p: &Projection, field: &EdgeField, x: f32, y: f32, z: f32) -> Option<f32> {
    let m = &p.m;
    let qz = m[8] * x + m[9] * y + m[10] * z + m[11];
    if !(qz > 0.5) {
        return None;
    }
    let qx = m[0] * x + m[1] * y + m[2] * z + m[3];
    let qy = m[4] * x + m[5] * y + m[6] * z + m[7];
    let inv = 1.0 / qz;
    let (u, v) = (p.fx * qx * inv + p.cx, p.fy * qy * inv + p.cy);
    if !(u >= 0.0 && v >= 0.0 && u < p.w_max && v < p.h_max) {
        return None;
    }
    let (x0, y0) = (u as usize, v as usize);
    let (ax, ay) = (u - x0 as f32, v - y0 as f32);
    let i = y0 * field.width + x0;
    let f = &field.data;
    let top = f[i] + ax * (f[i + 1] - f[i]);
    let bottom = f[i + field.width] + ax * (f[i + field.width + 1] - f[i + field.width]);
    Some(top + ay * (bottom - top))
}

fn moments_portable(samples: &Samples, field: &EdgeField, p: &Projection) -> Moments {
    let mut acc = Moments::default();
    let mut lanes = [[0.0f32; LANES]; 6];
    let mut count = [0u32; LANES];
    let n = samples.len();
    for start in (0..n).step_by(BLOCK) {
        for i in start..(start + BLOCK).min(n) {
            let l = i % LANES;
            if let Some(d) = sample(p, field, samples.x[i], samples.y[i], samples.z[i]) {
                let (w, e) = (samples.weight[i], samples.edge[i]);
                let we = w * e;
                lanes[0][l] += w;
                lanes[1][l] += we;
                lanes[2][l] += w * d;
                lanes[3][l] += we * e;
                lanes[4][l] += w * d * d;
                lanes[5][l] += we * d;
                count[l] += 1;
            }
        }
        flush(&mut acc, &mut lanes, &mut count);
    }
    acc
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn moments_avx2(samples: &Samples, field: &EdgeField, p: &Projection) -> Moments {
    use std::arch::x86_64::*;
    let n = samples.len();
    let mut acc = Moments::default();
    let m = p.m;
    let s = |v: f32| _mm256_set1_ps(v);
    let (m0, m1, m2, m3) = (s(m[0]), s(m[1]), s(m[2]), s(m[3]));
    let (m4, m5, m6, m7) = (s(m[4]), s(m[5]), s(m[6]), s(m[7]));
    let (m8, m9, m10, m11) = (s(m[8]), s(m[9]), s(m[10]), s(m[11]));
    let (fx, fy, cx, cy) = (s(p.fx), s(p.fy), s(p.cx), s(p.cy));
    let (w_max, h_max, half, zero, one) = (s(p.w_max), s(p.h_max), s(0.5), s(0.0), s(1.0));
    let width = _mm256_set1_epi32(field.width as i32);
    let f = field.data.as_ptr();
    let mut lanes = [[0.0f32; LANES]; 6];
    let mut count = [0u32; LANES];
    let full = n - n % LANES;
    let mut i = 0;
    while i < full {
        let end = (i + BLOCK).min(full);
        let (mut sw, mut se, mut sd) = (zero, zero, zero);
        let (mut see, mut sdd, mut sed, mut sc) = (zero, zero, zero, zero);
        while i < end {
            let x = _mm256_loadu_ps(samples.x.as_ptr().add(i));
            let y = _mm256_loadu_ps(samples.y.as_ptr().add(i));
            let z = _mm256_loadu_ps(samples.z.as_ptr().add(i));
            let qz = _mm256_fmadd_ps(m8, x, _mm256_fmadd_ps(m9, y, _mm256_fmadd_ps(m10, z, m11)));
            let qx = _mm256_fmadd_ps(m0, x, _mm256_fmadd_ps(m1, y, _mm256_fmadd_ps(m2, z, m3)));
            let qy = _mm256_fmadd_ps(m4, x, _mm256_fmadd_ps(m5, y, _mm256_fmadd_ps(m6, z, m7)));
            let inv = _mm256_div_ps(one, qz);
            let u = _mm256_fmadd_ps(_mm256_mul_ps(fx, qx), inv, cx);
            let v = _mm256_fmadd_ps(_mm256_mul_ps(fy, qy), inv, cy);
            // The portable kernel's tests, NaN failing each (ordered comparisons).
            let ok = _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(qz, half),
                    _mm256_cmp_ps::<_CMP_GE_OQ>(u, zero),
                ),
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(v, zero),
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_LT_OQ>(u, w_max),
                        _mm256_cmp_ps::<_CMP_LT_OQ>(v, h_max),
                    ),
                ),
            );
            // Lanes that do not count read pixel (0, 0).
            let u = _mm256_and_ps(u, ok);
            let v = _mm256_and_ps(v, ok);
            let x0 = _mm256_floor_ps(u);
            let y0 = _mm256_floor_ps(v);
            let (ax, ay) = (_mm256_sub_ps(u, x0), _mm256_sub_ps(v, y0));
            let idx = _mm256_add_epi32(
                _mm256_mullo_epi32(_mm256_cvttps_epi32(y0), width),
                _mm256_cvttps_epi32(x0),
            );
            let f00 = _mm256_i32gather_ps::<4>(f, idx);
            let f01 = _mm256_i32gather_ps::<4>(f.add(1), idx);
            let f10 = _mm256_i32gather_ps::<4>(f.add(field.width), idx);
            let f11 = _mm256_i32gather_ps::<4>(f.add(field.width + 1), idx);
            let top = _mm256_fmadd_ps(ax, _mm256_sub_ps(f01, f00), f00);
            let bottom = _mm256_fmadd_ps(ax, _mm256_sub_ps(f11, f10), f10);
            let d = _mm256_fmadd_ps(ay, _mm256_sub_ps(bottom, top), top);
            let w = _mm256_and_ps(_mm256_loadu_ps(samples.weight.as_ptr().add(i)), ok);
            let e = _mm256_loadu_ps(samples.edge.as_ptr().add(i));
            let we = _mm256_mul_ps(w, e);
            let wd = _mm256_mul_ps(w, d);
            sw = _mm256_add_ps(sw, w);
            se = _mm256_add_ps(se, we);
            sd = _mm256_add_ps(sd, wd);
            see = _mm256_fmadd_ps(we, e, see);
            sdd = _mm256_fmadd_ps(wd, d, sdd);
            sed = _mm256_fmadd_ps(we, d, sed);
            sc = _mm256_add_ps(sc, _mm256_and_ps(one, ok));
            i += LANES;
        }
        for (lane, v) in lanes.iter_mut().zip([sw, se, sd, see, sdd, sed]) {
            _mm256_storeu_ps(lane.as_mut_ptr(), v);
        }
        let mut c = [0.0f32; LANES];
        _mm256_storeu_ps(c.as_mut_ptr(), sc);
        for (k, v) in count.iter_mut().zip(c) {
            *k = v as u32;
        }
        flush(&mut acc, &mut lanes, &mut count);
    }
    // The last samples, fewer than a lane's width, one at a time.
    for j in full..n {
        if let Some(d) = sample(p, field, samples.x[j], samples.y[j], samples.z[j]) {
            acc.add_sample(samples.weight[j] as f64, samples.edge[j] as f64, d as f64);
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// The scalar loop in double that both kernels must match.
    fn reference(s: &Samples, field: &EdgeField, p: &Projection) -> Moments {
        let mut acc = Moments::default();
        for i in 0..s.len() {
            if let Some(d) = sample(p, field, s.x[i], s.y[i], s.z[i]) {
                acc.add_sample(s.weight[i] as f64, s.edge[i] as f64, d as f64);
            }
        }
        acc
    }

    fn close(a: &Moments, b: &Moments) -> bool {
        let near = |x: f64, y: f64| (x - y).abs() <= 1e-5 * (x.abs() + y.abs()).max(1.0);
        a.count == b.count
            && near(a.w, b.w)
            && near(a.e, b.e)
            && near(a.d, b.d)
            && near(a.ee, b.ee)
            && near(a.dd, b.dd)
            && near(a.ed, b.ed)
    }

    #[test]
    fn both_kernels_match_a_double_precision_loop() {
        let mut rng = Rng::from_parts(&[b"score kernel"]);
        let (width, height) = (97, 61);
        let field = EdgeField {
            width,
            height,
            data: (0..width * height).map(|_| rng.uniform() as f32 * 4.0 - 1.0).collect(),
        };
        let k = Intrinsics::new(80.0, 80.0, 48.0, 30.0, width as u32, height as u32)
            .expect("valid intrinsics");
        let mut s = Samples::default();
        // 1003 samples: whole blocks, a partial block and a tail; some behind the camera, some
        // outside the image, some NaN.
        for i in 0..1003 {
            let (x, y) = ((rng.uniform() - 0.5) * 30.0, (rng.uniform() - 0.5) * 20.0);
            let z = if i % 17 == 0 { -3.0 } else { rng.uniform() * 40.0 };
            let x = if i % 101 == 0 { f64::NAN } else { x };
            s.push(
                [x as f32, y as f32, z as f32],
                rng.uniform() as f32,
                1.0 + rng.uniform() as f32,
            );
        }
        let pose = Rigid3::identity();
        let p = Projection::new(&field, &k, &pose);
        let want = reference(&s, &field, &p);
        assert!(want.count > 300 && want.count < 1003, "{want:?}");
        assert!(close(&moments_portable(&s, &field, &p), &want));
        assert!(
            close(&moments(&s, &field, &k, &pose), &want),
            "{:?}",
            moments(&s, &field, &k, &pose)
        );
    }
}
