//! KITTI raw date folder: `calib_cam_to_cam.txt` (`P_rect_0i`, `S_rect_0i`, `R_rect_00`) and
//! `calib_velo_to_cam.txt` (`R`, `T`).

use std::path::Path;

use nalgebra::Vector3;

use super::entries::Entries;
use super::kitti::{kitti_cameras, rotation9};
use super::{CalibKind, Calibration, MAX_IMAGE_SIDE};
use crate::error::{Error, Result};
use crate::geometry::rigid_from_parts;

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
