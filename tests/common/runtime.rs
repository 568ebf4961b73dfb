//! Test helper, included by path (`#[path]`) in the test crates that load models: whether ONNX
//! Runtime is there, and which model file to test.

use std::path::{Path, PathBuf};

/// Whether ONNX Runtime loads. Without it: a message and `false` (the caller skips), unless
/// `VP2P_REQUIRE_ORT` is set (`make test` sets it), where the test fails with the reason.
pub fn have_runtime() -> bool {
    match vp2p_core::network::runtime::locate_library() {
        Ok(_) => true,
        Err(e) if std::env::var_os("VP2P_REQUIRE_ORT").is_none() => {
            eprintln!("skipped: {e}");
            false
        }
        Err(e) => panic!("VP2P_REQUIRE_ORT is set but {e}"),
    }
}

/// The model under test: `VP2P_TEST_MODEL`, or the default `models/vp2p-small.onnx` of the
/// workspace that `manifest_dir` (the including crate's `CARGO_MANIFEST_DIR`) belongs to;
/// `None`, with a message, when that file is absent.
pub fn test_model(manifest_dir: &str) -> Option<PathBuf> {
    let p = std::env::var_os("VP2P_TEST_MODEL").map(PathBuf::from).unwrap_or_else(|| {
        let root = Path::new(manifest_dir)
            .ancestors()
            .find(|a| a.join("Cargo.lock").is_file())
            .unwrap_or(Path::new(manifest_dir));
        root.join("models/vp2p-small.onnx")
    });
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("skipped: no model at {} (set VP2P_TEST_MODEL)", p.display());
        None
    }
}
