//! Calibrations: intrinsics of each camera and, where the file holds it, the ground-truth
//! extrinsic `cam_from_lidar` of each camera.
//!
//! | kind | file(s) | camera i's `cam_from_lidar` |
//! |---|---|---|
//! | KITTI odometry | `calib.txt`: `P0..P3`, `Tr` (velo -> rectified cam0) | `T(K^-1 P_i[:,3]) * Tr` |
//! | KITTI raw | `calib_cam_to_cam.txt` (`P_rect_0i`, `S_rect_0i`, `R_rect_00`) + `calib_velo_to_cam.txt` (`R`, `T`) | `T(K^-1 P_i[:,3]) * R_rect_00 * [R T]` |
//! | KITTI object | `calib/NNNNNN.txt`: `P0..P3`, `R0_rect`, `Tr_velo_to_cam` | `T(K^-1 P_i[:,3]) * R0_rect * Tr_velo_to_cam` |
//! | nuScenes sample | `calib.json`: per camera `cam2img` (3x3) and `lidar2cam` (4x4) | `lidar2cam` |
//! | plain | `key: value` lines `fx fy cx cy width height`, optional `cam_from_lidar` (12 numbers, `[R t]` row-major) | as given |
//!
//! `T(K^-1 P[:,3])` is the pure translation hidden in a rectified projection matrix (the stereo
//! baseline), as the published pair protocol applies it. KITTI cameras are named `0`-`3`
//! (colour: `2` left, `3` right); nuScenes cameras by their channel (`CAM_FRONT`, ...).
//!
//! Every calibration is checked for meaning, not only for form: each rotation it holds must be
//! one (orthonormal within [`ROTATION_TOLERANCE`], determinant +1; it is then made exactly
//! orthonormal, as files print a few digits only), each camera's focal lengths lie in
//! [`FOCAL_RANGE_PX`] and its principal point within [`MAX_PRINCIPAL_POINT_PX`] pixels, and no
//! key (or JSON object key) may be given twice. Files are read through
//! [`super::file::read_file`], at most [`super::Limits::max_text_bytes`].
//!
//! One file per format (`kitti_odometry`, `kitti_raw`, `kitti_object`, `nuscenes`, `plain`);
//! `check` holds the checks every format applies, `entries` the reading of a file's text.

mod check;
mod entries;
mod kitti;
mod kitti_object;
mod kitti_odometry;
mod kitti_raw;
mod nuscenes;
mod plain;

use std::path::{Path, PathBuf};

use serde::Serialize;

pub use self::check::{check_rotation, FOCAL_RANGE_PX, MAX_PRINCIPAL_POINT_PX, ROTATION_TOLERANCE};
use self::entries::Entries;
pub use self::kitti_raw::read_kitti_raw;
pub use self::nuscenes::{nuscenes_image_name, nuscenes_lidar_name, read_nuscenes};
use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Rigid3};

/// Which calibration format a [`Calibration`] came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CalibKind {
    KittiOdometry,
    KittiRaw,
    KittiObject,
    NuScenes,
    Plain,
}

/// The shortest plausible focal length, as a share of the image's larger side (a field of
/// view of about 175 degrees).
pub const MIN_FOCAL_SHARE: f64 = 0.02;

/// The longest plausible focal length, as a share of the image's larger side (about 0.6
/// degrees).
pub const MAX_FOCAL_SHARE: f64 = 100.0;

/// The largest image side a calibration may state (`S_rect`, `width`, `height`), pixels.
pub const MAX_IMAGE_SIDE: f64 = 1e6;

/// One camera of a calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraCalib {
    pub name: String,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Image size when the file states it (KITTI raw `S_rect`, plain files).
    pub image_size: Option<(u32, u32)>,
    /// Ground-truth extrinsic, when the file holds one.
    pub cam_from_lidar: Option<Rigid3>,
}

impl CameraCalib {
    /// Validated intrinsics for an image of `width x height`.
    pub fn intrinsics(&self, width: u32, height: u32) -> Result<Intrinsics> {
        Intrinsics::new(self.fx, self.fy, self.cx, self.cy, width, height)
    }

    /// [`Self::intrinsics`] for the image they are used with, checked against its size: the
    /// principal point inside the image and focal lengths of a plausible field of view
    /// (between [`MIN_FOCAL_SHARE`] and [`MAX_FOCAL_SHARE`] of the image's larger side:
    /// about 175 to 0.6 degrees). A calibration of another camera or a typo (cx = 1e5 for a
    /// 1242-pixel image) is refused instead of registering nonsense.
    pub fn intrinsics_for_image(&self, width: u32, height: u32) -> Result<Intrinsics> {
        let k = self.intrinsics(width, height)?;
        let bad = |what: String| {
            Err(Error::InvalidIntrinsics { what: format!("{what} for a {width}x{height} image") })
        };
        if !((0.0..=width as f64).contains(&self.cx) && (0.0..=height as f64).contains(&self.cy)) {
            return bad(format!(
                "principal point ({}, {}) lies outside the image",
                self.cx, self.cy
            ));
        }
        let side = width.max(height) as f64;
        for (name, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(MIN_FOCAL_SHARE * side..=MAX_FOCAL_SHARE * side).contains(&f) {
                return bad(format!(
                    "focal length {name} = {f} px is implausible (outside {}..{} px)",
                    MIN_FOCAL_SHARE * side,
                    MAX_FOCAL_SHARE * side
                ));
            }
        }
        Ok(k)
    }
}

/// A calibration file (or folder) and its cameras.
#[derive(Clone, Debug)]
pub struct Calibration {
    pub kind: CalibKind,
    pub source: PathBuf,
    pub cameras: Vec<CameraCalib>,
}

impl Calibration {
    /// Reads any calibration the data layer knows, detecting the kind from the path and contents:
    /// a KITTI raw date folder (or one of its two files), a folder holding `calib.json` or
    /// `calib.txt`, a `.json` (nuScenes), or a text file (KITTI odometry, KITTI object, plain).
    pub fn read(path: &Path) -> Result<Self> {
        if path.is_dir() {
            if path.join("calib_cam_to_cam.txt").is_file() {
                return read_kitti_raw(path);
            }
            for (name, f) in [
                ("calib.json", read_nuscenes as fn(&Path) -> Result<Self>),
                ("calib.txt", read_text),
            ] {
                if path.join(name).is_file() {
                    return f(&path.join(name));
                }
            }
            return Err(Error::calib(
                path,
                "folder holds no calib_cam_to_cam.txt, calib.json or calib.txt",
            ));
        }
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name == "calib_cam_to_cam.txt" || name == "calib_velo_to_cam.txt" {
            return read_kitti_raw(path.parent().unwrap_or(Path::new(".")));
        }
        if name.to_ascii_lowercase().ends_with(".json") {
            return read_nuscenes(path);
        }
        read_text(path)
    }

    /// The camera called `name`.
    pub fn camera(&self, name: &str) -> Result<&CameraCalib> {
        self.cameras.iter().find(|c| c.name == name).ok_or_else(|| {
            let names: Vec<&str> = self.cameras.iter().map(|c| c.name.as_str()).collect();
            Error::calib(
                &self.source,
                format!("no camera '{name}' (cameras: {})", names.join(", ")),
            )
        })
    }

    /// The colour camera used by default: KITTI camera 2, nuScenes CAM_FRONT, a plain file's one.
    pub fn default_camera(&self) -> &str {
        match self.kind {
            CalibKind::KittiOdometry | CalibKind::KittiRaw | CalibKind::KittiObject => "2",
            CalibKind::NuScenes => "CAM_FRONT",
            CalibKind::Plain => "camera",
        }
    }
}

/// The files [`Calibration::read`] reads for `path`: a KITTI raw date folder's two files, a
/// folder's `calib.json` or `calib.txt`, or `path` itself (what an output must not overwrite).
pub fn calibration_files(path: &Path) -> Vec<PathBuf> {
    let raw =
        |dir: &Path| vec![dir.join("calib_cam_to_cam.txt"), dir.join("calib_velo_to_cam.txt")];
    if path.is_dir() {
        if path.join("calib_cam_to_cam.txt").is_file() {
            return raw(path);
        }
        return ["calib.json", "calib.txt"]
            .iter()
            .map(|n| path.join(n))
            .filter(|p| p.is_file())
            .take(1)
            .collect();
    }
    match path.file_name().and_then(|n| n.to_str()) {
        Some("calib_cam_to_cam.txt" | "calib_velo_to_cam.txt") => {
            raw(path.parent().unwrap_or(Path::new(".")))
        }
        _ => vec![path.to_path_buf()],
    }
}

fn read_text(path: &Path) -> Result<Calibration> {
    let e = Entries::read(path)?;
    if e.has("Tr_velo_to_cam") {
        kitti_object::read_kitti_object_entries(&e)
    } else if e.has("Tr") {
        kitti_odometry::read_kitti_odometry_entries(&e)
    } else if e.has("fx") {
        plain::read_plain_entries(&e)
    } else if e.has("P_rect_02") {
        Err(Error::calib(
            path,
            "a KITTI raw calib_cam_to_cam.txt must be read with its folder's calib_velo_to_cam.txt",
        ))
    } else {
        Err(Error::calib(path, "not a known calibration (no 'Tr', 'Tr_velo_to_cam' or 'fx' entry)"))
    }
}

#[cfg(test)]
mod tests;
