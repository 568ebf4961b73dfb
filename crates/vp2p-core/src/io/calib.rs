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

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::file::{read_file, Limits};
use super::text::{key_values, parse_floats, parse_json_strict};
use crate::error::{Error, Result};
use crate::geometry::{rigid_from_3x4, rigid_from_parts, Intrinsics, Rigid3};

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

/// Largest entry of `R^T R - I`, and largest difference of the determinant from 1, that a
/// calibration's rotation may show.
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// Focal lengths a calibration may state, in pixels.
pub const FOCAL_RANGE_PX: (f64, f64) = (1.0, 1e6);

/// Largest magnitude of a principal point coordinate, in pixels.
pub const MAX_PRINCIPAL_POINT_PX: f64 = 1e6;

/// A calibration's text; a leading UTF-8 byte order mark (which some editors write) dropped.
fn read_to_string(path: &Path) -> Result<String> {
    let bytes = read_file(path, Limits::DEFAULT.max_text_bytes, "a calibration")?;
    let text = String::from_utf8(bytes).map_err(|_| Error::calib(path, "not a text file"))?;
    Ok(match text.strip_prefix('\u{FEFF}') {
        Some(rest) => rest.to_string(),
        None => text,
    })
}

/// The calibration's JSON, duplicate object keys refused.
fn read_json(path: &Path) -> Result<serde_json::Value> {
    parse_json_strict(&read_to_string(path)?)
        .map_err(|err| Error::calib(path, format!("invalid JSON: {err}")))
}

/// Refuses a matrix that is not a rotation (module header); `what` names it in the error.
fn check_rotation(path: &Path, what: &str, r: &Matrix3<f64>) -> Result<()> {
    if r.iter().any(|v| !v.is_finite()) {
        return Err(Error::calib(path, format!("{what}: the rotation is not finite")));
    }
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off > ROTATION_TOLERANCE {
        return Err(Error::calib(
            path,
            format!("{what} is not a rotation: R^T R differs from the identity by {off:.3e} (tolerance {ROTATION_TOLERANCE:e})"),
        ));
    }
    let det = r.determinant();
    if (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(Error::calib(
            path,
            format!("{what} is not a rotation: its determinant is {det:.6}, not +1 (a reflection)"),
        ));
    }
    Ok(())
}

/// The rigid transform of a row-major `[R | t]`, its rotation checked first.
fn checked_rigid_3x4(path: &Path, what: &str, m: &[f64; 12]) -> Result<Rigid3> {
    let rot = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    check_rotation(path, what, &rot)?;
    Ok(rigid_from_3x4(m))
}

/// A number as an error message shows it: in exponent form when very small or very large.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-3..1e7).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Refuses intrinsics that are not finite or not plausible (module header); `what` names the
/// camera or key.
fn check_intrinsics(path: &Path, what: &str, fx: f64, fy: f64, cx: f64, cy: f64) -> Result<()> {
    let (lo, hi) = FOCAL_RANGE_PX;
    for (name, f) in [("fx", fx), ("fy", fy)] {
        if !(f.is_finite() && (lo..=hi).contains(&f)) {
            return Err(Error::calib(
                path,
                format!(
                    "{what}: focal length {name} = {} pixels is outside [{lo}, {hi:e}]",
                    num(f)
                ),
            ));
        }
    }
    for (name, c) in [("cx", cx), ("cy", cy)] {
        if !(c.is_finite() && c.abs() <= MAX_PRINCIPAL_POINT_PX) {
            return Err(Error::calib(path, format!("{what}: principal point {name} = {} pixels is not within +-{MAX_PRINCIPAL_POINT_PX:e}", num(c))));
        }
    }
    Ok(())
}

/// Numeric `key: values` of a text calibration (lines that are not numeric are kept out).
struct Entries {
    path: PathBuf,
    items: Vec<(usize, String, String)>,
}

impl Entries {
    /// Reads `path`; a key given twice is refused.
    fn read(path: &Path) -> Result<Self> {
        let items = key_values(&read_to_string(path)?);
        let mut first: std::collections::HashMap<&str, usize> = std::collections::HashMap::new();
        for (line, key, _) in &items {
            if let Some(was) = first.insert(key.as_str(), *line) {
                return Err(Error::Malformed {
                    path: path.to_path_buf(),
                    line: *line,
                    what: format!("'{key}' is given twice (lines {was} and {line})"),
                });
            }
        }
        Ok(Self { path: path.to_path_buf(), items })
    }
    fn has(&self, key: &str) -> bool {
        self.items.iter().any(|(_, k, _)| k == key)
    }
    /// The values of `key`, which must number exactly `n`.
    fn floats(&self, key: &str, n: usize) -> Result<Vec<f64>> {
        let (line, _, v) = self
            .items
            .iter()
            .find(|(_, k, _)| k == key)
            .ok_or_else(|| Error::calib(&self.path, format!("missing '{key}'")))?;
        let vals = parse_floats(&self.path, *line, v)?;
        if vals.len() != n {
            return Err(Error::Malformed {
                path: self.path.clone(),
                line: *line,
                what: format!("'{key}' has {} values, expected {n}", vals.len()),
            });
        }
        Ok(vals)
    }
    fn mat3x4(&self, key: &str) -> Result<[f64; 12]> {
        Ok(self.floats(key, 12)?.try_into().unwrap())
    }
    /// The rigid transform of `key`'s 12 numbers, its rotation checked.
    fn rigid(&self, key: &str) -> Result<Rigid3> {
        checked_rigid_3x4(&self.path, &format!("'{key}'"), &self.mat3x4(key)?)
    }
}

fn read_text(path: &Path) -> Result<Calibration> {
    let e = Entries::read(path)?;
    if e.has("Tr_velo_to_cam") {
        read_kitti_object_entries(&e)
    } else if e.has("Tr") {
        read_kitti_odometry_entries(&e)
    } else if e.has("fx") {
        read_plain_entries(&e)
    } else if e.has("P_rect_02") {
        Err(Error::calib(
            path,
            "a KITTI raw calib_cam_to_cam.txt must be read with its folder's calib_velo_to_cam.txt",
        ))
    } else {
        Err(Error::calib(path, "not a known calibration (no 'Tr', 'Tr_velo_to_cam' or 'fx' entry)"))
    }
}

/// Splits a rectified 3x4 projection into its camera intrinsics and hidden translation
/// `K^-1 P[:, 3]`.
fn split_projection(path: &Path, key: &str, p: &[f64; 12]) -> Result<(CameraCalib, Vector3<f64>)> {
    let k = Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]);
    let ok =
        k[(1, 0)] == 0.0 && k[(2, 0)] == 0.0 && k[(2, 1)] == 0.0 && (k[(2, 2)] - 1.0).abs() < 1e-9;
    if !ok {
        return Err(Error::calib(
            path,
            format!("'{key}' is not of the form K [I | t] with K upper triangular"),
        ));
    }
    let kinv =
        k.try_inverse().ok_or_else(|| Error::calib(path, format!("'{key}' has a singular K")))?;
    let t = kinv * Vector3::new(p[3], p[7], p[11]);
    let cam = CameraCalib {
        name: String::new(),
        fx: p[0],
        fy: p[5],
        cx: p[2],
        cy: p[6],
        image_size: None,
        cam_from_lidar: None,
    };
    check_intrinsics(path, &format!("'{key}'"), cam.fx, cam.fy, cam.cx, cam.cy)?;
    cam.intrinsics(1, 1).map_err(|err| Error::calib(path, format!("'{key}': {err}")))?;
    Ok((cam, t))
}

fn translation(t: Vector3<f64>) -> Rigid3 {
    Rigid3::translation(t.x, t.y, t.z)
}

/// KITTI cameras 0-3 from `P{prefix}i` projections and the rectified-cam0-from-LiDAR transform.
fn kitti_cameras(
    e: &Entries,
    key_of: impl Fn(usize) -> String,
    cam0_from_lidar: Rigid3,
) -> Result<Vec<CameraCalib>> {
    (0..4)
        .map(|i| {
            let key = key_of(i);
            let (mut cam, t) = split_projection(&e.path, &key, &e.mat3x4(&key)?)?;
            cam.name = i.to_string();
            cam.cam_from_lidar = Some(translation(t) * cam0_from_lidar);
            Ok(cam)
        })
        .collect()
}

fn read_kitti_odometry_entries(e: &Entries) -> Result<Calibration> {
    let tr = e.rigid("Tr")?;
    let cameras = kitti_cameras(e, |i| format!("P{i}"), tr)?;
    Ok(Calibration { kind: CalibKind::KittiOdometry, source: e.path.clone(), cameras })
}

/// The rotation of `key`'s 9 numbers (row-major), checked.
fn rotation9(e: &Entries, key: &str) -> Result<Matrix3<f64>> {
    let r = Matrix3::from_row_slice(&e.floats(key, 9)?);
    check_rotation(&e.path, &format!("'{key}'"), &r)?;
    Ok(r)
}

fn read_kitti_object_entries(e: &Entries) -> Result<Calibration> {
    let r0 = rigid_from_parts(&rotation9(e, "R0_rect")?, &Vector3::zeros());
    let tr = e.rigid("Tr_velo_to_cam")?;
    let cameras = kitti_cameras(e, |i| format!("P{i}"), r0 * tr)?;
    Ok(Calibration { kind: CalibKind::KittiObject, source: e.path.clone(), cameras })
}

/// Reads a KITTI raw date folder's `calib_cam_to_cam.txt` and `calib_velo_to_cam.txt`.
pub fn read_kitti_raw(dir: &Path) -> Result<Calibration> {
    let c2c = Entries::read(&dir.join("calib_cam_to_cam.txt"))?;
    let v2c = Entries::read(&dir.join("calib_velo_to_cam.txt"))?;
    let velo =
        rigid_from_parts(&rotation9(&v2c, "R")?, &Vector3::from_row_slice(&v2c.floats("T", 3)?));
    let rect = rigid_from_parts(&rotation9(&c2c, "R_rect_00")?, &Vector3::zeros());
    let mut cameras = kitti_cameras(&c2c, |i| format!("P_rect_0{i}"), rect * velo)?;
    for (i, cam) in cameras.iter_mut().enumerate() {
        let key = format!("S_rect_0{i}");
        if c2c.has(&key) {
            let s = c2c.floats(&key, 2)?;
            // Checked, not cast: 1e12 would saturate to 4294967295 pixels.
            if !s.iter().all(|v| v.is_finite() && v.round() >= 1.0 && v.round() < MAX_IMAGE_SIDE) {
                return Err(Error::calib(&c2c.path, format!("'{key}' = {} {}: an image size is a positive number of pixels under {MAX_IMAGE_SIDE}", s[0], s[1])));
            }
            cam.image_size = Some((s[0].round() as u32, s[1].round() as u32));
        }
    }
    Ok(Calibration { kind: CalibKind::KittiRaw, source: dir.to_path_buf(), cameras })
}

fn read_plain_entries(e: &Entries) -> Result<Calibration> {
    let one = |k: &str| -> Result<f64> { Ok(e.floats(k, 1)?[0]) };
    let size = |k: &str| -> Result<u32> {
        let v = one(k)?;
        if v >= 1.0 && v.fract() == 0.0 && v < MAX_IMAGE_SIDE {
            Ok(v as u32)
        } else {
            Err(Error::calib(
                &e.path,
                format!("'{k}' must be a positive whole number of pixels, got {v}"),
            ))
        }
    };
    let cam = CameraCalib {
        name: "camera".into(),
        fx: one("fx")?,
        fy: one("fy")?,
        cx: one("cx")?,
        cy: one("cy")?,
        image_size: Some((size("width")?, size("height")?)),
        cam_from_lidar: if e.has("cam_from_lidar") {
            Some(e.rigid("cam_from_lidar")?)
        } else {
            None
        },
    };
    check_intrinsics(&e.path, "camera", cam.fx, cam.fy, cam.cx, cam.cy)?;
    let (w, h) = cam.image_size.unwrap();
    cam.intrinsics_for_image(w, h).map_err(|err| Error::calib(&e.path, err.to_string()))?;
    Ok(Calibration { kind: CalibKind::Plain, source: e.path.clone(), cameras: vec![cam] })
}

/// Reads the nuScenes sample's `calib.json` (per camera `cam2img` and `lidar2cam`).
pub fn read_nuscenes(path: &Path) -> Result<Calibration> {
    let v = read_json(path)?;
    let cams = v
        .get("cameras")
        .and_then(|c| c.as_object())
        .ok_or_else(|| Error::calib(path, "no 'cameras' object"))?;
    let matrix = |name: &str,
                  key: &str,
                  rows: usize,
                  cols: usize,
                  cam: &serde_json::Value|
     -> Result<Vec<f64>> {
        let bad =
            || Error::calib(path, format!("{name}.{key} is not a {rows}x{cols} matrix of numbers"));
        let m = cam.get(key).and_then(|m| m.as_array()).ok_or_else(bad)?;
        if m.len() < rows {
            return Err(bad());
        }
        let mut out = Vec::with_capacity(rows * cols);
        for row in &m[..rows] {
            let row = row.as_array().filter(|r| r.len() == cols).ok_or_else(bad)?;
            for x in row {
                out.push(x.as_f64().filter(|x| x.is_finite()).ok_or_else(bad)?);
            }
        }
        Ok(out)
    };
    let mut cameras = Vec::new();
    for (name, cam) in cams {
        let k = matrix(name, "cam2img", 3, 3, cam)?;
        let m = matrix(name, "lidar2cam", 3, 4, cam)?;
        if [k[3], k[6], k[7]] != [0.0; 3] || k[8] != 1.0 {
            return Err(Error::calib(
                path,
                format!("{name}.cam2img is not of the form [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"),
            ));
        }
        check_intrinsics(path, name, k[0], k[4], k[2], k[5])?;
        if let Some(row) = cam.get("lidar2cam").and_then(|m| m.as_array()).and_then(|m| m.get(3)) {
            if row
                .as_array()
                .and_then(|r| r.iter().map(|x| x.as_f64()).collect::<Option<Vec<f64>>>())
                != Some(vec![0.0, 0.0, 0.0, 1.0])
            {
                return Err(Error::calib(
                    path,
                    format!("{name}.lidar2cam's last row is not [0, 0, 0, 1]"),
                ));
            }
        }
        let cam_from_lidar =
            checked_rigid_3x4(path, &format!("{name}.lidar2cam"), &m.try_into().unwrap())?;
        let c = CameraCalib {
            name: name.clone(),
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            image_size: None,
            cam_from_lidar: Some(cam_from_lidar),
        };
        c.intrinsics(1, 1).map_err(|err| Error::calib(path, format!("{name}: {err}")))?;
        cameras.push(c);
    }
    if cameras.is_empty() {
        return Err(Error::calib(path, "no cameras"));
    }
    Ok(Calibration { kind: CalibKind::NuScenes, source: path.to_path_buf(), cameras })
}

/// The camera image file name of a nuScenes calib.json camera, if it names one.
pub fn nuscenes_image_name(path: &Path, camera: &str) -> Result<String> {
    let v = read_json(path)?;
    let key = format!("cameras.{camera}.img_path");
    let name = v
        .pointer(&format!("/cameras/{camera}/img_path"))
        .and_then(|p| p.as_str())
        .ok_or_else(|| Error::calib(path, format!("no {key}")))?;
    inside_dataset(path, &key, name)
}

/// The LiDAR file name of a nuScenes calib.json.
pub fn nuscenes_lidar_name(path: &Path) -> Result<String> {
    let v = read_json(path)?;
    let name = v
        .get("lidar_path")
        .and_then(|p| p.as_str())
        .ok_or_else(|| Error::calib(path, "no 'lidar_path'"))?;
    inside_dataset(path, "lidar_path", name)
}

/// A file name a dataset file gives (`key` of `path`), which must stay inside the dataset's
/// folder: relative, without `..` (an absolute path or `../../..` would read any file).
fn inside_dataset(path: &Path, key: &str, name: &str) -> Result<String> {
    let inside = !name.is_empty()
        && Path::new(name)
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_) | std::path::Component::CurDir));
    if !inside {
        return Err(Error::calib(path, format!("'{key}' = {:?} leaves the dataset's folder: a path relative to it, without '..', is expected", name)));
    }
    Ok(name.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn tmp(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("vp2p-calib-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    const P: &str = "7.2e+02 0 6.1e+02 {T} 0 7.2e+02 1.7e+02 0 0 0 1 0";
    const TR: &str = "0 -1 0 0.1 0 0 -1 -0.2 1 0 0 -0.3";

    #[test]
    fn odometry_baseline_and_extrinsic() {
        let text = format!(
            "P0: {}\nP1: {}\nP2: {}\nP3: {}\nTr: {TR}\n",
            P.replace("{T}", "0"),
            P.replace("{T}", "-3.6e+02"),
            P.replace("{T}", "4.32e+01"),
            P.replace("{T}", "-3.6e+02")
        );
        let c = Calibration::read(&tmp("calib.txt", &text)).unwrap();
        assert_eq!(c.kind, CalibKind::KittiOdometry);
        let c0 = c.camera("0").unwrap().cam_from_lidar.unwrap();
        let c2 = c.camera("2").unwrap().cam_from_lidar.unwrap();
        // LiDAR forward (x) maps to camera forward (z); the cameras differ by the baseline.
        let p = Point3::new(10.0, 0.0, 0.0);
        assert!((c0 * p - Point3::new(0.1, -0.2, 9.7)).norm() < 1e-9);
        assert!(((c2 * p - c0 * p).x - 43.2 / 720.0).abs() < 1e-9);
        assert!(c.camera("7").is_err());
    }

    #[test]
    fn bad_calibrations_get_errors() {
        let p = tmp("short.txt", &format!("P0: 1 2 3\nTr: {TR}\n"));
        assert!(matches!(Calibration::read(&p), Err(Error::Malformed { line: 1, .. })));
        let p = tmp("nan.txt", &format!("P0: {}\nP1: x\nTr: {TR}\n", P.replace("{T}", "0")));
        assert!(matches!(Calibration::read(&p), Err(Error::Malformed { line: 2, .. })));
        let p = tmp("none.txt", "hello: world\n");
        assert!(matches!(Calibration::read(&p), Err(Error::Calibration { .. })));
        let p = tmp("neg.txt", "fx: -1\nfy: 1\ncx: 0\ncy: 0\nwidth: 10\nheight: 10\n");
        assert!(matches!(Calibration::read(&p), Err(Error::Calibration { .. })));
        let p = tmp("bad.json", "{\"cameras\": {\"CAM_FRONT\": {\"cam2img\": [[1, 0]]}}}");
        assert!(matches!(Calibration::read(&p), Err(Error::Calibration { .. })));
        let p = tmp("broken.json", "{");
        assert!(matches!(Calibration::read(&p), Err(Error::Calibration { .. })));
    }

    #[test]
    fn calibrations_without_meaning_are_refused() {
        let odo = |tr: &str, p2: &str| {
            format!(
                "P0: {}\nP1: {}\nP2: {p2}\nP3: {}\nTr: {tr}\n",
                P.replace("{T}", "0"),
                P.replace("{T}", "0"),
                P.replace("{T}", "0")
            )
        };
        let good_p = P.replace("{T}", "0");
        // A rotation printed with a few digits passes (and is made exact)...
        let rounded =
            "0.0004 -0.99997 -0.0072 0.1 0.0105 0.0072 -0.99992 -0.2 0.99994 0.0003 0.0105 -0.3";
        let c = Calibration::read(&tmp("rounded.txt", &odo(rounded, &good_p))).unwrap();
        let r = c.camera("0").unwrap().cam_from_lidar.unwrap().rotation.to_rotation_matrix();
        assert!((r.matrix().transpose() * r.matrix() - Matrix3::identity()).abs().max() < 1e-12);
        // ...a scaled or sheared one, or a reflection, is refused, naming the key.
        for (name, tr, what) in [
            (
                "scaled.txt",
                "0 -2 0 0.1 0 0 -1 -0.2 1 0 0 -0.3",
                "'Tr' is not a rotation: R^T R differs from the identity by 3.000e0",
            ),
            ("shear.txt", "0 -1 0.1 0.1 0 0 -1 -0.2 1 0 0 -0.3", "'Tr' is not a rotation"),
            (
                "mirror.txt",
                "0 1 0 0.1 0 0 -1 -0.2 1 0 0 -0.3",
                "'Tr' is not a rotation: its determinant is -1.000000, not +1",
            ),
            ("zero.txt", "0 0 0 0.1 0 0 0 -0.2 0 0 0 -0.3", "'Tr' is not a rotation"),
        ] {
            let e = Calibration::read(&tmp(name, &odo(tr, &good_p))).unwrap_err();
            assert!(matches!(e, Error::Calibration { .. }), "{e}");
            assert!(e.to_string().contains(name) && e.to_string().contains(what), "{e}");
        }
        // Focal lengths outside [1, 1e6] pixels, a principal point beyond 1e6 pixels.
        for (name, p2) in [
            ("tiny-f.txt", "1e-300 0 600 0 0 1e-300 170 0 0 0 1 0"),
            ("huge-f.txt", "1e7 0 600 0 0 1e7 170 0 0 0 1 0"),
            ("far-c.txt", "700 0 1e9 0 0 700 170 0 0 0 1 0"),
        ] {
            let e = Calibration::read(&tmp(name, &odo(TR, p2))).unwrap_err();
            assert!(e.to_string().contains(name) && e.to_string().contains("'P2'"), "{e}");
        }
        let p = tmp(
            "plain-f.txt",
            "fx: 1e-300\nfy: 1e-300\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n",
        );
        assert!(
            Calibration::read(&p)
                .unwrap_err()
                .to_string()
                .contains("focal length fx = 1e-300 pixels is outside [1, 1e6]"),
            "plain files too"
        );
        let p = tmp("plain-r.txt", "fx: 500\nfy: 500\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\ncam_from_lidar: 1 0 0 0 0 1 0 0 0 0 2 0\n");
        assert!(Calibration::read(&p)
            .unwrap_err()
            .to_string()
            .contains("'cam_from_lidar' is not a rotation"));
        // A key given twice.
        let twice = format!("{}Tr: {TR}\n", odo(TR, &good_p));
        let e = Calibration::read(&tmp("twice.txt", &twice)).unwrap_err();
        assert!(matches!(e, Error::Malformed { line: 6, .. }), "{e}");
        assert!(e.to_string().contains("'Tr' is given twice (lines 5 and 6)"), "{e}");
        let raw = tmp_raw("raw-twice", "R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\nR: 1 0 0 0 1 0 0 0 1\n");
        assert!(Calibration::read(&raw).unwrap_err().to_string().contains("'R' is given twice"));
        let raw = tmp_raw("raw-bad-r", "R: 1 0 0 0 1 0 0 0 -1\nT: 0 0 0\n");
        assert!(Calibration::read(&raw).unwrap_err().to_string().contains("'R' is not a rotation"));
        assert!(Calibration::read(&tmp_raw("raw-good", "R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")).is_ok());
        // nuScenes: duplicate JSON keys, a lidar2cam that is no rigid transform, an odd cam2img.
        let cam = |k: &str, m: &str| format!("{{\"cam2img\": {k}, \"lidar2cam\": {m}}}");
        let k = "[[1266, 0, 816], [0, 1266, 491], [0, 0, 1]]";
        let m = "[[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]";
        let json = |cams: &str| format!("{{\"cameras\": {{{cams}}}}}");
        assert!(Calibration::read(&tmp(
            "nu.json",
            &json(&format!("\"CAM_FRONT\": {}", cam(k, m)))
        ))
        .is_ok());
        let dup = json(&format!("\"CAM_FRONT\": {}, \"CAM_FRONT\": {}", cam(k, m), cam(k, m)));
        let e = Calibration::read(&tmp("nu-dup.json", &dup)).unwrap_err().to_string();
        assert!(e.contains("invalid JSON: the key 'CAM_FRONT' is given twice"), "{e}");
        let scaled = "[[0, -3, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]";
        let e = Calibration::read(&tmp(
            "nu-r.json",
            &json(&format!("\"CAM_FRONT\": {}", cam(k, scaled))),
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("CAM_FRONT.lidar2cam is not a rotation"), "{e}");
        let row = "[[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 1, 1]]";
        let e = Calibration::read(&tmp(
            "nu-row.json",
            &json(&format!("\"CAM_FRONT\": {}", cam(k, row))),
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("last row is not [0, 0, 0, 1]"), "{e}");
        let k2 = "[[1266, 0, 816], [0, 1266, 491], [0, 0, 2]]";
        let e =
            Calibration::read(&tmp("nu-k.json", &json(&format!("\"CAM_FRONT\": {}", cam(k2, m)))))
                .unwrap_err()
                .to_string();
        assert!(e.contains("CAM_FRONT.cam2img is not of the form"), "{e}");
    }

    /// A KITTI raw date folder with the given calib_velo_to_cam.txt.
    fn tmp_raw(name: &str, velo: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("vp2p-calib-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = P.replace("{T}", "0");
        std::fs::write(
            dir.join("calib_cam_to_cam.txt"),
            format!("calib_time: 09-Jan-2012 13:57:47\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_00: {p}\nP_rect_01: {p}\nP_rect_02: {p}\nP_rect_03: {p}\n"),
        )
        .unwrap();
        std::fs::write(dir.join("calib_velo_to_cam.txt"), velo).unwrap();
        dir
    }

    #[test]
    fn calibrations_are_read_within_bounds_and_from_regular_files_only() {
        let p = tmp("huge.txt", "");
        let f = std::fs::File::create(&p).unwrap();
        f.set_len(Limits::DEFAULT.max_text_bytes + 1).unwrap(); // sparse: no disk used
        let e = Calibration::read(&p).unwrap_err();
        assert!(matches!(e, Error::TooLarge { .. }), "{e}");
        assert!(
            e.to_string().contains("huge.txt: too large")
                && e.to_string().contains("a calibration"),
            "{e}"
        );
        let e = Calibration::read(Path::new("/dev/zero")).unwrap_err();
        assert!(matches!(e, Error::NotRegularFile { .. }), "{e}");
        std::fs::remove_file(&p).ok();
    }

    #[test]
    fn a_utf8_bom_is_accepted_in_calibration_files() {
        let text = "fx: 500\nfy: 510\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n";
        let c = Calibration::read(&tmp("bom.txt", &format!("\u{FEFF}{text}"))).unwrap();
        assert_eq!(c.kind, CalibKind::Plain);
        let dir = tmp_raw("bom-raw", &format!("\u{FEFF}R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n"));
        assert_eq!(Calibration::read(&dir).unwrap().kind, CalibKind::KittiRaw);
    }

    #[test]
    fn intrinsics_checked_against_the_image_and_s_rect_not_saturated() {
        let cam = CameraCalib {
            name: "2".into(),
            fx: 721.5,
            fy: 721.5,
            cx: 1e5,
            cy: 172.9,
            image_size: None,
            cam_from_lidar: None,
        };
        let e = cam.intrinsics_for_image(1242, 375).unwrap_err().to_string();
        assert!(e.contains("principal point") && e.contains("1242x375"), "{e}");
        let tiny = CameraCalib { cx: 600.0, fx: 2.0, ..cam.clone() };
        assert!(tiny
            .intrinsics_for_image(1242, 375)
            .unwrap_err()
            .to_string()
            .contains("focal length fx"));
        let good = CameraCalib { cx: 609.6, ..cam };
        assert!(good.intrinsics_for_image(1242, 375).is_ok());
        // A plain file stating its size is checked on reading.
        let e = Calibration::read(&tmp(
            "far-cx-sized.txt",
            "fx: 721.5\nfy: 721.5\ncx: 100000\ncy: 172.9\nwidth: 1242\nheight: 375\n",
        ))
        .unwrap_err();
        assert!(e.to_string().contains("principal point"), "{e}");
        // S_rect of 1e12: refused, not cast to 4294967295 pixels.
        let dir = tmp_raw("s-rect", "R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n");
        let c2c = dir.join("calib_cam_to_cam.txt");
        let text = std::fs::read_to_string(&c2c).unwrap();
        std::fs::write(&c2c, format!("{text}S_rect_02: 1e12 3.75e+02\n")).unwrap();
        let e = Calibration::read(&dir).unwrap_err().to_string();
        assert!(e.contains("S_rect_02") && e.contains("calib_cam_to_cam.txt"), "{e}");
    }

    #[test]
    fn nuscenes_paths_outside_the_dataset_are_refused() {
        for (bad, ok) in [
            ("../../../etc/passwd", false),
            ("/etc/passwd", false),
            ("samples/../../x.bin", false),
            ("", false),
            ("samples/LIDAR_TOP/x.bin", true),
        ] {
            let p = tmp(
                "nu-paths.json",
                &format!(
                    r#"{{"lidar_path": {bad:?}, "cameras": {{"CAM_FRONT": {{"img_path": {bad:?}}}}}}}"#
                ),
            );
            for r in [nuscenes_lidar_name(&p), nuscenes_image_name(&p, "CAM_FRONT")] {
                match r {
                    Ok(name) => assert!(ok, "{bad:?} accepted as {name}"),
                    Err(e) => assert!(
                        !ok && e.to_string().contains("leaves the dataset's folder"),
                        "{bad:?}: {e}"
                    ),
                }
            }
        }
    }

    #[test]
    fn plain_intrinsics_file() {
        let p = tmp(
            "cam.txt",
            "# my camera\nfx: 500\nfy: 510\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\ncam_from_lidar: 0 -1 0 0 0 0 -1 0 1 0 0 0\n",
        );
        let c = Calibration::read(&p).unwrap();
        assert_eq!(c.kind, CalibKind::Plain);
        let cam = c.camera(c.default_camera()).unwrap();
        assert_eq!(cam.image_size, Some((640, 480)));
        assert!(cam.cam_from_lidar.is_some());
    }
}
