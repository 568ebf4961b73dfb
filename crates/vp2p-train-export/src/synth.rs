//! Synthetic scenes in memory: `SynthSequence`, vp2p-synth's frames as the KITTI odometry
//! reader would load them once written.

use pyo3::prelude::*;

use crate::errors::invalid;
use crate::frames::PyFrame;

/// A synthetic sequence of vp2p-synth (default parameters but for `randomise`, the scene's
/// domain randomisation; camera 2), generated frame by frame
/// in memory. Frame `i` equals what `vp2p synth` writes as `sequences/<sequence>/.../<i:06>`
/// read back through the KITTI odometry reader: same image, cloud, intrinsics and extrinsic,
/// same name, so the same pair draws.
#[pyclass(name = "SynthSequence", module = "vp2p_train._native", frozen)]
pub(crate) struct PySynthSequence {
    street: vp2p_synth::Street,
    params: vp2p_synth::SynthOptions,
    seed: u64,
    sequence: String,
    frames: usize,
}

#[pymethods]
impl PySynthSequence {
    #[new]
    #[pyo3(signature = (seed, sequence, frames, randomise = false))]
    fn new(seed: u64, sequence: String, frames: usize, randomise: bool) -> PyResult<Self> {
        if frames == 0 {
            return Err(invalid("a synthetic sequence needs at least one frame"));
        }
        if sequence.is_empty()
            || !sequence.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(invalid(format!(
                "sequence name {sequence:?} must be letters, digits, '-' or '_'"
            )));
        }
        let mut params = vp2p_synth::SynthOptions::default();
        params.scene.randomise = randomise;
        let street = vp2p_synth::Street::new(&params.scene, seed, &sequence, frames);
        Ok(Self { street, params, seed, sequence, frames })
    }
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }
    #[getter]
    fn sequence(&self) -> &str {
        &self.sequence
    }
    fn __len__(&self) -> usize {
        self.frames
    }
    /// Generates frame `index` (image of camera 2, scan, calibration).
    fn frame(&self, py: Python<'_>, index: usize) -> PyResult<PyFrame> {
        if index >= self.frames {
            return Err(invalid(format!("frame {index} out of range ({} frames)", self.frames)));
        }
        let inner = py.allow_threads(|| {
            vp2p_synth::generate_core_frame(&self.street, &self.params, index, 2)
        });
        Ok(PyFrame { inner })
    }
}
