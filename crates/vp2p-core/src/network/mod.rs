//! The network: one ONNX model run by ONNX Runtime (through ort, feature `onnx`, on by
//! default), image + point features + [`crate::plan::GeometryPlan`] in, pixel and point
//! descriptors and overlap scores out.
//!
//! - [`contract`]: what a model must declare (inputs, outputs, metadata) and the check that
//!   turns its metadata into a [`ModelContract`] (the pair, plan and matcher options it was
//!   trained with); no ONNX Runtime needed.
//! - [`runtime`] (feature `onnx`): finding ONNX Runtime's shared library without help
//!   (`ORT_DYLIB_PATH`, beside the executable, `target/ort`, `.venv`) or saying how to get it.
//! - [`Model`] (feature `onnx`): [`Model::load`] / [`Model::from_bytes`] check the model and
//!   [`Model::run`] infers one pair. Threads: [`ModelOptions::threads`] (intra-op). Feature
//!   `cuda` registers the CUDA execution provider and fails loudly when it cannot.

pub mod contract;
#[cfg(feature = "onnx")]
mod model;
#[doc(hidden)]
pub mod onnx_writer;
#[cfg(feature = "onnx")]
pub mod runtime;

pub use contract::{check_contract, DType, Dim, ModelContract, TensorInfo};
#[cfg(feature = "onnx")]
pub use model::{image_tensor, Model, ModelInfo, ModelOptions, NetworkOutput, EMBEDDED_MODEL_NAME};
