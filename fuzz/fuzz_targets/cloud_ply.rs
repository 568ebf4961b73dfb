//! PLY clouds: ascii, binary little- and big-endian.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::cloud::read_cloud;
use vp2p_fuzz::{check_cloud, scratch_file};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("input.ply", data);
    check_cloud(&path, read_cloud(&path));
});
