//! # vp2p-synth
//!
//! Procedural KITTI-like street scenes: for every frame a camera image and a Velodyne-like
//! scan of the same primitives, with exact calibration and poses, written in the KITTI
//! odometry layout so that every vp2p command runs on them.
//!
//! In pipeline order:
//! 1. [`Street`] (`street`): a sequence's centre line, cross-section, lighting, ego drive and
//!    traffic, from `(seed, sequence)`.
//! 2. `layout` + `objects`: per block of street, roads with lane markings and zebra crossings,
//!    kerbs and sidewalks, facades with windows and doors, yards with hedges and fences, trees,
//!    lamps, signs, parked cars and intersections; [`Street::scene`] gathers a frame's [`Scene`].
//! 3. `shapes` + `bvh`: boxes, cylinders and ellipsoids under a BVH; `material`: their
//!    procedural textures, LiDAR reflectance and dropout.
//! 4. [`render_camera`] and [`scan_lidar`]: the two sensors of the KITTI [`Rig`].
//! 5. [`write_sequence`]: frames in parallel, deterministic for a seed.
//!
//! ```no_run
//! let dir = std::path::Path::new("synthetic");
//! let summary = vp2p_synth::write_sequence(dir, "00", 2, 1, |_done| {}).unwrap();
//! assert_eq!(summary.frames, 2);
//! ```

pub mod bvh;
pub mod camera;
pub mod error;
pub mod kitti;
pub mod layout;
pub mod lidar;
pub mod material;
pub mod noise;
pub mod objects;
pub mod rig;
pub mod scene;
pub mod shapes;
pub mod street;

use std::path::Path;

use vp2p_core::rng::Rng;
use vp2p_core::{PointCloud, Rigid3};

pub use camera::{render_camera, CameraOptions, Rendered};
pub use error::{Result, SynthError};
pub use kitti::{write_sequence_with, SequenceSummary};
pub use lidar::{scan_lidar, LidarOptions};
pub use rig::Rig;
pub use scene::Scene;
pub use street::Street;

/// Options of the scene layout.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneOptions {
    /// Length of street one block of content covers (metres of arc length).
    pub block_m: f64,
    /// Blocks within this arc-length distance of the ego vehicle are in a frame's scene
    /// (cover the LiDAR range).
    pub radius_m: f64,
    /// Probability that a straight block is an intersection.
    pub intersection_prob: f64,
    /// Probability that a parking slot holds a car.
    pub parked_car_prob: f64,
    /// Domain randomisation, for training (off by default: the scenes are as without it). Each
    /// street draws its own [`street::Variety`]: how green it is (lots of trees and bushes
    /// instead of buildings, rows of street trees: the vegetation walls of suburban and rural
    /// roads) and how densely cars are parked, instead of the fixed `parked_car_prob`.
    pub randomise: bool,
    /// Probability that a slot of the moving traffic holds a car.
    pub traffic_density: f64,
    /// Range of the ego speed (m/s), drawn per sequence.
    pub min_speed_mps: f64,
    pub max_speed_mps: f64,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            block_m: 20.0,
            radius_m: 125.0,
            intersection_prob: 0.2,
            parked_car_prob: 0.55,
            randomise: false,
            traffic_density: 0.6,
            min_speed_mps: 5.0,
            max_speed_mps: 12.0,
        }
    }
}

/// Everything a synthetic sequence depends on besides its seed and name.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthOptions {
    pub scene: SceneOptions,
    pub camera: CameraOptions,
    pub lidar: LidarOptions,
    pub rig: Rig,
    /// Render the right colour camera (`image_3`, P3) too.
    pub image_3: bool,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            scene: SceneOptions::default(),
            camera: CameraOptions::default(),
            lidar: LidarOptions::default(),
            rig: Rig::kitti(),
            image_3: false,
        }
    }
}

/// One generated frame.
#[derive(Clone, Debug)]
pub struct FrameData {
    /// Rendered cameras: `(camera index, render)`, camera 2 first.
    pub images: Vec<(usize, Rendered)>,
    /// The scan in the Velodyne frame.
    pub cloud: PointCloud,
    pub world_from_velo: Rigid3,
}

/// The per-frame seed of a sensor, from `(seed, sequence, frame, sensor)`, so frames can be
/// generated in any order and on any number of threads.
pub fn frame_seed(street: &Street, frame: usize, sensor: &str) -> u64 {
    Rng::from_parts(&[
        &street.seed.to_le_bytes(),
        street.sequence.as_bytes(),
        &(frame as u64).to_le_bytes(),
        sensor.as_bytes(),
    ])
    .next_u64()
}

/// Generates frame `frame` of a street.
pub fn generate_frame(street: &Street, params: &SynthOptions, frame: usize) -> FrameData {
    let scene = street.scene_with_height(frame, params.lidar.mount_height_m);
    let cams: &[usize] = if params.image_3 { &[2, 3] } else { &[2] };
    let images = cams
        .iter()
        .map(|&c| {
            (
                c,
                render_camera(
                    &scene,
                    &params.rig,
                    c,
                    &params.camera,
                    frame_seed(street, frame, &format!("camera {c}")),
                ),
            )
        })
        .collect();
    let cloud = scan_lidar(&scene, &params.lidar, frame_seed(street, frame, "lidar"));
    FrameData { images, cloud, world_from_velo: scene.world_from_velo }
}

/// Frame `frame` of a street as the KITTI odometry reader loads it once written: the image of
/// `camera` (the first rendered one when that camera was not rendered), the scan, the rig's
/// intrinsics and `cam_from_velo` as the ground truth, and the paths the files would have
/// (`synthetic/sequences/SEQ/image_C/NNNNNN.png`, `.../velodyne/NNNNNN.bin`), which errors name.
pub fn generate_core_frame(
    street: &Street,
    params: &SynthOptions,
    frame: usize,
    camera: usize,
) -> vp2p_core::io::Frame {
    let mut data = generate_frame(street, params, frame);
    let k = data.images.iter().position(|(c, _)| *c == camera).unwrap_or(0);
    let (cam, rendered) = data.images.swap_remove(k);
    let name = format!("{frame:06}");
    let dir = Path::new("synthetic/sequences").join(&street.sequence);
    vp2p_core::io::Frame {
        sequence: street.sequence.clone(),
        camera: cam.to_string(),
        image: rendered.image,
        cloud: data.cloud,
        intrinsics: params.rig.intrinsics(cam),
        cam_from_lidar: Some(params.rig.cam_from_velo(cam)),
        image_path: dir.join(format!("image_{cam}/{name}.png")),
        cloud_path: dir.join(format!("velodyne/{name}.bin")),
        name,
    }
}

/// Where the rig's camera 2 sees the ground: the median over 8 frames of two reference streets
/// (seeds 0 and 1, sequence `ground`) of the plane fitted in each cloud seen from the camera
/// (`vp2p_core::ground::camera_ground_plane`), the normal renormalised, as the trainer records a
/// model's training plane. A model whose `vp2p.ground_plane` is another rig's (the shipped one
/// records KITTI's) registers synthetic frames levelled onto this one
/// (`RegisterOptions::ground_target`); None when no frame has a ground.
pub fn rig_ground_plane(params: &SynthOptions) -> Option<vp2p_core::ground::GroundPlane> {
    let mut planes: Vec<[f64; 4]> = Vec::new();
    for seed in 0..2 {
        let street = Street::new(&params.scene, seed, "ground", 4);
        for i in 0..4 {
            let f = generate_core_frame(&street, params, i, 2);
            let gt = f.cam_from_lidar?;
            if let Some(p) =
                vp2p_core::ground::camera_ground_plane(&f.cloud.xyz, &gt, &Default::default())
            {
                planes.push([p.normal[0], p.normal[1], p.normal[2], p.offset_m]);
            }
        }
    }
    if planes.is_empty() {
        return None;
    }
    let median = |k: usize| {
        let mut v: Vec<f64> = planes.iter().map(|p| p[k]).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    };
    let n = [median(0), median(1), median(2)];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    Some(vp2p_core::ground::GroundPlane {
        normal: [n[0] / len, n[1] / len, n[2] / len],
        offset_m: median(3),
    })
}

/// Writes `frames` frames of sequence `sequence` with the default parameters; see
/// [`write_sequence_with`].
pub fn write_sequence(
    out_dir: &Path,
    sequence: &str,
    frames: usize,
    seed: u64,
    progress: impl Fn(usize) + Sync,
) -> Result<SequenceSummary> {
    write_sequence_with(&SynthOptions::default(), out_dir, sequence, frames, seed, progress)
}

/// Runs `f` on a pool of `threads` threads (all cores when `None`), so one option sets the
/// parallelism of everything inside.
pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    match threads {
        None => Ok(f()),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|source| SynthError::ThreadPool { threads: n, source })?;
            Ok(pool.install(f))
        }
    }
}
