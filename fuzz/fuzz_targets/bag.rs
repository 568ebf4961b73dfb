//! Recordings (MCAP, ROS 2 messages): the container, then every message decoded as its topic's
//! type, then the image and scan topics paired and loaded as frames (the camera from the first
//! CameraInfo topic, or a fixed one).
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::bag::frames::{self, BagPairs};
use vp2p_core::io::bag::messages::MessageKind;
use vp2p_core::io::bag::Bag;
use vp2p_core::io::distortion::{Distortion, LensCamera};
use vp2p_core::io::Limits;
use vp2p_fuzz::check;

fuzz_target!(|data: &[u8]| {
    let path = vp2p_fuzz::scratch().join("fuzz.mcap");
    let Some(bag) = check(&path, Bag::from_bytes(&path, data.to_vec())) else { return };
    let of = |kind: &dyn Fn(MessageKind) -> bool| -> Vec<String> {
        bag.topics
            .iter()
            .filter(|t| t.readable() && t.kind.is_some_and(kind))
            .map(|t| t.name.clone())
            .collect()
    };
    let camera = of(&|k| k == MessageKind::CameraInfo)
        .first()
        .and_then(|t| check(&path, frames::camera_from_topic(&bag, t)))
        .unwrap_or(LensCamera {
            fx: 5.0,
            fy: 5.0,
            cx: 3.0,
            cy: 2.0,
            image_size: None,
            distortion: Distortion::None,
        });
    let _ = check(&path, frames::static_transforms(&bag));
    let limits = Limits {
        max_image_side: 256,
        max_image_pixels: 1 << 14,
        max_cloud_points: 1 << 14,
        ..Limits::DEFAULT
    };
    for image in of(&|k| k.is_image()) {
        for cloud in of(&|k| k == MessageKind::PointCloud2) {
            let Some(pairs) = check(&path, BagPairs::new(&bag, &image, &cloud, 50_000_000)) else {
                continue;
            };
            if let Some(loaded) =
                check(&path, frames::load_pairs(&bag, &pairs.pairs, &camera, "camera", &limits))
            {
                for l in &loaded {
                    let c = &l.frame.cloud;
                    assert!(!c.xyz.is_empty() && c.xyz.len() == c.intensity.len());
                    assert!(c.xyz.iter().flatten().chain(&c.intensity).all(|v| v.is_finite()));
                }
            }
        }
    }
});
