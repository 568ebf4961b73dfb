//! Image decoding (PNG, JPEG) within the size limits, under either name. Decoding runs under a
//! cap of 2^22 pixels (the default's 2^26 lets a 664-byte JPEG decode 20 million pixels, a
//! bounded but slow unit); the size check itself under the default limits.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::image::{read_image_size, read_image_with};
use vp2p_core::io::Limits;
use vp2p_fuzz::{check, scratch_file};

fuzz_target!(|data: &[u8]| {
    for name in ["input.png", "input.jpg"] {
        let path = scratch_file(name, data);
        let size = check(&path, read_image_size(&path));
        let limits = Limits { max_image_pixels: 1 << 22, ..Limits::DEFAULT };
        if let Some(image) = check(&path, read_image_with(&path, &limits)) {
            assert_eq!(
                size,
                Some(image.dimensions()),
                "the header's size and the decoded size differ"
            );
        }
    }
});
