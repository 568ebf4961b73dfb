//! Frames and datasets: `Frame`, `Dataset` and `load_frame_files`, the data layer of
//! vp2p-core (every layout it reads).

use std::path::PathBuf;

use numpy::ndarray::Array2;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vp2p_core::io::{Dataset, Frame};

use crate::convert::*;
use crate::errors::{err, invalid};

/// A loaded frame: image, cloud (LiDAR frame), intrinsics and ground-truth `cam_from_lidar`.
#[pyclass(name = "Frame", module = "vp2p_train._native", frozen)]
pub(crate) struct PyFrame {
    pub(crate) inner: Frame,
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
        let flat: Vec<f32> =
            c.xyz.iter().zip(&c.intensity).flat_map(|(p, i)| [p[0], p[1], p[2], *i]).collect();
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
        let p = vp2p_core::ground::camera_ground_plane(
            &f.cloud.xyz,
            f.cam_from_lidar.as_ref()?,
            &Default::default(),
        )?;
        Some([p.normal[0], p.normal[1], p.normal[2], p.offset_m])
    }
    fn __repr__(&self) -> String {
        let f = &self.inner;
        format!(
            "Frame(sequence={:?}, name={:?}, camera={:?}, image={}x{}, points={})",
            f.sequence,
            f.name,
            f.camera,
            f.image.width(),
            f.image.height(),
            f.cloud.len()
        )
    }
}

/// A dataset folder of any layout vp2p-core reads (KITTI odometry, raw, object; nuScenes sample).
#[pyclass(name = "Dataset", module = "vp2p_train._native", frozen)]
pub(crate) struct PyDataset {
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
        let f = frames.get(index).ok_or_else(|| {
            invalid(format!("frame {index} out of range ({} frames)", frames.len()))
        })?;
        let camera = camera.unwrap_or_else(|| self.inner.kind.default_camera().to_string());
        let inner = py.allow_threads(|| self.inner.load(f, &camera)).map_err(err)?;
        Ok(PyFrame { inner })
    }
    fn __repr__(&self) -> String {
        format!(
            "Dataset(kind={:?}, root={:?}, frames={})",
            self.inner.kind.name(),
            self.inner.root,
            self.inner.frames().len()
        )
    }
}

/// A frame from an image, a cloud and a calibration file.
#[pyfunction]
#[pyo3(signature = (image_path, cloud_path, calib_path, camera=None))]
pub(crate) fn load_frame_files(
    py: Python<'_>,
    image_path: PathBuf,
    cloud_path: PathBuf,
    calib_path: PathBuf,
    camera: Option<String>,
) -> PyResult<PyFrame> {
    let inner = py
        .allow_threads(|| {
            vp2p_core::io::dataset::load_frame_files(
                &image_path,
                &cloud_path,
                &calib_path,
                camera.as_deref(),
            )
        })
        .map_err(err)?;
    Ok(PyFrame { inner })
}
