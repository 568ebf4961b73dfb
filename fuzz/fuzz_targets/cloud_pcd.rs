//! PCD clouds: `DATA ascii`, `binary` and `binary_compressed`.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::cloud::read_cloud;
use vp2p_fuzz::{check_cloud, scratch_file};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("input.pcd", data);
    check_cloud(&path, read_cloud(&path));
});
