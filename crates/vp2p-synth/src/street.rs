//! The street of one sequence: its centre line (straight and curved pieces), cross-section,
//! lighting, the ego vehicle's drive and the moving traffic.
//!
//! Arc length `s` runs along the centre line; lateral offset `d` is positive to the left of the
//! direction of travel. Traffic keeps to the right: the ego lane has `d < 0`. Everything is
//! a pure function of `(seed, sequence)` and, for the drive and traffic, of the frame time,
//! so frames can be generated in any order.

use nalgebra::{Translation3, UnitQuaternion};
use vp2p_core::rng::Rng;
use vp2p_core::Rigid3;

use crate::material::Rgb;
use crate::shapes::{P3, V3};
use crate::SceneOptions;

/// Frame period of the sequence (KITTI records at 10 Hz).
pub const FRAME_PERIOD_S: f64 = 0.1;
/// Arc length where frame 0 is taken; the street begins with a straight piece longer than this,
/// so the sensors see street behind them too.
pub const START_S: f64 = 140.0;
/// Spacing of the stored centre-line samples.
const SAMPLE_M: f64 = 1.0;

/// The street's cross-section (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrossSection {
    pub lane_w: f64,
    pub lanes_per_dir: u8,
    /// Width of the parking strip on each side (0: none).
    pub parking_w: f64,
    pub sidewalk_w: f64,
    pub kerb_h: f64,
}

impl CrossSection {
    /// Half-width of the carriageway, kerb to centre line.
    pub fn half_width(&self) -> f64 {
        self.lanes_per_dir as f64 * self.lane_w + self.parking_w.max(0.4)
    }
}

/// Sun, sky and haze of a sequence (linear RGB radiance).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lighting {
    /// Unit vector towards the sun (world frame, z up).
    pub sun_dir: V3,
    pub sun: Rgb,
    pub sky_zenith: Rgb,
    pub sky_horizon: Rgb,
    /// Diffuse light from the sky on an upward-facing surface.
    pub ambient: Rgb,
    /// Distance at which haze hides 63% of a surface.
    pub haze_m: f64,
}

/// What domain randomisation ([`crate::SceneOptions::randomise`]) draws for a street; without
/// it, no greenery beyond the usual and the fixed parked-car probability.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variety {
    /// Probability that a lot holds trees and bushes instead of a building (0 to 1); rows of
    /// street trees line a block with probability 0.55 + 0.45 x greenery.
    pub greenery: f64,
    /// Probability that a parking slot holds a car.
    pub parked_car_prob: f64,
}

impl Variety {
    /// The variety of street `(seed, sequence)`: drawn from its own stream when `params`
    /// randomise, so that the street's other draws stay as they were.
    pub fn of(params: &SceneOptions, seed: u64, sequence: &str) -> Variety {
        if !params.randomise {
            return Variety { greenery: 0.0, parked_car_prob: params.parked_car_prob };
        }
        let mut rng = seq_rng(seed, sequence, "variety");
        Variety { greenery: rng.uniform(), parked_car_prob: rng.uniform_in(0.3, 0.95) }
    }
}

/// A car of the moving traffic at one instant.
#[derive(Clone, Copy, Debug)]
pub struct TrafficCar {
    /// Identity, for the car's looks.
    pub id: u64,
    pub s: f64,
    pub d: f64,
    /// Whether it drives against the direction of increasing `s`.
    pub oncoming: bool,
}

#[derive(Clone, Debug)]
struct Lane {
    d: f64,
    oncoming: bool,
    speed: f64,
    gap: f64,
    phase: f64,
    presence: f64,
}

/// The street of one sequence.
#[derive(Clone, Debug)]
pub struct Street {
    pub seed: u64,
    pub sequence: String,
    pub params: SceneOptions,
    pub cross: CrossSection,
    pub lighting: Lighting,
    pub variety: Variety,
    /// Ego speed (m/s) and lateral offset.
    pub ego_speed: f64,
    pub ego_d: f64,
    /// Gap to a car driving ahead in the ego lane at the ego's speed, if any.
    pub lead_gap: Option<f64>,
    /// Centre-line samples every metre: (x, y, heading).
    samples: Vec<(f64, f64, f64)>,
    curvature: Vec<f64>,
    lanes: Vec<Lane>,
}

fn seq_rng(seed: u64, sequence: &str, what: &str) -> Rng {
    Rng::from_parts(&[&seed.to_le_bytes(), sequence.as_bytes(), what.as_bytes()])
}

impl Street {
    /// The street long enough for `frames` frames.
    pub fn new(params: &SceneOptions, seed: u64, sequence: &str, frames: usize) -> Street {
        let mut rng = seq_rng(seed, sequence, "street");
        let lanes_per_dir = if rng.uniform() < 0.7 { 1 } else { 2 };
        let cross = CrossSection {
            lane_w: rng.uniform_in(3.0, 3.7),
            lanes_per_dir,
            parking_w: if rng.uniform() < 0.8 { rng.uniform_in(2.0, 2.5) } else { 0.0 },
            sidewalk_w: rng.uniform_in(2.0, 4.5),
            kerb_h: rng.uniform_in(0.1, 0.17),
        };
        let lighting = lighting(&mut rng);
        let ego_speed = rng.uniform_in(params.min_speed_mps, params.max_speed_mps);
        let ego_lane = if lanes_per_dir == 2 { rng.below(2) as f64 } else { 0.0 };
        let ego_d = -(ego_lane + 0.5) * cross.lane_w;
        let lead_gap = (rng.uniform() < 0.35).then(|| rng.uniform_in(10.0, 30.0));
        let mut lanes = Vec::new();
        for k in 0..lanes_per_dir {
            let d = (k as f64 + 0.5) * cross.lane_w;
            lanes.push(Lane {
                d,
                oncoming: true,
                speed: rng.uniform_in(6.0, 14.0),
                gap: rng.uniform_in(18.0, 60.0),
                phase: rng.uniform_in(0.0, 60.0),
                presence: params.traffic_density,
            });
            if k as f64 != ego_lane {
                lanes.push(Lane {
                    d: -d,
                    oncoming: false,
                    speed: rng.uniform_in(4.0, 15.0),
                    gap: rng.uniform_in(20.0, 60.0),
                    phase: rng.uniform_in(0.0, 60.0),
                    presence: params.traffic_density,
                });
            }
        }
        let needed = START_S
            + frames as f64 * ego_speed * FRAME_PERIOD_S
            + params.radius_m
            + 2.0 * params.block_m;
        let (samples, curvature) = centre_line(&mut seq_rng(seed, sequence, "route"), needed);
        let variety = Variety::of(params, seed, sequence);
        Street {
            seed,
            sequence: sequence.to_string(),
            params: params.clone(),
            cross,
            lighting,
            variety,
            ego_speed,
            ego_d,
            lead_gap,
            samples,
            curvature,
            lanes,
        }
    }

    /// Length of the stored centre line.
    pub fn length(&self) -> f64 {
        (self.samples.len() - 1) as f64 * SAMPLE_M
    }

    /// Centre-line point (z = 0) and heading at arc length `s` (clamped to the street).
    pub fn at(&self, s: f64) -> (P3, f64) {
        let u = (s / SAMPLE_M).clamp(0.0, (self.samples.len() - 1) as f64);
        let i = (u.floor() as usize).min(self.samples.len() - 2);
        let f = u - i as f64;
        let (a, b) = (self.samples[i], self.samples[i + 1]);
        let mut dh = b.2 - a.2;
        if dh > std::f64::consts::PI {
            dh -= 2.0 * std::f64::consts::PI;
        } else if dh < -std::f64::consts::PI {
            dh += 2.0 * std::f64::consts::PI;
        }
        (P3::new(a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f, 0.0), a.2 + dh * f)
    }

    /// The point at arc length `s`, lateral offset `d` and height `z`.
    pub fn point(&self, s: f64, d: f64, z: f64) -> P3 {
        let (p, h) = self.at(s);
        P3::new(p.x - h.sin() * d, p.y + h.cos() * d, z)
    }

    /// Largest absolute curvature (1/m) of the centre line over `[s0, s1]`.
    pub fn max_curvature(&self, s0: f64, s1: f64) -> f64 {
        let a = (s0 / SAMPLE_M).floor().max(0.0) as usize;
        let b = ((s1 / SAMPLE_M).ceil() as usize).min(self.curvature.len());
        self.curvature[a.min(b)..b].iter().fold(0.0, |m, k| m.max(k.abs()))
    }

    /// Arc length of the ego vehicle at `frame`.
    pub fn ego_s(&self, frame: usize) -> f64 {
        START_S + frame as f64 * self.ego_speed * FRAME_PERIOD_S
    }

    /// Pose of the Velodyne at `frame`: x forward along the lane, y left, z up, mounted
    /// `params.lidar_height_m` above the road.
    pub fn world_from_velo(&self, frame: usize, lidar_height_m: f64) -> Rigid3 {
        let s = self.ego_s(frame);
        let (_, h) = self.at(s);
        let p = self.point(s, self.ego_d, lidar_height_m);
        Rigid3::from_parts(
            Translation3::new(p.x, p.y, p.z),
            UnitQuaternion::from_axis_angle(&V3::z_axis(), h),
        )
    }

    /// The moving cars within `radius` of arc length `s_centre` at time `t`.
    pub fn traffic(&self, t: f64, s_centre: f64, radius: f64) -> Vec<TrafficCar> {
        let mut cars = Vec::new();
        for (li, lane) in self.lanes.iter().enumerate() {
            let v = if lane.oncoming { -lane.speed } else { lane.speed };
            // Car k sits at phase + k * gap + v * t.
            let base = lane.phase + v * t;
            let k0 = ((s_centre - radius - base) / lane.gap).floor() as i64;
            let k1 = ((s_centre + radius - base) / lane.gap).ceil() as i64;
            for k in k0..=k1 {
                let id = (li as u64) << 48 ^ (k as u64 & 0xFFFF_FFFF_FFFF);
                let mut r = Rng::from_parts(&[
                    &self.seed.to_le_bytes(),
                    self.sequence.as_bytes(),
                    b"car",
                    &id.to_le_bytes(),
                ]);
                if r.uniform() >= lane.presence {
                    continue;
                }
                let s = base + k as f64 * lane.gap + r.uniform_in(0.0, 0.4) * lane.gap;
                if (s - s_centre).abs() <= radius && s > 3.0 && s < self.length() - 3.0 {
                    cars.push(TrafficCar { id, s, d: lane.d, oncoming: lane.oncoming });
                }
            }
        }
        if let Some(gap) = self.lead_gap {
            let s = self.ego_s(0) + gap + self.ego_speed * t;
            cars.push(TrafficCar { id: u64::MAX, s, d: self.ego_d, oncoming: false });
        }
        cars
    }
}

fn lighting(rng: &mut Rng) -> Lighting {
    let az = rng.uniform_in(0.0, 2.0 * std::f64::consts::PI);
    let el = rng.uniform_in(12.0f64, 62.0).to_radians();
    let sun_dir = V3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    let overcast = rng.uniform() < 0.25;
    // Lower sun: warmer and weaker.
    let warm = (1.0 - el.sin()).powi(2);
    let strength = if overcast { rng.uniform_in(0.6, 1.2) } else { rng.uniform_in(2.6, 3.6) };
    let sun = [strength, strength * (1.0 - 0.15 * warm), strength * (1.0 - 0.35 * warm)];
    let (zenith, horizon) = if overcast {
        let g = rng.uniform_in(0.55, 0.85);
        ([g * 0.95, g, g * 1.05], [g * 1.1, g * 1.1, g * 1.12])
    } else {
        let b = rng.uniform_in(0.7, 1.0);
        ([0.12 * b, 0.25 * b, 0.62 * b], [0.62, 0.7, 0.8])
    };
    let amb = if overcast { rng.uniform_in(0.9, 1.3) } else { rng.uniform_in(0.55, 0.8) };
    Lighting {
        sun_dir,
        sun,
        sky_zenith: zenith,
        sky_horizon: horizon,
        ambient: [amb * 0.9, amb * 0.95, amb * 1.1],
        haze_m: if overcast { rng.uniform_in(150.0, 400.0) } else { rng.uniform_in(300.0, 1000.0) },
    }
}

/// Centre-line samples and curvature every metre, at least `length` metres: a straight start,
/// then straight pieces and arcs whose turns mostly alternate so the street does not loop.
fn centre_line(rng: &mut Rng, length: f64) -> (Vec<(f64, f64, f64)>, Vec<f64>) {
    let mut pieces: Vec<(f64, f64)> = vec![(START_S + rng.uniform_in(30.0, 120.0), 0.0)]; // (length, curvature)
    let mut total = pieces[0].0;
    let mut turn = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
    while total < length {
        let arc = if rng.uniform() < 0.55 {
            let radius = rng.uniform_in(35.0, 250.0);
            let angle = rng.uniform_in(12.0f64, 70.0).to_radians();
            if rng.uniform() < 0.75 {
                turn = -turn;
            }
            (radius * angle, turn / radius)
        } else {
            (0.0, 0.0)
        };
        let straight = rng.uniform_in(30.0, 180.0);
        if arc.0 > 0.0 {
            pieces.push(arc);
            total += arc.0;
        }
        pieces.push((straight, 0.0));
        total += straight;
    }
    let n = total.ceil() as usize + 2;
    let mut samples = Vec::with_capacity(n);
    let mut curv = Vec::with_capacity(n);
    let (mut x, mut y, mut h) = (0.0f64, 0.0f64, 0.0f64);
    let mut piece = 0;
    let mut left = pieces[0].0;
    for _ in 0..n {
        samples.push((x, y, h));
        let k = pieces.get(piece).map_or(0.0, |p| p.1);
        curv.push(k);
        // One metre along: exact for constant curvature.
        let mid = h + k * SAMPLE_M / 2.0;
        let chord = if k.abs() > 1e-12 { 2.0 * (k * SAMPLE_M / 2.0).sin() / k } else { SAMPLE_M };
        x += chord * mid.cos();
        y += chord * mid.sin();
        h += k * SAMPLE_M;
        left -= SAMPLE_M;
        while left <= 0.0 && piece + 1 < pieces.len() {
            piece += 1;
            left += pieces[piece].0;
        }
    }
    (samples, curv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn randomised_streets_vary_in_greenery_and_parking_and_plain_ones_do_not() {
        use crate::material::Material;
        let plain = SceneOptions::default();
        let randomised = SceneOptions { randomise: true, ..plain.clone() };
        let foliage = |street: &Street| {
            street
                .scene(0)
                .materials
                .iter()
                .filter(|m| matches!(m, Material::Foliage { .. }))
                .count()
        };
        let mut drawn = Vec::new();
        for seed in 0..12 {
            let p = Street::new(&plain, seed, "00", 4);
            assert_eq!(
                p.variety,
                Variety { greenery: 0.0, parked_car_prob: plain.parked_car_prob }
            );
            let r = Street::new(&randomised, seed, "00", 4);
            // The variety has a stream of its own: the street's other draws are unchanged.
            assert_eq!((r.cross, r.lighting, r.ego_speed), (p.cross, p.lighting, p.ego_speed));
            assert!(
                (0.0..=1.0).contains(&r.variety.greenery)
                    && (0.3..=0.95).contains(&r.variety.parked_car_prob)
            );
            drawn.push((r.variety.greenery, foliage(&r) as f64 - foliage(&p) as f64));
        }
        drawn.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (low, high) = (&drawn[..4], &drawn[8..]);
        assert!(high[0].0 - low[3].0 > 0.05, "greenery drawn {drawn:?}");
        // Green streets carry many more trees and bushes than plain ones; the least green few
        // barely more.
        let mean = |v: &[(f64, f64)]| v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64;
        assert!(
            mean(high) > 50.0 && mean(high) > 3.0 * mean(low).max(1.0),
            "extra foliage by greenery {drawn:?}"
        );
    }

    #[test]
    fn street_prefix_does_not_depend_on_the_frame_count() {
        let p = SceneOptions::default();
        let a = Street::new(&p, 3, "00", 10);
        let b = Street::new(&p, 3, "00", 2000);
        assert!(b.length() > a.length());
        for s in [0.0, 50.0, 140.0, a.length() - 1.0] {
            assert_eq!(a.at(s), b.at(s));
        }
        assert_eq!(a.world_from_velo(7, 1.73), b.world_from_velo(7, 1.73));
    }

    #[test]
    fn centre_line_has_unit_speed() {
        let s = Street::new(&SceneOptions::default(), 11, "04", 3000);
        for i in 0..(s.length() as usize - 1) {
            let (a, _) = s.at(i as f64);
            let (b, _) = s.at(i as f64 + 1.0);
            assert!(((b - a).norm() - 1.0).abs() < 1e-3);
        }
        assert!(s.max_curvature(0.0, s.length()) > 0.0, "a long street has curves");
    }
}
