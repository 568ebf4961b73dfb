//! A KITTI raw date folder's calibration: `calib_cam_to_cam.txt`, then a NUL byte, then
//! `calib_velo_to_cam.txt`.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::Calibration;
use vp2p_fuzz::{check, scratch};

fuzz_target!(|data: &[u8]| {
    let (cam, velo) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let dir = scratch().join("raw");
    std::fs::create_dir_all(&dir).expect("a calibration folder");
    std::fs::write(dir.join("calib_cam_to_cam.txt"), cam).expect("a calibration file");
    std::fs::write(dir.join("calib_velo_to_cam.txt"), velo).expect("a calibration file");
    check(&dir, Calibration::read(&dir));
});
