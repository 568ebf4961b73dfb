//! The registration: one image and one LiDAR scan in, `cam_from_lidar` out.
//!
//! **Contract.** Given an image, its intrinsics, a cloud in the LiDAR frame and a [`Model`],
//! [`register`] returns a [`RegisterOutcome`]: the [`Registration`] when it finds a pose (the
//! estimated `cam_from_lidar`, `p_cam = cam_from_lidar * p_lidar`, with its correspondences,
//! inliers, overlap scores and the covariance when refined), or, when too few matches or inliers
//! remain, why not ([`NoPoseReason`]); the time of each stage in either case
//! ([`RegisterOutcome::times`]). Finding no pose is an outcome, not an error: the
//! [`Error`](crate::Error) of the `Result` around it is a failure of the input (a non-finite
//! point, mismatched lengths), the model or ONNX Runtime.
//! Every choice after the network, and the ground levelling, is the [`InferenceSettings`] of
//! [`RegisterOptions::inference`]: by default the model's own
//! ([`crate::network::ModelContract::inference`], the settings it was validated with).
//!
//! The stages, in order, each a function of `stages` and named as [`StageTimes`] names its
//! time:
//! - **preprocess**: the nominal axis change `nominal_from_lidar` ([`LidarAxes`]; default
//!   KITTI's x forward / y left / z up to the camera's x right / y down / z forward) and, when
//!   the settings ask for it and the model records its training ground plane, the ground
//!   levelling ([`crate::ground`]: the fitted ground moved onto that plane), so that the unknown
//!   `cam_from_nominal` is in the family the network was trained on (yaw about the camera's y
//!   axis plus a translation); then the pair protocol's own steps ([`crate::pairs::prepare_cloud`],
//!   [`crate::pairs::prepare_image`], centred crop) with the model's [`crate::pairs::PairOptions`],
//!   the point draw seeded by [`RegisterOptions::seed`];
//! - **plan**: [`plan::build_plan`] with the model's plan options;
//! - **network**: [`Model::run`];
//! - **match**: [`crate::matcher::match_pixels_to_points`] with the settings' matcher (kind,
//!   temperature, threshold, caps, minimum kept);
//! - **pnp**: [`crate::pose::estimate_pose`] with the settings' solver, iterations, inlier
//!   threshold and local optimisation ([`crate::settings::PnpSettings::ransac_options`]) on the
//!   feature grid;
//! - **refine** (when the settings' `pnp.refine` is on): robust Levenberg-Marquardt on the
//!   inliers ([`crate::pose::refine_found_pose`]), with the 6x6 covariance; inliers re-selected
//!   at the refined pose.
//!
//! `cam_from_lidar = cam_from_nominal * nominal_from_lidar`. [`Registrar::register_prepared`]
//! starts at plan with an already prepared pair (the benchmark's seeded pairs, whose points
//! are in the perturbed camera frame) and returns the pose of the points' own frame;
//! [`register_network_output`] starts at match. Deterministic: the same inputs, model and
//! options give the same pose.

mod stages;

use std::path::Path;
use std::time::Instant;

use image::RgbImage;
use nalgebra::{Matrix3, Matrix6};

use crate::cloud::PointCloud;
use crate::error::Result;
use crate::geometry::{Intrinsics, Rigid3};
use crate::ground::{GroundFit, GroundPlane};
use crate::io::Frame;
use crate::network::{Model, NetworkOutput};
use crate::pairs::Pair;
use crate::plan;
use crate::pose::PnpRansacOptions;
pub use crate::settings::InferenceSettings;
use crate::support;
pub use crate::times::StageTimes;

/// The LiDAR's axes, which fix the nominal rotation into the camera frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum LidarAxes {
    /// x forward, y left, z up (KITTI's Velodyne; most driving datasets).
    #[default]
    ForwardLeftUp,
    /// x right, y forward, z up (nuScenes' LiDAR).
    RightForwardUp,
    /// Already camera-like: x right, y down, z forward (the identity).
    Camera,
    /// Any other convention: the nominal `camera_from_lidar` to apply first.
    Custom(Rigid3),
}

impl LidarAxes {
    /// The nominal transform into camera axes (`nominal_from_lidar`).
    pub fn nominal_from_lidar(&self) -> Rigid3 {
        // Rows: the camera's x (right), y (down), z (forward) in LiDAR coordinates.
        // Exact axis permutations: taken as they are (an iterative projection onto SO(3) from
        // the identity can stall on a 90 degree rotation).
        let rot = |m: Matrix3<f64>| {
            Rigid3::from_parts(
                nalgebra::Translation3::identity(),
                nalgebra::UnitQuaternion::from_rotation_matrix(
                    &nalgebra::Rotation3::from_matrix_unchecked(m),
                ),
            )
        };
        match self {
            LidarAxes::ForwardLeftUp => {
                rot(Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0))
            }
            LidarAxes::RightForwardUp => {
                rot(Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0))
            }
            LidarAxes::Camera => Rigid3::identity(),
            LidarAxes::Custom(t) => *t,
        }
    }
}

/// Options of the pipeline: the rig's and the run's; the inference settings come from the
/// model unless given.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RegisterOptions {
    /// The LiDAR's axis convention (default x forward, y left, z up).
    pub lidar_axes: LidarAxes,
    /// Seed of the point draw, the ground fit and RANSAC.
    pub seed: u64,
    /// The inference settings (matcher, PnP, ground levelling); `None`: the model's own
    /// ([`crate::network::ModelContract::inference`]). [`crate::settings::Preset`] and
    /// [`crate::settings::SettingsOverrides`] derive others from those.
    pub inference: Option<InferenceSettings>,
    /// The plane to level the ground onto instead of the model's `vp2p.ground_plane`: where the
    /// training camera of a rig like the user's saw the ground, for a model trained on several
    /// rigs (the shipped model records KITTI's; synthetic frames level onto the synthetic
    /// rig's, `vp2p_synth::rig_ground_plane`). Used only when the settings level the ground.
    pub ground_target: Option<GroundPlane>,
    /// Replaces the PnP-RANSAC options that the settings' PnP section gives, for experiments
    /// with options the settings do not name (the settings' `pnp.refine` still decides refine).
    pub pnp: Option<PnpRansacOptions>,
}

/// One 2D-3D correspondence.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Correspondence {
    /// Centre of the matched cell on the feature grid (`col + 0.5`, `row + 0.5`), in the
    /// grid's pixels ([`Registration::grid_intrinsics`]).
    pub grid_pixel: [f32; 2],
    /// The matched point, in the frame of the input cloud (LiDAR for [`register`]).
    pub point: [f32; 3],
    /// Its index among the network's points.
    pub point_index: u32,
    /// Cosine similarity of the descriptors.
    pub similarity: f32,
}

/// What the pipeline found.
#[derive(Clone, Debug, PartialEq)]
pub struct Registration {
    /// The estimate: `p_cam = cam_from_lidar * p_lidar` (for [`Registrar::register_prepared`],
    /// "lidar" is the frame of the points it was given).
    pub cam_from_lidar: Rigid3,
    /// The part the network and PnP estimated, after the nominal axis change.
    pub cam_from_nominal: Rigid3,
    /// The axis change applied first: the nominal one, followed by the ground levelling when
    /// there was one (`cam_from_lidar = cam_from_nominal * nominal_from_lidar`).
    pub nominal_from_lidar: Rigid3,
    /// The ground levelling, when it ran and found a ground.
    pub ground: Option<GroundLevelling>,
    pub correspondences: Vec<Correspondence>,
    /// Per correspondence: reprojection error within the RANSAC threshold at the final pose.
    pub inliers: Vec<bool>,
    pub num_inliers: usize,
    /// The network's overlap scores: one per feature-grid cell (row-major), one per point.
    pub pixel_scores: Vec<f32>,
    pub point_scores: Vec<f32>,
    /// Pixels and points that passed the threshold and caps.
    pub num_pixels_kept: usize,
    pub num_points_kept: usize,
    /// 6x6 covariance of the refined pose (order: rotation [rad], translation [m], left
    /// tangent of `cam_from_nominal`), when refined and well conditioned.
    pub covariance: Option<Matrix6<f64>>,
    /// Intrinsics of the feature grid the correspondences live on.
    pub grid_intrinsics: Intrinsics,
    pub times: StageTimes,
}

impl Registration {
    /// The share of the correspondences that are inliers ([`crate::support`]).
    pub fn support(&self) -> f64 {
        support::support_share(self.num_inliers, self.correspondences.len())
    }

    /// Fewer than [`support::LOW_SUPPORT_SHARE`] of the matches agree with the pose: the scene
    /// is likely unlike the model's training data, and the pose likely wrong
    /// ([`crate::support`]).
    pub fn low_support(&self) -> bool {
        support::is_low_support(self.num_inliers, self.correspondences.len())
    }
}

/// What a registration call found: the [`Registration`] when there was a pose, and otherwise
/// why there was none ([`NoPoseReason`]); the stage times in either case ([`Self::times`]).
///
/// Finding no pose is an outcome of inputs that were fine (too few matches, or no RANSAC
/// consensus), not an error: [`Error`](crate::Error) is kept for failures of the input, the
/// model or the environment.
#[derive(Clone, Debug, PartialEq)]
#[must_use]
// One outcome a frame: its size is nothing beside the registration's cost, and a box would
// only make every match on it longer.
#[allow(clippy::large_enum_variant)]
pub enum RegisterOutcome {
    /// A pose was found; the registration holds its stage times.
    Registered(Registration),
    /// No pose was found: why, and the times of the stages that ran (the others 0) and the total.
    NoPose { reason: NoPoseReason, times: StageTimes },
}

impl RegisterOutcome {
    /// The stage times, whether or not a pose was found.
    pub fn times(&self) -> &StageTimes {
        match self {
            RegisterOutcome::Registered(reg) => &reg.times,
            RegisterOutcome::NoPose { times, .. } => times,
        }
    }

    fn times_mut(&mut self) -> &mut StageTimes {
        match self {
            RegisterOutcome::Registered(reg) => &mut reg.times,
            RegisterOutcome::NoPose { times, .. } => times,
        }
    }

    /// The registration, when a pose was found.
    pub fn registration(&self) -> Option<&Registration> {
        match self {
            RegisterOutcome::Registered(reg) => Some(reg),
            RegisterOutcome::NoPose { .. } => None,
        }
    }

    /// The registration, when a pose was found.
    pub fn into_registration(self) -> Option<Registration> {
        match self {
            RegisterOutcome::Registered(reg) => Some(reg),
            RegisterOutcome::NoPose { .. } => None,
        }
    }

    /// Why no pose was found, when none was.
    pub fn no_pose(&self) -> Option<&NoPoseReason> {
        match self {
            RegisterOutcome::Registered(_) => None,
            RegisterOutcome::NoPose { reason, .. } => Some(reason),
        }
    }

    /// The registration, or why there is none (the stage times are dropped with the latter).
    pub fn into_result(self) -> std::result::Result<Registration, NoPoseReason> {
        match self {
            RegisterOutcome::Registered(reg) => Ok(reg),
            RegisterOutcome::NoPose { reason, .. } => Err(reason),
        }
    }
}

/// Why the pipeline found no pose. It implements [`std::error::Error`] for a caller that treats
/// it as one (the command line exits 3 with it); the library returns it in a
/// [`RegisterOutcome`].
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum NoPoseReason {
    /// Fewer matches than PnP-RANSAC needs (`needed`): few cells or points scored above the
    /// threshold.
    TooFewMatches {
        matches: usize,
        needed: usize,
        /// Feature-grid cells kept (of `cells`) and points kept (of `points`).
        cells_kept: usize,
        cells: usize,
        points_kept: usize,
        points: usize,
        score_threshold: f32,
    },
    /// RANSAC found no pose with `needed` inliers among the matches.
    NoConsensus { needed: usize, matches: usize, iterations: usize },
}

impl std::fmt::Display for NoPoseReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NoPoseReason::TooFewMatches { matches, needed, cells_kept, cells, points_kept, points, score_threshold } => write!(
                f,
                "{matches} matches, at least {needed} needed ({cells_kept} of {cells} cells and {points_kept} of {points} points scored above {score_threshold})"
            ),
            NoPoseReason::NoConsensus { needed, matches, iterations } => {
                write!(f, "RANSAC found no pose with {needed} inliers among {matches} matches ({iterations} iterations)")
            }
        }
    }
}

impl std::error::Error for NoPoseReason {}

/// What the ground levelling of preprocess did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundLevelling {
    /// The ground fitted in the cloud after the nominal axis change.
    pub fitted: GroundFit,
    /// The model's training ground plane, where the fitted one was moved.
    pub target: GroundPlane,
    /// The levelling (`levelled_from_nominal`).
    pub transform: Rigid3,
}

impl GroundLevelling {
    /// The tilt it removed, degrees.
    pub fn tilt_deg(&self) -> f64 {
        self.fitted.plane.normal().angle(&self.target.normal()).to_degrees()
    }
    /// The height change, metres.
    pub fn height_change_m(&self) -> f64 {
        self.target.offset_m - self.fitted.plane.offset_m
    }
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// A model and the options to register with it.
#[derive(Debug)]
pub struct Registrar {
    model: Model,
    opts: RegisterOptions,
}

/// One registration's input: an image with its intrinsics and a cloud in the LiDAR frame, and
/// the names of their files for errors.
#[derive(Clone, Copy, Debug)]
pub struct FrameInput<'a> {
    pub image: &'a RgbImage,
    pub intrinsics: &'a Intrinsics,
    pub cloud: &'a PointCloud,
    pub image_path: &'a Path,
    pub cloud_path: &'a Path,
}

impl<'a> FrameInput<'a> {
    /// An input with no files behind it (errors name `<image>` and `<cloud>`).
    pub fn new(image: &'a RgbImage, intrinsics: &'a Intrinsics, cloud: &'a PointCloud) -> Self {
        Self {
            image,
            intrinsics,
            cloud,
            image_path: Path::new("<image>"),
            cloud_path: Path::new("<cloud>"),
        }
    }

    /// A loaded frame's image, intrinsics and cloud, named by its files.
    pub fn of_frame(frame: &'a Frame) -> Self {
        Self {
            image: &frame.image,
            intrinsics: &frame.intrinsics,
            cloud: &frame.cloud,
            image_path: &frame.image_path,
            cloud_path: &frame.cloud_path,
        }
    }
}

/// A prepared pair, the input of the stages after preprocess: the cropped image (the model's
/// crop size), the feature grid's intrinsics, and the points with their intensities and
/// normals.
#[derive(Clone, Copy, Debug)]
pub struct PreparedInput<'a> {
    pub image: &'a RgbImage,
    pub grid_intrinsics: &'a Intrinsics,
    pub points: &'a [[f32; 3]],
    pub intensity: &'a [f32],
    pub normals: &'a [[f32; 3]],
}

impl Registrar {
    pub fn new(model: Model, opts: RegisterOptions) -> Self {
        Self { model, opts }
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The same model with other options.
    pub fn with_options(self, opts: RegisterOptions) -> Self {
        Self { model: self.model, opts }
    }

    pub fn options(&self) -> &RegisterOptions {
        &self.opts
    }

    /// The inference settings it registers with: the options' or the model's.
    pub fn settings(&self) -> &InferenceSettings {
        settings_of(&self.model, &self.opts)
    }

    /// Registers an image to a cloud in the LiDAR frame (module header).
    pub fn register(
        &self,
        image: &RgbImage,
        intrinsics: &Intrinsics,
        cloud: &PointCloud,
    ) -> Result<RegisterOutcome> {
        register_input(&self.model, &self.opts, &FrameInput::new(image, intrinsics, cloud))
    }

    /// Registers a loaded frame (its ground truth, if any, is not used); errors name its files.
    pub fn register_frame(&self, frame: &Frame) -> Result<RegisterOutcome> {
        register_input(&self.model, &self.opts, &FrameInput::of_frame(frame))
    }

    /// Registers an input whose errors name its files (module header).
    pub fn register_input(&self, input: &FrameInput) -> Result<RegisterOutcome> {
        register_input(&self.model, &self.opts, input)
    }

    /// The stages after preprocess on a prepared pair whose points are in any frame the network
    /// was trained on (the perturbed camera frame of [`crate::pairs::make_pair`]). The result's
    /// `cam_from_lidar` is `cam_from_points`; no axis change is applied.
    pub fn register_prepared(
        &self,
        image: &RgbImage,
        grid_intrinsics: &Intrinsics,
        points: &[[f32; 3]],
        intensity: &[f32],
        normals: &[[f32; 3]],
    ) -> Result<RegisterOutcome> {
        let input = PreparedInput { image, grid_intrinsics, points, intensity, normals };
        register_prepared(&self.model, &self.opts, &input)
    }

    /// [`Registrar::register_prepared`] on a [`Pair`]: estimates `pair.cam_from_perturbed`.
    pub fn register_pair(&self, pair: &Pair) -> Result<RegisterOutcome> {
        self.register_prepared(
            &pair.image,
            &pair.grid_intrinsics,
            &pair.points,
            &pair.intensity,
            &pair.normals,
        )
    }
}

/// Registers `image` (with `intrinsics`) to `cloud` (LiDAR frame) with `model` (module header).
pub fn register(
    model: &Model,
    image: &RgbImage,
    intrinsics: &Intrinsics,
    cloud: &PointCloud,
    opts: &RegisterOptions,
) -> Result<RegisterOutcome> {
    register_input(model, opts, &FrameInput::new(image, intrinsics, cloud))
}

/// The inference settings of a registration: the options', or else the model's.
fn settings_of<'a>(model: &'a Model, opts: &'a RegisterOptions) -> &'a InferenceSettings {
    opts.inference.as_ref().unwrap_or(&model.contract().inference)
}

/// The PnP options: the given ones, or those of the settings' PnP section, seeded.
fn pnp_options(settings: &InferenceSettings, opts: &RegisterOptions) -> PnpRansacOptions {
    opts.pnp.clone().unwrap_or_else(|| settings.pnp.ransac_options(opts.seed))
}

/// Runs `stage`, adding its time to `ms`.
fn timed<T>(ms: &mut f64, stage: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let out = stage();
    *ms += ms_since(t);
    out
}

/// The whole registration: preprocess, then the stages on the prepared pair, the pose taken
/// back to the LiDAR's frame.
fn register_input(
    model: &Model,
    opts: &RegisterOptions,
    input: &FrameInput,
) -> Result<RegisterOutcome> {
    let start = Instant::now();
    let pre = stages::preprocess(model, settings_of(model, opts), opts, input)?;
    let preprocess_ms = ms_since(start);
    let mut outcome = register_prepared(model, opts, &pre.input())?;
    if let RegisterOutcome::Registered(reg) = &mut outcome {
        stages::to_lidar_frame(reg, &pre);
    }
    let times = outcome.times_mut();
    times.preprocess_ms = preprocess_ms;
    times.total_ms = ms_since(start);
    Ok(outcome)
}

/// Plan and network on a prepared pair, then the stages after the network.
fn register_prepared(
    model: &Model,
    opts: &RegisterOptions,
    input: &PreparedInput,
) -> Result<RegisterOutcome> {
    let start = Instant::now();
    stages::check_prepared(model, input)?;
    let mut times = StageTimes::default();
    let plan =
        timed(&mut times.plan_ms, || plan::build_plan(input.points, &model.contract().plan))?;
    let out = timed(&mut times.network_ms, || stages::network(model, input, plan))?;
    let settings = settings_of(model, opts);
    let mut outcome =
        register_network_output(out, input.points, input.grid_intrinsics, settings, opts, times)?;
    outcome.times_mut().total_ms = ms_since(start);
    Ok(outcome)
}

/// The stages after the network on its outputs for `points` (the cloud the network saw, on the
/// feature grid of `grid_intrinsics`) with `settings` (a model's own in [`Registrar`]): match,
/// PnP-RANSAC (seeded by `opts.seed`, or `opts.pnp` when given), then refine when the settings
/// ask for it. `times` holds the stages before, to which these add theirs (not the total). The
/// trainer's validation runs this on PyTorch's outputs at the settings its export records, so
/// that a checkpoint is chosen by the very pipeline it is used with.
pub fn register_network_output(
    out: NetworkOutput,
    points: &[[f32; 3]],
    grid_intrinsics: &Intrinsics,
    settings: &InferenceSettings,
    opts: &RegisterOptions,
    mut times: StageTimes,
) -> Result<RegisterOutcome> {
    stages::check_network_output(&out, points, grid_intrinsics)?;
    let grid_width = grid_intrinsics.width() as usize;
    let matched = timed(&mut times.match_ms, || {
        stages::matching(&out, points, grid_width, &settings.matcher)
    })?;
    let pnp_opts = pnp_options(settings, opts);
    if let Some(reason) = stages::too_few_matches(&matched, &out, &pnp_opts, &settings.matcher) {
        return Ok(RegisterOutcome::NoPose { reason, times });
    }
    let (problem, searched) =
        timed(&mut times.pnp_ms, || stages::pnp(&matched.matches, grid_intrinsics, &pnp_opts))?;
    let Some(found) = searched.pose else {
        let reason = stages::no_consensus(&matched, &pnp_opts, &searched);
        return Ok(RegisterOutcome::NoPose { reason, times });
    };
    let found = match settings.pnp.refine {
        true => timed(&mut times.refine_ms, || stages::refine(&problem, &found, &pnp_opts)),
        false => found,
    };
    Ok(RegisterOutcome::Registered(stages::registration(
        out,
        matched,
        found,
        grid_intrinsics,
        times,
    )))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn nominal_axes_map_forward_to_the_optical_axis() {
        let fwd = LidarAxes::ForwardLeftUp.nominal_from_lidar();
        assert!((fwd * Point3::new(1.0, 0.0, 0.0) - Point3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((fwd * Point3::new(0.0, 1.0, 0.0) - Point3::new(-1.0, 0.0, 0.0)).norm() < 1e-12); // left -> -x
        assert!((fwd * Point3::new(0.0, 0.0, 1.0) - Point3::new(0.0, -1.0, 0.0)).norm() < 1e-12); // up -> -y
        let nus = LidarAxes::RightForwardUp.nominal_from_lidar();
        assert!((nus * Point3::new(0.0, 1.0, 0.0) - Point3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((nus * Point3::new(1.0, 0.0, 0.0) - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(LidarAxes::Camera.nominal_from_lidar(), Rigid3::identity());
    }

    #[test]
    fn a_missing_pose_is_an_outcome_with_its_reason_and_times() {
        let times = StageTimes {
            plan_ms: 1.0,
            network_ms: 2.0,
            match_ms: 0.5,
            pnp_ms: 0.25,
            total_ms: 4.0,
            ..Default::default()
        };
        let reason = NoPoseReason::NoConsensus { needed: 6, matches: 256, iterations: 10_000 };
        let outcome = RegisterOutcome::NoPose { reason: reason.clone(), times };
        assert_eq!(
            (outcome.times(), outcome.registration(), outcome.no_pose()),
            (&times, None, Some(&reason))
        );
        assert_eq!(outcome.clone().into_result(), Err(reason.clone()));
        assert_eq!(outcome.into_registration(), None);
        assert_eq!(
            reason.to_string(),
            "RANSAC found no pose with 6 inliers among 256 matches (10000 iterations)"
        );
        let few = NoPoseReason::TooFewMatches {
            matches: 3,
            needed: 6,
            cells_kept: 2,
            cells: 5120,
            points_kept: 3,
            points: 8192,
            score_threshold: 0.95,
        };
        assert_eq!(
            few.to_string(),
            "3 matches, at least 6 needed (2 of 5120 cells and 3 of 8192 points scored above 0.95)"
        );
    }
}
