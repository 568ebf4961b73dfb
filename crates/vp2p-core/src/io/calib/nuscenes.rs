//! The nuScenes sample's `calib.json`: per camera `cam2img` (3x3) and `lidar2cam` (4x4), and
//! the image and LiDAR file names it gives.

use std::path::Path;

use super::check::{check_intrinsics, checked_rigid_3x4};
use super::entries::read_json;
use super::{CalibKind, Calibration, CameraCalib};
use crate::error::{Error, Result};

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
