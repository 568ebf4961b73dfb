//! Text calibrations, told apart by their content: KITTI odometry `calib.txt`, KITTI object
//! `calib/NNNNNN.txt`, plain intrinsics files.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::Calibration;
use vp2p_fuzz::{check, scratch_file};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("calib.txt", data);
    if let Some(calib) = check(&path, Calibration::read(&path)) {
        let _ = calib.camera(calib.default_camera()).map(|c| c.intrinsics(1242, 375));
    }
});
