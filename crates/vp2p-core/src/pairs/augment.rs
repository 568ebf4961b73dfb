//! Training-only augmentation beyond the published protocol, for models that must transfer
//! from synthetic scenes to real cameras and LiDARs.
//!
//! Every field is a strength; 0 turns that augmentation off, and the defaults are all 0 (the
//! published protocol, and evaluation pairs never see any of it). Each draw comes from its
//! own named stream of the pair's key, so switching one augmentation on leaves the other draws
//! of the pair (points, crop, jitter, perturbation) as they were.
//!
//! Photometric, on the cropped image after the colour jitter:
//! - `gamma`: the image raised to a gamma log-uniform in [1 / (1 + g), 1 + g];
//! - `blur_prob`, `blur_sigma_px`: with that probability a Gaussian blur, sigma uniform in
//!   [`blur_sigma_px` / 4, `blur_sigma_px`];
//! - `noise_std`: additive Gaussian sensor noise, its standard deviation uniform in
//!   [0, `noise_std`] (in units of the full 0-255 range);
//! - `jpeg_prob`, `jpeg_quality_min`: with that probability the image is JPEG-encoded and
//!   decoded again, quality uniform in [`jpeg_quality_min`, 95].
//!
//! LiDAR, on the scan in the LiDAR frame before anything else (the sensor at the origin):
//! - `point_dropout`: a share uniform in [0, `point_dropout`] of the points dropped at random;
//! - `ring_dropout`: each of 64 elevation rings (the scan's elevation range cut in 64 bands,
//!   a 64-beam sensor's rings) dropped with this probability: a sparser sensor;
//! - `range_noise_m`: each point moved along its ray by Gaussian noise of this standard deviation;
//! - `intensity_scale`, `intensity_noise`: intensities times a factor uniform in
//!   [1 - s, 1 + s] (another sensor's calibration), plus Gaussian noise, clamped to [0, 1].
//!
//! A dropout never leaves fewer than [`MIN_POINTS_KEPT`] points (it is then skipped).
//!
//! Geometric, exact (the ground truth follows), applied by [`crate::pairs::make_pair`]:
//! - `flip_prob`: with that probability the frame is mirrored left-right: the image flipped
//!   horizontally, the principal point mirrored (`cx' = width - cx`), and the points' camera
//!   x negated (a mirror street: traffic on the other side, every structure where the flipped
//!   image shows it);
//! - `zoom`: the image resize factor times a factor log-uniform in [1 / (1 + z), 1 + z]
//!   (another focal length; the intrinsics follow), never so small that the image is smaller
//!   than the crop.

use image::RgbImage;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::rng::Rng;

/// Below this many points a LiDAR dropout is not applied.
pub const MIN_POINTS_KEPT: usize = 1_000;

/// Rings of the elevation banding of [`Augmentation::ring_dropout`].
const RINGS: usize = 64;

/// Strengths of the training augmentations (all 0 by default: none).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Augmentation {
    pub gamma: f32,
    pub blur_prob: f32,
    pub blur_sigma_px: f32,
    pub noise_std: f32,
    pub jpeg_prob: f32,
    pub jpeg_quality_min: u8,
    pub point_dropout: f32,
    pub ring_dropout: f32,
    pub range_noise_m: f32,
    pub intensity_scale: f32,
    pub intensity_noise: f32,
    pub flip_prob: f32,
    pub zoom: f32,
}

/// The option keys of [`Augmentation`] in the pair options' JSON, in field order.
pub const AUGMENT_KEYS: [&str; 13] = [
    "aug_gamma",
    "aug_blur_prob",
    "aug_blur_sigma_px",
    "aug_noise_std",
    "aug_jpeg_prob",
    "aug_jpeg_quality_min",
    "aug_point_dropout",
    "aug_ring_dropout",
    "aug_range_noise_m",
    "aug_intensity_scale",
    "aug_intensity_noise",
    "aug_flip_prob",
    "aug_zoom",
];

impl Augmentation {
    /// Whether any photometric augmentation is on.
    pub fn photometric(&self) -> bool {
        self.gamma > 0.0 || self.blur_prob > 0.0 || self.noise_std > 0.0 || self.jpeg_prob > 0.0
    }

    /// Whether any LiDAR augmentation is on.
    pub fn lidar(&self) -> bool {
        self.point_dropout > 0.0
            || self.ring_dropout > 0.0
            || self.range_noise_m > 0.0
            || self.intensity_scale > 0.0
            || self.intensity_noise > 0.0
    }

    /// The strength of option `key` (one of [`AUGMENT_KEYS`]).
    pub fn get(&self, key: &str) -> Option<f64> {
        Some(match key {
            "aug_gamma" => self.gamma as f64,
            "aug_blur_prob" => self.blur_prob as f64,
            "aug_blur_sigma_px" => self.blur_sigma_px as f64,
            "aug_noise_std" => self.noise_std as f64,
            "aug_jpeg_prob" => self.jpeg_prob as f64,
            "aug_jpeg_quality_min" => self.jpeg_quality_min as f64,
            "aug_point_dropout" => self.point_dropout as f64,
            "aug_ring_dropout" => self.ring_dropout as f64,
            "aug_range_noise_m" => self.range_noise_m as f64,
            "aug_intensity_scale" => self.intensity_scale as f64,
            "aug_intensity_noise" => self.intensity_noise as f64,
            "aug_flip_prob" => self.flip_prob as f64,
            "aug_zoom" => self.zoom as f64,
            _ => return None,
        })
    }

    /// Sets option `key` to `v`, refusing values out of range; Ok(false) for a key that is
    /// not an augmentation's.
    pub fn set(&mut self, key: &str, v: f64) -> Result<bool> {
        let bad = |range: &str| Error::InvalidInput {
            what: format!("pair option '{key}' = {v}: must be {range}"),
        };
        let unit = |v: f64| {
            if v.is_finite() && (0.0..=1.0).contains(&v) {
                Ok(v as f32)
            } else {
                Err(bad("in [0, 1]"))
            }
        };
        let nonneg = |v: f64, max: f64| {
            if v.is_finite() && (0.0..=max).contains(&v) {
                Ok(v as f32)
            } else {
                Err(bad(&format!("in [0, {max}]")))
            }
        };
        match key {
            "aug_gamma" => self.gamma = nonneg(v, 4.0)?,
            "aug_blur_prob" => self.blur_prob = unit(v)?,
            "aug_blur_sigma_px" => self.blur_sigma_px = nonneg(v, 10.0)?,
            "aug_noise_std" => self.noise_std = nonneg(v, 64.0)?,
            "aug_jpeg_prob" => self.jpeg_prob = unit(v)?,
            "aug_jpeg_quality_min" => {
                if !(v.is_finite() && (1.0..=95.0).contains(&v) && v.fract() == 0.0) {
                    return Err(bad("an integer in [1, 95]"));
                }
                self.jpeg_quality_min = v as u8
            }
            "aug_point_dropout" => self.point_dropout = nonneg(v, 0.9)?,
            "aug_ring_dropout" => self.ring_dropout = nonneg(v, 0.9)?,
            "aug_range_noise_m" => self.range_noise_m = nonneg(v, 1.0)?,
            "aug_intensity_scale" => self.intensity_scale = unit(v)?,
            "aug_intensity_noise" => self.intensity_noise = unit(v)?,
            "aug_flip_prob" => self.flip_prob = unit(v)?,
            "aug_zoom" => self.zoom = nonneg(v, 1.0)?,
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Whether this pair is mirrored ([`Augmentation::flip_prob`]), from its own stream.
    pub fn draw_flip(&self, rng_of: impl Fn(&str) -> Rng) -> bool {
        self.flip_prob > 0.0 && rng_of("aug_flip").uniform() < self.flip_prob as f64
    }

    /// The factor on the image resize of [`Augmentation::zoom`] (1 when off), from its own
    /// stream; at least `min_factor` (the smallest that still fits the crop).
    pub fn draw_zoom(&self, min_factor: f64, rng_of: impl Fn(&str) -> Rng) -> f64 {
        if self.zoom <= 0.0 {
            return 1.0;
        }
        let z = ((1.0 + self.zoom as f64).ln() * rng_of("aug_zoom").uniform_in(-1.0, 1.0)).exp();
        z.max(min_factor)
    }

    /// The photometric augmentations on `image`, each from its own stream of `rng_of`.
    pub fn apply_photometric(&self, image: &mut RgbImage, rng_of: impl Fn(&str) -> Rng) {
        if self.gamma > 0.0 {
            let mut rng = rng_of("aug_gamma");
            let g = ((1.0 + self.gamma as f64).ln() * rng.uniform_in(-1.0, 1.0)).exp();
            let lut: Vec<u8> = (0..256)
                .map(|i| ((i as f64 / 255.0).powf(g) * 255.0).round().clamp(0.0, 255.0) as u8)
                .collect();
            image.pixels_mut().for_each(|p| p.0.iter_mut().for_each(|c| *c = lut[*c as usize]));
        }
        if self.blur_prob > 0.0 && self.blur_sigma_px > 0.0 {
            let mut rng = rng_of("aug_blur");
            if rng.uniform() < self.blur_prob as f64 {
                let sigma = (self.blur_sigma_px as f64 * rng.uniform_in(0.25, 1.0)) as f32;
                gaussian_blur(image, sigma);
            }
        }
        if self.noise_std > 0.0 {
            let mut rng = rng_of("aug_noise");
            let std = self.noise_std as f64 * rng.uniform();
            image.pixels_mut().for_each(|p| {
                p.0.iter_mut().for_each(|c| {
                    *c = (*c as f64 + std * rng.normal()).round().clamp(0.0, 255.0) as u8
                })
            });
        }
        if self.jpeg_prob > 0.0 {
            let mut rng = rng_of("aug_jpeg");
            if rng.uniform() < self.jpeg_prob as f64 {
                let lo = self.jpeg_quality_min.clamp(1, 95) as u64;
                let quality = (lo + rng.below(96 - lo)) as u8;
                if let Some(decoded) = jpeg_roundtrip(image, quality) {
                    *image = decoded;
                }
            }
        }
    }

    /// The LiDAR augmentations on `cloud` (LiDAR frame, sensor at the origin).
    pub fn apply_lidar(&self, cloud: &PointCloud, rng_of: impl Fn(&str) -> Rng) -> PointCloud {
        let n = cloud.xyz.len();
        let mut keep = vec![true; n];
        if self.point_dropout > 0.0 {
            let mut rng = rng_of("aug_point_dropout");
            let share = self.point_dropout as f64 * rng.uniform();
            keep.iter_mut().for_each(|k| *k = rng.uniform() >= share);
        }
        if self.ring_dropout > 0.0 {
            let mut rng = rng_of("aug_ring_dropout");
            let elevation: Vec<f32> =
                cloud.xyz.iter().map(|p| p[2].atan2((p[0] * p[0] + p[1] * p[1]).sqrt())).collect();
            let finite = elevation.iter().copied().filter(|e| e.is_finite());
            let (lo, hi) = finite
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), e| (lo.min(e), hi.max(e)));
            if hi > lo {
                let dropped: Vec<bool> =
                    (0..RINGS).map(|_| rng.uniform() < self.ring_dropout as f64).collect();
                for (k, e) in keep.iter_mut().zip(&elevation) {
                    let ring = (((e - lo) / (hi - lo)) * RINGS as f32)
                        .clamp(0.0, (RINGS - 1) as f32) as usize;
                    *k &= !dropped[ring];
                }
            }
        }
        if keep.iter().filter(|k| **k).count() < MIN_POINTS_KEPT.min(n) {
            keep.iter_mut().for_each(|k| *k = true);
        }
        let mut out = PointCloud {
            xyz: cloud.xyz.iter().zip(&keep).filter(|(_, k)| **k).map(|(p, _)| *p).collect(),
            intensity: cloud
                .intensity
                .iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(i, _)| *i)
                .collect(),
        };
        if self.range_noise_m > 0.0 {
            let mut rng = rng_of("aug_range_noise");
            for p in out.xyz.iter_mut() {
                let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                if r > 1e-3 {
                    let f = 1.0 + (self.range_noise_m as f64 * rng.normal()) as f32 / r;
                    p.iter_mut().for_each(|c| *c *= f);
                }
            }
        }
        if self.intensity_scale > 0.0 || self.intensity_noise > 0.0 {
            let mut rng = rng_of("aug_intensity");
            let scale = 1.0 + self.intensity_scale as f64 * rng.uniform_in(-1.0, 1.0);
            let noise = self.intensity_noise as f64;
            for i in out.intensity.iter_mut() {
                *i = ((*i as f64) * scale + noise * rng.normal()).clamp(0.0, 1.0) as f32;
            }
        }
        out
    }
}

/// A separable Gaussian blur of standard deviation `sigma` pixels (radius 3 sigma, at least
/// 1), the borders clamped.
fn gaussian_blur(image: &mut RgbImage, sigma: f32) {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let mut k: Vec<f32> =
        (-r..=r).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    let (w, h) = (image.width() as i64, image.height() as i64);
    let src: Vec<f32> = image.as_raw().iter().map(|&v| v as f32).collect();
    let mut tmp = vec![0.0f32; src.len()];
    let at = |x: i64, y: i64| ((y * w + x) * 3) as usize;
    for y in 0..h {
        for x in 0..w {
            for (j, kv) in k.iter().enumerate() {
                let sx = (x + j as i64 - r).clamp(0, w - 1);
                for c in 0..3 {
                    tmp[at(x, y) + c] += kv * src[at(sx, y) + c];
                }
            }
        }
    }
    let out: &mut [u8] = image;
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let v: f32 = k
                    .iter()
                    .enumerate()
                    .map(|(j, kv)| kv * tmp[at(x, (y + j as i64 - r).clamp(0, h - 1)) + c])
                    .sum();
                out[at(x, y) + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

fn jpeg_roundtrip(image: &RgbImage, quality: u8) -> Option<RgbImage> {
    use image::codecs::jpeg::JpegEncoder;
    let mut buf = Vec::new();
    JpegEncoder::new_with_quality(&mut buf, quality).encode_image(image).ok()?;
    let decoded =
        image::load_from_memory_with_format(&buf, image::ImageFormat::Jpeg).ok()?.to_rgb8();
    (decoded.dimensions() == image.dimensions()).then_some(decoded)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rng_of(seed: u64) -> impl Fn(&str) -> Rng {
        move |s: &str| Rng::from_parts(&[&seed.to_le_bytes(), s.as_bytes()])
    }

    /// A ramp with a checker on it (a blur changes the checker, a gamma the ramp).
    fn gradient() -> RgbImage {
        RgbImage::from_fn(64, 32, |x, y| {
            let c = if (x / 2 + y / 2) % 2 == 0 { 40 } else { 0 };
            image::Rgb([(x * 3 + c) as u8, (y * 6 + c) as u8, ((x + y) * 2) as u8])
        })
    }

    fn ring_scan() -> PointCloud {
        // 64 rings of 200 points each, between -25 and +3 deg of elevation, 20 m away.
        let mut xyz = Vec::new();
        for r in 0..64 {
            let el = (-25.0 + 28.0 * r as f32 / 63.0).to_radians();
            for a in 0..200 {
                let az = (a as f32 / 200.0) * std::f32::consts::TAU;
                xyz.push([20.0 * el.cos() * az.cos(), 20.0 * el.cos() * az.sin(), 20.0 * el.sin()]);
            }
        }
        let intensity = (0..xyz.len()).map(|i| (i % 100) as f32 / 100.0).collect();
        PointCloud { xyz, intensity }
    }

    #[test]
    fn nothing_changes_when_every_strength_is_zero() {
        let a = Augmentation::default();
        assert!(!a.photometric() && !a.lidar());
        let mut img = gradient();
        a.apply_photometric(&mut img, rng_of(1));
        assert!(img == gradient());
        let scan = ring_scan();
        let out = a.apply_lidar(&scan, rng_of(1));
        assert_eq!((out.xyz, out.intensity), (scan.xyz, scan.intensity));
    }

    #[test]
    fn photometric_augmentations_change_the_image_and_are_seeded() {
        for (key, v) in [
            ("aug_gamma", 0.5),
            ("aug_blur_prob", 1.0),
            ("aug_noise_std", 8.0),
            ("aug_jpeg_prob", 1.0),
        ] {
            let mut a =
                Augmentation { blur_sigma_px: 2.0, jpeg_quality_min: 10, ..Default::default() };
            assert!(a.set(key, v).unwrap());
            let (mut x, mut y) = (gradient(), gradient());
            a.apply_photometric(&mut x, rng_of(7));
            a.apply_photometric(&mut y, rng_of(7));
            assert!(x == y, "{key}: the same seed gives the same image");
            assert!(x != gradient(), "{key}: the image changed");
        }
    }

    #[test]
    fn ring_dropout_removes_whole_rings_and_point_dropout_a_share() {
        let scan = ring_scan();
        let a = Augmentation { ring_dropout: 0.5, ..Default::default() };
        let out = a.apply_lidar(&scan, rng_of(3));
        assert!(out.xyz.len() < scan.xyz.len() && out.xyz.len() >= MIN_POINTS_KEPT);
        assert_eq!(out.xyz.len() % 200, 0, "whole rings of 200 points go");
        assert_eq!(out.intensity.len(), out.xyz.len());
        let b = Augmentation { point_dropout: 0.5, ..Default::default() };
        let kept = b.apply_lidar(&scan, rng_of(3)).xyz.len() as f64 / scan.xyz.len() as f64;
        assert!((0.5..=1.0).contains(&kept), "kept {kept}");
    }

    #[test]
    fn range_noise_moves_points_along_their_rays_and_intensity_stays_in_range() {
        let scan = ring_scan();
        let a = Augmentation {
            range_noise_m: 0.05,
            intensity_scale: 0.5,
            intensity_noise: 0.2,
            ..Default::default()
        };
        let out = a.apply_lidar(&scan, rng_of(5));
        let mut moved = 0.0f64;
        for (p, q) in scan.xyz.iter().zip(&out.xyz) {
            let (rp, rq) = (
                p.iter().map(|c| c * c).sum::<f32>().sqrt(),
                q.iter().map(|c| c * c).sum::<f32>().sqrt(),
            );
            let cos = p.iter().zip(q).map(|(a, b)| a * b).sum::<f32>() / (rp * rq);
            assert!(cos > 0.999_999, "direction kept");
            moved += ((rq - rp) as f64).powi(2);
        }
        let rms = (moved / scan.xyz.len() as f64).sqrt();
        assert!((0.04..0.06).contains(&rms), "rms range change {rms}");
        assert!(out.intensity.iter().all(|i| (0.0..=1.0).contains(i)));
        assert_ne!(out.intensity, scan.intensity);
    }

    #[test]
    fn out_of_range_strengths_are_refused() {
        let mut a = Augmentation::default();
        for (key, v) in [
            ("aug_blur_prob", 1.5),
            ("aug_point_dropout", 0.95),
            ("aug_gamma", f64::NAN),
            ("aug_jpeg_quality_min", 0.0),
        ] {
            let e = a.set(key, v).unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
        assert!(!a.set("something_else", 1.0).unwrap());
        for k in AUGMENT_KEYS {
            assert!(a.get(k).is_some(), "{k}");
        }
    }
}
