//! The nuScenes sample's `calib.json`, and the file names it gives.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::calib::{nuscenes_image_name, nuscenes_lidar_name};
use vp2p_core::io::Calibration;
use vp2p_fuzz::{check, scratch_file};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("calib.json", data);
    if let Some(calib) = check(&path, Calibration::read(&path)) {
        for camera in &calib.cameras {
            check(&path, nuscenes_image_name(&path, &camera.name));
        }
        check(&path, nuscenes_lidar_name(&path));
    }
});
