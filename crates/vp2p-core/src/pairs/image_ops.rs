//! Image operations of the pair protocol: bilinear resampling, cropping and colour jitter.

use image::{Rgb, RgbImage};

use crate::rng::Rng;

/// Resamples to `width x height` by bilinear interpolation with pixel centres at `i + 0.5`
/// (OpenCV's `INTER_LINEAR` mapping: `src = (dst + 0.5) * src_size / dst_size - 0.5`, clamped
/// at the borders), so continuous coordinates scale exactly by the size ratio.
pub fn resize_bilinear(img: &RgbImage, width: u32, height: u32) -> RgbImage {
    let (sw, sh) = img.dimensions();
    let taps = |dst: u32, src_size: u32| -> Vec<(u32, u32, f32)> {
        let scale = src_size as f64 / dst as f64;
        (0..dst)
            .map(|d| {
                let s = ((d as f64 + 0.5) * scale - 0.5).max(0.0);
                let i0 = (s.floor() as u32).min(src_size - 1);
                let i1 = (i0 + 1).min(src_size - 1);
                (i0, i1, (s - i0 as f64).clamp(0.0, 1.0) as f32)
            })
            .collect()
    };
    let xs = taps(width, sw);
    let ys = taps(height, sh);
    let mut out = RgbImage::new(width, height);
    for (y, &(y0, y1, wy)) in ys.iter().enumerate() {
        for (x, &(x0, x1, wx)) in xs.iter().enumerate() {
            let (a, b, c, d) = (
                img.get_pixel(x0, y0),
                img.get_pixel(x1, y0),
                img.get_pixel(x0, y1),
                img.get_pixel(x1, y1),
            );
            let mut px = [0u8; 3];
            for ch in 0..3 {
                let top = a[ch] as f32 * (1.0 - wx) + b[ch] as f32 * wx;
                let bot = c[ch] as f32 * (1.0 - wx) + d[ch] as f32 * wx;
                px[ch] = (top * (1.0 - wy) + bot * wy).round().clamp(0.0, 255.0) as u8;
            }
            out.put_pixel(x as u32, y as u32, Rgb(px));
        }
    }
    out
}

/// The `width x height` crop at `(x0, y0)`; the caller checks that it fits.
pub fn crop(img: &RgbImage, x0: u32, y0: u32, width: u32, height: u32) -> RgbImage {
    image::imageops::crop_imm(img, x0, y0, width, height).to_image()
}

/// Colour jitter factors: brightness, contrast, saturation (multiplicative) and hue (fraction
/// of a turn), each drawn uniformly in the given ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColorJitter {
    pub brightness: f32,
    pub contrast: f32,
    pub saturation: f32,
    pub hue: f32,
}

impl ColorJitter {
    /// Draws factors: brightness, contrast, saturation in `[1 - s, 1 + s]`, hue in `[-h, h]`.
    pub fn draw(rng: &mut Rng, spread: f32, hue: f32) -> Self {
        let mut f = || rng.uniform_in((1.0 - spread) as f64, (1.0 + spread) as f64) as f32;
        let (brightness, contrast, saturation) = (f(), f(), f());
        Self {
            brightness,
            contrast,
            saturation,
            hue: rng.uniform_in(-hue as f64, hue as f64) as f32,
        }
    }

    /// Applies brightness, contrast (about the mean grey), saturation (about each pixel's grey)
    /// and hue rotation, in that order.
    pub fn apply(&self, img: &mut RgbImage) {
        let grey = |p: [f32; 3]| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2];
        let n = (img.width() * img.height()).max(1) as f32;
        let mean = img.pixels().map(|p| grey([p[0] as f32, p[1] as f32, p[2] as f32])).sum::<f32>()
            / n
            * self.brightness;
        for px in img.pixels_mut() {
            let mut p = [
                px[0] as f32 * self.brightness,
                px[1] as f32 * self.brightness,
                px[2] as f32 * self.brightness,
            ];
            for v in &mut p {
                *v = (*v - mean) * self.contrast + mean;
            }
            let g = grey(p);
            for v in &mut p {
                *v = g + (*v - g) * self.saturation;
            }
            if self.hue != 0.0 {
                p = rotate_hue(p.map(|v| v.clamp(0.0, 255.0)), self.hue);
            }
            *px = Rgb(p.map(|v| v.round().clamp(0.0, 255.0) as u8));
        }
    }
}

/// Rotates the hue of an RGB colour (0-255) by `turns` of the colour wheel, via HSV.
fn rotate_hue(p: [f32; 3], turns: f32) -> [f32; 3] {
    let [r, g, b] = p.map(|v| v / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    if d <= 0.0 {
        return p;
    }
    let h = if max == r {
        ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        (b - r) / d + 2.0
    } else {
        (r - g) / d + 4.0
    } / 6.0;
    let h = (h + turns).rem_euclid(1.0) * 6.0;
    let (s, v) = (d / max, max);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r1, g1, b1) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [(r1 + m) * 255.0, (g1 + m) * 255.0, (b1 + m) * 255.0]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halving_averages_2x2_blocks() {
        let mut img = RgbImage::new(4, 2);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = Rgb([(x * 40 + y * 10) as u8, 0, 255]);
        }
        let half = resize_bilinear(&img, 2, 1);
        assert_eq!(half.get_pixel(0, 0)[0], 25); // mean of 0, 40, 10, 50
        assert_eq!(half.get_pixel(1, 0)[0], 105);
        assert_eq!(half.get_pixel(1, 0)[2], 255);
    }

    #[test]
    fn identity_jitter_and_hue_roundtrip() {
        let mut img = RgbImage::from_fn(5, 5, |x, y| Rgb([(x * 50) as u8, (y * 50) as u8, 100]));
        let orig = img.clone();
        ColorJitter { brightness: 1.0, contrast: 1.0, saturation: 1.0, hue: 0.0 }.apply(&mut img);
        assert_eq!(img, orig);
        let p = rotate_hue(rotate_hue([200.0, 50.0, 30.0], 0.1), -0.1);
        assert!(
            (p[0] - 200.0).abs() < 0.5 && (p[1] - 50.0).abs() < 0.5 && (p[2] - 30.0).abs() < 0.5
        );
        let q = rotate_hue([255.0, 0.0, 0.0], 1.0 / 3.0);
        assert!(q[1] > 254.0 && q[0] < 1.0);
    }
}
