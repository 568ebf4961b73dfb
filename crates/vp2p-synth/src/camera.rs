//! The camera renderer: one ray per pixel through the pixel centre, cast against the scene's
//! shapes; Lambertian shading from the sun with cast shadows, sky light, sky reflections on
//! glass and paint, a sky gradient with the sun's glow, distance haze, a soft tone curve, sRGB
//! encoding and Gaussian-like sensor noise.

use image::RgbImage;
use nalgebra::Point2;
use rayon::prelude::*;
use vp2p_core::rng::Rng;

use crate::material::Rgb;
use crate::rig::Rig;
use crate::scene::Scene;
use crate::shapes::{Ray, V3};

/// Options of the camera renderer.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraOptions {
    /// Standard deviation of the sensor noise, in 8-bit levels.
    pub noise_sigma: f64,
    /// Cast shadows from the sun.
    pub shadows: bool,
    /// Shadow rays are cast only from hits closer than this (metres).
    pub shadow_range_m: f64,
    /// Exposure: linear radiance is multiplied by this before the tone curve.
    pub exposure: f64,
    /// The lens: each pixel's ray goes through the undistorted place of its centre (a
    /// distorted image, as a real lens makes it; none by default).
    pub distortion: vp2p_core::io::distortion::Distortion,
}

impl Default for CameraOptions {
    fn default() -> Self {
        Self {
            noise_sigma: 2.0,
            shadows: true,
            shadow_range_m: 80.0,
            exposure: 0.85,
            distortion: vp2p_core::io::distortion::Distortion::None,
        }
    }
}

/// A rendered image with its depth map.
#[derive(Clone, Debug)]
pub struct Rendered {
    pub image: RgbImage,
    /// Depth (camera z, metres) of the surface seen through each pixel centre, row-major;
    /// 0 where the pixel sees the sky.
    pub depth: Vec<f32>,
}

impl Rendered {
    /// Depth at pixel `(col, row)`.
    pub fn depth_at(&self, col: u32, row: u32) -> f32 {
        self.depth[(row * self.image.width() + col) as usize]
    }
}

fn sky(l: &crate::street::Lighting, d: &V3) -> Rgb {
    let e = d.z.max(0.0).sqrt();
    let c = d.dot(&l.sun_dir).max(0.0);
    let glow = 0.15 * c.powi(8) + 3.0 * c.powi(512);
    std::array::from_fn(|k| {
        l.sky_horizon[k] + (l.sky_zenith[k] - l.sky_horizon[k]) * e + glow * l.sun[k] / 3.0
    })
}

/// Tone curve and sRGB encoding from linear radiance (times exposure) to 8-bit levels.
struct ToneLut(Vec<f32>);

const LUT_N: usize = 4096;
const LUT_MAX: f64 = 8.0;

impl ToneLut {
    fn new() -> Self {
        let v = (0..LUT_N)
            .map(|i| {
                let x = i as f64 / (LUT_N - 1) as f64 * LUT_MAX;
                let t = 1.0 - (-x).exp();
                let srgb =
                    if t <= 0.0031308 { 12.92 * t } else { 1.055 * t.powf(1.0 / 2.4) - 0.055 };
                (srgb * 255.0) as f32
            })
            .collect();
        ToneLut(v)
    }
    #[inline]
    fn map(&self, x: f64) -> f64 {
        let i = ((x / LUT_MAX) * (LUT_N - 1) as f64).clamp(0.0, (LUT_N - 1) as f64) as usize;
        self.0[i] as f64
    }
}

/// A cheap, nearly normal draw: the centred sum of four 16-bit uniforms, scaled to unit variance.
#[inline]
fn approx_normal(rng: &mut Rng) -> f64 {
    let r = rng.next_u64();
    let s = (r & 0xFFFF) + ((r >> 16) & 0xFFFF) + ((r >> 32) & 0xFFFF) + (r >> 48);
    (s as f64 / 65536.0 - 2.0) * 3.0f64.sqrt()
}

/// Renders camera `cam` (0-3) of the rig at the scene's sensor pose. `noise_seed` seeds the
/// sensor noise (per row, so the result does not depend on the thread count).
pub fn render_camera(
    scene: &Scene,
    rig: &Rig,
    cam: usize,
    params: &CameraOptions,
    noise_seed: u64,
) -> Rendered {
    let k = rig.intrinsics(cam);
    let (w, h) = (rig.width, rig.height);
    let world_from_cam = scene.world_from_velo * rig.cam_from_velo(cam).inverse();
    let origin = world_from_cam.translation.vector.into();
    let rot = world_from_cam.rotation;
    let lut = ToneLut::new();
    let light = &scene.lighting;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    let mut depth = vec![0f32; (w * h) as usize];
    rgb.par_chunks_mut(w as usize * 3).zip(depth.par_chunks_mut(w as usize)).enumerate().for_each(
        |(row, (rgb_row, depth_row))| {
            let mut rng =
                Rng::from_parts(&[&noise_seed.to_le_bytes(), &(row as u64).to_le_bytes()]);
            for col in 0..w as usize {
                let mut d_cam = k.unproject(&Point2::new(col as f64 + 0.5, row as f64 + 0.5));
                if !params.distortion.is_none() {
                    match params.distortion.undistort(d_cam.x, d_cam.y) {
                        Some((x, y)) => (d_cam.x, d_cam.y) = (x, y),
                        // Outside the lens's field: black, as a real sensor's corner.
                        None => {
                            rgb_row[col * 3..col * 3 + 3].fill(0);
                            continue;
                        }
                    }
                }
                let norm = d_cam.norm();
                let dir = rot * (d_cam / norm);
                let ray = Ray { origin, dir };
                let rad = match scene.intersect(&ray, 1e-3, 1e4) {
                    Some(hit) => {
                        depth_row[col] = (hit.t / norm) as f32;
                        let s = &hit.surface;
                        let n = hit.normal;
                        let ndl = n.dot(&light.sun_dir).max(0.0);
                        let lit = if ndl > 0.0 && params.shadows && hit.t < params.shadow_range_m {
                            let sray = Ray { origin: hit.point + n * 2e-3, dir: light.sun_dir };
                            if scene.occluded(&sray, 1e-4, 150.0) {
                                0.0
                            } else {
                                1.0
                            }
                        } else if params.shadows && hit.t < params.shadow_range_m {
                            0.0
                        } else {
                            1.0
                        };
                        let sky_vis = 0.55 + 0.45 * n.z;
                        let refl = if s.gloss > 0.0 {
                            let r = dir - n * (2.0 * dir.dot(&n));
                            sky(light, &r)
                        } else {
                            [0.0; 3]
                        };
                        let fog = 1.0 - (-hit.t / light.haze_m).exp();
                        let mut out = [0.0; 3];
                        for c in 0..3 {
                            let diffuse = s.albedo[c]
                                * (light.sun[c] * ndl * lit + light.ambient[c] * sky_vis);
                            let v = diffuse + s.gloss * 0.6 * refl[c];
                            out[c] = v * (1.0 - fog) + light.sky_horizon[c] * fog;
                        }
                        out
                    }
                    None => sky(light, &dir),
                };
                for c in 0..3 {
                    let v = lut.map(rad[c] * params.exposure)
                        + params.noise_sigma * approx_normal(&mut rng);
                    rgb_row[col * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        },
    );
    Rendered { image: RgbImage::from_raw(w, h, rgb).expect("buffer matches the size"), depth }
}
