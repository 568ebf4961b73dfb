//! A bench's `pairs.csv` when resuming: its records, the torn tail.
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::benchmark::resume::ResumeState;
use vp2p_fuzz::{check, scratch_file};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("pairs.csv", data);
    if let Some(state) = check(&path, ResumeState::read(&path)) {
        assert!(state.valid_len <= data.len() as u64);
        let _ = state.done();
    }
});
