//! Plain `key: value` calibration: `fx fy cx cy width height`, optional `cam_from_lidar` (12
//! numbers, `[R t]` row-major).

use super::check::check_intrinsics;
use super::entries::Entries;
use super::{CalibKind, Calibration, CameraCalib, MAX_IMAGE_SIDE};
use crate::error::{Error, Result};

pub(super) fn read_plain_entries(e: &Entries) -> Result<Calibration> {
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
