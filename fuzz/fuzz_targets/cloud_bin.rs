//! KITTI velodyne `.bin` and nuScenes `.pcd.bin` clouds.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::cloud::{read_cloud_as, CloudFormat};
use vp2p_fuzz::{check_cloud, scratch_file};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("input.bin", data);
    check_cloud(&path, read_cloud_as(&path, CloudFormat::KittiBin));
    check_cloud(&path, read_cloud_as(&path, CloudFormat::NuScenesBin));
});
