//! KITTI odometry `calib.txt`: `P0..P3` and `Tr` (LiDAR to rectified camera 0).

use super::entries::Entries;
use super::kitti::kitti_cameras;
use super::{CalibKind, Calibration};
use crate::error::Result;

pub(super) fn read_kitti_odometry_entries(e: &Entries) -> Result<Calibration> {
    let tr = e.rigid("Tr")?;
    let cameras = kitti_cameras(e, |i| format!("P{i}"), tr)?;
    Ok(Calibration { kind: CalibKind::KittiOdometry, source: e.path.clone(), cameras })
}
