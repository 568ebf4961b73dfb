//! Image edges as a smooth field: what the scan's depth edges are scored against.
//!
//! Contract: [`edge_strength`] turns a colour image into its grey gradient magnitude (central
//! differences after a 1-pixel Gaussian), damped where the whole neighbourhood is textured
//! (divided by the local mean magnitude over a window of [`TEXTURE_WINDOW_PX`], so a lone
//! silhouette counts more than grass or gravel). [`EdgeField::blurred`] spreads it with a
//! Gaussian of `sigma` pixels (the coarse-to-fine levels of the search) and standardises it to
//! zero mean and unit variance over the image, so frames pool without one dominating.
//! [`EdgeField::sample`] reads it bilinearly; outside the image it is `None`.

use image::RgbImage;

/// The texture-normalisation window, pixels.
pub const TEXTURE_WINDOW_PX: usize = 41;

/// A single-channel float image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeField {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl EdgeField {
    /// Bilinear sample at pixel coordinates `(u, v)` (pixel centres at `+0.5`).
    #[inline]
    pub fn sample(&self, u: f64, v: f64) -> Option<f32> {
        let (x, y) = (u - 0.5, v - 0.5);
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x as usize, y as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let i = y0 * self.width + x0;
        let d = &self.data;
        let top = d[i] + fx * (d[i + 1] - d[i]);
        let bottom = d[i + self.width] + fx * (d[i + self.width + 1] - d[i + self.width]);
        Some(top + fy * (bottom - top))
    }

    /// This field spread by a Gaussian of `sigma_px` (none at 0), then standardised.
    pub fn blurred(&self, sigma_px: f64) -> EdgeField {
        let mut out = if sigma_px > 0.0 { gaussian_blur(self, sigma_px) } else { self.clone() };
        standardise(&mut out.data);
        out
    }
}

/// Grey levels in [0, 1].
pub fn grey(image: &RgbImage) -> EdgeField {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let data = image
        .pixels()
        .map(|p| (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0)
        .collect();
    EdgeField { width: w, height: h, data }
}

/// The texture-damped gradient magnitude of `image` (module header).
pub fn edge_strength(image: &RgbImage) -> EdgeField {
    let g = gaussian_blur(&grey(image), 1.0);
    let (w, h) = (g.width, g.height);
    let mut mag = vec![0.0f32; w * h];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w - 1 {
            let i = y * w + x;
            let gx = g.data[i + 1] - g.data[i - 1];
            let gy = g.data[i + w] - g.data[i - w];
            mag[i] = (gx * gx + gy * gy).sqrt();
        }
    }
    let field = EdgeField { width: w, height: h, data: mag };
    let local = box_mean(&field, TEXTURE_WINDOW_PX / 2);
    let global = field.data.iter().map(|&v| v as f64).sum::<f64>() / (w * h).max(1) as f64;
    let eps = (global as f32).max(1e-6);
    let data = field.data.iter().zip(&local.data).map(|(&m, &l)| m / (l + eps)).collect();
    EdgeField { width: w, height: h, data }
}

fn standardise(v: &mut [f32]) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    let inv = if var > 1e-20 { 1.0 / var.sqrt() } else { 0.0 };
    for x in v {
        *x = ((*x as f64 - mean) * inv) as f32;
    }
}

/// Separable Gaussian, kernel radius 3 sigma, edges clamped.
pub fn gaussian_blur(f: &EdgeField, sigma: f64) -> EdgeField {
    let radius = (3.0 * sigma).ceil().max(1.0) as isize;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / sum).collect();
    let (w, h) = (f.width as isize, f.height as isize);
    let mut tmp = vec![0.0f32; f.data.len()];
    for y in 0..h {
        let row = &f.data[(y * w) as usize..((y + 1) * w) as usize];
        for x in 0..w {
            let mut acc = 0.0;
            for (k, kv) in kernel.iter().enumerate() {
                let xx = (x + k as isize - radius).clamp(0, w - 1);
                acc += kv * row[xx as usize];
            }
            tmp[(y * w + x) as usize] = acc;
        }
    }
    let mut out = vec![0.0f32; f.data.len()];
    for y in 0..h {
        for (k, kv) in kernel.iter().enumerate() {
            let yy = (y + k as isize - radius).clamp(0, h - 1);
            let src = &tmp[(yy * w) as usize..((yy + 1) * w) as usize];
            let dst = &mut out[(y * w) as usize..((y + 1) * w) as usize];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += kv * s;
            }
        }
    }
    EdgeField { width: f.width, height: f.height, data: out }
}

/// Mean over a `(2r+1)^2` window, clipped at the borders (summed-area table).
fn box_mean(f: &EdgeField, r: usize) -> EdgeField {
    let (w, h) = (f.width, f.height);
    let mut sat = vec![0.0f64; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0.0;
        for x in 0..w {
            row += f.data[y * w + x] as f64;
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
        }
    }
    let mut data = vec![0.0f32; w * h];
    for y in 0..h {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
        for x in 0..w {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
            let s = sat[y1 * (w + 1) + x1] - sat[y0 * (w + 1) + x1] - sat[y1 * (w + 1) + x0]
                + sat[y0 * (w + 1) + x0];
            data[y * w + x] = (s / ((y1 - y0) * (x1 - x0)) as f64) as f32;
        }
    }
    EdgeField { width: w, height: h, data }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_gives_an_edge_on_the_step_and_sampling_is_bilinear() {
        let img = RgbImage::from_fn(64, 32, |x, _| {
            if x < 32 {
                image::Rgb([0, 0, 0])
            } else {
                image::Rgb([255, 255, 255])
            }
        });
        let e = edge_strength(&img).blurred(2.0);
        let at = |x: usize| e.data[16 * 64 + x];
        assert!(at(32) > at(20) && at(31) > at(10), "{} {}", at(32), at(20));
        let mean: f64 = e.data.iter().map(|&v| v as f64).sum::<f64>() / e.data.len() as f64;
        assert!(mean.abs() < 1e-4);
        let f = EdgeField { width: 2, height: 2, data: vec![0.0, 1.0, 2.0, 3.0] };
        assert_eq!(f.sample(1.0, 1.0), Some(1.5));
        assert_eq!(f.sample(0.5, 0.5), Some(0.0));
        assert_eq!(f.sample(0.4, 1.0), None);
        assert_eq!(f.sample(1.6, 1.0), None);
    }
}
