//! `--initial` of `vp2p register` and `vp2p calibrate`: a starting pose read from a calibration
//! (its camera's extrinsic) or from a pose JSON (`cam_from_lidar` rows, or `rotation` and
//! `translation`), its rotation checked as a calibration's is.

use std::path::Path;

use anyhow::{Context, Result};
use serde_json::Value;
use vp2p_core::io::calib::check_rotation;
use vp2p_core::io::Calibration;
use vp2p_core::names::Shown;
use vp2p_core::Rigid3;

/// Reads `--initial`: a calibration's extrinsic for `camera`, or a JSON pose.
pub fn read_initial(path: &Path, camera: &str) -> Result<Rigid3> {
    let is_json = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if is_json {
        let text = vp2p_core::io::file::read_text(path, 1 << 20, "pose")?;
        let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
        let v: Value =
            serde_json::from_str(text).with_context(|| format!("{}: not JSON", path.shown()))?;
        if v.get("cam2img").is_none()
            && (v.get("cam_from_lidar").is_some() || v.get("rotation").is_some())
        {
            return pose_from_json(path, &v)
                .with_context(|| format!("{}: not a pose", path.shown()));
        }
    }
    let calib = Calibration::read(&crate::calib_path::calibration_path(path))?;
    let cam = calib.camera(camera).or_else(|_| calib.camera(calib.default_camera()))?;
    cam.cam_from_lidar.with_context(|| {
        format!("{}: the calibration holds no extrinsic for camera {camera}", path.shown())
    })
}

fn pose_from_json(path: &Path, v: &Value) -> Result<Rigid3> {
    let rows = |v: &Value, n: usize, m: usize| -> Result<Vec<f64>> {
        let r = v.as_array().filter(|r| r.len() == n).context("wrong number of rows")?;
        let mut out = Vec::new();
        for row in r {
            let row = row.as_array().filter(|c| c.len() == m).context("wrong number of columns")?;
            for x in row {
                out.push(
                    x.as_f64()
                        .filter(|x| x.is_finite())
                        .context("a value that is not a finite number")?,
                );
            }
        }
        Ok(out)
    };
    let (r, t) = if let Some(m) = v.get("cam_from_lidar") {
        let m = rows(m, 4, 4)
            .or_else(|_| rows(m, 3, 4))
            .context("cam_from_lidar: expected 4x4 (or 3x4) rows")?;
        (vec![m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]], vec![m[3], m[7], m[11]])
    } else {
        let r = rows(&v["rotation"], 3, 3).context("rotation: expected 3x3 rows")?;
        let t = v["translation"]
            .as_array()
            .filter(|t| t.len() == 3)
            .context("translation: expected 3 numbers")?;
        let t: Vec<f64> = t
            .iter()
            .map(|x| x.as_f64().filter(|x| x.is_finite()))
            .collect::<Option<_>>()
            .context("translation: a value that is not a finite number")?;
        (r, t)
    };
    let rot = nalgebra::Matrix3::from_row_slice(&r);
    check_rotation(path, "the pose's rotation", &rot)?;
    Ok(vp2p_core::geometry::rigid_from_parts(&rot, &nalgebra::Vector3::new(t[0], t[1], t[2])))
}
