//! Dataset layouts, each yielding [`Frame`]s: the image of the chosen colour camera, the cloud
//! (LiDAR frame), that camera's intrinsics and ground-truth `cam_from_lidar`.
//!
//! | kind | root | frames |
//! |---|---|---|
//! | KITTI odometry | a folder holding `sequences/`, `sequences/` itself, or one `sequences/NN` | `NN/velodyne/*.bin`, `NN/image_{2,3}/*.png`, `NN/calib.txt` |
//! | KITTI raw | a date folder (`calib_cam_to_cam.txt`, `calib_velo_to_cam.txt`), or one of its `*_sync` drives | `*_sync/velodyne_points/data/*.bin`, `*_sync/image_0{2,3}/data/*.png` |
//! | KITTI object | a folder holding `training/` (or `testing/`), or the split folder itself | `velodyne/*.bin`, `image_{2,3}/*.png`, `calib/*.txt` |
//! | nuScenes sample | a folder holding `calib.json` | the `lidar_path` and each camera's `img_path` it names |

use crate::names::Shown;
use std::path::{Path, PathBuf};

use image::RgbImage;
use serde::Serialize;

use super::calib::{nuscenes_image_name, nuscenes_lidar_name, Calibration};
use super::{read_cloud, read_image};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Rigid3};

/// The dataset layouts the data layer reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    KittiOdometry,
    KittiRaw,
    KittiObject,
    NuScenesSample,
}

impl DatasetKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::KittiOdometry => "KITTI odometry",
            Self::KittiRaw => "KITTI raw",
            Self::KittiObject => "KITTI object",
            Self::NuScenesSample => "nuScenes sample",
        }
    }
    /// The colour camera used when none is chosen.
    pub fn default_camera(self) -> &'static str {
        match self {
            Self::NuScenesSample => "CAM_FRONT",
            _ => "2",
        }
    }
}

/// One frame of a dataset, not yet loaded.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameRef {
    /// Sequence (odometry `NN`), drive folder (raw), split (object) or sample token (nuScenes).
    pub sequence: String,
    /// The frame's file stem (`000042`, `0000000042`).
    pub name: String,
    /// Position of the frame in its sequence.
    pub index: usize,
    #[serde(serialize_with = "crate::names::serialize_path")]
    pub cloud_path: PathBuf,
    /// Calibration source (file or folder) for [`Calibration::read`].
    #[serde(serialize_with = "crate::names::serialize_path")]
    pub calib_path: PathBuf,
    #[serde(skip)]
    image_of: ImageNaming,
}

#[derive(Clone, Debug, PartialEq)]
enum ImageNaming {
    /// `<dir>/<prefix><camera><suffix>/<stem>.png`
    Kitti { dir: PathBuf, prefix: &'static str, suffix: &'static str },
    /// Named inside calib.json.
    NuScenes { dir: PathBuf },
}

impl FrameRef {
    /// The image file of `camera` for this frame.
    pub fn image_path(&self, camera: &str) -> Result<PathBuf> {
        match &self.image_of {
            ImageNaming::Kitti { dir, prefix, suffix } => {
                if !matches!(camera, "0" | "1" | "2" | "3") {
                    return Err(Error::layout(
                        dir,
                        format!("KITTI cameras are 0-3, not '{camera}'"),
                    ));
                }
                Ok(dir.join(format!("{prefix}{camera}{suffix}")).join(format!("{}.png", self.name)))
            }
            ImageNaming::NuScenes { dir } => {
                Ok(dir.join(nuscenes_image_name(&self.calib_path, camera)?))
            }
        }
    }
}

/// A loaded frame.
#[derive(Clone, Debug)]
pub struct Frame {
    pub sequence: String,
    pub name: String,
    pub camera: String,
    pub image: RgbImage,
    /// The scan in the LiDAR frame.
    pub cloud: PointCloud,
    pub intrinsics: Intrinsics,
    /// Ground truth, when the calibration holds it (always, for the dataset layouts).
    pub cam_from_lidar: Option<Rigid3>,
    pub image_path: PathBuf,
    pub cloud_path: PathBuf,
}

/// Loads a frame from an image, a cloud and a calibration (anything [`Calibration::read`]
/// takes). The calibration's image size, when it states one, must match the image.
pub fn load_frame_files(
    image_path: &Path,
    cloud_path: &Path,
    calib_path: &Path,
    camera: Option<&str>,
) -> Result<Frame> {
    let calib = Calibration::read(calib_path)?;
    let camera = camera.unwrap_or(calib.default_camera()).to_string();
    let cam = calib.camera(&camera)?;
    let image = read_image(image_path)?;
    if let Some((w, h)) = cam.image_size {
        if (w, h) != image.dimensions() {
            return Err(Error::layout(
                image_path,
                format!(
                    "image is {}x{} but the calibration {} is for {w}x{h}",
                    image.width(),
                    image.height(),
                    calib_path.shown()
                ),
            ));
        }
    }
    let intrinsics = cam
        .intrinsics_for_image(image.width(), image.height())
        .map_err(|e| Error::calib(calib_path, format!("camera {camera}: {e}")))?;
    let cloud = read_cloud(cloud_path)?;
    Ok(Frame {
        sequence: String::new(),
        name: cloud_path.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_string(),
        camera,
        image,
        cloud,
        intrinsics,
        cam_from_lidar: cam.cam_from_lidar,
        image_path: image_path.to_path_buf(),
        cloud_path: cloud_path.to_path_buf(),
    })
}

/// A dataset folder and its frames, in sequence then file order.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub kind: DatasetKind,
    pub root: PathBuf,
    frames: Vec<FrameRef>,
}

impl Dataset {
    /// Detects the layout of `root` and lists its frames.
    pub fn open(root: &Path) -> Result<Self> {
        if !root.is_dir() {
            return Err(Error::layout(root, "not a folder"));
        }
        let (kind, frames) = if let Some(frames) = detect_odometry(root)? {
            (DatasetKind::KittiOdometry, frames)
        } else if let Some(frames) = detect_raw(root)? {
            (DatasetKind::KittiRaw, frames)
        } else if let Some(frames) = detect_object(root)? {
            (DatasetKind::KittiObject, frames)
        } else if root.join("calib.json").is_file() {
            (DatasetKind::NuScenesSample, nuscenes_frames(root)?)
        } else {
            return Err(Error::layout(
                root,
                "not a dataset folder: expected KITTI odometry (sequences/NN), KITTI raw (a date folder with \
                 calib_cam_to_cam.txt), KITTI object (training/ with calib, image_2, velodyne) or a nuScenes sample (calib.json)",
            ));
        };
        if frames.is_empty() {
            return Err(Error::layout(
                root,
                format!("{} layout found, but it holds no frames", kind.name()),
            ));
        }
        Ok(Self { kind, root: root.to_path_buf(), frames })
    }

    pub fn frames(&self) -> &[FrameRef] {
        &self.frames
    }

    /// Sequences in order, with their frame counts.
    pub fn sequences(&self) -> Vec<(String, usize)> {
        let mut out: Vec<(String, usize)> = Vec::new();
        for f in &self.frames {
            match out.last_mut() {
                Some((s, n)) if *s == f.sequence => *n += 1,
                _ => out.push((f.sequence.clone(), 1)),
            }
        }
        out
    }

    /// Loads a frame with the image of `camera` (KITTI `2` / `3`, nuScenes channel).
    pub fn load(&self, frame: &FrameRef, camera: &str) -> Result<Frame> {
        let mut f = load_frame_files(
            &frame.image_path(camera)?,
            &frame.cloud_path,
            &frame.calib_path,
            Some(camera),
        )?;
        if f.cam_from_lidar.is_none() {
            return Err(Error::calib(
                &frame.calib_path,
                format!("no extrinsic for camera {camera}"),
            ));
        }
        f.sequence = frame.sequence.clone();
        f.name = frame.name.clone();
        Ok(f)
    }
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    v.sort();
    Ok(v)
}

/// `*.bin` files of `dir` as frames.
fn bin_frames(
    dir: &Path,
    sequence: &str,
    calib: impl Fn(&str) -> PathBuf,
    image_of: ImageNaming,
) -> Result<Vec<FrameRef>> {
    let mut frames = Vec::new();
    for path in sorted_entries(dir)? {
        if path.extension().and_then(|e| e.to_str()) != Some("bin") || !path.is_file() {
            continue;
        }
        let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_string();
        frames.push(FrameRef {
            sequence: sequence.to_string(),
            index: frames.len(),
            calib_path: calib(&name),
            cloud_path: path,
            name,
            image_of: image_of.clone(),
        });
    }
    Ok(frames)
}

fn dir_name(p: &Path) -> String {
    p.file_name().and_then(|s| s.to_str()).unwrap_or("").to_string()
}

fn odometry_sequence(seq: &Path) -> Result<Vec<FrameRef>> {
    let calib = seq.join("calib.txt");
    let image_of = ImageNaming::Kitti { dir: seq.to_path_buf(), prefix: "image_", suffix: "" };
    bin_frames(&seq.join("velodyne"), &dir_name(seq), |_| calib.clone(), image_of)
}

fn detect_odometry(root: &Path) -> Result<Option<Vec<FrameRef>>> {
    let is_seq = |p: &Path| p.join("velodyne").is_dir() && p.join("calib.txt").is_file();
    if is_seq(root) {
        return Ok(Some(odometry_sequence(root)?));
    }
    let seqs =
        if root.join("sequences").is_dir() { root.join("sequences") } else { root.to_path_buf() };
    let mut frames = Vec::new();
    let mut found = false;
    for p in sorted_entries(&seqs)? {
        if p.is_dir() && is_seq(&p) {
            found = true;
            frames.extend(odometry_sequence(&p)?);
        }
    }
    Ok(found.then_some(frames))
}

fn raw_drive(date_dir: &Path, drive: &Path) -> Result<Vec<FrameRef>> {
    let image_of =
        ImageNaming::Kitti { dir: drive.to_path_buf(), prefix: "image_0", suffix: "/data" };
    bin_frames(
        &drive.join("velodyne_points").join("data"),
        &dir_name(drive),
        |_| date_dir.to_path_buf(),
        image_of,
    )
}

fn detect_raw(root: &Path) -> Result<Option<Vec<FrameRef>>> {
    let is_drive = |p: &Path| p.join("velodyne_points").join("data").is_dir();
    if is_drive(root) {
        let date = root.parent().filter(|d| d.join("calib_cam_to_cam.txt").is_file());
        return match date {
            Some(d) => Ok(Some(raw_drive(d, root)?)),
            None => Err(Error::layout(
                root,
                "a KITTI raw drive folder, but its parent has no calib_cam_to_cam.txt",
            )),
        };
    }
    if !root.join("calib_cam_to_cam.txt").is_file() {
        return Ok(None);
    }
    let mut frames = Vec::new();
    for p in sorted_entries(root)? {
        if p.is_dir() && is_drive(&p) {
            frames.extend(raw_drive(root, &p)?);
        }
    }
    Ok(Some(frames))
}

fn detect_object(root: &Path) -> Result<Option<Vec<FrameRef>>> {
    let is_split = |p: &Path| p.join("velodyne").is_dir() && p.join("calib").is_dir();
    let mut splits: Vec<PathBuf> =
        ["training", "testing"].iter().map(|s| root.join(s)).filter(|p| is_split(p)).collect();
    if splits.is_empty() && is_split(root) {
        splits.push(root.to_path_buf());
    }
    if splits.is_empty() {
        return Ok(None);
    }
    let mut frames = Vec::new();
    for split in splits {
        let calib_dir = split.join("calib");
        let image_of = ImageNaming::Kitti { dir: split.clone(), prefix: "image_", suffix: "" };
        frames.extend(bin_frames(
            &split.join("velodyne"),
            &dir_name(&split),
            |n| calib_dir.join(format!("{n}.txt")),
            image_of,
        )?);
    }
    Ok(Some(frames))
}

fn nuscenes_frames(root: &Path) -> Result<Vec<FrameRef>> {
    let calib = root.join("calib.json");
    let lidar = nuscenes_lidar_name(&calib)?;
    let name = lidar.trim_end_matches(".pcd.bin").to_string();
    Ok(vec![FrameRef {
        sequence: dir_name(root),
        name,
        index: 0,
        cloud_path: root.join(lidar),
        calib_path: calib,
        image_of: ImageNaming::NuScenes { dir: root.to_path_buf() },
    }])
}
