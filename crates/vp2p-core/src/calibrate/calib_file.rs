//! The result as a calibration file of the drive's own layout, ready for `--calib`.
//!
//! Contract: [`layout_files`] takes the layout's calibration (as [`Calibration::read`] found
//! it: KITTI odometry `calib.txt`, KITTI raw date folder), the camera the result is for, and
//! the estimated `cam_from_lidar` of that camera; it returns `(file name, text)` pairs whose
//! reading gives back that extrinsic for that camera, the other lines of the files unchanged:
//! - odometry: `calib.txt` with `Tr` replaced by `Tr_old * X_old^-1 * X_new` (camera i's
//!   extrinsic is `T_i * Tr`, so `T_i^-1 = Tr_old * X_old^-1`);
//! - raw: `calib_velo_to_cam.txt` with `R`, `T` replaced likewise (`X = T_i R_rect [R T]`),
//!   and `calib_cam_to_cam.txt` as it was, so that the folder is a date folder.
//!
//! Every layout (and one without an extrinsic) also gets [`plain_file`]: the plain format's
//! intrinsics and `cam_from_lidar`.

use std::path::Path;

use crate::error::{Error, Result};
use crate::geometry::{rigid_to_3x4, Intrinsics, Rigid3};
use crate::io::calib::{CalibKind, Calibration};

fn numbers(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.12e}")).collect::<Vec<_>>().join(" ")
}

fn row_major(t: &Rigid3) -> (Vec<f64>, Vec<f64>) {
    let m = rigid_to_3x4(t);
    let r = (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| m[(i, j)]).collect();
    let tr = (0..3).map(|i| m[(i, 3)]).collect();
    (r, tr)
}

/// Replaces the values of `key:` lines (module header); every key must be found once.
fn replace_lines(text: &str, path: &Path, values: &[(&str, String)]) -> Result<String> {
    let mut out = String::new();
    let mut found = vec![false; values.len()];
    for line in text.lines() {
        let key = line.split(':').next().unwrap_or("").trim();
        match values.iter().position(|(k, _)| *k == key) {
            Some(i) if line.contains(':') => {
                found[i] = true;
                out.push_str(&format!("{key}: {}\n", values[i].1));
            }
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    if let Some(i) = found.iter().position(|f| !f) {
        return Err(Error::calib(path, format!("no '{}' line to replace", values[i].0)));
    }
    Ok(out)
}

/// The layout's own calibration files with the new extrinsic (module header).
pub fn layout_files(
    calib: &Calibration,
    camera: &str,
    cam_from_lidar: &Rigid3,
) -> Result<Vec<(String, String)>> {
    let cam = calib.camera(camera)?;
    let Some(old) = cam.cam_from_lidar else { return Ok(Vec::new()) };
    let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| Error::io(p, e));
    let strip_bom = |s: String| s.strip_prefix('\u{feff}').map(str::to_string).unwrap_or(s);
    match calib.kind {
        CalibKind::KittiOdometry => {
            let path = &calib.source;
            let text = strip_bom(read(path)?);
            let tr_new = raw_tr(&text, path)? * old.inverse() * cam_from_lidar;
            let m = rigid_to_3x4(&tr_new);
            let v: Vec<f64> =
                (0..3).flat_map(|i| (0..4).map(move |j| (i, j))).map(|(i, j)| m[(i, j)]).collect();
            Ok(vec![("calib.txt".into(), replace_lines(&text, path, &[("Tr", numbers(&v))])?)])
        }
        CalibKind::KittiRaw => {
            let v2c = calib.source.join("calib_velo_to_cam.txt");
            let c2c = calib.source.join("calib_cam_to_cam.txt");
            let text = strip_bom(read(&v2c)?);
            let velo_old = raw_velo(&text, &v2c)?;
            let velo_new = velo_old * old.inverse() * cam_from_lidar;
            let (r, t) = row_major(&velo_new);
            let new_text = replace_lines(&text, &v2c, &[("R", numbers(&r)), ("T", numbers(&t))])?;
            Ok(vec![
                ("calib_cam_to_cam.txt".into(), read(&c2c)?),
                ("calib_velo_to_cam.txt".into(), new_text),
            ])
        }
        _ => Ok(Vec::new()),
    }
}

fn floats_of(text: &str, path: &Path, key: &str, n: usize) -> Result<Vec<f64>> {
    for line in text.lines() {
        if let Some((k, v)) = line.split_once(':') {
            if k.trim() == key {
                let vals: Vec<f64> = v.split_whitespace().filter_map(|t| t.parse().ok()).collect();
                if vals.len() == n {
                    return Ok(vals);
                }
            }
        }
    }
    Err(Error::calib(path, format!("no '{key}' line of {n} numbers")))
}

fn raw_tr(text: &str, path: &Path) -> Result<Rigid3> {
    let v = floats_of(text, path, "Tr", 12)?;
    Ok(crate::geometry::rigid_from_3x4(&v.try_into().expect("12 numbers")))
}

fn raw_velo(text: &str, path: &Path) -> Result<Rigid3> {
    let r = floats_of(text, path, "R", 9)?;
    let t = floats_of(text, path, "T", 3)?;
    let m = [r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2]];
    Ok(crate::geometry::rigid_from_3x4(&m))
}

/// The plain calibration format: the camera's intrinsics and the extrinsic (module header).
pub fn plain_file(intrinsics: &Intrinsics, cam_from_lidar: &Rigid3) -> String {
    let m = rigid_to_3x4(cam_from_lidar);
    let v: Vec<f64> =
        (0..3).flat_map(|i| (0..4).map(move |j| (i, j))).map(|(i, j)| m[(i, j)]).collect();
    format!(
        "fx: {:.9}\nfy: {:.9}\ncx: {:.9}\ncy: {:.9}\nwidth: {}\nheight: {}\ncam_from_lidar: {}\n",
        intrinsics.fx(),
        intrinsics.fy(),
        intrinsics.cx(),
        intrinsics.cy(),
        intrinsics.width(),
        intrinsics.height(),
        numbers(&v)
    )
}
