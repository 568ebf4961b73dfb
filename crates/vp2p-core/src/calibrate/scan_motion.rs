//! The LiDAR's motion between consecutive scans, from the scans alone: a scan-to-scan ICP.
//!
//! Contract: [`register`] takes two scans, each in its sensor's frame, and an initial guess of
//! `lidar_target_from_lidar_source`, and returns the refined transform or why none was found
//! ([`IcpFailure`]: too few usable points, a degenerate system, no convergence, too few
//! points that agree, or a motion beyond [`IcpOptions::max_motion_m`]). [`drive_motions`]
//! registers each scan of a drive onto the one before it (`lidar_i_from_lidar_{i+1}`),
//! starting each pair from the previous pair's motion (constant velocity); the first pair,
//! a pair after a failure and a pair that fails from that guess try a few cold starts
//! (identity, 1-2 m along x and y) and keep the one with the most points that agree. Neither uses a camera or any calibration: the motions are
//! the LiDAR's own. Non-finite points, points nearer than `min_range_m` (the vehicle) and
//! farther than `max_range_m` are ignored; an empty or degenerate scan gives a failure, never
//! a panic.
//!
//! Method (after KISS-ICP, Vizzo et al., RA-L 2023): the source scan is voxel-downsampled
//! (`source_voxel_m`, at most `max_source_points`), the target finer (`target_voxel_m`, at
//! most `max_target_points`) and put in a voxel hash whose cell is the correspondence
//! distance, so that the 27 cells around a point hold every target point within that
//! distance (at most [`MAX_POINTS_PER_CELL`] per cell). Point-to-point Gauss-Newton on the
//! left-multiplied increment, with a Geman-McClure kernel of scale a third of the distance,
//! runs at each distance of `stages_m` (coarse to fine) until the increment falls below
//! `tolerance` or `iterations_per_stage` is spent; the last stage must end with an increment
//! under ten tolerances.
//! Cost: O(`max_source_points` * 27 * `MAX_POINTS_PER_CELL` * iterations) per pair, memory
//! O(`max_target_points`), whatever the scans hold.

use std::collections::hash_map::Entry;
use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::{Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use rayon::prelude::*;
use serde::Serialize;

use crate::geometry::Rigid3;
use crate::voxel_key::{pack, voxel_of};

/// A voxel of the target's hash holds at most this many points.
pub const MAX_POINTS_PER_CELL: usize = 20;

/// The ICP's settings (module header).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IcpOptions {
    pub min_range_m: f32,
    pub max_range_m: f32,
    pub source_voxel_m: f32,
    pub target_voxel_m: f32,
    pub max_source_points: usize,
    pub max_target_points: usize,
    /// Correspondence distances, coarse to fine, metres.
    pub stages_m: Vec<f64>,
    pub iterations_per_stage: usize,
    /// Convergence: the increment's translation (metres) plus rotation (radians); the last
    /// stage fails when its last increment is over ten times this.
    pub tolerance: f64,
    /// At the result, at least this share of the source points must have a target point
    /// within the last stage's distance.
    pub min_inlier_share: f64,
    /// A pair that moved farther than this is a failure (a 10 Hz scanner at 100 m/s).
    pub max_motion_m: f64,
}

impl Default for IcpOptions {
    fn default() -> Self {
        Self {
            min_range_m: 3.0,
            max_range_m: 60.0,
            source_voxel_m: 1.5,
            target_voxel_m: 0.5,
            max_source_points: 4000,
            max_target_points: 60_000,
            stages_m: vec![2.0, 1.0, 0.5],
            iterations_per_stage: 12,
            tolerance: 1e-3,
            min_inlier_share: 0.3,
            max_motion_m: 10.0,
        }
    }
}

/// Why a pair has no motion.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum IcpFailure {
    /// A scan has fewer usable points (finite, within range) than this.
    TooFewPoints { source: usize, target: usize },
    /// The normal equations could not be solved (a scan of one plane, a line).
    Degenerate,
    /// The last stage did not converge within its iterations.
    NoConvergence,
    /// Too few source points agree with the target at the result.
    TooFewInliers { share: f64 },
    /// The result moved implausibly far.
    TooFar { motion_m: f64 },
}

impl std::fmt::Display for IcpFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFewPoints { source, target } => {
                write!(f, "too few usable points ({source} in the source, {target} in the target)")
            }
            Self::Degenerate => write!(f, "degenerate geometry"),
            Self::NoConvergence => write!(f, "no convergence"),
            Self::TooFewInliers { share } => {
                write!(f, "only {:.0} % of the points agree", share * 100.0)
            }
            Self::TooFar { motion_m } => write!(f, "an implausible motion of {motion_m:.1} m"),
        }
    }
}

/// A registration's result.
#[derive(Clone, Debug, PartialEq)]
pub struct IcpResult {
    pub target_from_source: Rigid3,
    pub iterations: usize,
    /// Share of the source points with a target point within the last stage's distance.
    pub inlier_share: f64,
    /// Their RMS distance, metres.
    pub rms_m: f64,
}

/// A downsampled scan (module header), ready to register.
#[derive(Clone, Debug, Default)]
pub struct Prepared {
    pub source: Vec<[f32; 3]>,
    pub target: Vec<[f32; 3]>,
}

/// Fewer usable points than this in either scan: no registration.
const MIN_POINTS: usize = 50;

#[derive(Default)]
struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(5) ^ b as u64).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
        }
    }
    fn write_u64(&mut self, k: u64) {
        self.0 = (k ^ (k >> 29)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        self.0 ^= self.0 >> 32;
    }
}

type KeyMap<V> = HashMap<u64, V, BuildHasherDefault<KeyHasher>>;

/// One point per occupied voxel of `voxel_m` (the first in the scan's order), of the finite
/// points within range; at most `max_points` (an even stride over the voxels).
pub fn downsample(
    xyz: &[[f32; 3]],
    voxel_m: f32,
    min_range_m: f32,
    max_range_m: f32,
    max_points: usize,
) -> Vec<[f32; 3]> {
    let mut seen: HashSet<u64, BuildHasherDefault<KeyHasher>> = HashSet::default();
    let mut out = Vec::new();
    let (r0, r1) = (min_range_m * min_range_m, max_range_m * max_range_m);
    for p in xyz {
        if !p.iter().all(|c| c.is_finite()) {
            continue;
        }
        let r2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        if r2 < r0 || r2 > r1 {
            continue;
        }
        let Some(k) = pack(voxel_of(p, voxel_m)) else { continue };
        if seen.insert(k) {
            out.push(*p);
        }
    }
    if out.len() > max_points && max_points > 0 {
        let stride = out.len().div_ceil(max_points);
        out = out.into_iter().step_by(stride).collect();
    } else if max_points == 0 {
        out.clear();
    }
    out
}

/// Both downsamplings of one scan (module header).
pub fn prepare(xyz: &[[f32; 3]], opts: &IcpOptions) -> Prepared {
    Prepared {
        source: downsample(
            xyz,
            opts.source_voxel_m,
            opts.min_range_m,
            opts.max_range_m,
            opts.max_source_points,
        ),
        target: downsample(
            xyz,
            opts.target_voxel_m,
            opts.min_range_m,
            opts.max_range_m,
            opts.max_target_points,
        ),
    }
}

/// The target's voxel hash at one correspondence distance.
struct VoxelHash {
    cell: f32,
    cells: KeyMap<Vec<[f32; 3]>>,
}

impl VoxelHash {
    fn new(points: &[[f32; 3]], cell: f32) -> Self {
        let mut cells: KeyMap<Vec<[f32; 3]>> = KeyMap::default();
        for p in points {
            let Some(k) = pack(voxel_of(p, cell)) else { continue };
            match cells.entry(k) {
                Entry::Occupied(mut e) => {
                    if e.get().len() < MAX_POINTS_PER_CELL {
                        e.get_mut().push(*p);
                    }
                }
                Entry::Vacant(e) => {
                    e.insert(vec![*p]);
                }
            }
        }
        Self { cell, cells }
    }

    /// The nearest stored point within `max_d2` (squared) of `q`, and its squared distance.
    fn nearest(&self, q: [f32; 3], max_d2: f32) -> Option<([f32; 3], f32)> {
        if !q.iter().all(|c| c.is_finite()) {
            return None;
        }
        let c = voxel_of(&q, self.cell);
        let mut best: Option<([f32; 3], f32)> = None;
        let mut best_d2 = max_d2;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(k) = pack([c[0] + dx, c[1] + dy, c[2] + dz]) else { continue };
                    let Some(points) = self.cells.get(&k) else { continue };
                    for p in points {
                        let d2 =
                            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                        if d2 <= best_d2 {
                            best_d2 = d2;
                            best = Some((*p, d2));
                        }
                    }
                }
            }
        }
        best
    }
}

/// The normal equations of one Gauss-Newton step, and what the correspondences were.
#[derive(Clone, Copy)]
struct Normal {
    h: Matrix6<f64>,
    g: Vector6<f64>,
    inliers: usize,
    sum_d2: f64,
}

impl Normal {
    fn zero() -> Self {
        Self { h: Matrix6::zeros(), g: Vector6::zeros(), inliers: 0, sum_d2: 0.0 }
    }
    fn add(mut self, o: Self) -> Self {
        self.h += o.h;
        self.g += o.g;
        self.inliers += o.inliers;
        self.sum_d2 += o.sum_d2;
        self
    }
}

fn normal_equations(
    source: &[[f32; 3]],
    hash: &VoxelHash,
    pose: &Rigid3,
    max_d: f64,
    kernel: f64,
) -> Normal {
    let max_d2 = (max_d * max_d) as f32;
    let k2 = kernel * kernel;
    source
        .par_chunks(512)
        .map(|chunk| {
            let mut acc = Normal::zero();
            for p in chunk {
                let x = pose * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let Some((q, d2)) = hash.nearest([x.x as f32, x.y as f32, x.z as f32], max_d2)
                else {
                    continue;
                };
                let r = Vector3::new(x.x - q[0] as f64, x.y - q[1] as f64, x.z - q[2] as f64);
                let r2 = r.norm_squared();
                // Geman-McClure: w = k^4 / (k^2 + r^2)^2.
                let w = (k2 / (k2 + r2)).powi(2);
                // d(x)/d(rho, phi) = [I | -[x]_x] for x' = exp(delta) x.
                let mut j = nalgebra::Matrix3x6::<f64>::zeros();
                j.fixed_view_mut::<3, 3>(0, 0).copy_from(&nalgebra::Matrix3::identity());
                j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-x.coords.cross_matrix()));
                acc.h += w * j.transpose() * j;
                acc.g += w * j.transpose() * r;
                acc.inliers += 1;
                acc.sum_d2 += d2 as f64;
            }
            acc
        })
        .reduce(Normal::zero, Normal::add)
}

/// Registers `source` onto `target` from `initial` (module header).
pub fn register(
    source: &Prepared,
    target: &Prepared,
    initial: &Rigid3,
    opts: &IcpOptions,
) -> Result<IcpResult, IcpFailure> {
    let (src, tgt) = (&source.source, &target.target);
    if src.len() < MIN_POINTS || tgt.len() < MIN_POINTS {
        return Err(IcpFailure::TooFewPoints { source: src.len(), target: tgt.len() });
    }
    let mut pose = *initial;
    let mut iterations = 0;
    let stages: Vec<f64> = opts.stages_m.iter().copied().filter(|d| *d > 0.0).collect();
    if stages.is_empty() {
        return Err(IcpFailure::NoConvergence);
    }
    let mut last = Normal::zero();
    for (si, &max_d) in stages.iter().enumerate() {
        let hash = VoxelHash::new(tgt, max_d as f32);
        let kernel = max_d / 3.0;
        let mut converged = false;
        let mut size = f64::INFINITY;
        for _ in 0..opts.iterations_per_stage.max(1) {
            iterations += 1;
            let n = normal_equations(src, &hash, &pose, max_d, kernel);
            if n.inliers < MIN_POINTS {
                return Err(IcpFailure::TooFewInliers {
                    share: n.inliers as f64 / src.len() as f64,
                });
            }
            let Some(chol) = n.h.cholesky() else { return Err(IcpFailure::Degenerate) };
            let delta = -chol.solve(&n.g);
            if !delta.iter().all(|v| v.is_finite()) {
                return Err(IcpFailure::Degenerate);
            }
            let step = Rigid3::from_parts(
                Translation3::new(delta[0], delta[1], delta[2]),
                UnitQuaternion::from_scaled_axis(Vector3::new(delta[3], delta[4], delta[5])),
            );
            pose = step * pose;
            size = delta.fixed_rows::<3>(0).norm() + delta.fixed_rows::<3>(3).norm();
            if size < opts.tolerance {
                converged = true;
                break;
            }
        }
        if si + 1 == stages.len() {
            // Correspondences that switch back and forth leave steps of a few tolerances.
            if !converged && size > 10.0 * opts.tolerance {
                return Err(IcpFailure::NoConvergence);
            }
            last = normal_equations(src, &hash, &pose, max_d, kernel);
        }
    }
    let share = last.inliers as f64 / src.len() as f64;
    if share < opts.min_inlier_share {
        return Err(IcpFailure::TooFewInliers { share });
    }
    let motion_m = pose.translation.vector.norm();
    if !(motion_m <= opts.max_motion_m) {
        return Err(IcpFailure::TooFar { motion_m });
    }
    Ok(IcpResult {
        target_from_source: pose,
        iterations,
        inlier_share: share,
        rms_m: (last.sum_d2 / last.inliers.max(1) as f64).sqrt(),
    })
}

/// One consecutive pair of a drive: `lidar_i_from_lidar_{i+1}` or why not.
#[derive(Clone, Debug, PartialEq)]
pub struct PairMotion {
    pub motion: Result<IcpResult, IcpFailure>,
}

impl PairMotion {
    pub fn lidar_i_from_lidar_next(&self) -> Option<Rigid3> {
        self.motion.as_ref().ok().map(|r| r.target_from_source)
    }
}

/// Starts tried where there is no velocity to go on (the first pair, after a failure): the
/// identity and moves of 1 and 2 m either way along the sensor's x and y axes. Point-to-point
/// ICP slides slowly along a corridor's walls, so a start near the truth matters more than
/// iterations.
const COLD_STARTS_M: [[f64; 2]; 9] = [
    [0.0, 0.0],
    [1.0, 0.0],
    [-1.0, 0.0],
    [2.0, 0.0],
    [-2.0, 0.0],
    [0.0, 1.0],
    [0.0, -1.0],
    [0.0, 2.0],
    [0.0, -2.0],
];

/// Registration from the cold starts: the result with the most points that agree.
fn register_cold(
    source: &Prepared,
    target: &Prepared,
    opts: &IcpOptions,
) -> Result<IcpResult, IcpFailure> {
    let mut best: Option<Result<IcpResult, IcpFailure>> = None;
    for [x, y] in COLD_STARTS_M {
        let start = Rigid3::translation(x, y, 0.0);
        let r = register(source, target, &start, opts);
        best = match (best, r) {
            (None, r) => Some(r),
            (Some(Ok(b)), Ok(r)) => Some(Ok(if r.inlier_share > b.inlier_share { r } else { b })),
            (Some(Ok(b)), Err(_)) => Some(Ok(b)),
            (Some(Err(_)), r) => Some(r),
        };
        // Too few points fails alike from every start.
        if matches!(best, Some(Err(IcpFailure::TooFewPoints { .. }))) {
            break;
        }
    }
    best.expect("at least one start")
}

/// Each scan registered onto the one before it, from a constant-velocity guess (module
/// header; the cold starts where there is no velocity); `scans.len() - 1` pairs (none for
/// fewer than two scans).
pub fn drive_motions(scans: &[&[[f32; 3]]], opts: &IcpOptions) -> Vec<PairMotion> {
    let prepared: Vec<Prepared> = scans.par_iter().map(|s| prepare(s, opts)).collect();
    let mut velocity: Option<Rigid3> = None;
    let mut out = Vec::with_capacity(prepared.len().saturating_sub(1));
    for w in prepared.windows(2) {
        let motion = match &velocity {
            Some(v) => match register(&w[1], &w[0], v, opts) {
                Ok(r) => Ok(r),
                Err(_) => register_cold(&w[1], &w[0], opts),
            },
            None => register_cold(&w[1], &w[0], opts),
        };
        velocity = motion.as_ref().ok().map(|r| r.target_from_source);
        out.push(PairMotion { motion });
    }
    out
}

/// `lidar_i_from_lidar_j` for every `j` within `k` of `i` that a chain of registered pairs
/// reaches (`j` = `i` excluded), in order of `j`: the chain stops at the first failed pair.
pub fn neighbours_of(pairs: &[PairMotion], i: usize, k: usize) -> Vec<(usize, Rigid3)> {
    let n = pairs.len() + 1;
    let mut out = Vec::new();
    // Before i: lidar_i_from_lidar_j = (lidar_j_from_lidar_{j+1} ... lidar_{i-1}_from_lidar_i)^-1.
    let mut j_from_i = Rigid3::identity();
    let mut before = Vec::new();
    for j in (i.saturating_sub(k)..i).rev() {
        let Some(m) = pairs[j].lidar_i_from_lidar_next() else { break };
        j_from_i = m * j_from_i;
        before.push((j, j_from_i.inverse()));
    }
    out.extend(before.into_iter().rev());
    let mut i_from_j = Rigid3::identity();
    for j in i + 1..(i + k + 1).min(n) {
        let Some(m) = pairs[j - 1].lidar_i_from_lidar_next() else { break };
        i_from_j *= m;
        out.push((j, i_from_j));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// A street: ground, two facades with recesses, poles and parked cars at irregular places,
    /// sampled at random (each scan its own samples), seen from `lidar_from_world`'s origin.
    fn street_scan(lidar_from_world: &Rigid3, seed: u64, n: usize) -> Vec<[f32; 3]> {
        const POLES: [f64; 9] = [-33.0, -21.5, -13.0, -4.2, 3.7, 11.0, 19.4, 27.0, 36.0];
        const CARS: [f64; 7] = [-30.0, -17.5, -9.0, 1.5, 8.0, 17.0, 29.5];
        const STEPS: [f64; 8] = [-36.0, -25.0, -18.0, -6.0, 2.0, 13.0, 21.0, 31.0];
        let mut rng = Rng::from_parts(&[&seed.to_le_bytes(), b"icp-test"]);
        let mut u = |a: f64, b: f64| a + (b - a) * rng.uniform();
        let mut world = Vec::with_capacity(n);
        while world.len() < n {
            let kind = (u(0.0, 1.0) * 5.0) as usize;
            let p = match kind {
                // Ground.
                0 => [u(-40.0, 40.0), u(-8.0, 8.0), -1.7],
                // Facades at y = +-8, recessed by 1 m between every other pair of steps, and
                // the steps' side walls.
                1 | 2 => {
                    let x = u(-40.0, 40.0);
                    let side = if kind == 1 { 1.0 } else { -1.0 };
                    let k = STEPS.iter().filter(|&&s| s < x).count();
                    if u(0.0, 1.0) < 0.15 {
                        let s = STEPS[(k.max(1) - 1).min(STEPS.len() - 1)];
                        [s, side * u(8.0, 9.0), u(-1.7, 6.0)]
                    } else {
                        [x, side * (8.0 + (k % 2) as f64), u(-1.7, 6.0)]
                    }
                }
                // Poles, 0.3 m across, on both sides.
                3 => {
                    let k = (u(0.0, 1.0) * POLES.len() as f64) as usize % POLES.len();
                    let side = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
                    let a = u(0.0, std::f64::consts::TAU);
                    [POLES[k] + 0.15 * a.cos(), side * 5.5 + 0.15 * a.sin(), u(-1.7, 3.0)]
                }
                // Parked cars (boxes) on the left.
                _ => {
                    let k = (u(0.0, 1.0) * CARS.len() as f64) as usize % CARS.len();
                    let x0 = CARS[k];
                    match u(0.0, 4.0) as usize {
                        0 => [u(x0, x0 + 4.0), 4.0, u(-1.7, -0.2)],
                        1 => [x0, u(4.0, 6.0), u(-1.7, -0.2)],
                        2 => [x0 + 4.0, u(4.0, 6.0), u(-1.7, -0.2)],
                        _ => [u(x0, x0 + 4.0), u(4.0, 6.0), -0.2],
                    }
                }
            };
            world.push(Point3::new(p[0], p[1], p[2]));
        }
        world
            .into_iter()
            .map(|w| lidar_from_world * w)
            .filter(|q| q.coords.norm() < 50.0)
            .map(|q| [q.x as f32, q.y as f32, q.z as f32])
            .collect()
    }

    fn pose(x: f64, y: f64, yaw_deg: f64) -> Rigid3 {
        Rigid3::from_parts(
            Translation3::new(x, y, 0.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, yaw_deg.to_radians())),
        )
    }

    #[test]
    fn recovers_a_known_motion_from_identity_and_chains_it() {
        // world_from_lidar_i: the car drives along x, turning slowly.
        let world_from: Vec<Rigid3> =
            (0..4).map(|i| pose(1.0 * i as f64, 0.05 * i as f64, 1.5 * i as f64)).collect();
        let scans: Vec<Vec<[f32; 3]>> = world_from
            .iter()
            .enumerate()
            .map(|(i, w)| street_scan(&w.inverse(), i as u64, 60_000))
            .collect();
        let opts = IcpOptions::default();
        let refs: Vec<&[[f32; 3]]> = scans.iter().map(|s| s.as_slice()).collect();
        let pairs = drive_motions(&refs, &opts);
        assert_eq!(pairs.len(), 3);
        for (i, p) in pairs.iter().enumerate() {
            let truth = world_from[i].inverse() * world_from[i + 1];
            let got = p.lidar_i_from_lidar_next().unwrap_or_else(|| panic!("pair {i}: {p:?}"));
            let e = crate::metrics::pose_error(&got, &truth);
            assert!(e.rre_geodesic_deg < 0.2 && e.rte_m < 0.05, "pair {i}: {e:?} {p:?}");
        }
        let chained = neighbours_of(&pairs, 1, 2);
        assert_eq!(chained.iter().map(|c| c.0).collect::<Vec<_>>(), vec![0, 2, 3]);
        for (j, t) in chained {
            let truth = world_from[1].inverse() * world_from[j];
            let e = crate::metrics::pose_error(&t, &truth);
            assert!(e.rre_geodesic_deg < 0.3 && e.rte_m < 0.1, "1 from {j}: {e:?}");
        }
    }

    #[test]
    fn bad_scans_fail_without_panicking_and_break_the_chain() {
        let good = street_scan(&Rigid3::identity(), 1, 30_000);
        let moved = street_scan(&pose(-1.0, 0.0, 0.0), 2, 30_000);
        let nan = vec![[f32::NAN, 0.0, 1.0]; 1000];
        let empty: Vec<[f32; 3]> = Vec::new();
        let opts = IcpOptions::default();
        let scans: Vec<&[[f32; 3]]> = vec![
            good.as_slice(),
            moved.as_slice(),
            nan.as_slice(),
            empty.as_slice(),
            good.as_slice(),
        ];
        let pairs = drive_motions(&scans, &opts);
        assert!(pairs[0].motion.is_ok(), "{:?}", pairs[0]);
        for p in &pairs[1..] {
            assert!(p.motion.is_err(), "{p:?}");
        }
        assert_eq!(neighbours_of(&pairs, 1, 3).iter().map(|c| c.0).collect::<Vec<_>>(), vec![0]);
        assert!(neighbours_of(&pairs, 3, 3).is_empty());
        // A single plane slides along itself: whatever comes of it, it comes bounded.
        let plane: Vec<[f32; 3]> = (0..10_000)
            .map(|i| [(i % 100) as f32 * 0.4 - 20.0, (i / 100) as f32 * 0.4 - 20.0, -1.7])
            .collect();
        let p = prepare(&plane, &opts);
        let _ = register(&p, &p, &pose(0.5, 0.0, 0.0), &opts);
        assert!(drive_motions(&[], &opts).is_empty());
        assert!(drive_motions(&[good.as_slice()], &opts).is_empty());
    }
}
