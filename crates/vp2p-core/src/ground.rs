//! # Ground plane: fit it in a cloud, and level a cloud onto the plane a model was trained on
//!
//! The network learns from pairs whose points sit in the camera frame up to a yaw about the
//! camera's y axis and a horizontal shift, so the ground always lies where the training rig's
//! camera sees it. A user's cloud, through the nominal LiDAR axis change, differs from that by the
//! rig's tilt (about a degree on KITTI) and the sensors' height difference, which the network
//! was never shown. [`levelling`] moves the ground plane fitted in the cloud onto the model's
//! training plane ([`crate::network::ModelContract::ground_plane`]), leaving only the trained
//! family (yaw and shift) to the network and PnP.
//!
//! **Contract of [`fit_ground_plane`].** Points in camera-like axes (x right, y down, z forward)
//! with the sensor at the origin. Candidates: points at least `min_depth_below_m` below the
//! sensor (`y >=`) within `max_range_m` horizontally, at most `max_candidates` of them (an even
//! stride through the cloud). RANSAC on 3-point samples (`iterations`, seeded: deterministic),
//! keeping planes whose normal is within `max_tilt_deg` of +y, scored by the number of candidates
//! within `inlier_threshold_m`; then a least-squares refit (smallest eigenvector of the inliers'
//! covariance). `None` when fewer than `min_inliers` candidates support the best plane. Cost:
//! `iterations x max_candidates` point-plane distances (a few ms at the defaults).
//!
//! The band is thin (3 cm, the LiDAR's noise and a little): in a 10 cm band a plane leaning
//! across a kerb to take in a sidewalk scores about as well as the road's, and its bias of a few
//! tenths of a degree is enough to cost the network most of its frames (synthetic streets,
//! `examples/settings_sweep.rs`).

use nalgebra::{Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::geometry::Rigid3;
use crate::rng::Rng;

/// A plane `normal . p = offset_m`, `normal` a unit vector pointing down (+y in camera axes):
/// `offset_m` is the height of the origin above the plane.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroundPlane {
    pub normal: [f64; 3],
    pub offset_m: f64,
}

/// The greatest height of a target ground plane, metres (a camera on a mast, not a satellite).
pub const MAX_GROUND_HEIGHT_M: f64 = 100.0;

impl GroundPlane {
    pub fn normal(&self) -> Vector3<f64> {
        Vector3::from(self.normal)
    }

    /// A target plane from `NX,NY,NZ,D` (a flag or a model's `vp2p.ground_plane`): four
    /// finite numbers, a normal (normalised here; of unit length to 1e-3 when `unit`) within
    /// 60 degrees of +y (down), and a height D in (0, [`MAX_GROUND_HEIGHT_M`]] (the camera
    /// above the ground). The one check of such a plane, wherever it comes from; the error
    /// says what is wrong, for the caller to name its source.
    pub fn parse_target(text: &str, unit: bool) -> std::result::Result<Self, String> {
        let v: Vec<f64> = text
            .split(',')
            .map(|t| t.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| format!("{e}: expected four numbers NX,NY,NZ,D"))?;
        let [nx, ny, nz, d] = v[..] else { return Err("expected four numbers NX,NY,NZ,D".into()) };
        let len = (nx * nx + ny * ny + nz * nz).sqrt();
        if !(v.iter().all(|x| x.is_finite()) && len > 0.0) {
            return Err("the numbers must be finite and the normal non-zero".into());
        }
        if unit && (len - 1.0).abs() >= 1e-3 {
            return Err(format!("the normal's length is {len}, not 1"));
        }
        if ny / len <= 0.5 {
            return Err("the normal must point down (+y, within 60 deg)".into());
        }
        if !(d > 0.0 && d <= MAX_GROUND_HEIGHT_M) {
            return Err(format!("the height D {d} must be in (0, {MAX_GROUND_HEIGHT_M}] metres"));
        }
        Ok(GroundPlane { normal: [nx / len, ny / len, nz / len], offset_m: d })
    }
}

/// Options of [`fit_ground_plane`] (module header).
#[derive(Clone, Debug, PartialEq)]
pub struct GroundOptions {
    pub min_depth_below_m: f64,
    pub max_range_m: f64,
    pub max_candidates: usize,
    pub iterations: usize,
    pub max_tilt_deg: f64,
    pub inlier_threshold_m: f64,
    pub min_inliers: usize,
    pub seed: u64,
}

impl Default for GroundOptions {
    fn default() -> Self {
        Self {
            min_depth_below_m: 0.5,
            max_range_m: 40.0,
            max_candidates: 4000,
            iterations: 1000,
            max_tilt_deg: 15.0,
            inlier_threshold_m: 0.03,
            min_inliers: 100,
            seed: 0,
        }
    }
}

/// A fitted ground plane and its support.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundFit {
    pub plane: GroundPlane,
    pub inliers: usize,
    pub candidates: usize,
}

/// Fits the ground plane of `points` (module header).
pub fn fit_ground_plane(points: &[[f32; 3]], opts: &GroundOptions) -> Option<GroundFit> {
    let r2 = opts.max_range_m * opts.max_range_m;
    let all: Vec<usize> = (0..points.len())
        .filter(|&i| {
            let p = points[i];
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            y >= opts.min_depth_below_m && x * x + z * z <= r2 && y.is_finite()
        })
        .collect();
    let stride = all.len().div_ceil(opts.max_candidates.max(1)).max(1);
    let cand: Vec<Vector3<f64>> = all
        .iter()
        .step_by(stride)
        .map(|&i| Vector3::new(points[i][0] as f64, points[i][1] as f64, points[i][2] as f64))
        .collect();
    if cand.len() < opts.min_inliers.max(3) {
        return None;
    }
    let min_cos = opts.max_tilt_deg.to_radians().cos();
    let mut rng = Rng::from_parts(&[&opts.seed.to_le_bytes(), b"ground"]);
    let n = cand.len() as u64;
    let (mut best, mut best_plane) = (0usize, (Vector3::y(), 0.0));
    for _ in 0..opts.iterations {
        let (a, b, c) =
            (cand[rng.below(n) as usize], cand[rng.below(n) as usize], cand[rng.below(n) as usize]);
        let Some(mut normal) = (b - a).cross(&(c - a)).try_normalize(1e-9) else { continue };
        if normal.y < 0.0 {
            normal = -normal;
        }
        if normal.y < min_cos {
            continue;
        }
        let d = normal.dot(&a);
        let count =
            cand.iter().filter(|p| (normal.dot(p) - d).abs() < opts.inlier_threshold_m).count();
        if count > best {
            (best, best_plane) = (count, (normal, d));
        }
    }
    if best < opts.min_inliers {
        return None;
    }
    // Least-squares refit on the inliers.
    let (n0, d0) = best_plane;
    let inl: Vec<&Vector3<f64>> =
        cand.iter().filter(|p| (n0.dot(p) - d0).abs() < opts.inlier_threshold_m).collect();
    let mean = inl.iter().copied().sum::<Vector3<f64>>() / inl.len() as f64;
    let cov = inl.iter().fold(Matrix3::zeros(), |m, p| m + (*p - mean) * (*p - mean).transpose());
    let eig = cov.symmetric_eigen();
    let mut normal: Vector3<f64> = eig.eigenvectors.column(eig.eigenvalues.imin()).into();
    if normal.y < 0.0 {
        normal = -normal;
    }
    if !(normal.y >= min_cos) {
        normal = n0;
    }
    let plane = GroundPlane { normal: normal.into(), offset_m: normal.dot(&mean) };
    Some(GroundFit { plane, inliers: inl.len(), candidates: cand.len() })
}

/// The ground plane of a cloud (`lidar_points`, LiDAR frame) seen from the camera: fitted with
/// `opts` in the cloud rotated into the camera's axes about the sensor's origin (where the
/// registration fits it, the sensor at the origin), then moved to the camera's origin (the
/// offset grows by `n . t`). What a model's training plane is the median of.
pub fn camera_ground_plane(
    lidar_points: &[[f32; 3]],
    cam_from_lidar: &Rigid3,
    opts: &GroundOptions,
) -> Option<GroundPlane> {
    let sensor = cam_from_lidar.translation.vector;
    let centred: Vec<[f32; 3]> = lidar_points
        .iter()
        .map(|p| {
            let q = cam_from_lidar * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)
                - sensor;
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    let fit = fit_ground_plane(&centred, opts)?;
    Some(GroundPlane {
        normal: fit.plane.normal,
        offset_m: fit.plane.offset_m + fit.plane.normal().dot(&sensor),
    })
}

/// The transform that moves plane `from` onto plane `to` (both in the same frame): the smallest
/// rotation turning one normal into the other (about a horizontal axis: no yaw), then a shift
/// along the target normal. `to_from_from`, in the `a_from_b` sense: apply it to the points.
pub fn levelling(from: &GroundPlane, to: &GroundPlane) -> Rigid3 {
    let (ns, nt) = (from.normal(), to.normal());
    let rot = UnitQuaternion::rotation_between(&ns, &nt).unwrap_or_else(UnitQuaternion::identity);
    Rigid3::from_parts(Translation3::from(nt * (to.offset_m - from.offset_m)), rot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    /// The plane seen from another frame: `b_from_a` applied to a plane given in frame a.
    fn transformed(plane: &GroundPlane, b_from_a: &Rigid3) -> GroundPlane {
        let n = b_from_a.rotation * plane.normal();
        let p = b_from_a * Point3::from(plane.normal() * plane.offset_m);
        GroundPlane { normal: n.into(), offset_m: n.dot(&p.coords) }
    }

    /// A ground plane 1.7 m below the origin tilted by `tilt` about x, with walls and noise.
    fn scene(tilt_deg: f64, seed: u64) -> (Vec<[f32; 3]>, Rigid3) {
        let mut rng = Rng::new(seed);
        let tilt = Rigid3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_scaled_axis(Vector3::x() * tilt_deg.to_radians()),
        );
        let mut pts = Vec::new();
        for _ in 0..20_000 {
            let (x, z) = (rng.uniform_in(-30.0, 30.0), rng.uniform_in(-30.0, 30.0));
            pts.push(Point3::new(x, 1.7 + 0.02 * rng.normal(), z));
        }
        // Walls and objects: points off the ground.
        for _ in 0..15_000 {
            let side = if rng.uniform() < 0.5 { -8.0 } else { 8.0 };
            pts.push(Point3::new(
                side + 0.05 * rng.normal(),
                rng.uniform_in(-3.0, 1.6),
                rng.uniform_in(-30.0, 30.0),
            ));
        }
        (pts.iter().map(|p| tilt * p).map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(), tilt)
    }

    #[test]
    fn fits_a_tilted_ground_among_walls() {
        for (tilt_deg, seed) in [(0.0, 1), (1.0, 2), (-4.0, 3)] {
            let (pts, tilt) = scene(tilt_deg, seed);
            let fit = fit_ground_plane(&pts, &GroundOptions::default()).expect("a ground");
            let want = tilt.rotation * Vector3::y();
            assert!(
                fit.plane.normal().angle(&want).to_degrees() < 0.1,
                "tilt {tilt_deg}: {:?}",
                fit.plane
            );
            assert!((fit.plane.offset_m - 1.7).abs() < 0.01, "{:?}", fit.plane);
            // Deterministic.
            assert_eq!(fit_ground_plane(&pts, &GroundOptions::default()), Some(fit));
        }
    }

    /// A street seen from a sensor 1.7 m above the road, with a LiDAR's falling density (points
    /// uniform in range and bearing) and range noise (1.5 cm along the ray): the road 8 m wide,
    /// sidewalks 2.5 m wide raised by kerbs of 0.15 m on one side and 0.12 m on the other,
    /// facades beyond.
    fn street(seed: u64) -> Vec<[f32; 3]> {
        let mut rng = Rng::new(seed);
        let mut pts = Vec::new();
        while pts.len() < 30_000 {
            let (r, a) = (
                rng.uniform_in(3.0, 40.0),
                rng.uniform_in(-std::f64::consts::PI, std::f64::consts::PI),
            );
            let (x, z) = (r * a.sin(), r * a.cos());
            let y = match x {
                x if x.abs() > 6.5 => continue,
                x if x > 4.0 => 1.55,
                x if x < -4.0 => 1.58,
                _ => 1.7,
            };
            let p = Vector3::new(x, y, z);
            pts.push(p + p.normalize() * (0.015 * rng.normal()));
        }
        for _ in 0..10_000 {
            let side = if rng.uniform() < 0.5 { -6.5 } else { 6.5 };
            pts.push(Vector3::new(side, rng.uniform_in(-4.0, 1.55), rng.uniform_in(-35.0, 35.0)));
        }
        pts.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect()
    }

    /// The road's plane, not one that leans across the kerb to take in a sidewalk: a bias of a
    /// few tenths of a degree is what the network notices (`examples/settings_sweep.rs`).
    #[test]
    fn fits_the_road_not_a_plane_across_the_kerb() {
        for seed in [5, 6, 7] {
            let fit = fit_ground_plane(&street(seed), &GroundOptions::default()).expect("a ground");
            let tilt = fit.plane.normal().angle(&Vector3::y()).to_degrees();
            assert!(
                tilt < 0.05 && (fit.plane.offset_m - 1.7).abs() < 0.005,
                "seed {seed}: tilt {tilt:.3} deg, {:?}",
                fit.plane
            );
        }
    }

    #[test]
    fn no_ground_is_none() {
        // Nothing below the sensor (the upper parts of the walls only), or too little ground.
        let (pts, _) = scene(0.0, 4);
        let upper: Vec<[f32; 3]> = pts.iter().copied().filter(|p| p[1] < 0.4).collect();
        assert!(fit_ground_plane(&upper, &GroundOptions::default()).is_none());
        let sparse: Vec<[f32; 3]> = pts.iter().copied().filter(|p| p[1] > 1.6).take(50).collect();
        assert!(fit_ground_plane(&sparse, &GroundOptions::default()).is_none());
        assert!(fit_ground_plane(&[], &GroundOptions::default()).is_none());
    }

    #[test]
    fn levelling_moves_one_plane_onto_the_other() {
        let from = GroundPlane {
            normal: Vector3::new(0.02, 1.0, -0.015).normalize().into(),
            offset_m: 1.73,
        };
        let to = GroundPlane {
            normal: Vector3::new(-0.01, 1.0, 0.012).normalize().into(),
            offset_m: 1.65,
        };
        let l = levelling(&from, &to);
        let moved = transformed(&from, &l);
        assert!(
            moved.normal().angle(&to.normal()) < 1e-12
                && (moved.offset_m - to.offset_m).abs() < 1e-12,
            "{moved:?}"
        );
        // No yaw: the image of the forward axis stays in the plane spanned by z and the normals.
        let fwd = l.rotation * Vector3::z();
        assert!(fwd.x.abs() < 0.03, "{fwd:?}");
    }
}
