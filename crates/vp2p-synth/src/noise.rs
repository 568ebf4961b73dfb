//! Hash-based value noise for procedural textures: pure functions of position, so textures
//! need no state and render the same in any order.

/// A 32-bit integer hash of lattice coordinates (a variant of the "lowbias32" mixer).
#[inline]
pub fn hash3(x: i32, y: i32, z: i32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ (z as u32).wrapping_mul(0xCB1A_B31F);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^ (h >> 16)
}

/// A lattice value in `[0, 1)`.
#[inline]
pub fn lattice(x: i32, y: i32, z: i32) -> f64 {
    (hash3(x, y, z) >> 8) as f64 * (1.0 / (1u32 << 24) as f64)
}

#[inline]
fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// 2D value noise in `[0, 1)`, smooth between integer lattice points; `layer` decorrelates uses.
#[inline]
pub fn noise2(x: f64, y: f64, layer: i32) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i32, yf as i32);
    let (tx, ty) = (smooth(x - xf), smooth(y - yf));
    let a = lattice(xi, yi, layer);
    let b = lattice(xi + 1, yi, layer);
    let c = lattice(xi, yi + 1, layer);
    let d = lattice(xi + 1, yi + 1, layer);
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

/// 3D value noise in `[0, 1)`.
#[inline]
pub fn noise3(x: f64, y: f64, z: f64) -> f64 {
    let (xf, yf, zf) = (x.floor(), y.floor(), z.floor());
    let (xi, yi, zi) = (xf as i32, yf as i32, zf as i32);
    let (tx, ty, tz) = (smooth(x - xf), smooth(y - yf), smooth(z - zf));
    let mut v = [0.0; 2];
    for (k, slot) in v.iter_mut().enumerate() {
        let zk = zi + k as i32;
        let a = lattice(xi, yi, zk);
        let b = lattice(xi + 1, yi, zk);
        let c = lattice(xi, yi + 1, zk);
        let d = lattice(xi + 1, yi + 1, zk);
        let top = a + (b - a) * tx;
        let bottom = c + (d - c) * tx;
        *slot = top + (bottom - top) * ty;
    }
    v[0] + (v[1] - v[0]) * tz
}

/// Fractal sum of `octaves` octaves of 2D noise (gain 0.5, lacunarity 2), in `[0, 1)`.
pub fn fbm2(x: f64, y: f64, octaves: u32, layer: i32) -> f64 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * noise2(x * f, y * f, layer + o as i32 * 17);
        norm += amp;
        amp *= 0.5;
        f *= 2.0;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_continuous_and_varied() {
        let mut lo: f64 = 1.0;
        let mut hi: f64 = 0.0;
        for i in 0..1000 {
            let x = i as f64 * 0.137 - 40.0;
            let v = noise2(x, 0.3 * x, 3);
            lo = lo.min(v);
            hi = hi.max(v);
            assert!((noise2(x + 1e-6, 0.3 * x, 3) - v).abs() < 1e-4);
            assert!((0.0..1.0).contains(&noise3(x, -x, 0.5 * x)));
        }
        assert!(lo < 0.2 && hi > 0.8, "{lo} {hi}");
    }
}
