//! Dataset-layout discovery (KITTI odometry, raw, object, nuScenes sample) on a folder made
//! from the input (see `vp2p_fuzz::tree`), and the loading of its first frames.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::io::Dataset;
use vp2p_fuzz::{check, tree};

fuzz_target!(|data: &[u8]| {
    let root = tree::materialize("dataset", data);
    if let Some(dataset) = check(&root, Dataset::open(&root)) {
        let _ = dataset.sequences();
        for frame in dataset.frames().iter().take(2) {
            let _ = dataset.load(frame, dataset.kind.default_camera());
        }
    }
});
