//! Embeds the default model (`models/vp2p-small.onnx`) when it exists at build time: sets the
//! cfg `vp2p_default_model` and `VP2P_DEFAULT_MODEL` (its path) for `include_bytes!`.

use std::path::PathBuf;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(vp2p_default_model)");
    let manifest =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let model = manifest.join("../../models/vp2p-small.onnx");
    // Watched whether or not it exists, so adding the model rebuilds the binary.
    println!("cargo::rerun-if-changed={}", model.display());
    if model.is_file() {
        let abs = model.canonicalize().unwrap_or(model);
        println!("cargo::rustc-cfg=vp2p_default_model");
        println!("cargo::rustc-env=VP2P_DEFAULT_MODEL={}", abs.display());
    }
}
