//! Image decoding (PNG, JPEG) within the size limits, under either name.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::image::{read_image, read_image_size};
use vp2p_fuzz::{check, scratch_file};

fuzz_target!(|data: &[u8]| {
    for name in ["input.png", "input.jpg"] {
        let path = scratch_file(name, data);
        let size = check(&path, read_image_size(&path));
        if let Some(image) = check(&path, read_image(&path)) {
            assert_eq!(size, Some(image.dimensions()), "the header's size and the decoded size differ");
        }
    }
});
