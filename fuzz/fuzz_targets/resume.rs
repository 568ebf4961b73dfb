//! A bench's `pairs.csv` when resuming: its records, the torn tail; and the readers'
//! properties: every record read back has errors and times finite and never negative, no more
//! inliers than correspondences, and no pair twice (a summary made from them is sound).
#![no_main]
use libfuzzer_sys::fuzz_target;
use vp2p_core::benchmark::resume::ResumeState;
use vp2p_fuzz::{check, scratch_file};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("pairs.csv", data);
    if let Some(state) = check(&path, ResumeState::read(&path)) {
        assert!(state.valid_len <= data.len() as u64);
        assert_eq!(state.done().len(), state.records.len(), "a pair recorded twice");
        for r in &state.records {
            let e = r.pose_error.map_or([0.0; 3], |e| [e.rte_m, e.rre_deg, e.rre_geodesic_deg]);
            assert!(
                e.iter().chain(&r.times.to_array()).all(|v| v.is_finite() && *v >= 0.0),
                "{r:?}"
            );
            assert!(r.inliers <= r.correspondences, "{r:?}");
        }
    }
});
