//! Shared helpers of the workspace integration tests.

use std::path::PathBuf;

/// `../shared/data` beside the project, or `None` (with a message) when it is absent, so tests
/// that need the real frames skip on a checkout without them.
pub fn shared_data(test: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("shared").join("data");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "skipping {test}: ../shared/data is absent (the real KITTI and nuScenes sample frames)"
        );
        None
    }
}
