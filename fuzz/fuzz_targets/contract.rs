//! The model contract check: a model's inputs, outputs and metadata (see
//! `vp2p_fuzz::signature`) against this build's plan and pair settings.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use vp2p_core::network::contract::check_contract;
use vp2p_fuzz::{check, signature};

fuzz_target!(|data: &[u8]| {
    let (inputs, outputs, metadata) = signature::decode(&String::from_utf8_lossy(data));
    let path = Path::new("model.onnx");
    if let Some(contract) = check(path, check_contract(path, &inputs, &outputs, &metadata)) {
        let _ = contract.grid_size();
    }
});
