//! The published KITTI pair protocol (DeepI2P, CorrI2P, VP2P-Match), seeded.
//!
//! From a [`Frame`] (image, cloud in the LiDAR frame, intrinsics, ground-truth
//! `cam_from_lidar`) to a [`Pair`]:
//! 1. points into the colour camera's frame, `p_cam = cam_from_lidar * p_lidar` (the whole
//!    360° scan is kept);
//! 2. voxel downsampling ([`voxel_downsample`], 0.1 m);
//! 3. normals ([`normals`], radius 0.6 m, at most 30 neighbours, oriented to the sensor);
//! 4. exactly `num_points` points (40,960), drawn without repeats when there are enough, with
//!    repeats otherwise, in shuffled order;
//! 5. the image resized by 0.5 (bilinear) and cropped to 160x512, centred for evaluation and at
//!    a random offset for training (which also gets colour jitter); the intrinsics follow, and
//!    those of the 1/4 feature grid (40x128) are K/4;
//! 6. ground-truth overlap, before the perturbation: a point is in when it projects into the
//!    grid with z > 0, a cell is in when at least one point lands on it;
//! 7. the mis-registration: rotation about the camera y axis, angle uniform in +-2 pi,
//!    translation x and z uniform in +-10 m (y = 0), applied to points and normals. The pose to
//!    recover is its inverse, [`Pair::cam_from_perturbed`].
//!
//! Steps 2-4 ([`prepare_cloud`]) and 5 ([`prepare_image`]) are public: registration
//! ([`crate::register`]) runs the very same code on a user's frame.
//!
//! Every random draw comes from [`crate::rng::Rng`] seeded by (seed, sequence, frame, camera)
//! and a stream name per step, so a pair is the same in every run and every tool, and changing
//! one option (say the point count) leaves the other draws alone.

pub mod augment;
pub mod image_ops;
pub mod normals;
pub mod voxel_downsample;

use std::path::Path;

use image::RgbImage;
use nalgebra::{Point3, Vector3};

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::geometry::{yaw_about_y, Intrinsics, Rigid3};
use crate::io::Frame;
use crate::rng::Rng;

pub use augment::Augmentation;
pub use image_ops::ColorJitter;

/// Evaluation (centred crop, no jitter) or training (random crop, colour jitter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PairMode {
    Eval,
    Train,
}

/// Options of the protocol; the defaults are the published KITTI values.
#[derive(Clone, Debug, PartialEq)]
pub struct PairOptions {
    /// Voxel size of the downsampling (0.1 m).
    pub voxel_size_m: f32,
    /// Normal estimation: neighbourhood radius (0.6 m) and neighbour cap (30).
    pub normal_radius_m: f32,
    pub normal_max_neighbors: usize,
    /// Points per pair (40,960).
    pub num_points: usize,
    /// Image resize factor (0.5) and crop size (160 x 512; nuScenes uses 160 x 320).
    pub resize_scale: f64,
    /// When positive, the focal length (pixels of the resized image) of the training camera,
    /// which the image of a camera of another focal length is scaled to in place of
    /// `resize_scale`, so that the network sees objects at the sizes it was trained on
    /// ([`PairOptions::image_scale`]). 0 (the default): every image is scaled by
    /// `resize_scale`.
    pub focal_px: f64,
    pub crop_height: u32,
    pub crop_width: u32,
    /// Stride of the feature grid (4: 40 x 128 cells).
    pub grid_stride: u32,
    /// Mis-registration: yaw uniform in +-`max_yaw_rad` (2 pi), x and z in +-`max_translation_m` (10 m).
    pub max_yaw_rad: f64,
    pub max_translation_m: f64,
    /// Colour jitter in training: factors in 1 +- `jitter_spread` (0.2), hue +- `jitter_hue` (0.1).
    pub jitter_spread: f32,
    pub jitter_hue: f32,
    /// Training only (0, 0: the published protocol): before the mis-registration, the points are
    /// tilted about the camera's x and z axes, each angle uniform in +-`train_tilt_rad`, and
    /// shifted along y by up to +-`train_height_m`. A user's cloud arrives through a nominal axis
    /// change that is off the true extrinsic by about a degree and a few decimetres; a network
    /// trained on exactly level clouds does not tolerate that. The ground truth includes the tilt,
    /// so the pose is no longer yaw + shift only (4-DoF PnP losses do not fit it).
    pub train_tilt_rad: f64,
    pub train_height_m: f64,
    /// Training only: photometric and LiDAR augmentation ([`augment`]; none by default).
    pub augment: Augmentation,
}

impl Default for PairOptions {
    fn default() -> Self {
        Self {
            voxel_size_m: 0.1,
            normal_radius_m: 0.6,
            normal_max_neighbors: 30,
            num_points: 40_960,
            resize_scale: 0.5,
            focal_px: 0.0,
            crop_height: 160,
            crop_width: 512,
            grid_stride: 4,
            max_yaw_rad: 2.0 * std::f64::consts::PI,
            max_translation_m: 10.0,
            jitter_spread: 0.2,
            jitter_hue: 0.1,
            train_tilt_rad: 0.0,
            train_height_m: 0.0,
            augment: Augmentation::default(),
        }
    }
}

/// How far (relative) a camera's focal length after `resize_scale` may lie from
/// [`PairOptions::focal_px`] and still be resized by `resize_scale`: KITTI's cameras, whose
/// days differ by 2 %, keep the published protocol's factor; another rig's camera (the
/// shipped model's training camera has 361 px after halving; a 1920 x 1200 camera with
/// fx = 2117 px, 1058 px) is scaled to the training focal length.
pub const FOCAL_TOLERANCE: f64 = 0.15;

impl PairOptions {
    /// The factor an image of `intrinsics` is resized by: `resize_scale`, or with `focal_px`
    /// for a camera whose focal length after `resize_scale` differs from `focal_px` by more
    /// than [`FOCAL_TOLERANCE`], the factor that takes its `fx` to `focal_px`, raised where the
    /// image would then be smaller than the crop (a narrow camera's image still fills the
    /// crop, its objects larger than the training camera's by the factor of the raise).
    pub fn image_scale(&self, intrinsics: &Intrinsics) -> f64 {
        let to_focal = self.focal_px / intrinsics.fx();
        if !(self.focal_px > 0.0) || (self.resize_scale / to_focal - 1.0).abs() <= FOCAL_TOLERANCE {
            return self.resize_scale;
        }
        // The smallest factor whose resized image holds the crop (rounding included).
        let fits = ((self.crop_width as f64 + 0.5) / intrinsics.width() as f64)
            .max((self.crop_height as f64 + 0.5) / intrinsics.height() as f64);
        to_focal.max(fits)
    }

    /// Whether `self` and `other` make the same evaluation pairs: every option but the
    /// training-only ones (tilt, height, augmentation) equal.
    pub fn same_eval_pairs(&self, other: &PairOptions) -> bool {
        let eval = |o: &PairOptions| PairOptions {
            train_tilt_rad: 0.0,
            train_height_m: 0.0,
            augment: Augmentation::default(),
            ..o.clone()
        };
        eval(self) == eval(other)
    }
}

/// Identifies a pair: its draws are seeded from these.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PairKey<'a> {
    pub seed: u64,
    pub sequence: &'a str,
    pub frame: &'a str,
    pub camera: &'a str,
}

impl PairKey<'_> {
    /// The generator of one named step of this pair.
    pub fn rng(&self, stream: &str) -> Rng {
        Rng::from_parts(&[
            &self.seed.to_le_bytes(),
            self.sequence.as_bytes(),
            self.frame.as_bytes(),
            self.camera.as_bytes(),
            stream.as_bytes(),
        ])
    }
}

/// An image-cloud pair ready for the network.
#[derive(Clone, Debug)]
pub struct Pair {
    /// The cropped image, `crop_width x crop_height`.
    pub image: RgbImage,
    /// Intrinsics of the cropped image.
    pub intrinsics: Intrinsics,
    /// Intrinsics of the feature grid (K/4, last row kept; 128 x 40 cells).
    pub grid_intrinsics: Intrinsics,
    /// Top-left corner of the crop in the resized image.
    pub crop_offset: (u32, u32),
    /// `num_points` points in the perturbed camera frame (what the network sees).
    pub points: Vec<[f32; 3]>,
    pub intensity: Vec<f32>,
    /// Unit normals, in the perturbed frame.
    pub normals: Vec<[f32; 3]>,
    /// Ground-truth grid cell of each point (`row * grid_width + col`), -1 when outside.
    pub point_cell: Vec<i32>,
    /// Ground-truth overlap of each grid cell (row-major, `grid_height * grid_width`).
    pub cell_in_overlap: Vec<bool>,
    /// The pose to recover: `p_cam = cam_from_perturbed * p_perturbed`.
    pub cam_from_perturbed: Rigid3,
}

impl Pair {
    /// Whether point `i` is in the ground-truth overlap.
    pub fn point_in_overlap(&self, i: usize) -> bool {
        self.point_cell[i] >= 0
    }
    /// Per-point network input, `[N x 7]` row-major: x, y, z, intensity, nx, ny, nz.
    pub fn point_features(&self) -> Vec<f32> {
        point_features(&self.points, &self.intensity, &self.normals)
    }
}

/// The seeded mis-registration `perturbed_from_cam`: yaw about y, translation in x and z.
pub fn draw_perturbation(rng: &mut Rng, max_yaw_rad: f64, max_translation_m: f64) -> Rigid3 {
    let yaw = rng.uniform_in(-max_yaw_rad, max_yaw_rad);
    let tx = rng.uniform_in(-max_translation_m, max_translation_m);
    let tz = rng.uniform_in(-max_translation_m, max_translation_m);
    yaw_about_y(yaw, Vector3::new(tx, 0.0, tz))
}

/// The training tilt of [`PairOptions::train_tilt_rad`]: rotations about x and z, each uniform
/// in +-`max_tilt_rad`, and a shift along y uniform in +-`max_height_m`.
pub fn draw_tilt(rng: &mut Rng, max_tilt_rad: f64, max_height_m: f64) -> Rigid3 {
    let pitch = rng.uniform_in(-max_tilt_rad, max_tilt_rad);
    let roll = rng.uniform_in(-max_tilt_rad, max_tilt_rad);
    let dy = rng.uniform_in(-max_height_m, max_height_m);
    let rotation = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch)
        * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    Rigid3::from_parts(nalgebra::Translation3::new(0.0, dy, 0.0), rotation)
}

/// Indices of exactly `n` of `m` items: without repeats when `m >= n`, otherwise every item once
/// plus `n - m` drawn with repeats; shuffled. None when there are no items (`m = 0`).
pub fn sample_indices(rng: &mut Rng, m: usize, n: usize) -> Vec<usize> {
    if m == 0 {
        return Vec::new();
    }
    let mut idx: Vec<usize> = (0..m).collect();
    if m >= n {
        // Partial Fisher-Yates: the first n of a random permutation.
        for i in 0..n {
            let j = i + rng.below((m - i) as u64) as usize;
            idx.swap(i, j);
        }
        idx.truncate(n);
    } else {
        for _ in m..n {
            idx.push(rng.below(m as u64) as usize);
        }
    }
    rng.shuffle(&mut idx);
    idx
}

/// `num_points` points of a cloud prepared by the protocol's steps 2-4, in the frame the cloud
/// was given in.
#[derive(Clone, Debug, PartialEq)]
pub struct PreparedCloud {
    pub points: Vec<[f32; 3]>,
    pub intensity: Vec<f32>,
    /// Unit normals, oriented towards the sensor.
    pub normals: Vec<[f32; 3]>,
}

impl PreparedCloud {
    /// Per-point network input, `[N x 7]` row-major: x, y, z, intensity, nx, ny, nz.
    pub fn point_features(&self) -> Vec<f32> {
        point_features(&self.points, &self.intensity, &self.normals)
    }
}

/// `[N x 7]` row-major network input: x, y, z, intensity, nx, ny, nz.
pub fn point_features(points: &[[f32; 3]], intensity: &[f32], normals: &[[f32; 3]]) -> Vec<f32> {
    let mut f = Vec::with_capacity(points.len() * 7);
    for ((p, i), n) in points.iter().zip(intensity).zip(normals) {
        f.extend_from_slice(&[p[0], p[1], p[2], *i, n[0], n[1], n[2]]);
    }
    f
}

/// Points with a coordinate beyond this many metres of the frame's origin (or not finite, as a
/// transform of a huge coordinate may make them) are dropped before the voxel downsampling:
/// no LiDAR ranges that far, and the voxel grids (of the downsampling and of the plan, 0.05 m
/// voxels reaching about 52 km) do not.
pub const MAX_POINT_RANGE_M: f32 = 10_000.0;

/// Steps 2-4 on a cloud already in the target frame (the camera frame for the protocol, the
/// nominal camera frame for registration): voxel downsampling, exactly `num_points` points
/// drawn by `rng`, and their normals, oriented towards `sensor` (the LiDAR origin in that
/// frame). Normals are estimated for the drawn points only, their neighbours searched in the
/// whole downsampled cloud (the same normals as estimating all of them, for less work).
/// Points beyond [`MAX_POINT_RANGE_M`] are left out; a cloud with no point left is
/// [`Error::NoPointsLeft`]. `cloud_path` names the cloud in errors.
pub fn prepare_cloud(
    cloud: &PointCloud,
    sensor: [f32; 3],
    opts: &PairOptions,
    rng: &mut Rng,
    cloud_path: &Path,
) -> Result<PreparedCloud> {
    if cloud.is_empty() {
        return Err(Error::EmptyCloud { path: cloud_path.to_path_buf() });
    }
    if opts.num_points == 0 || !(opts.voxel_size_m > 0.0) {
        return Err(Error::InvalidInput {
            what: format!(
                "pair options: num_points {} and voxel size {} must be positive",
                opts.num_points, opts.voxel_size_m
            ),
        });
    }
    let in_range = |p: &[f32; 3]| p.iter().all(|c| c.abs() <= MAX_POINT_RANGE_M);
    let kept;
    let cloud = if cloud.xyz.iter().all(in_range) {
        cloud
    } else {
        let keep: Vec<usize> = (0..cloud.len()).filter(|&i| in_range(&cloud.xyz[i])).collect();
        kept = PointCloud {
            xyz: keep.iter().map(|&i| cloud.xyz[i]).collect(),
            intensity: keep.iter().map(|&i| cloud.intensity[i]).collect(),
        };
        &kept
    };
    let down = voxel_downsample::voxel_downsample(cloud, opts.voxel_size_m);
    if down.is_empty() {
        return Err(Error::NoPointsLeft {
            path: cloud_path.to_path_buf(),
            what: format!("every one of its points lies beyond {MAX_POINT_RANGE_M} m of the origin (or is not finite)"),
        });
    }
    let pick = sample_indices(rng, down.len(), opts.num_points);
    let normals = normals::estimate_normals_at(
        &down.xyz,
        &pick,
        opts.normal_radius_m,
        opts.normal_max_neighbors,
        sensor,
    );
    Ok(PreparedCloud {
        points: pick.iter().map(|&i| down.xyz[i]).collect(),
        intensity: pick.iter().map(|&i| down.intensity[i]).collect(),
        normals,
    })
}

/// Where the crop of step 5 sits in the resized image.
#[derive(Debug)]
pub enum CropPlacement<'a> {
    /// Centred (evaluation, registration).
    Centred,
    /// At a random offset (training).
    Random(&'a mut Rng),
}

/// An image prepared by step 5, with its intrinsics and those of the feature grid.
#[derive(Clone, Debug, PartialEq)]
pub struct PreparedImage {
    /// `crop_width x crop_height`.
    pub image: RgbImage,
    pub intrinsics: Intrinsics,
    /// The feature grid's (K/`grid_stride`, last row kept).
    pub grid_intrinsics: Intrinsics,
    /// Top-left corner of the crop in the resized image.
    pub crop_offset: (u32, u32),
}

/// Step 5: the image resized by [`PairOptions::image_scale`] (bilinear) and cropped to
/// `crop_width x crop_height`; the intrinsics follow, the grid's are K/`grid_stride`. An image
/// too small for the crop is an error naming `image_path`.
pub fn prepare_image(
    image: &RgbImage,
    intrinsics: &Intrinsics,
    opts: &PairOptions,
    crop: CropPlacement,
    image_path: &Path,
) -> Result<PreparedImage> {
    let (iw, ih) = image.dimensions();
    if (iw, ih) != (intrinsics.width(), intrinsics.height()) {
        return Err(Error::layout(
            image_path,
            format!(
                "image is {iw}x{ih} but its intrinsics are for {}x{}",
                intrinsics.width(),
                intrinsics.height()
            ),
        ));
    }
    let scale = opts.image_scale(intrinsics);
    if opts.grid_stride == 0 || !(scale.is_finite() && scale > 0.0) {
        return Err(Error::InvalidInput {
            what: format!(
                "pair options: grid stride {} and resize scale {scale} must be positive",
                opts.grid_stride
            ),
        });
    }
    let (rw, rh) = ((iw as f64 * scale).round() as u32, (ih as f64 * scale).round() as u32);
    if rw < opts.crop_width
        || rh < opts.crop_height
        || opts.crop_width < opts.grid_stride
        || opts.crop_height < opts.grid_stride
    {
        return Err(Error::layout(
            image_path,
            format!(
                "image {iw}x{ih} resized by {scale} is {rw}x{rh}, smaller than the {}x{} crop",
                opts.crop_width, opts.crop_height
            ),
        ));
    }
    let resized = image_ops::resize_bilinear(image, rw, rh);
    let (x0, y0) = match crop {
        CropPlacement::Centred => ((rw - opts.crop_width) / 2, (rh - opts.crop_height) / 2),
        CropPlacement::Random(rng) => {
            let x0 = rng.below((rw - opts.crop_width + 1) as u64) as u32;
            let y0 = rng.below((rh - opts.crop_height + 1) as u64) as u32;
            (x0, y0)
        }
    };
    let image = image_ops::crop(&resized, x0, y0, opts.crop_width, opts.crop_height);
    let intrinsics =
        intrinsics.resized(rw, rh)?.cropped(x0, y0, opts.crop_width, opts.crop_height)?;
    let grid_intrinsics = intrinsics.downsampled(opts.grid_stride)?;
    Ok(PreparedImage { image, intrinsics, grid_intrinsics, crop_offset: (x0, y0) })
}

/// Builds the pair of `frame` for `key` under `opts`.
pub fn make_pair(frame: &Frame, key: &PairKey, opts: &PairOptions, mode: PairMode) -> Result<Pair> {
    let cam_from_lidar = frame.cam_from_lidar.ok_or_else(|| Error::InvalidInput {
        what: format!(
            "frame {} has no ground-truth extrinsic: the pair protocol needs one",
            frame.name
        ),
    })?;
    if frame.cloud.is_empty() {
        return Err(Error::EmptyCloud { path: frame.cloud_path.clone() });
    }

    // Training augmentation of the scan, in the LiDAR frame (none by default).
    let augmented;
    let scan = if mode == PairMode::Train && opts.augment.lidar() {
        augmented = opts.augment.apply_lidar(&frame.cloud, |s| key.rng(s));
        &augmented
    } else {
        &frame.cloud
    };
    // 1. Camera frame. 2-4. Voxel downsampling, exactly N points, their normals, oriented
    // towards the LiDAR (the sensor origin seen from the camera).
    // A mirrored training frame (augmentation) negates the camera x of every point and of the
    // sensor, and flips the image below.
    let flip = mode == PairMode::Train && opts.augment.draw_flip(|s| key.rng(s));
    let mirror = |mut p: [f32; 3]| {
        if flip {
            p[0] = -p[0];
        }
        p
    };
    let cam = PointCloud {
        xyz: scan.xyz.iter().map(|p| mirror(to_f32(&(cam_from_lidar * to_point(p))))).collect(),
        intensity: scan.intensity.clone(),
    };
    let sensor = mirror(to_f32(&Point3::from(cam_from_lidar.translation.vector)));
    let cloud = prepare_cloud(&cam, sensor, opts, &mut key.rng("points"), &frame.cloud_path)?;

    // 5. Image and intrinsics (mirrored and zoomed for training when those augmentations are on).
    let mut crop_rng = key.rng("crop");
    let placement = match mode {
        PairMode::Eval => CropPlacement::Centred,
        PairMode::Train => CropPlacement::Random(&mut crop_rng),
    };
    let flipped;
    let (source_image, source_intrinsics) = if flip {
        let k = &frame.intrinsics;
        flipped = image::imageops::flip_horizontal(&frame.image);
        (
            &flipped,
            Intrinsics::new(
                k.fx(),
                k.fy(),
                k.width() as f64 - k.cx(),
                k.cy(),
                k.width(),
                k.height(),
            )?,
        )
    } else {
        (&frame.image, frame.intrinsics)
    };
    let zoomed;
    let image_opts = if mode == PairMode::Train && opts.augment.zoom > 0.0 {
        let (iw, ih) = frame.image.dimensions();
        let base = opts.image_scale(&frame.intrinsics);
        // The smallest factor whose resized image still holds the crop (rounding included).
        let fits = ((opts.crop_width as f64 + 0.5) / (iw as f64 * base))
            .max((opts.crop_height as f64 + 0.5) / (ih as f64 * base));
        zoomed = PairOptions {
            resize_scale: base * opts.augment.draw_zoom(fits, |s| key.rng(s)),
            focal_px: 0.0,
            ..opts.clone()
        };
        &zoomed
    } else {
        opts
    };
    let PreparedImage { mut image, intrinsics, grid_intrinsics, crop_offset } =
        prepare_image(source_image, &source_intrinsics, image_opts, placement, &frame.image_path)?;
    if mode == PairMode::Train {
        ColorJitter::draw(&mut key.rng("jitter"), opts.jitter_spread, opts.jitter_hue)
            .apply(&mut image);
        opts.augment.apply_photometric(&mut image, |s| key.rng(s));
    }

    // 6. Ground-truth overlap on the grid, before the perturbation.
    let (gw, gh) = (grid_intrinsics.width(), grid_intrinsics.height());
    let mut cell_in_overlap = vec![false; (gw * gh) as usize];
    let point_cell: Vec<i32> = cloud
        .points
        .iter()
        .map(|p| {
            let cell =
                grid_intrinsics.project(&to_point(p)).and_then(|uv| grid_intrinsics.pixel_of(&uv));
            match cell {
                Some((c, r)) => {
                    let idx = (r * gw + c) as usize;
                    cell_in_overlap[idx] = true;
                    idx as i32
                }
                None => -1,
            }
        })
        .collect();

    // 7. Mis-registration.
    let mut perturbed_from_cam =
        draw_perturbation(&mut key.rng("perturbation"), opts.max_yaw_rad, opts.max_translation_m);
    if mode == PairMode::Train && (opts.train_tilt_rad > 0.0 || opts.train_height_m > 0.0) {
        perturbed_from_cam *=
            draw_tilt(&mut key.rng("tilt"), opts.train_tilt_rad, opts.train_height_m);
    }
    let rot = perturbed_from_cam.rotation;
    let points = cloud.points.iter().map(|p| to_f32(&(perturbed_from_cam * to_point(p)))).collect();
    let normals = cloud
        .normals
        .iter()
        .map(|n| {
            let n = rot * Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
            [n.x as f32, n.y as f32, n.z as f32]
        })
        .collect();
    Ok(Pair {
        image,
        intrinsics,
        grid_intrinsics,
        crop_offset,
        points,
        intensity: cloud.intensity,
        normals,
        point_cell,
        cell_in_overlap,
        cam_from_perturbed: perturbed_from_cam.inverse(),
    })
}

fn to_point(p: &[f32; 3]) -> Point3<f64> {
    Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

fn to_f32(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_only_options_leave_the_eval_pairs_alone() {
        let a = PairOptions::default();
        let mut b = PairOptions { train_tilt_rad: 0.02, ..a.clone() };
        b.augment.point_dropout = 0.3;
        assert!(a.same_eval_pairs(&b) && b.same_eval_pairs(&a));
        assert!(!a.same_eval_pairs(&PairOptions { num_points: 8192, ..a.clone() }));
    }

    #[test]
    fn a_focal_length_scales_each_camera_to_it_and_the_crop_stays_filled() {
        let k = |fx: f64, w: u32, h: u32| {
            Intrinsics::new(fx, fx, w as f64 / 2.0, h as f64 / 2.0, w, h).unwrap()
        };
        let kitti = k(721.5377, 1242, 375);
        let off = PairOptions::default();
        assert_eq!(off.image_scale(&k(2000.0, 4000, 2000)), 0.5);
        let on = PairOptions { focal_px: 721.5377 / 2.0, ..Default::default() };
        assert!((on.image_scale(&kitti) - 0.5).abs() < 1e-12);
        // Another day's KITTI camera (2 % off) keeps the published factor; 20 % off does not.
        assert_eq!(on.image_scale(&k(707.0912, 1226, 370)), 0.5);
        let off20 = on.image_scale(&k(1.2 * 721.5377, 1490, 450));
        assert!((off20 - 0.5 / 1.2).abs() < 1e-12, "{off20}");
        // Twice the focal length at twice the resolution: a quarter, the same view.
        assert!((on.image_scale(&k(2.0 * 721.5377, 2484, 750)) - 0.25).abs() < 1e-12);
        // A narrow camera (1920 x 1200, fx 2117): 0.170 would leave 327 px for a 512 px crop.
        let narrow = on.image_scale(&k(2117.0, 1920, 1200));
        assert!((narrow - 512.5 / 1920.0).abs() < 1e-12, "{narrow}");
        // The prepared image of the doubled camera has the training focal length and fills
        // the crop.
        let image = RgbImage::new(2484, 750);
        let p = prepare_image(
            &image,
            &k(2.0 * 721.5377, 2484, 750),
            &on,
            CropPlacement::Centred,
            Path::new("x.png"),
        )
        .unwrap();
        assert!((p.intrinsics.fx() - 721.5377 / 2.0).abs() < 1e-9, "{}", p.intrinsics.fx());
        assert_eq!(p.image.dimensions(), (512, 160));
    }

    #[test]
    fn sample_indices_counts() {
        let mut rng = Rng::new(3);
        let a = sample_indices(&mut rng, 100, 40);
        let mut s = a.clone();
        s.sort();
        s.dedup();
        assert_eq!((a.len(), s.len()), (40, 40));
        let b = sample_indices(&mut rng, 10, 25);
        assert_eq!(b.len(), 25);
        for i in 0..10 {
            assert!(b.contains(&i));
        }
    }

    #[test]
    fn perturbations_follow_the_published_ranges() {
        let mut rng = Rng::new(11);
        let (mut max_t, mut max_yaw) = (0.0f64, 0.0f64);
        for _ in 0..2000 {
            let t = draw_perturbation(&mut rng, 2.0 * std::f64::consts::PI, 10.0);
            let v = t.translation.vector;
            assert!(v.x.abs() <= 10.0 && v.z.abs() <= 10.0 && v.y == 0.0);
            // Rotation about y only: the y axis is fixed.
            assert!((t.rotation * Vector3::y() - Vector3::y()).norm() < 1e-12);
            max_t = max_t.max(v.x.abs()).max(v.z.abs());
            max_yaw = max_yaw.max(t.rotation.angle());
        }
        assert!(max_t > 9.5 && max_yaw > 3.0);
    }

    /// A flat patch of ground and a wall ahead, in the LiDAR frame (x forward, z up).
    fn wall_frame() -> Frame {
        let mut rng = Rng::new(5);
        let mut cloud = PointCloud::default();
        for _ in 0..6000 {
            let (x, y) = (rng.uniform_in(3.0, 30.0) as f32, rng.uniform_in(-8.0, 8.0) as f32);
            cloud.xyz.push([x, y, -1.7]);
            cloud.xyz.push([20.0, y, rng.uniform_in(-1.7, 3.0) as f32]);
            cloud.intensity.extend([0.2, 0.6]);
        }
        let lidar_to_cam = nalgebra::Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
        Frame {
            sequence: "s".into(),
            name: "000000".into(),
            camera: "2".into(),
            image: RgbImage::new(1242, 375),
            cloud,
            intrinsics: Intrinsics::new(721.5, 721.5, 609.6, 172.9, 1242, 375).unwrap(),
            cam_from_lidar: Some(crate::geometry::rigid_from_parts(
                &lidar_to_cam,
                &Vector3::new(0.06, -0.08, -0.27),
            )),
            image_path: "frame.png".into(),
            cloud_path: "frame.bin".into(),
        }
    }

    #[test]
    fn clouds_out_of_range_are_an_error_not_a_panic() {
        // Coordinates all huge but finite: every point beyond the voxel grid. Until now the
        // downsampling kept none and the draw of points panicked (`Rng::below(0)`).
        let mut frame = wall_frame();
        frame.cloud.xyz = frame
            .cloud
            .xyz
            .iter()
            .enumerate()
            .map(|(i, _)| [3e38, -1e30 * i as f32, 1e37])
            .collect();
        let key = PairKey { seed: 0, sequence: "s", frame: "000000", camera: "2" };
        let opts = PairOptions { num_points: 512, ..Default::default() };
        let e = make_pair(&frame, &key, &opts, PairMode::Eval).unwrap_err();
        assert!(matches!(e, Error::NoPointsLeft { .. }), "{e}");
        assert!(
            e.to_string().starts_with(
                "frame.bin: no point left: every one of its points lies beyond 10000 m"
            ),
            "{e}"
        );
        // The same through prepare_cloud, with points that a transform made infinite or NaN.
        let weird = PointCloud {
            xyz: vec![[f32::INFINITY, 0.0, 1.0], [f32::NAN, 1.0, 2.0], [2e4, 0.0, 0.0]],
            intensity: vec![0.0; 3],
        };
        let e = prepare_cloud(&weird, [0.0; 3], &opts, &mut Rng::new(1), Path::new("c.bin"))
            .unwrap_err();
        assert!(matches!(e, Error::NoPointsLeft { .. }), "{e}");
        // A few such points among good ones are left out; the rest is the pair it was.
        let good = wall_frame();
        let mut mixed = good.clone();
        mixed.cloud.xyz.extend([[3e38, 0.0, 0.0], [0.0, -2e4, 5.0]]);
        mixed.cloud.intensity.extend([1.0, 1.0]);
        let a = make_pair(&good, &key, &opts, PairMode::Eval).unwrap();
        let b = make_pair(&mixed, &key, &opts, PairMode::Eval).unwrap();
        assert_eq!(a.points, b.points);
        assert!(b.points.iter().flatten().all(|c| c.abs() < 100.0));
        assert!(sample_indices(&mut Rng::new(0), 0, 10).is_empty());
    }

    #[test]
    fn mirrored_and_zoomed_pairs_keep_every_point_on_its_pixel() {
        // The wall frame with its image red left of the principal point and blue right of it,
        // and each point's intensity saying on which side of the camera it lies.
        let mut frame = wall_frame();
        let cx = frame.intrinsics.cx();
        frame.image = RgbImage::from_fn(1242, 375, |x, _| {
            if (x as f64 + 0.5) < cx {
                image::Rgb([255, 0, 0])
            } else {
                image::Rgb([0, 0, 255])
            }
        });
        let lidar_y_of_camera = 0.06; // camera x = -(y_lidar - 0.06)
        frame.cloud.intensity = frame
            .cloud
            .xyz
            .iter()
            .map(|p| if p[1] > lidar_y_of_camera { 1.0 } else { 0.0 })
            .collect();
        let base = PairOptions {
            num_points: 4096,
            jitter_spread: 0.0,
            jitter_hue: 0.0,
            ..Default::default()
        };
        for (flip_prob, zoom) in [(1.0, 0.0), (0.0, 0.4), (1.0, 0.4)] {
            let mut opts = base.clone();
            opts.augment.flip_prob = flip_prob;
            opts.augment.zoom = zoom;
            let mut scales = Vec::new();
            for seed in 0..6 {
                let key = PairKey { seed, sequence: "s", frame: "000000", camera: "2" };
                let pair = make_pair(&frame, &key, &opts, PairMode::Train).unwrap();
                let again = make_pair(&frame, &key, &opts, PairMode::Train).unwrap();
                assert!(again.points == pair.points && again.image == pair.image, "seeded");
                scales.push(pair.intrinsics.fx());
                let k = &pair.intrinsics;
                let (mut checked, mut left_of_camera_on_right) = (0, 0);
                for (p, i) in pair.points.iter().zip(&pair.intensity) {
                    let Some(uv) = k.project(&(pair.cam_from_perturbed * to_point(p))) else {
                        continue;
                    };
                    let Some((c, r)) = k.pixel_of(&uv) else {
                        continue;
                    };
                    if (uv.x - k.cx()).abs() < 3.0 {
                        continue;
                    }
                    let red = pair.image.get_pixel(c, r).0[0] > 127;
                    assert_eq!(
                        red,
                        *i == 1.0,
                        "flip {flip_prob} zoom {zoom} seed {seed}: point {p:?} at {uv}"
                    );
                    checked += 1;
                    left_of_camera_on_right += (*i == 1.0 && uv.x > k.cx()) as usize;
                }
                assert!(checked > 300, "{checked} points checked");
                // Mirrored: what was left of the camera is now right of it.
                assert_eq!(left_of_camera_on_right > 0, flip_prob == 1.0);
            }
            // The zoom changes the focal length from pair to pair; without it every pair has
            // the published half-size focal length.
            let spread = scales.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                - scales.iter().cloned().fold(f64::INFINITY, f64::min);
            assert_eq!(spread > 1.0, zoom > 0.0, "focal lengths {scales:?}");
            // Evaluation pairs never see either.
            let key = PairKey { seed: 0, sequence: "s", frame: "000000", camera: "2" };
            let (a, b) = (
                make_pair(&frame, &key, &opts, PairMode::Eval).unwrap(),
                make_pair(&frame, &key, &base, PairMode::Eval).unwrap(),
            );
            assert!(a.points == b.points && a.image == b.image && a.intrinsics == b.intrinsics);
        }
    }

    #[test]
    fn training_tilt_moves_the_points_and_the_truth_together() {
        let frame = wall_frame();
        let key = PairKey { seed: 3, sequence: "s", frame: "000000", camera: "2" };
        let plain = PairOptions { num_points: 2048, ..Default::default() };
        let tilted = PairOptions { train_tilt_rad: 0.03, train_height_m: 0.3, ..plain.clone() };
        // Evaluation pairs ignore the training options; training pairs without them are unchanged.
        let eval = make_pair(&frame, &key, &plain, PairMode::Eval).unwrap();
        assert_eq!(make_pair(&frame, &key, &tilted, PairMode::Eval).unwrap().points, eval.points);
        let train = make_pair(&frame, &key, &plain, PairMode::Train).unwrap();
        let train_tilted = make_pair(&frame, &key, &tilted, PairMode::Train).unwrap();
        assert_ne!(train_tilted.points, train.points);
        // The same camera-frame points under both truths; the two differ by the tilt alone.
        for (a, b) in train.points.iter().zip(&train_tilted.points) {
            let pa = train.cam_from_perturbed * to_point(a);
            let pb = train_tilted.cam_from_perturbed * to_point(b);
            assert!((pa - pb).norm() < 1e-4, "{pa} vs {pb}");
        }
        // perturbed (tilted) from perturbed (plain): the tilt, conjugated by the yaw and shift.
        let between = train_tilted.cam_from_perturbed.inverse() * train.cam_from_perturbed;
        let angle = between.rotation.angle();
        assert!(angle > 1e-4 && angle <= 0.03 * 2f64.sqrt() + 1e-9, "tilt {angle} rad");
        // The normals turn with the points: still unit vectors.
        for n in &train_tilted.normals {
            assert!(((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-4);
        }
        // Tilts stay within their ranges.
        let mut rng = Rng::new(8);
        for _ in 0..500 {
            let t = draw_tilt(&mut rng, 0.02, 0.25);
            let v = t.translation.vector;
            assert!(v.x == 0.0 && v.z == 0.0 && v.y.abs() <= 0.25);
            assert!(t.rotation.angle() <= 0.02 * 2f64.sqrt() + 1e-9);
        }
    }
}
