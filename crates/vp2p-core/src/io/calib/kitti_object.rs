//! KITTI object `calib/NNNNNN.txt`: `P0..P3`, `R0_rect` and `Tr_velo_to_cam`.

use nalgebra::Vector3;

use super::entries::Entries;
use super::kitti::{kitti_cameras, rotation9};
use super::{CalibKind, Calibration};
use crate::error::Result;
use crate::geometry::rigid_from_parts;

pub(super) fn read_kitti_object_entries(e: &Entries) -> Result<Calibration> {
    let r0 = rigid_from_parts(&rotation9(e, "R0_rect")?, &Vector3::zeros());
    let tr = e.rigid("Tr_velo_to_cam")?;
    let cameras = kitti_cameras(e, |i| format!("P{i}"), r0 * tr)?;
    Ok(Calibration { kind: CalibKind::KittiObject, source: e.path.clone(), cameras })
}
