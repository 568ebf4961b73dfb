//! A Velodyne HDL-64E-like scanner: 64 beams in two blocks (32 from +2 deg to -8.33 deg at
//! 1/3 deg, 32 down to -24.8 deg at about 1/2 deg), a full turn in fixed azimuth steps, one
//! return per ray, range noise, dropout (glass, foliage, grazing angles, far range) and
//! reflectance from the material and the incidence angle. No motion distortion: the sweep
//! is taken at the frame's pose.

use rayon::prelude::*;
use vp2p_core::rng::Rng;
use vp2p_core::PointCloud;

use crate::scene::{Scene, DEFAULT_LIDAR_HEIGHT_M};
use crate::shapes::{Ray, V3};

/// Options of the LiDAR simulator.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarOptions {
    pub beams: usize,
    pub elevation_max_deg: f64,
    pub elevation_min_deg: f64,
    /// Azimuth step of each beam (HDL-64E: 0.08 deg at 5 Hz to 0.35 deg at 20 Hz).
    pub azimuth_step_deg: f64,
    pub max_range_m: f64,
    pub min_range_m: f64,
    /// Height of the sensor above the road.
    pub mount_height_m: f64,
    /// Standard deviation of the range noise (clamped at 3 sigma).
    pub range_noise_m: f64,
    /// Whether returns are lost at all (glass, foliage, grazing angles, far range, `base_dropout`).
    pub dropout: bool,
    /// Probability that any return is lost.
    pub base_dropout: f64,
    /// Standard deviation of the reflectance noise.
    pub reflectance_noise: f64,
}

impl Default for LidarOptions {
    fn default() -> Self {
        Self {
            beams: 64,
            elevation_max_deg: 2.0,
            elevation_min_deg: -24.8,
            azimuth_step_deg: 0.17,
            max_range_m: 120.0,
            min_range_m: 1.0,
            mount_height_m: DEFAULT_LIDAR_HEIGHT_M,
            range_noise_m: 0.015,
            dropout: true,
            base_dropout: 0.03,
            reflectance_noise: 0.03,
        }
    }
}

impl LidarOptions {
    /// A noise- and dropout-free scanner (for tests of the geometry).
    pub fn exact() -> Self {
        Self { range_noise_m: 0.0, dropout: false, reflectance_noise: 0.0, ..Self::default() }
    }

    /// Beam elevations (degrees), top beam first: the upper half of the beams spans
    /// `elevation_max_deg` to `-8.33` deg, the lower half the rest down to `elevation_min_deg`.
    pub fn elevations_deg(&self) -> Vec<f64> {
        let n = self.beams.max(1);
        let split = -8.33f64.max(self.elevation_min_deg);
        let upper = n / 2;
        let lower = n - upper;
        let mut out = Vec::with_capacity(n);
        for i in 0..upper {
            out.push(
                self.elevation_max_deg
                    + (split - self.elevation_max_deg) * i as f64 / (upper.max(2) - 1) as f64,
            );
        }
        let start = if upper > 0 { split - 0.5 } else { self.elevation_max_deg };
        for i in 0..lower {
            out.push(
                start + (self.elevation_min_deg - start) * i as f64 / (lower.max(2) - 1) as f64,
            );
        }
        out
    }
}

/// Scans the scene from its Velodyne pose; points in the Velodyne frame (x forward, y left,
/// z up), beam by beam from the top, each beam in azimuth order.
pub fn scan_lidar(scene: &Scene, params: &LidarOptions, seed: u64) -> PointCloud {
    let elev = params.elevations_deg();
    let steps = (360.0 / params.azimuth_step_deg).round() as usize;
    let origin = scene.world_from_velo.translation.vector.into();
    let rot = scene.world_from_velo.rotation;
    let start = Rng::from_parts(&[&seed.to_le_bytes(), b"start"]).uniform_in(0.0, 360.0);
    let beams: Vec<(Vec<[f32; 3]>, Vec<f32>)> = elev
        .par_iter()
        .enumerate()
        .map(|(b, &e)| {
            let mut rng = Rng::from_parts(&[&seed.to_le_bytes(), &(b as u64).to_le_bytes()]);
            let e = (e + 0.02 * rng.normal()).to_radians();
            let offset = rng.uniform_in(-0.1, 0.1);
            let (ce, se) = (e.cos(), e.sin());
            let mut xyz = Vec::with_capacity(steps);
            let mut refl = Vec::with_capacity(steps);
            for a in 0..steps {
                let az = (start + offset + a as f64 * params.azimuth_step_deg).to_radians();
                let d_velo = V3::new(ce * az.cos(), ce * az.sin(), se);
                let ray = Ray { origin, dir: rot * d_velo };
                let Some(hit) = scene.intersect(&ray, params.min_range_m, params.max_range_m)
                else {
                    continue;
                };
                let cos_inc = hit.normal.dot(&ray.dir).abs();
                let far = hit.t / params.max_range_m;
                let keep = (1.0 - params.base_dropout)
                    * (1.0 - hit.surface.dropout)
                    * (1.0 - 0.6 * (1.0 - cos_inc).powi(8))
                    * (1.0 - 0.5 * far.powi(3));
                let u = rng.uniform();
                let n1 = rng.normal();
                let n2 = rng.normal();
                if params.dropout && u >= keep {
                    continue;
                }
                let r = hit.t + params.range_noise_m * n1.clamp(-3.0, 3.0);
                let p = d_velo * r;
                xyz.push([p.x as f32, p.y as f32, p.z as f32]);
                let i = hit.surface.reflectance * (0.35 + 0.65 * cos_inc)
                    + params.reflectance_noise * n2;
                refl.push(i.clamp(0.0, 0.99) as f32);
            }
            (xyz, refl)
        })
        .collect();
    let mut cloud = PointCloud::default();
    for (xyz, refl) in beams {
        cloud.xyz.extend(xyz);
        cloud.intensity.extend(refl);
    }
    cloud
}
