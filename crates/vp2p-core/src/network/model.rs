//! A loaded model: an ONNX Runtime session whose signature and metadata passed
//! [`super::check_contract`], and its inference call.
//!
//! **Contract of [`Model::run`]:** given the prepared image (`crop_width x crop_height`), the
//! `[N x 7]` point features and the [`GeometryPlan`] of those N points (built with
//! [`ModelContract::plan`]), returns the four outputs, checked: `T = grid cells` pixel
//! descriptors of size `D` and scores, `N` point descriptors and scores. ONNX Runtime's own
//! failures and outputs of other shapes are [`Error::Model`] naming the model.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use image::RgbImage;
use ort::session::{Session, SessionInputValue};
use ort::value::{TensorElementType, TensorRef, ValueType};

use super::contract::{check_contract, DType, Dim, ModelContract, TensorInfo, OUTPUT_NAMES};
use super::runtime;
use crate::error::{Error, Result};
use crate::plan::{ArrayData, GeometryPlan};

/// How a session is set up.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ModelOptions {
    /// Intra-op threads of ONNX Runtime (`None`: ONNX Runtime's default, one per core).
    pub threads: Option<usize>,
}

/// What a model file declares: inputs, outputs and metadata, as read by ONNX Runtime.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    /// The file, or `<embedded default model>`.
    pub source: PathBuf,
    pub inputs: Vec<TensorInfo>,
    pub outputs: Vec<TensorInfo>,
    /// Custom metadata (`vp2p.*` and any other key), plus the producer under `producer`.
    pub metadata: BTreeMap<String, String>,
    /// The ONNX Runtime library that loaded it.
    pub runtime_library: PathBuf,
}

/// The network's outputs for one pair.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkOutput {
    /// `[T x D]` row-major, one row per feature-grid cell (row-major cells).
    pub pixel_descriptors: Vec<f32>,
    /// `[T]` overlap scores.
    pub pixel_scores: Vec<f32>,
    /// `[N x D]`.
    pub point_descriptors: Vec<f32>,
    /// `[N]` overlap scores.
    pub point_scores: Vec<f32>,
    /// `D`.
    pub descriptor_dim: usize,
}

/// A model checked against the contract, ready to run.
pub struct Model {
    info: ModelInfo,
    contract: ModelContract,
    // `Session::run` takes `&mut`; the lock makes a `Model` shareable between threads.
    session: Mutex<Session>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("source", &self.info.source)
            .field("contract", &self.contract)
            .finish()
    }
}

/// The name under which an embedded model reports errors.
pub const EMBEDDED_MODEL_NAME: &str = "<embedded default model>";

fn dtype_of(t: TensorElementType) -> DType {
    match t {
        TensorElementType::Float32 => DType::F32,
        TensorElementType::Int64 => DType::I64,
        other => DType::Other(format!("{other}")),
    }
}

fn tensor_info(name: &str, ty: &ValueType) -> TensorInfo {
    match ty {
        ValueType::Tensor { ty, shape, dimension_symbols } => TensorInfo {
            name: name.to_string(),
            dtype: dtype_of(*ty),
            shape: shape
                .iter()
                .enumerate()
                .map(|(i, &d)| {
                    if d >= 0 {
                        Dim::Fixed(d as u64)
                    } else {
                        Dim::Symbolic(dimension_symbols.get(i).cloned().unwrap_or_default())
                    }
                })
                .collect(),
        },
        other => TensorInfo {
            name: name.to_string(),
            dtype: DType::Other(format!("{other:?}")),
            shape: Vec::new(),
        },
    }
}

impl Model {
    /// Loads and checks the model at `path` (default options).
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, &ModelOptions::default())
    }

    /// Loads and checks the model at `path`.
    pub fn load_with(path: &Path, opts: &ModelOptions) -> Result<Self> {
        let bytes = crate::io::file::read_file(
            path,
            crate::io::Limits::DEFAULT.max_model_bytes,
            "an ONNX model",
        )?;
        Self::from_bytes_with(&bytes, path, opts)
    }

    /// Loads and checks a model held in memory; `name` stands for it in errors.
    pub fn from_bytes(bytes: &[u8], name: &Path) -> Result<Self> {
        Self::from_bytes_with(bytes, name, &ModelOptions::default())
    }

    /// [`Model::from_bytes`] with options.
    pub fn from_bytes_with(bytes: &[u8], name: &Path, opts: &ModelOptions) -> Result<Self> {
        let fail = |what: String| Error::Model { path: name.to_path_buf(), what };
        let (lib, env) = runtime::environment()?;
        let mut builder = Session::builder(env)
            .map_err(|e| fail(format!("ONNX Runtime session options: {e}")))?;
        if let Some(t) = opts.threads {
            if t == 0 {
                return Err(Error::InvalidInput { what: "threads must be at least 1".into() });
            }
            builder = builder
                .with_intra_threads(t)
                .map_err(|e| fail(format!("setting {t} threads: {e}")))?;
            builder = builder
                .with_inter_threads(1)
                .map_err(|e| fail(format!("setting inter-op threads: {e}")))?;
        }
        // Idle intra-op threads sleep instead of spinning: the plan, matcher and PnP that
        // follow a run share the same cores.
        builder = builder
            .with_intra_op_spinning(false)
            .map_err(|e| fail(format!("disabling thread spinning: {e}")))?;
        #[cfg(feature = "cuda")]
        {
            builder = builder
                .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
                .map_err(|e| {
                    fail(format!(
                        "the CUDA execution provider could not be registered (feature `cuda`): {e}"
                    ))
                })?;
        }
        let session = builder
            .commit_from_memory(bytes)
            .map_err(|e| fail(format!("ONNX Runtime cannot load it: {e}")))?;
        let inputs: Vec<TensorInfo> =
            session.inputs().iter().map(|o| tensor_info(o.name(), o.dtype())).collect();
        let outputs: Vec<TensorInfo> =
            session.outputs().iter().map(|o| tensor_info(o.name(), o.dtype())).collect();
        let mut metadata = BTreeMap::new();
        let md = session.metadata().map_err(|e| fail(format!("reading the metadata: {e}")))?;
        for key in md.custom_keys().map_err(|e| fail(format!("reading the metadata: {e}")))? {
            if let Some(v) = md.custom(&key) {
                metadata.insert(key, v);
            }
        }
        if let Some(p) = md.producer() {
            metadata.insert("producer".into(), p);
        }
        drop(md);
        let contract = check_contract(name, &inputs, &outputs, &metadata)?;
        let info = ModelInfo {
            source: name.to_path_buf(),
            inputs,
            outputs,
            metadata,
            runtime_library: lib.to_path_buf(),
        };
        Ok(Self { info, contract, session: Mutex::new(session) })
    }

    /// Inputs, outputs and metadata.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The options the model was trained with (pair protocol, plan, matcher, RANSAC).
    pub fn contract(&self) -> &ModelContract {
        &self.contract
    }

    /// Runs the network on one prepared pair (module header).
    pub fn run(
        &self,
        image: &RgbImage,
        point_features: &[f32],
        plan: &GeometryPlan,
    ) -> Result<NetworkOutput> {
        let fail = |what: String| Error::Model { path: self.info.source.clone(), what };
        let c = &self.contract;
        let (w, h) = image.dimensions();
        if (w, h) != (c.pair.crop_width, c.pair.crop_height) {
            return Err(Error::InvalidInput {
                what: format!(
                    "the model takes {}x{} images, not {w}x{h}",
                    c.pair.crop_width, c.pair.crop_height
                ),
            });
        }
        let n = point_features.len() / 7;
        if n == 0 || point_features.len() != n * 7 || plan.num_points != n {
            return Err(Error::InvalidInput {
                what: format!(
                    "{} point features for a plan of {} points: expected [N x 7] with N > 0",
                    point_features.len(),
                    plan.num_points
                ),
            });
        }
        let image_chw = image_tensor(image);
        let shape4 = [1usize, 3, h as usize, w as usize];
        let mut feed: Vec<(String, SessionInputValue<'_>)> =
            Vec::with_capacity(self.info.inputs.len());
        let tensor_err = |name: &str, e: ort::Error| fail(format!("input '{name}': {e}"));
        feed.push((
            "image".into(),
            TensorRef::from_array_view((shape4, image_chw.as_slice()))
                .map_err(|e| tensor_err("image", e))?
                .into(),
        ));
        feed.push((
            "point_features".into(),
            TensorRef::from_array_view(([n, 7usize], point_features))
                .map_err(|e| tensor_err("point_features", e))?
                .into(),
        ));
        let arrays = plan.arrays();
        for a in &arrays {
            let v: SessionInputValue<'_> = match &a.data {
                ArrayData::I64(d) => TensorRef::from_array_view((a.shape.clone(), d.as_ref()))
                    .map_err(|e| tensor_err(&a.name, e))?
                    .into(),
                ArrayData::F32(d) => TensorRef::from_array_view((a.shape.clone(), d.as_ref()))
                    .map_err(|e| tensor_err(&a.name, e))?
                    .into(),
            };
            feed.push((a.name.clone(), v));
        }
        let mut session = self.session.lock().unwrap_or_else(|p| p.into_inner());
        let outputs = session.run(feed).map_err(|e| fail(format!("inference failed: {e}")))?;
        let take = |name: &str| -> Result<(Vec<i64>, Vec<f32>)> {
            let v = outputs.get(name).ok_or_else(|| fail(format!("no output '{name}'")))?;
            let (shape, data) =
                v.try_extract_tensor::<f32>().map_err(|e| fail(format!("output '{name}': {e}")))?;
            Ok((shape.to_vec(), data.to_vec()))
        };
        let [pd, ps, qd, qs] = OUTPUT_NAMES;
        let (pd_shape, pixel_descriptors) = take(pd)?;
        let (_, pixel_scores) = take(ps)?;
        let (qd_shape, point_descriptors) = take(qd)?;
        let (_, point_scores) = take(qs)?;
        drop(outputs);
        drop(session);
        let (gw, gh) = c.grid_size();
        let cells = (gw * gh) as usize;
        let d = c.descriptor_dim;
        if pd_shape != [cells as i64, d as i64]
            || pixel_scores.len() != cells
            || qd_shape != [n as i64, d as i64]
            || point_scores.len() != n
        {
            return Err(fail(format!(
                "outputs of unexpected shapes: {pd} {pd_shape:?}, {ps} [{}], {qd} {qd_shape:?}, {qs} [{}] for {cells} cells, {n} points, D = {d}",
                pixel_scores.len(),
                point_scores.len()
            )));
        }
        Ok(NetworkOutput {
            pixel_descriptors,
            pixel_scores,
            point_descriptors,
            point_scores,
            descriptor_dim: d,
        })
    }
}

/// The image as the network takes it: `[1 x 3 x H x W]` float RGB in [0, 1], channels first.
pub fn image_tensor(image: &RgbImage) -> Vec<f32> {
    let (w, h) = image.dimensions();
    let plane = (w * h) as usize;
    let mut out = vec![0f32; 3 * plane];
    for (i, p) in image.pixels().enumerate() {
        for c in 0..3 {
            out[c * plane + i] = p[c] as f32 / 255.0;
        }
    }
    out
}
