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

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::text::{key_values, parse_floats};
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
            for (name, f) in [("calib.json", read_nuscenes as fn(&Path) -> Result<Self>), ("calib.txt", read_text)] {
                if path.join(name).is_file() {
                    return f(&path.join(name));
                }
            }
            return Err(Error::calib(path, "folder holds no calib_cam_to_cam.txt, calib.json or calib.txt"));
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
            Error::calib(&self.source, format!("no camera '{name}' (cameras: {})", names.join(", ")))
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

fn read_to_string(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|_| Error::calib(path, "not a text file"))
}

/// Numeric `key: values` of a text calibration (lines that are not numeric are kept out).
struct Entries {
    path: PathBuf,
    items: Vec<(usize, String, String)>,
}

impl Entries {
    fn read(path: &Path) -> Result<Self> {
        Ok(Self { path: path.to_path_buf(), items: key_values(&read_to_string(path)?) })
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
        Err(Error::calib(path, "a KITTI raw calib_cam_to_cam.txt must be read with its folder's calib_velo_to_cam.txt"))
    } else {
        Err(Error::calib(path, "not a known calibration (no 'Tr', 'Tr_velo_to_cam' or 'fx' entry)"))
    }
}

/// Splits a rectified 3x4 projection into its camera intrinsics and hidden translation
/// `K^-1 P[:, 3]`.
fn split_projection(path: &Path, key: &str, p: &[f64; 12]) -> Result<(CameraCalib, Vector3<f64>)> {
    let k = Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]);
    let ok = k[(1, 0)] == 0.0 && k[(2, 0)] == 0.0 && k[(2, 1)] == 0.0 && (k[(2, 2)] - 1.0).abs() < 1e-9;
    if !ok {
        return Err(Error::calib(path, format!("'{key}' is not of the form K [I | t] with K upper triangular")));
    }
    let kinv = k.try_inverse().ok_or_else(|| Error::calib(path, format!("'{key}' has a singular K")))?;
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
    cam.intrinsics(1, 1).map_err(|err| Error::calib(path, format!("'{key}': {err}")))?;
    Ok((cam, t))
}

fn translation(t: Vector3<f64>) -> Rigid3 {
    Rigid3::translation(t.x, t.y, t.z)
}

/// KITTI cameras 0-3 from `P{prefix}i` projections and the rectified-cam0-from-LiDAR transform.
fn kitti_cameras(e: &Entries, key_of: impl Fn(usize) -> String, cam0_from_lidar: Rigid3) -> Result<Vec<CameraCalib>> {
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
    let tr = rigid_from_3x4(&e.mat3x4("Tr")?);
    let cameras = kitti_cameras(e, |i| format!("P{i}"), tr)?;
    Ok(Calibration { kind: CalibKind::KittiOdometry, source: e.path.clone(), cameras })
}

fn rotation9(e: &Entries, key: &str) -> Result<Matrix3<f64>> {
    let r = e.floats(key, 9)?;
    Ok(Matrix3::from_row_slice(&r))
}

fn read_kitti_object_entries(e: &Entries) -> Result<Calibration> {
    let r0 = rigid_from_parts(&rotation9(e, "R0_rect")?, &Vector3::zeros());
    let tr = rigid_from_3x4(&e.mat3x4("Tr_velo_to_cam")?);
    let cameras = kitti_cameras(e, |i| format!("P{i}"), r0 * tr)?;
    Ok(Calibration { kind: CalibKind::KittiObject, source: e.path.clone(), cameras })
}

/// Reads a KITTI raw date folder's `calib_cam_to_cam.txt` and `calib_velo_to_cam.txt`.
pub fn read_kitti_raw(dir: &Path) -> Result<Calibration> {
    let c2c = Entries::read(&dir.join("calib_cam_to_cam.txt"))?;
    let v2c = Entries::read(&dir.join("calib_velo_to_cam.txt"))?;
    let velo = rigid_from_parts(&rotation9(&v2c, "R")?, &Vector3::from_row_slice(&v2c.floats("T", 3)?));
    let rect = rigid_from_parts(&rotation9(&c2c, "R_rect_00")?, &Vector3::zeros());
    let mut cameras = kitti_cameras(&c2c, |i| format!("P_rect_0{i}"), rect * velo)?;
    for (i, cam) in cameras.iter_mut().enumerate() {
        let key = format!("S_rect_0{i}");
        if c2c.has(&key) {
            let s = c2c.floats(&key, 2)?;
            cam.image_size = Some((s[0].round() as u32, s[1].round() as u32));
        }
    }
    Ok(Calibration { kind: CalibKind::KittiRaw, source: dir.to_path_buf(), cameras })
}

fn read_plain_entries(e: &Entries) -> Result<Calibration> {
    let one = |k: &str| -> Result<f64> { Ok(e.floats(k, 1)?[0]) };
    let size = |k: &str| -> Result<u32> {
        let v = one(k)?;
        if v >= 1.0 && v.fract() == 0.0 && v < 1e6 {
            Ok(v as u32)
        } else {
            Err(Error::calib(&e.path, format!("'{k}' must be a positive whole number of pixels, got {v}")))
        }
    };
    let cam = CameraCalib {
        name: "camera".into(),
        fx: one("fx")?,
        fy: one("fy")?,
        cx: one("cx")?,
        cy: one("cy")?,
        image_size: Some((size("width")?, size("height")?)),
        cam_from_lidar: if e.has("cam_from_lidar") { Some(rigid_from_3x4(&e.mat3x4("cam_from_lidar")?)) } else { None },
    };
    let (w, h) = cam.image_size.unwrap();
    cam.intrinsics(w, h).map_err(|err| Error::calib(&e.path, err.to_string()))?;
    Ok(Calibration { kind: CalibKind::Plain, source: e.path.clone(), cameras: vec![cam] })
}

/// Reads the nuScenes sample's `calib.json` (per camera `cam2img` and `lidar2cam`).
pub fn read_nuscenes(path: &Path) -> Result<Calibration> {
    let text = read_to_string(path)?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|err| Error::calib(path, format!("invalid JSON: {err}")))?;
    let cams = v
        .get("cameras")
        .and_then(|c| c.as_object())
        .ok_or_else(|| Error::calib(path, "no 'cameras' object"))?;
    let matrix = |name: &str, key: &str, rows: usize, cols: usize, cam: &serde_json::Value| -> Result<Vec<f64>> {
        let bad = || Error::calib(path, format!("{name}.{key} is not a {rows}x{cols} matrix of numbers"));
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
        let c = CameraCalib {
            name: name.clone(),
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            image_size: None,
            cam_from_lidar: Some(rigid_from_3x4(&m.try_into().unwrap())),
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
    let v: serde_json::Value = serde_json::from_str(&read_to_string(path)?)
        .map_err(|err| Error::calib(path, format!("invalid JSON: {err}")))?;
    v.pointer(&format!("/cameras/{camera}/img_path"))
        .and_then(|p| p.as_str())
        .map(|s| s.to_string())
        .ok_or_else(|| Error::calib(path, format!("no cameras.{camera}.img_path")))
}

/// The LiDAR file name of a nuScenes calib.json.
pub fn nuscenes_lidar_name(path: &Path) -> Result<String> {
    let v: serde_json::Value = serde_json::from_str(&read_to_string(path)?)
        .map_err(|err| Error::calib(path, format!("invalid JSON: {err}")))?;
    v.get("lidar_path").and_then(|p| p.as_str()).map(|s| s.to_string()).ok_or_else(|| Error::calib(path, "no 'lidar_path'"))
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
