//! The registration's stages, one function each, in the order the pipeline of [`super`] calls
//! them (its module header says what each does): preprocess, plan (in [`crate::plan`]),
//! network, match, PnP, refine; the checks of each stage's input, and the [`Registration`] the
//! results make.

use crate::names::Shown;

use nalgebra::{Point2, Point3};

use super::{
    Correspondence, FrameInput, GroundLevelling, NoPoseReason, PreparedInput, Registration,
    StageTimes,
};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Rigid3};
use crate::ground::{self, GroundOptions};
use crate::matcher::{self, Matches};
use crate::network::{Model, NetworkOutput};
use crate::options::MatchOptions;
use crate::pairs::{self, CropPlacement};
use crate::plan::GeometryPlan;
use crate::pose::PoseEstimate;
use crate::pose::{self, PnpOutcome, PnpProblem, PnpRansacOptions, RefineOptions};
use crate::rng::Rng;
use crate::settings::InferenceSettings;

fn to_f64(p: &[f32; 3]) -> Point3<f64> {
    Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

fn to_f32(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// What preprocess hands on: the prepared pair and how its points relate to the LiDAR's.
pub(super) struct Preprocessed {
    pub cloud: pairs::PreparedCloud,
    pub image: pairs::PreparedImage,
    /// The nominal axis change, then the ground levelling when there was one.
    pub nominal_from_lidar: Rigid3,
    pub ground: Option<GroundLevelling>,
}

impl Preprocessed {
    /// The input of the stages after preprocess.
    pub fn input(&self) -> PreparedInput<'_> {
        PreparedInput {
            image: &self.image.image,
            grid_intrinsics: &self.image.grid_intrinsics,
            points: &self.cloud.points,
            intensity: &self.cloud.intensity,
            normals: &self.cloud.normals,
        }
    }
}

/// Refuses a cloud with a non-finite point or a number of intensities other than its points'.
fn check_cloud(input: &FrameInput) -> Result<()> {
    let (cloud, cloud_path) = (input.cloud, input.cloud_path);
    if let Some(i) = cloud.xyz.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(Error::NonFinite {
            path: cloud_path.to_path_buf(),
            index: i,
            offset: 0,
            value: f32::NAN,
        });
    }
    if cloud.intensity.len() != cloud.xyz.len() {
        return Err(Error::InvalidInput {
            what: format!(
                "{}: {} points but {} intensities",
                cloud_path.shown(),
                cloud.xyz.len(),
                cloud.intensity.len()
            ),
        });
    }
    Ok(())
}

/// The ground levelling of the cloud in nominal axes, when the settings ask for it and there
/// is a plane to level onto (the options' or the model's).
fn level_ground(
    model: &Model,
    settings: &InferenceSettings,
    opts: &super::RegisterOptions,
    nominal: &PointCloud,
) -> Option<GroundLevelling> {
    let level = &settings.ground;
    match (level.level, opts.ground_target.or(model.contract().ground_plane)) {
        (true, Some(target)) => ground::fit_ground_plane(
            &nominal.xyz,
            &GroundOptions {
                seed: opts.seed,
                inlier_threshold_m: level.band_m,
                ..GroundOptions::default()
            },
        )
        .map(|fitted| {
            let transform = ground::levelling(&fitted.plane, &target);
            GroundLevelling { fitted, target, transform }
        }),
        _ => None,
    }
}

/// Preprocess: the nominal axis change, the ground levelling, then the pair protocol's cloud
/// and image steps.
pub(super) fn preprocess(
    model: &Model,
    settings: &InferenceSettings,
    opts: &super::RegisterOptions,
    input: &FrameInput,
) -> Result<Preprocessed> {
    let pair_opts = &model.contract().pair;
    let mut nominal_from_lidar = opts.lidar_axes.nominal_from_lidar();
    check_cloud(input)?;
    let mut nominal = PointCloud {
        xyz: input.cloud.xyz.iter().map(|p| to_f32(&(nominal_from_lidar * to_f64(p)))).collect(),
        intensity: input.cloud.intensity.clone(),
    };
    let ground = level_ground(model, settings, opts, &nominal);
    if let Some(g) = &ground {
        for p in &mut nominal.xyz {
            *p = to_f32(&(g.transform * to_f64(p)));
        }
        nominal_from_lidar = g.transform * nominal_from_lidar;
    }
    let sensor = to_f32(&Point3::from(nominal_from_lidar.translation.vector));
    let mut rng = Rng::from_parts(&[&opts.seed.to_le_bytes(), b"register", b"points"]);
    let cloud = pairs::prepare_cloud(&nominal, sensor, pair_opts, &mut rng, input.cloud_path)?;
    let image = pairs::prepare_image(
        input.image,
        input.intrinsics,
        pair_opts,
        CropPlacement::Centred,
        input.image_path,
    )?;
    Ok(Preprocessed { cloud, image, nominal_from_lidar, ground })
}

/// Takes a registration of the preprocessed points back to the LiDAR's frame.
pub(super) fn to_lidar_frame(reg: &mut Registration, pre: &Preprocessed) {
    let nominal_from_lidar = pre.nominal_from_lidar;
    let lidar_from_nominal = nominal_from_lidar.inverse();
    reg.cam_from_nominal = reg.cam_from_lidar;
    reg.cam_from_lidar = reg.cam_from_nominal * nominal_from_lidar;
    reg.nominal_from_lidar = nominal_from_lidar;
    reg.ground = pre.ground;
    for c in &mut reg.correspondences {
        c.point = to_f32(&(lidar_from_nominal * to_f64(&c.point)));
    }
}

/// Refuses a prepared pair of another grid than the model's, or of mismatched lengths.
pub(super) fn check_prepared(model: &Model, input: &PreparedInput) -> Result<()> {
    let (gw, gh) = model.contract().grid_size();
    let k = input.grid_intrinsics;
    if (k.width(), k.height()) != (gw, gh) {
        return Err(Error::InvalidInput {
            what: format!(
                "the model's feature grid is {gw}x{gh} cells, the grid intrinsics are for {}x{}",
                k.width(),
                k.height()
            ),
        });
    }
    let (points, intensity, normals) = (input.points, input.intensity, input.normals);
    if points.is_empty() || intensity.len() != points.len() || normals.len() != points.len() {
        return Err(Error::InvalidInput {
            what: format!(
                "{} points, {} intensities and {} normals: expected as many of each, at least one",
                points.len(),
                intensity.len(),
                normals.len()
            ),
        });
    }
    Ok(())
}

/// Network: the model on the pair and its plan (dropped once the network has run).
pub(super) fn network(
    model: &Model,
    input: &PreparedInput,
    plan: GeometryPlan,
) -> Result<NetworkOutput> {
    let features = pairs::point_features(input.points, input.intensity, input.normals);
    let out = model.run(input.image, &features, &plan)?;
    drop(plan);
    Ok(out)
}

/// Refuses network outputs of other sizes than the grid's and the points'.
pub(super) fn check_network_output(
    out: &NetworkOutput,
    points: &[[f32; 3]],
    grid_intrinsics: &Intrinsics,
) -> Result<()> {
    let cells = (grid_intrinsics.width() * grid_intrinsics.height()) as usize;
    let (n, d) = (points.len(), out.descriptor_dim);
    if d == 0
        || out.pixel_scores.len() != cells
        || out.pixel_descriptors.len() != cells * d
        || out.point_scores.len() != n
        || out.point_descriptors.len() != n * d
    {
        return Err(Error::InvalidInput {
            what: format!(
                "network outputs of {} cells and {} points ({}-d descriptors) for a grid of {cells} cells and {n} points",
                out.pixel_scores.len(),
                out.point_scores.len(),
                d
            ),
        });
    }
    Ok(())
}

/// What match found: the matches and how many pixels and points passed the selection.
pub(super) struct Matched {
    pub matches: Matches,
    pub num_pixels_kept: usize,
    pub num_points_kept: usize,
}

/// Match: the selection of pixels and points, then each kept pixel's point.
pub(super) fn matching(
    out: &NetworkOutput,
    points: &[[f32; 3]],
    grid_width: usize,
    m_opts: &MatchOptions,
) -> Result<Matched> {
    let kept = |scores: &[f32], cap: usize| {
        matcher::select(scores, m_opts.score_threshold, cap, m_opts.selection).len()
    };
    let num_pixels_kept = kept(&out.pixel_scores, m_opts.max_pixels);
    let num_points_kept = kept(&out.point_scores, m_opts.max_points);
    let matches = matcher::match_pixels_to_points(
        &out.pixel_descriptors,
        &out.pixel_scores,
        grid_width,
        &out.point_descriptors,
        &out.point_scores,
        points,
        out.descriptor_dim,
        m_opts,
    )?;
    Ok(Matched { matches, num_pixels_kept, num_points_kept })
}

/// The fewest matches (and inliers) PnP-RANSAC takes.
fn needed(pnp_opts: &PnpRansacOptions) -> usize {
    pnp_opts.min_num_inliers.max(4)
}

/// Why there is no pose when there are fewer matches than PnP needs.
pub(super) fn too_few_matches(
    matched: &Matched,
    out: &NetworkOutput,
    pnp_opts: &PnpRansacOptions,
    m_opts: &MatchOptions,
) -> Option<NoPoseReason> {
    let needed = needed(pnp_opts);
    (matched.matches.len() < needed).then(|| NoPoseReason::TooFewMatches {
        matches: matched.matches.len(),
        needed,
        cells_kept: matched.num_pixels_kept,
        cells: out.pixel_scores.len(),
        points_kept: matched.num_points_kept,
        points: out.point_scores.len(),
        score_threshold: m_opts.score_threshold,
    })
}

/// PnP: RANSAC on the matches, on the feature grid.
pub(super) fn pnp(
    matches: &Matches,
    grid_intrinsics: &Intrinsics,
    pnp_opts: &PnpRansacOptions,
) -> Result<(PnpProblem, PnpOutcome)> {
    let pixels: Vec<Point2<f64>> =
        matches.pixel_xy.iter().map(|p| Point2::new(p[0] as f64, p[1] as f64)).collect();
    let world: Vec<Point3<f64>> = matches.points.iter().map(to_f64).collect();
    let problem = PnpProblem::new(*grid_intrinsics, pixels, world)?;
    let outcome = pose::estimate_pose(&problem, pnp_opts)?;
    Ok((problem, outcome))
}

/// Why there is no pose when RANSAC found none.
pub(super) fn no_consensus(
    matched: &Matched,
    pnp_opts: &PnpRansacOptions,
    searched: &PnpOutcome,
) -> NoPoseReason {
    NoPoseReason::NoConsensus {
        needed: needed(pnp_opts),
        matches: matched.matches.len(),
        iterations: searched.ransac.iterations,
    }
}

/// Refine: robust Levenberg-Marquardt on the inliers (a Cauchy loss at the inlier threshold),
/// with the covariance; the inliers re-selected at the refined pose.
pub(super) fn refine(
    problem: &PnpProblem,
    found: &PoseEstimate,
    pnp_opts: &PnpRansacOptions,
) -> PoseEstimate {
    let thr = pnp_opts.max_reproj_error_px;
    pose::refine_found_pose(problem, found, &RefineOptions::cauchy(thr), thr)
}

/// The registration the stages' results make (in the frame of the points they were given).
pub(super) fn registration(
    out: NetworkOutput,
    matched: Matched,
    found: PoseEstimate,
    grid_intrinsics: &Intrinsics,
    times: StageTimes,
) -> Registration {
    let PoseEstimate { cam_from_world, inliers, covariance, .. } = found;
    let num_inliers = inliers.iter().filter(|&&b| b).count();
    let m = &matched.matches;
    let correspondences = (0..m.len())
        .map(|i| Correspondence {
            grid_pixel: m.pixel_xy[i],
            point: m.points[i],
            point_index: m.point_index[i],
            similarity: m.similarity[i],
        })
        .collect();
    Registration {
        cam_from_lidar: cam_from_world,
        cam_from_nominal: cam_from_world,
        nominal_from_lidar: Rigid3::identity(),
        ground: None,
        correspondences,
        inliers,
        num_inliers,
        pixel_scores: out.pixel_scores,
        point_scores: out.point_scores,
        num_pixels_kept: matched.num_pixels_kept,
        num_points_kept: matched.num_points_kept,
        covariance,
        grid_intrinsics: *grid_intrinsics,
        times,
    }
}
