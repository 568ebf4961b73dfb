//! The CDR decoders of the ROS 2 messages vp2p reads, on any bytes; a PointCloud2 that decodes
//! is unpacked, an image that decodes is converted, a CameraInfo made a camera.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;
use vp2p_core::io::bag::{camera_info, image_msg, messages, pointcloud2};
use vp2p_core::io::Limits;

fuzz_target!(|data: &[u8]| {
    let limits = Limits { max_image_side: 256, max_image_pixels: 1 << 14, ..Limits::DEFAULT };
    let _ = messages::read_header(data);
    if let Ok(m) = messages::read_image(data) {
        let _ = image_msg::raw_to_rgb(&m, Path::new("m"), &limits);
    }
    if let Ok(m) = messages::read_compressed_image(data) {
        let _ = image_msg::compressed_to_rgb(&m, Path::new("m"), &limits);
    }
    if let Ok(m) = messages::read_point_cloud2(data) {
        if let Ok(u) = pointcloud2::unpack(&m, 1 << 14) {
            assert!(u.cloud.xyz.iter().flatten().all(|v| v.is_finite()));
        }
    }
    if let Ok(m) = messages::read_camera_info(data) {
        if let Ok(c) = camera_info::lens_camera(&m) {
            assert!(c.fx > 0.0 && c.fy > 0.0);
        }
    }
    let _ = messages::read_tf_message(data);
});
