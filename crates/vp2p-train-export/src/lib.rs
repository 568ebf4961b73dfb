//! `vp2p_train._native`: vp2p-core and vp2p-synth as a Python extension module.
//!
//! The trainer reads frames, builds pairs and geometry plans, scores poses and runs PnP through
//! this module, with the very code the `vp2p` binary runs, so training and inference cannot
//! drift apart. Nothing geometric is re-implemented in Python.
//!
//! | Python | Rust |
//! |---|---|
//! | `Dataset(path)`, `.kind`, `.frames()`, `.sequences()`, `.load(index, camera)` | [`vp2p_core::io::Dataset`] (every layout the data layer reads) |
//! | `load_frame_files(image, cloud, calib, camera)` | [`vp2p_core::io::dataset::load_frame_files`] |
//! | `SynthSequence(seed, sequence, frames)`, `.frame(i)` | [`vp2p_synth::generate_frame`], in memory, camera 2 |
//! | `make_pair(frame, seed, mode, pair_options_json, plan_options_json)` | [`vp2p_core::pairs::make_pair`] (+ [`vp2p_core::plan::build_plan`]) |
//! | `build_plan(points, plan_options_json)` | [`vp2p_core::plan::build_plan`], `GeometryPlan::arrays()` by name |
//! | `plan_array_names(plan_options_json)` | [`vp2p_core::plan::GeometryPlan::array_names`] |
//! | `pose_error(pred, gt)` | [`vp2p_core::metrics::pose_error`] |
//! | `estimate_pose(pixels, points, intrinsics, ...)` | [`vp2p_core::pose::estimate_pose`] |
//! | `match_descriptors(pixel_desc, pixel_scores, grid_width, point_desc, point_scores, points, options_json)` | [`vp2p_core::matcher::match_pixels_to_points`] |
//! | `register_outputs(pixel_desc, pixel_scores, point_desc, point_scores, points, intrinsics, settings_json, seed)` | [`vp2p_core::register::register_network_output`] (stages 4-6) |
//! | `register_prepared(model_path, image, point_features, intrinsics, seed)` | [`vp2p_core::Registrar::register_prepared`] with the model's own settings (stages 2-6 of `vp2p register`) |
//!
//! Arrays come back as NumPy arrays (row-major, the dtypes of the Rust data); transforms as
//! 4x4 float64 matrices. Every call that does real work releases the GIL, so DataLoader
//! workers and Python threads run side by side. Errors raise `Vp2pError` with the error chain.

use std::path::PathBuf;

use nalgebra::{Point2, Point3};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vp2p_core::geometry::{rigid_from_3x4, rigid_to_rows};
use vp2p_core::matcher::MatchOptions;
use vp2p_core::io::{Dataset, Frame};
use vp2p_core::pairs::{make_pair as core_make_pair, Pair, PairKey, PairMode, PairOptions};
use vp2p_core::plan::{build_plan as core_build_plan, ArrayData, GeometryPlan, PlanOptions, PLAN_VERSION};
use vp2p_core::pose::{estimate_pose as core_estimate_pose, PnpProblem, PnpRansacOptions};
use vp2p_core::{Intrinsics, Rigid3};

mod register;

create_exception!(_native, Vp2pError, PyException, "An error of the vp2p library (bad input, unreadable file, invalid option).");

fn err<E: std::error::Error>(e: E) -> PyErr {
    let mut msg = e.to_string();
    let mut src = e.source();
    while let Some(s) = src {
        msg += &format!(": {s}");
        src = s.source();
    }
    Vp2pError::new_err(msg)
}

fn invalid(msg: impl Into<String>) -> PyErr {
    Vp2pError::new_err(msg.into())
}

// ---------------------------------------------------------------------------------------------
// Options from JSON objects (the Python side passes `json.dumps(dict)`): unknown keys are errors.

/// [`PlanOptions`] from the defaults overlaid with the given keys ([`vp2p_core::options`]).
fn plan_options(text: Option<&str>) -> PyResult<PlanOptions> {
    vp2p_core::options::plan_options_from_json(&vp2p_core::options::json_object(text, "plan options").map_err(err)?).map_err(err)
}

/// [`PairOptions`] from the defaults overlaid with the given keys ([`vp2p_core::options`]).
fn pair_options(text: Option<&str>) -> PyResult<PairOptions> {
    vp2p_core::options::pair_options_from_json(&vp2p_core::options::json_object(text, "pair options").map_err(err)?).map_err(err)
}

/// The default options as JSON (`{"pair": ..., "plan": ...}`), for configs and model metadata.
#[pyfunction]
fn default_options_json() -> String {
    let pair = vp2p_core::options::pair_options_to_json(&PairOptions::default());
    serde_json::json!({ "pair": pair, "plan": PlanOptions::default() }).to_string()
}

// ---------------------------------------------------------------------------------------------
// Conversions.

fn rigid_to_numpy<'py>(py: Python<'py>, t: &Rigid3) -> Bound<'py, PyAny> {
    let rows = rigid_to_rows(t);
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    Array2::from_shape_vec((4, 4), flat).expect("4x4").into_pyarray(py).into_any()
}

fn rigid_from_numpy(m: &PyReadonlyArray2<f64>, what: &str) -> PyResult<Rigid3> {
    let a = m.as_array();
    if a.shape()[0] < 3 || a.shape()[1] != 4 {
        return Err(invalid(format!("{what} must be a 4x4 (or 3x4) matrix, not {:?}", a.shape())));
    }
    let mut v = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            v[r * 4 + c] = a[[r, c]];
        }
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(invalid(format!("{what} has non-finite entries")));
    }
    Ok(rigid_from_3x4(&v))
}

fn k_to_numpy<'py>(py: Python<'py>, k: &Intrinsics) -> Bound<'py, PyAny> {
    let m = k.matrix();
    let flat: Vec<f64> = (0..3).flat_map(|r| (0..3).map(move |c| m[(r, c)])).collect();
    Array2::from_shape_vec((3, 3), flat).expect("3x3").into_pyarray(py).into_any()
}

fn image_to_numpy<'py>(py: Python<'py>, img: &image::RgbImage) -> Bound<'py, PyAny> {
    let (w, h) = img.dimensions();
    Array3::from_shape_vec((h as usize, w as usize, 3), img.as_raw().clone()).expect("HxWx3").into_pyarray(py).into_any()
}

fn points_to_numpy<'py>(py: Python<'py>, pts: &[[f32; 3]]) -> Bound<'py, PyAny> {
    let flat: Vec<f32> = pts.iter().flatten().copied().collect();
    Array2::from_shape_vec((pts.len(), 3), flat).expect("Nx3").into_pyarray(py).into_any()
}

fn points_from_numpy(points: &PyReadonlyArray2<f32>) -> PyResult<Vec<[f32; 3]>> {
    let a = points.as_array();
    if a.shape()[1] != 3 {
        return Err(invalid(format!("points must be [N x 3], not {:?}", a.shape())));
    }
    Ok(a.outer_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

/// The plan as a dict `name -> array` (names, shapes and dtypes of `GeometryPlan::arrays()`).
fn plan_to_dict<'py>(py: Python<'py>, plan: &GeometryPlan) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for a in plan.arrays() {
        let arr = match a.data {
            ArrayData::I64(v) => numpy::ndarray::ArrayD::from_shape_vec(a.shape.clone(), v.into_owned())
                .map_err(|e| invalid(format!("plan array {}: {e}", a.name)))?
                .into_pyarray(py)
                .into_any(),
            ArrayData::F32(v) => numpy::ndarray::ArrayD::from_shape_vec(a.shape.clone(), v.into_owned())
                .map_err(|e| invalid(format!("plan array {}: {e}", a.name)))?
                .into_pyarray(py)
                .into_any(),
        };
        d.set_item(a.name, arr)?;
    }
    Ok(d)
}

fn pair_to_dict<'py>(py: Python<'py>, pair: &Pair) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let n = pair.points.len();
    d.set_item("image", image_to_numpy(py, &pair.image))?;
    d.set_item("points", points_to_numpy(py, &pair.points))?;
    d.set_item("features", Array2::from_shape_vec((n, 7), pair.point_features()).expect("Nx7").into_pyarray(py))?;
    d.set_item("intensity", Array1::from_vec(pair.intensity.clone()).into_pyarray(py))?;
    d.set_item("normals", points_to_numpy(py, &pair.normals))?;
    d.set_item("point_cell", Array1::from_iter(pair.point_cell.iter().map(|&c| c as i64)).into_pyarray(py))?;
    d.set_item("cell_in_overlap", Array1::from_vec(pair.cell_in_overlap.clone()).into_pyarray(py))?;
    d.set_item("cam_from_perturbed", rigid_to_numpy(py, &pair.cam_from_perturbed))?;
    d.set_item("K", k_to_numpy(py, &pair.intrinsics))?;
    d.set_item("grid_K", k_to_numpy(py, &pair.grid_intrinsics))?;
    d.set_item("grid_size", (pair.grid_intrinsics.height(), pair.grid_intrinsics.width()))?;
    d.set_item("crop_offset", pair.crop_offset)?;
    Ok(d)
}

// ---------------------------------------------------------------------------------------------
// Frames and datasets.

/// A loaded frame: image, cloud (LiDAR frame), intrinsics and ground-truth `cam_from_lidar`.
#[pyclass(name = "Frame", module = "vp2p_train._native", frozen)]
struct PyFrame {
    inner: Frame,
}

#[pymethods]
impl PyFrame {
    #[getter]
    fn sequence(&self) -> &str {
        &self.inner.sequence
    }
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }
    #[getter]
    fn camera(&self) -> &str {
        &self.inner.camera
    }
    /// `uint8 [H x W x 3]`.
    #[getter]
    fn image<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        image_to_numpy(py, &self.inner.image)
    }
    /// `float32 [M x 4]`: x, y, z (LiDAR frame), intensity.
    #[getter]
    fn cloud<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let c = &self.inner.cloud;
        let flat: Vec<f32> = c.xyz.iter().zip(&c.intensity).flat_map(|(p, i)| [p[0], p[1], p[2], *i]).collect();
        Array2::from_shape_vec((c.xyz.len(), 4), flat).expect("Mx4").into_pyarray(py).into_any()
    }
    /// `float64 [3 x 3]`.
    #[getter]
    #[pyo3(name = "K")]
    fn k<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        k_to_numpy(py, &self.inner.intrinsics)
    }
    /// `float64 [4 x 4]` or None.
    #[getter]
    fn cam_from_lidar<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.inner.cam_from_lidar.as_ref().map(|t| rigid_to_numpy(py, t))
    }
    /// The ground plane fitted in the cloud seen from the camera (`cam_from_lidar` applied):
    /// `[nx, ny, nz, d]` with `n . p = d`, `n` pointing down; None without a ground truth or a
    /// ground (`vp2p_core::ground`).
    fn ground_plane(&self) -> Option<[f64; 4]> {
        let f = &self.inner;
        let p = vp2p_core::ground::camera_ground_plane(&f.cloud.xyz, f.cam_from_lidar.as_ref()?, &Default::default())?;
        Some([p.normal[0], p.normal[1], p.normal[2], p.offset_m])
    }
    fn __repr__(&self) -> String {
        let f = &self.inner;
        format!("Frame(sequence={:?}, name={:?}, camera={:?}, image={}x{}, points={})", f.sequence, f.name, f.camera, f.image.width(), f.image.height(), f.cloud.len())
    }
}

/// A dataset folder of any layout vp2p-core reads (KITTI odometry, raw, object; nuScenes sample).
#[pyclass(name = "Dataset", module = "vp2p_train._native", frozen)]
struct PyDataset {
    inner: Dataset,
}

#[pymethods]
impl PyDataset {
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py.allow_threads(|| Dataset::open(&path)).map_err(err)?;
        Ok(Self { inner })
    }
    /// The layout's name ("KITTI odometry", ...).
    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind.name()
    }
    /// The camera used when none is named ("2" for KITTI, the front camera for nuScenes).
    #[getter]
    fn default_camera(&self) -> &'static str {
        self.inner.kind.default_camera()
    }
    #[getter]
    fn root(&self) -> PathBuf {
        self.inner.root.clone()
    }
    fn __len__(&self) -> usize {
        self.inner.frames().len()
    }
    /// Every frame as a dict: sequence, name, index (in its sequence), cloud_path, calib_path.
    fn frames<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.inner
            .frames()
            .iter()
            .map(|f| {
                let d = PyDict::new(py);
                d.set_item("sequence", &f.sequence)?;
                d.set_item("name", &f.name)?;
                d.set_item("index", f.index)?;
                d.set_item("cloud_path", &f.cloud_path)?;
                d.set_item("calib_path", &f.calib_path)?;
                Ok(d)
            })
            .collect()
    }
    /// `(sequence, frame count)` in order.
    fn sequences(&self) -> Vec<(String, usize)> {
        self.inner.sequences()
    }
    /// Loads frame `index` (position in `frames()`) with the image of `camera`.
    #[pyo3(signature = (index, camera=None))]
    fn load(&self, py: Python<'_>, index: usize, camera: Option<String>) -> PyResult<PyFrame> {
        let frames = self.inner.frames();
        let f = frames.get(index).ok_or_else(|| invalid(format!("frame {index} out of range ({} frames)", frames.len())))?;
        let camera = camera.unwrap_or_else(|| self.inner.kind.default_camera().to_string());
        let inner = py.allow_threads(|| self.inner.load(f, &camera)).map_err(err)?;
        Ok(PyFrame { inner })
    }
    fn __repr__(&self) -> String {
        format!("Dataset(kind={:?}, root={:?}, frames={})", self.inner.kind.name(), self.inner.root, self.inner.frames().len())
    }
}

/// A frame from an image, a cloud and a calibration file.
#[pyfunction]
#[pyo3(signature = (image_path, cloud_path, calib_path, camera=None))]
fn load_frame_files(py: Python<'_>, image_path: PathBuf, cloud_path: PathBuf, calib_path: PathBuf, camera: Option<String>) -> PyResult<PyFrame> {
    let inner = py
        .allow_threads(|| vp2p_core::io::dataset::load_frame_files(&image_path, &cloud_path, &calib_path, camera.as_deref()))
        .map_err(err)?;
    Ok(PyFrame { inner })
}

// ---------------------------------------------------------------------------------------------
// Synthetic scenes, in memory.

/// A synthetic sequence of vp2p-synth (default parameters but for `randomise`, the scene's
/// domain randomisation; camera 2), generated frame by frame
/// in memory. Frame `i` equals what `vp2p synth` writes as `sequences/<sequence>/.../<i:06>`
/// read back through the KITTI odometry reader: same image, cloud, intrinsics and extrinsic,
/// same name, so the same pair draws.
#[pyclass(name = "SynthSequence", module = "vp2p_train._native", frozen)]
struct PySynthSequence {
    street: vp2p_synth::Street,
    params: vp2p_synth::SynthParams,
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
        if sequence.is_empty() || !sequence.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
            return Err(invalid(format!("sequence name {sequence:?} must be letters, digits, '-' or '_'")));
        }
        let mut params = vp2p_synth::SynthParams::default();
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
        let inner = py.allow_threads(|| vp2p_synth::generate_core_frame(&self.street, &self.params, index, 2));
        Ok(PyFrame { inner })
    }
}

// ---------------------------------------------------------------------------------------------
// Pairs, plans, metrics, PnP.

/// The pair of `frame` under the protocol, seeded by `(seed, sequence, frame name, camera)`.
/// `mode` is "eval" (centred crop) or "train" (random crop, colour jitter). With
/// `plan_options_json` (a JSON object, "{}" for the defaults) the geometry plan of the pair's
/// points is built too, in the same call, and returned under "plan".
#[pyfunction]
#[pyo3(signature = (frame, seed, mode="eval", pair_options_json=None, plan_options_json=None))]
fn make_pair<'py>(
    py: Python<'py>,
    frame: &Bound<'py, PyFrame>,
    seed: u64,
    mode: &str,
    pair_options_json: Option<&str>,
    plan_options_json: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let mode = match mode {
        "eval" => PairMode::Eval,
        "train" => PairMode::Train,
        m => return Err(invalid(format!("mode must be 'eval' or 'train', not {m:?}"))),
    };
    let popts = pair_options(pair_options_json)?;
    let plan_opts = plan_options_json.map(|t| plan_options(Some(t))).transpose()?;
    let f: &Frame = &frame.get().inner;
    let (pair, plan) = py
        .allow_threads(|| -> vp2p_core::Result<(Pair, Option<GeometryPlan>)> {
            let key = PairKey { seed, sequence: &f.sequence, frame: &f.name, camera: &f.camera };
            let pair = core_make_pair(f, &key, &popts, mode)?;
            let plan = plan_opts.as_ref().map(|o| core_build_plan(&pair.points, o)).transpose()?;
            Ok((pair, plan))
        })
        .map_err(err)?;
    let d = pair_to_dict(py, &pair)?;
    if let Some(plan) = plan {
        d.set_item("plan", plan_to_dict(py, &plan)?)?;
    }
    Ok(d)
}

/// The geometry plan of `points` (`float32 [N x 3]`) as a dict `name -> array`.
#[pyfunction]
#[pyo3(signature = (points, plan_options_json=None))]
fn build_plan<'py>(py: Python<'py>, points: PyReadonlyArray2<'py, f32>, plan_options_json: Option<&str>) -> PyResult<Bound<'py, PyDict>> {
    let opts = plan_options(plan_options_json)?;
    let pts = points_from_numpy(&points)?;
    let plan = py.allow_threads(|| core_build_plan(&pts, &opts)).map_err(err)?;
    plan_to_dict(py, &plan)
}

/// The names of the plan arrays for these options, in `GeometryPlan::arrays()` order.
#[pyfunction]
#[pyo3(signature = (plan_options_json=None))]
fn plan_array_names(plan_options_json: Option<&str>) -> PyResult<Vec<String>> {
    Ok(GeometryPlan::array_names(&plan_options(plan_options_json)?))
}

/// The resolved plan options (defaults overlaid with the given keys) as JSON.
#[pyfunction]
#[pyo3(signature = (plan_options_json=None))]
fn resolve_plan_options(plan_options_json: Option<&str>) -> PyResult<String> {
    Ok(serde_json::to_string(&plan_options(plan_options_json)?).expect("serialisable"))
}

/// RTE (m), RRE (published Euler-sum form, degrees), geodesic RRE and success of `pred`
/// against `gt` (4x4 matrices, both `a_from_b` of the same frames).
#[pyfunction]
fn pose_error<'py>(py: Python<'py>, pred: PyReadonlyArray2<'py, f64>, gt: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyDict>> {
    let e = vp2p_core::metrics::pose_error(&rigid_from_numpy(&pred, "pred")?, &rigid_from_numpy(&gt, "gt")?);
    let d = PyDict::new(py);
    d.set_item("rte_m", e.rte_m)?;
    d.set_item("rre_deg", e.rre_deg)?;
    d.set_item("rre_geodesic_deg", e.rre_geodesic_deg)?;
    d.set_item("success", e.success())?;
    Ok(d)
}

/// The matcher of the `vp2p` pipeline ([`vp2p_core::matcher::match_pixels_to_points`]):
/// `pixel_desc` `[T x C]` and `pixel_scores` `[T]` on a grid `grid_width` cells wide,
/// `point_desc` `[N x C]`, `point_scores` `[N]`, `points` `[N x 3]`; options as JSON
/// (`score_threshold`, `max_pixels`, `max_points`, `selection` "TopScore"/"FirstInOrder",
/// `mutual`, `min_kept`; missing keys take the defaults). Returns a dict: pixel_xy `[M x 2]`
/// (cell centres), pixel_index `[M]`, point_index `[M]`, points `[M x 3]`, similarity `[M]`.
#[pyfunction]
#[pyo3(signature = (pixel_desc, pixel_scores, grid_width, point_desc, point_scores, points, options=None))]
#[allow(clippy::too_many_arguments)]
fn match_descriptors<'py>(
    py: Python<'py>,
    pixel_desc: PyReadonlyArray2<'py, f32>,
    pixel_scores: numpy::PyReadonlyArray1<'py, f32>,
    grid_width: usize,
    point_desc: PyReadonlyArray2<'py, f32>,
    point_scores: numpy::PyReadonlyArray1<'py, f32>,
    points: PyReadonlyArray2<'py, f32>,
    options: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let mut given = serde_json::to_value(MatchOptions::default()).map_err(|e| invalid(e.to_string()))?;
    if let Some(text) = options {
        let over: serde_json::Value = serde_json::from_str(text).map_err(|e| invalid(format!("match options: {e}")))?;
        let (Some(base), Some(over)) = (given.as_object_mut(), over.as_object()) else {
            return Err(invalid("match options must be a JSON object"));
        };
        for (k, v) in over {
            if !base.contains_key(k) {
                return Err(invalid(format!("unknown match option {k:?}; known: {:?}", base.keys().collect::<Vec<_>>())));
            }
            base.insert(k.clone(), v.clone());
        }
    }
    let opts: MatchOptions = serde_json::from_value(given).map_err(|e| invalid(format!("match options: {e}")))?;
    let (pd, pdd) = (pixel_desc.as_array(), point_desc.as_array());
    let c = pd.shape()[1];
    if pdd.shape()[1] != c || points.as_array().shape()[1] != 3 {
        return Err(invalid(format!("descriptor widths {} and {} must agree and points be [N x 3]", c, pdd.shape()[1])));
    }
    let owned = |a: numpy::ndarray::ArrayView2<f32>| a.iter().copied().collect::<Vec<f32>>();
    let (pd, pdd) = (owned(pd), owned(pdd));
    let (ps, qs) = (pixel_scores.as_array().to_vec(), point_scores.as_array().to_vec());
    let xyz: Vec<[f32; 3]> = points.as_array().outer_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let m = py
        .allow_threads(|| vp2p_core::matcher::match_pixels_to_points(&pd, &ps, grid_width, &pdd, &qs, &xyz, c, &opts))
        .map_err(err)?;
    let d = PyDict::new(py);
    let n = m.len();
    let flat2: Vec<f32> = m.pixel_xy.iter().flatten().copied().collect();
    let flat3: Vec<f32> = m.points.iter().flatten().copied().collect();
    d.set_item("pixel_xy", Array2::from_shape_vec((n, 2), flat2).expect("shape").into_pyarray(py))?;
    d.set_item("pixel_index", Array1::from_vec(m.pixel_index.iter().map(|&i| i as i64).collect()).into_pyarray(py))?;
    d.set_item("point_index", Array1::from_vec(m.point_index.iter().map(|&i| i as i64).collect()).into_pyarray(py))?;
    d.set_item("points", Array2::from_shape_vec((n, 3), flat3).expect("shape").into_pyarray(py))?;
    d.set_item("similarity", Array1::from_vec(m.similarity).into_pyarray(py))?;
    Ok(d)
}

/// PnP inside LO-RANSAC: `pixels` `[M x 2]` (u, v) observe `points` `[M x 3]`; `intrinsics` is
/// `(fx, fy, cx, cy, width, height)`. `preset` is "published_epnp" (OpenCV's solvePnPRansac
/// setting of the published evaluation) or "default" (P3P, LO, robust refinement).
/// Returns a dict: found, cam_from_world (4x4 or None), num_inliers, inliers (bool [M]),
/// iterations.
#[pyfunction]
#[pyo3(signature = (pixels, points, intrinsics, threshold_px=1.0, preset="published_epnp", seed=0))]
fn estimate_pose<'py>(
    py: Python<'py>,
    pixels: PyReadonlyArray2<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    intrinsics: (f64, f64, f64, f64, u32, u32),
    threshold_px: f64,
    preset: &str,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let (px, pt) = (pixels.as_array(), points.as_array());
    if px.shape()[1] != 2 || pt.shape()[1] != 3 || px.shape()[0] != pt.shape()[0] {
        return Err(invalid(format!("pixels must be [M x 2] and points [M x 3], not {:?} and {:?}", px.shape(), pt.shape())));
    }
    let (fx, fy, cx, cy, w, h) = intrinsics;
    let k = Intrinsics::new(fx, fy, cx, cy, w, h).map_err(err)?;
    let uv: Vec<Point2<f64>> = px.outer_iter().map(|r| Point2::new(r[0], r[1])).collect();
    let xyz: Vec<Point3<f64>> = pt.outer_iter().map(|r| Point3::new(r[0], r[1], r[2])).collect();
    let mut opts = match preset {
        "published_epnp" => PnpRansacOptions::published_epnp(),
        "default" => PnpRansacOptions::default(),
        p => return Err(invalid(format!("preset must be 'published_epnp' or 'default', not {p:?}"))),
    }
    .with_threshold_px(threshold_px);
    opts.ransac.seed = seed;
    let m = uv.len();
    let outcome = py
        .allow_threads(|| -> vp2p_core::Result<_> {
            let problem = PnpProblem::new(k, uv, xyz)?;
            core_estimate_pose(&problem, &opts)
        })
        .map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("iterations", outcome.ransac.iterations)?;
    match outcome.pose {
        Some(p) => {
            d.set_item("found", true)?;
            d.set_item("cam_from_world", rigid_to_numpy(py, &p.cam_from_world))?;
            d.set_item("num_inliers", p.num_inliers)?;
            d.set_item("inliers", Array1::from_vec(p.inliers).into_pyarray(py))?;
        }
        None => {
            d.set_item("found", false)?;
            d.set_item("cam_from_world", py.None())?;
            d.set_item("num_inliers", 0)?;
            d.set_item("inliers", Array1::from_elem(m, false).into_pyarray(py))?;
        }
    }
    Ok(d)
}

/// Sets the number of threads of the Rust side's pool (rayon's global pool). Only the first
/// call of a process takes effect (returns False afterwards or once the pool is running).
#[pyfunction]
fn init_threads(threads: usize) -> bool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().is_ok()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("PLAN_VERSION", PLAN_VERSION)?;
    m.add("Vp2pError", m.py().get_type::<Vp2pError>())?;
    m.add_class::<PyFrame>()?;
    m.add_class::<PyDataset>()?;
    m.add_class::<PySynthSequence>()?;
    m.add_function(wrap_pyfunction!(load_frame_files, m)?)?;
    m.add_function(wrap_pyfunction!(make_pair, m)?)?;
    m.add_function(wrap_pyfunction!(build_plan, m)?)?;
    m.add_function(wrap_pyfunction!(plan_array_names, m)?)?;
    m.add_function(wrap_pyfunction!(resolve_plan_options, m)?)?;
    m.add_function(wrap_pyfunction!(default_options_json, m)?)?;
    m.add_function(wrap_pyfunction!(pose_error, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_pose, m)?)?;
    m.add_function(wrap_pyfunction!(match_descriptors, m)?)?;
    m.add_function(wrap_pyfunction!(register::register_outputs, m)?)?;
    m.add_function(wrap_pyfunction!(register::register_prepared, m)?)?;
    m.add_function(wrap_pyfunction!(init_threads, m)?)?;
    Ok(())
}
