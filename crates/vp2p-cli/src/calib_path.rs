//! What `--calib` (and `--initial`) name: a calibration file or folder, a KITTI raw drive
//! folder standing for its date folder.

use std::path::PathBuf;

/// The calibration `--calib` names: a KITTI raw drive folder (`DATE/DRIVE_sync`) stands for its
/// date folder, which holds the drive's calibration files, as `vp2p inspect` and `vp2p bench`
/// take it; anything else as it is.
pub fn calibration_path(calib: &std::path::Path) -> PathBuf {
    let is_drive = calib.join("velodyne_points").is_dir() || calib.join("image_02").is_dir();
    match calib.parent() {
        Some(date)
            if calib.is_dir()
                && is_drive
                && !calib.join("calib_cam_to_cam.txt").exists()
                && date.join("calib_cam_to_cam.txt").is_file() =>
        {
            date.to_path_buf()
        }
        _ => calib.to_path_buf(),
    }
}
