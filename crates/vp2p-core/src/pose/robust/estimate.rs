//! # The robust pose pipeline [`estimate_pose`]: validation, the search, and what runs after it
//!
//! **Estimates** `cam_from_world` from 2D-3D correspondences with outliers: checks the problem
//! and the options, runs the LO-RANSAC search ([`crate::pose::robust::ransac`] with
//! [`crate::pose::robust::estimator::PnpEstimator`]), then, on the best model's inliers, an optional EPnP
//! refit ([`PnpRansacOptions::final_epnp_refit`]) and an optional robust refinement
//! ([`PnpRansacOptions::final_refinement`], [`crate::pose::robust::refine`]: twice, the inliers re-selected at
//! the refined pose in between) that also gives the 6x6 covariance; the inliers are selected
//! once more at the final pose.
//!
//! - **Minimum points:** 4 (fewer is `Err(InvalidInput)`, as are a non-positive threshold, a
//!   confidence outside (0, 1) and EPnP samples of fewer than 4 points).
//! - **Outcome:** `pose: None` when no model reaches [`PnpRansacOptions::min_num_inliers`]
//!   (all outliers, degenerate points, everything behind the camera) or the final pose is not
//!   finite: a normal outcome, not an error.
//! - **Cost:** the search's (see [`crate::pose::robust::estimator`]) plus O(n) per refinement step.

use nalgebra::Matrix6;

use crate::error::{Error, Result};
use crate::geometry::Rigid3;
use crate::pose::robust::estimator::{PnpEstimator, PnpRansacOptions, PnpSolver};
use crate::pose::robust::ransac::{ransac, Estimator, RansacStats};
use crate::pose::robust::refine::{
    covariance_from_hessian, levenberg_marquardt, refine_pose, PoseRt, RefineOptions, RefineStats,
    ReprojectionProblem,
};
use crate::pose::solvers::epnp::epnp_with_raw;
use crate::pose::{PnpData, PnpProblem};

/// A pose found by [`estimate_pose`].
#[derive(Clone, Debug)]
pub struct PoseEstimate {
    pub cam_from_world: Rigid3,
    /// Per correspondence: reprojection error below the threshold at `cam_from_world`.
    pub inliers: Vec<bool>,
    pub num_inliers: usize,
    /// 6x6 covariance of the final refinement (see [`crate::pose::robust::refine`]), if it ran and `H` was
    /// invertible.
    pub covariance: Option<Matrix6<f64>>,
    /// What the final refinement did, if it ran.
    pub refinement: Option<RefineStats>,
}

/// The outcome of [`estimate_pose`]: the pose when one was found, and what the search did.
#[derive(Clone, Debug)]
pub struct PnpOutcome {
    pub pose: Option<PoseEstimate>,
    pub ransac: RansacStats,
}

/// Robust PnP: LO-RANSAC with the chosen minimal solver, then the final steps (module header).
/// `Err(InvalidInput)` for fewer than 4 correspondences or invalid options; otherwise the
/// outcome, whose `pose` is `None` when no pose was found.
pub fn estimate_pose(problem: &PnpProblem, opts: &PnpRansacOptions) -> Result<PnpOutcome> {
    let bad = |what: String| Err(Error::InvalidInput { what });
    if problem.len() < 4 {
        return bad(format!("PnP needs at least 4 correspondences, got {}", problem.len()));
    }
    if !(opts.max_reproj_error_px.is_finite() && opts.max_reproj_error_px > 0.0) {
        return bad(format!(
            "max_reproj_error_px must be finite and positive ({})",
            opts.max_reproj_error_px
        ));
    }
    if !(opts.ransac.confidence > 0.0 && opts.ransac.confidence < 1.0) {
        return bad(format!("confidence must lie in (0, 1) ({})", opts.ransac.confidence));
    }
    if opts.solver == PnpSolver::Epnp && opts.epnp_sample_size < 4 {
        return bad(format!("EPnP samples need at least 4 points ({})", opts.epnp_sample_size));
    }
    let data = PnpData::new(problem);
    Ok(estimate_pose_data(&data, opts))
}

/// [`estimate_pose`] on prepared data (validated by the caller).
pub fn estimate_pose_data(data: &PnpData, opts: &PnpRansacOptions) -> PnpOutcome {
    let mut est = PnpEstimator::new(
        data,
        opts.solver,
        opts.epnp_sample_size,
        opts.max_reproj_error_px,
        opts.lo_max_iterations,
    );
    let (best, stats) = ransac(&mut est, &opts.ransac);
    let Some((mut pose, score)) = best else { return PnpOutcome { pose: None, ransac: stats } };
    if score.num_inliers < opts.min_num_inliers.max(est.sample_size()) {
        return PnpOutcome { pose: None, ransac: stats };
    }
    let mut inliers = Vec::with_capacity(score.num_inliers);
    est.collect_inliers(&pose, &mut inliers);

    if opts.final_epnp_refit && inliers.len() >= 4 {
        if let Some((rot, t)) =
            epnp_with_raw(inliers.len(), |k| (data.normalized(inliers[k]), data.point(inliers[k])))
        {
            pose = PoseRt { rot, t };
        }
    }
    let mut covariance = None;
    let mut refinement = None;
    if let Some(ref_opts) = &opts.final_refinement {
        // Refine on the inliers, re-select them at the refined pose, refine once more.
        let mut total = RefineStats::default();
        for round in 0..2 {
            let problem =
                ReprojectionProblem { data, indices: Some(&inliers), loss: ref_opts.loss };
            let (p, s, h) = levenberg_marquardt(&problem, &pose, ref_opts);
            if round == 0 {
                total.initial_cost = s.initial_cost;
            }
            total.iterations += s.iterations;
            total.accepted_steps += s.accepted_steps;
            total.final_cost = s.final_cost;
            total.converged = s.converged;
            pose = p;
            covariance = covariance_from_hessian(&h, ref_opts.pixel_sigma_px);
            let before = inliers.len();
            est.collect_inliers(&pose, &mut inliers);
            if inliers.len() == before || inliers.len() < 4 {
                break;
            }
        }
        refinement = Some(total);
    } else {
        est.collect_inliers(&pose, &mut inliers);
    }
    if !(pose.rot.iter().all(|v| v.is_finite()) && pose.t.iter().all(|v| v.is_finite()))
        || inliers.len() < opts.min_num_inliers
    {
        return PnpOutcome { pose: None, ransac: stats };
    }
    let mut mask = vec![false; data.len()];
    for &i in &inliers {
        mask[i] = true;
    }
    let estimate = PoseEstimate {
        cam_from_world: pose.to_rigid(),
        inliers: mask,
        num_inliers: inliers.len(),
        covariance,
        refinement,
    };
    PnpOutcome { pose: Some(estimate), ransac: stats }
}

/// Refines a pose [`estimate_pose`] found, for a caller that runs the refinement as a stage of
/// its own (the registration's `refine`, timed apart from the search): one robust
/// Levenberg-Marquardt on `found`'s inliers with `opts` ([`refine_pose`]), its covariance, and
/// the inliers re-selected at the refined pose ([`PnpProblem::inliers_at`] within
/// `threshold_px`). (The search's own final refinement,
/// [`PnpRansacOptions::final_refinement`], runs inside [`estimate_pose`] instead.)
pub fn refine_found_pose(
    problem: &PnpProblem,
    found: &PoseEstimate,
    opts: &RefineOptions,
    threshold_px: f64,
) -> PoseEstimate {
    let data = PnpData::new(problem);
    let idx: Vec<usize> =
        found.inliers.iter().enumerate().filter(|(_, &b)| b).map(|(i, _)| i).collect();
    let (cam_from_world, stats, covariance) =
        refine_pose(&data, Some(&idx), &found.cam_from_world, opts);
    let inliers = problem.inliers_at(&cam_from_world, threshold_px);
    let num_inliers = inliers.iter().filter(|&&b| b).count();
    PoseEstimate { cam_from_world, inliers, num_inliers, covariance, refinement: Some(stats) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Intrinsics;
    use crate::pose::robust::ransac::RansacOptions;
    use crate::pose::test_scene::{random_pose, scene, Scene};
    use crate::rng::Rng;
    use nalgebra::{Point2, Point3, Translation3, UnitQuaternion, Vector3};

    fn errors(a: &Rigid3, b: &Rigid3) -> (f64, f64) {
        (
            (a.rotation.inverse() * b.rotation).angle().to_degrees(),
            (a.translation.vector - b.translation.vector).norm(),
        )
    }

    #[test]
    fn outlier_sweep_p3p_lo() {
        let mut rng = Rng::new(100);
        for ratio in [0.0, 0.3, 0.5, 0.7, 0.9] {
            let mut ok = 0;
            let trials = 20;
            for s in 0..trials {
                let sc = scene(&mut rng, 400, 0.5, ratio);
                let opts = PnpRansacOptions {
                    ransac: RansacOptions {
                        seed: s,
                        max_iterations: 100_000,
                        ..Default::default()
                    },
                    ..Default::default()
                }
                .with_threshold_px(2.0);
                let out = estimate_pose(&sc.problem, &opts).unwrap();
                if let Some(p) = out.pose {
                    let (r, t) = errors(&p.cam_from_world, &sc.gt);
                    if r < 0.5 && t < 0.1 {
                        ok += 1;
                    }
                    assert!(p.covariance.is_some());
                    let expect = ((1.0 - ratio) * 400.0) as usize;
                    assert!(
                        p.num_inliers + 20 >= expect && p.num_inliers <= expect + 10,
                        "{} vs {expect}",
                        p.num_inliers
                    );
                }
            }
            assert!(ok >= trials - 1, "ratio {ratio}: {ok}/{trials}");
        }
    }

    /// An upright scene: the pose a yaw about y plus a shift, then tilted by `tilt_deg` about x.
    fn upright_scene(
        rng: &mut Rng,
        n: usize,
        noise_px: f64,
        outlier_ratio: f64,
        tilt_deg: f64,
    ) -> Scene {
        let mut sc = scene(rng, n, noise_px, outlier_ratio);
        let yaw = crate::geometry::yaw_about_y(
            rng.uniform_in(-3.1, 3.1),
            Vector3::new(
                rng.uniform_in(-5.0, 5.0),
                rng.uniform_in(-1.0, 1.0),
                rng.uniform_in(-5.0, 5.0),
            ),
        );
        let tilt = Rigid3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_scaled_axis(Vector3::x() * tilt_deg.to_radians()),
        );
        let gt = tilt * yaw;
        // The same observations, the points moved so that `gt` maps them to the same camera points.
        let cam: Vec<Point3<f64>> = sc.problem.points_world().iter().map(|p| sc.gt * p).collect();
        let world = cam.iter().map(|p| gt.inverse() * p).collect();
        sc.problem =
            PnpProblem::new(*sc.problem.intrinsics(), sc.problem.pixels().to_vec(), world).unwrap();
        sc.gt = gt;
        sc
    }

    #[test]
    fn upright_p2p_finds_upright_and_slightly_tilted_poses_among_many_outliers() {
        let mut rng = Rng::new(104);
        for tilt_deg in [0.0, 1.0] {
            let (mut ok, mut iterations) = (0, Vec::new());
            for s in 0..20 {
                // 5 % inliers: P3P's stopping rule asks for ~37,000 samples, upright P2P's ~1,800.
                let sc = upright_scene(&mut rng, 1000, 0.3, 0.95, tilt_deg);
                let opts = PnpRansacOptions {
                    solver: PnpSolver::Upright,
                    ransac: RansacOptions { seed: s, ..Default::default() },
                    ..Default::default()
                }
                .with_threshold_px(2.0);
                let out = estimate_pose(&sc.problem, &opts).unwrap();
                iterations.push(out.ransac.iterations);
                if let Some(p) = out.pose {
                    let (r, t) = errors(&p.cam_from_world, &sc.gt);
                    ok += (r < 0.3 && t < 0.1) as usize;
                }
            }
            iterations.sort();
            assert!(ok >= 19, "tilt {tilt_deg}: {ok}/20");
            assert!(
                iterations[10] < 5_000,
                "tilt {tilt_deg}: median {} iterations",
                iterations[10]
            );
        }
    }

    #[test]
    fn noise_sweep_error_grows_with_noise() {
        let mut rng = Rng::new(101);
        let mut medians = Vec::new();
        for noise in [0.0, 0.5, 1.0, 2.0] {
            let mut rot = Vec::new();
            for s in 0..15 {
                let sc = scene(&mut rng, 200, noise, 0.2);
                let opts = PnpRansacOptions {
                    ransac: RansacOptions { seed: s, ..Default::default() },
                    ..Default::default()
                }
                .with_threshold_px(3.0 * noise.max(0.3));
                let p = estimate_pose(&sc.problem, &opts).unwrap().pose.expect("pose");
                rot.push(errors(&p.cam_from_world, &sc.gt).0);
            }
            rot.sort_by(f64::total_cmp);
            medians.push(rot[7]);
        }
        assert!(medians[0] < 1e-6, "{medians:?}");
        assert!(medians[3] < 0.5, "{medians:?}");
        assert!(medians[1] < medians[3], "{medians:?}");
    }

    #[test]
    fn published_epnp_preset_finds_pose_at_moderate_outliers() {
        let mut rng = Rng::new(102);
        let mut ok = 0;
        for s in 0..20 {
            let sc = scene(&mut rng, 300, 0.5, 0.3);
            let opts = PnpRansacOptions {
                ransac: RansacOptions { seed: s, ..PnpRansacOptions::published_epnp().ransac },
                ..PnpRansacOptions::published_epnp()
            }
            .with_threshold_px(2.0);
            let out = estimate_pose(&sc.problem, &opts).unwrap();
            assert!(out.ransac.iterations <= 500);
            assert_eq!(out.ransac.local_optimizations, 0);
            if let Some(p) = out.pose {
                assert!(p.refinement.is_none() && p.covariance.is_none());
                let (r, t) = errors(&p.cam_from_world, &sc.gt);
                if r < 1.0 && t < 0.2 {
                    ok += 1;
                }
            }
        }
        assert!(ok >= 18, "{ok}/20");
    }

    #[test]
    fn fewer_than_four_points_is_an_error() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let pix = vec![Point2::new(1.0, 2.0); 3];
        let pts = vec![Point3::new(1.0, 2.0, 3.0); 3];
        let pr = PnpProblem::new(k, pix, pts).unwrap();
        assert!(matches!(
            estimate_pose(&pr, &PnpRansacOptions::default()),
            Err(Error::InvalidInput { .. })
        ));
        let pr0 = PnpProblem::new(k, vec![], vec![]).unwrap();
        assert!(estimate_pose(&pr0, &PnpRansacOptions::default()).is_err());
    }

    #[test]
    fn nan_input_is_an_error() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let mut pix = vec![Point2::new(1.0, 2.0); 5];
        let pts = vec![Point3::new(1.0, 2.0, 3.0); 5];
        pix[3].y = f64::NAN;
        assert!(matches!(PnpProblem::new(k, pix, pts.clone()), Err(Error::InvalidInput { .. })));
        let mut pts2 = pts.clone();
        pts2[0].z = f64::INFINITY;
        assert!(PnpProblem::new(k, vec![Point2::new(1.0, 2.0); 5], pts2).is_err());
        assert!(PnpProblem::new(k, vec![Point2::new(1.0, 2.0); 4], pts).is_err());
    }

    #[test]
    fn bad_options_are_errors() {
        let mut rng = Rng::new(104);
        let sc = scene(&mut rng, 20, 0.0, 0.0);
        let bad_thr = PnpRansacOptions { max_reproj_error_px: -1.0, ..Default::default() };
        assert!(estimate_pose(&sc.problem, &bad_thr).is_err());
        let bad_conf = PnpRansacOptions {
            ransac: RansacOptions { confidence: 1.0, ..Default::default() },
            ..Default::default()
        };
        assert!(estimate_pose(&sc.problem, &bad_conf).is_err());
        let bad_sample =
            PnpRansacOptions { solver: PnpSolver::Epnp, epnp_sample_size: 3, ..Default::default() };
        assert!(estimate_pose(&sc.problem, &bad_sample).is_err());
    }

    #[test]
    fn all_outliers_give_no_pose() {
        let mut rng = Rng::new(105);
        for s in 0..5 {
            let sc = scene(&mut rng, 100, 0.0, 1.0);
            for opts in [PnpRansacOptions::default(), PnpRansacOptions::published_epnp()] {
                let opts = PnpRansacOptions {
                    ransac: RansacOptions { seed: s, max_iterations: 2000, ..opts.ransac },
                    ..opts
                };
                let out = estimate_pose(&sc.problem, &opts).unwrap();
                assert!(out.pose.is_none(), "seed {s}: {:?}", out.ransac);
            }
        }
    }

    #[test]
    fn collinear_and_coincident_points_give_no_pose() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let gt = Rigid3::from_parts(
            Translation3::new(0.1, 0.2, 3.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.2, 0.3)),
        );
        let line: Vec<Point3<f64>> = (0..50)
            .map(|i| Point3::new(i as f64 * 0.1, i as f64 * 0.05, i as f64 * 0.02))
            .collect();
        let pix: Vec<Point2<f64>> = line.iter().map(|p| k.project(&(gt * p)).unwrap()).collect();
        let pr = PnpProblem::new(k, pix, line).unwrap();
        for opts in [PnpRansacOptions::default(), PnpRansacOptions::published_epnp()] {
            let out = estimate_pose(&pr, &opts).unwrap();
            assert!(out.pose.is_none());
            assert_eq!(out.ransac.models_generated, 0);
        }
        let same = vec![Point3::new(1.0, 1.0, 1.0); 10];
        let pix = vec![k.project(&(gt * same[0])).unwrap(); 10];
        let pr = PnpProblem::new(k, pix, same).unwrap();
        assert!(estimate_pose(&pr, &PnpRansacOptions::default()).unwrap().pose.is_none());
    }

    #[test]
    fn coplanar_points_work_with_both_solvers() {
        let mut rng = Rng::new(106);
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        for s in 0..10 {
            let gt = random_pose(&mut rng);
            let inv = gt.inverse();
            // A world plane z = 0 seen by the camera: build camera points on a plane.
            let normal = Vector3::new(rng.uniform_in(-0.4, 0.4), rng.uniform_in(-0.4, 0.4), -1.0)
                .normalize();
            let mut pix = Vec::new();
            let mut pts = Vec::new();
            for _ in 0..100 {
                let uv = Point2::new(rng.uniform_in(0.0, 640.0), rng.uniform_in(0.0, 480.0));
                let ray = k.unproject(&uv);
                let depth = Vector3::new(0.0, 0.0, 10.0).dot(&normal) / ray.dot(&normal);
                pix.push(Point2::new(uv.x + 0.3 * rng.normal(), uv.y + 0.3 * rng.normal()));
                pts.push(inv * Point3::from(ray * depth));
            }
            let pr = PnpProblem::new(k, pix, pts).unwrap();
            for base in [PnpRansacOptions::default(), PnpRansacOptions::published_epnp()] {
                let opts = PnpRansacOptions {
                    ransac: RansacOptions { seed: s, ..base.ransac.clone() },
                    ..base
                }
                .with_threshold_px(1.5);
                let p = estimate_pose(&pr, &opts).unwrap().pose.expect("pose");
                let (r, t) = errors(&p.cam_from_world, &gt);
                assert!(r < 1.0 && t < 0.3, "{r} deg {t} m");
            }
        }
    }

    #[test]
    fn points_behind_the_camera() {
        let mut rng = Rng::new(107);
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let gt = random_pose(&mut rng);
        let inv = gt.inverse();
        // All points behind the camera: their pixels are those of the mirrored points.
        let mut pix = Vec::new();
        let mut pts = Vec::new();
        for _ in 0..100 {
            let p_cam = Point3::new(
                rng.uniform_in(-3.0, 3.0),
                rng.uniform_in(-2.0, 2.0),
                -rng.uniform_in(2.0, 20.0),
            );
            pix.push(Point2::new(
                k.fx() * p_cam.x / p_cam.z + k.cx(),
                k.fy() * p_cam.y / p_cam.z + k.cy(),
            ));
            pts.push(inv * p_cam);
        }
        let pr = PnpProblem::new(k, pix.clone(), pts.clone()).unwrap();
        let out = estimate_pose(&pr, &PnpRansacOptions::default()).unwrap();
        if let Some(p) = &out.pose {
            // Whatever is returned must have its inliers in front of the camera, never the
            // mirrored ground truth.
            assert!(errors(&p.cam_from_world, &gt).0 > 1.0);
        }
        // Half behind: those are outliers, the pose is still found.
        for i in 0..50 {
            let p_cam = Point3::new(
                rng.uniform_in(-3.0, 3.0),
                rng.uniform_in(-2.0, 2.0),
                rng.uniform_in(2.0, 20.0),
            );
            pix[i] = k.project(&p_cam).unwrap();
            pts[i] = inv * p_cam;
        }
        let pr = PnpProblem::new(k, pix, pts).unwrap();
        let p = estimate_pose(&pr, &PnpRansacOptions::default()).unwrap().pose.expect("pose");
        assert!(errors(&p.cam_from_world, &gt).0 < 1e-6);
        assert_eq!(p.num_inliers, 50);
        assert!(p.inliers[..50].iter().all(|&b| b) && p.inliers[50..].iter().all(|&b| !b));
    }

    #[test]
    fn seeded_runs_are_deterministic() {
        let mut rng = Rng::new(108);
        let sc = scene(&mut rng, 300, 1.0, 0.6);
        let opts = PnpRansacOptions::default().with_threshold_px(3.0);
        let a = estimate_pose(&sc.problem, &opts).unwrap();
        let b = estimate_pose(&sc.problem, &opts).unwrap();
        assert_eq!(a.ransac, b.ransac);
        assert_eq!(a.pose.unwrap().cam_from_world, b.pose.unwrap().cam_from_world);
    }
}
