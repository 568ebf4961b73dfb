//! Conversions between the library's types and NumPy arrays and dicts: transforms as 4x4
//! float64 matrices, intrinsics as 3x3, images as HxWx3 uint8, points as Nx3 float32, plans
//! and pairs as dicts of arrays by name.

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vp2p_core::geometry::{rigid_from_3x4, rigid_to_rows};
use vp2p_core::pairs::Pair;
use vp2p_core::plan::{ArrayData, GeometryPlan};
use vp2p_core::{Intrinsics, Rigid3};

use crate::errors::invalid;

pub(crate) fn rigid_to_numpy<'py>(py: Python<'py>, t: &Rigid3) -> Bound<'py, PyAny> {
    let rows = rigid_to_rows(t);
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    Array2::from_shape_vec((4, 4), flat).expect("4x4").into_pyarray(py).into_any()
}

pub(crate) fn rigid_from_numpy(m: &PyReadonlyArray2<f64>, what: &str) -> PyResult<Rigid3> {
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

pub(crate) fn k_to_numpy<'py>(py: Python<'py>, k: &Intrinsics) -> Bound<'py, PyAny> {
    let m = k.matrix();
    let flat: Vec<f64> = (0..3).flat_map(|r| (0..3).map(move |c| m[(r, c)])).collect();
    Array2::from_shape_vec((3, 3), flat).expect("3x3").into_pyarray(py).into_any()
}

pub(crate) fn image_to_numpy<'py>(py: Python<'py>, img: &image::RgbImage) -> Bound<'py, PyAny> {
    let (w, h) = img.dimensions();
    Array3::from_shape_vec((h as usize, w as usize, 3), img.as_raw().clone())
        .expect("HxWx3")
        .into_pyarray(py)
        .into_any()
}

pub(crate) fn points_to_numpy<'py>(py: Python<'py>, pts: &[[f32; 3]]) -> Bound<'py, PyAny> {
    let flat: Vec<f32> = pts.iter().flatten().copied().collect();
    Array2::from_shape_vec((pts.len(), 3), flat).expect("Nx3").into_pyarray(py).into_any()
}

pub(crate) fn points_from_numpy(points: &PyReadonlyArray2<f32>) -> PyResult<Vec<[f32; 3]>> {
    let a = points.as_array();
    if a.shape()[1] != 3 {
        return Err(invalid(format!("points must be [N x 3], not {:?}", a.shape())));
    }
    Ok(a.outer_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

/// The plan as a dict `name -> array` (names, shapes and dtypes of `GeometryPlan::arrays()`).
pub(crate) fn plan_to_dict<'py>(
    py: Python<'py>,
    plan: &GeometryPlan,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for a in plan.arrays() {
        let arr = match a.data {
            ArrayData::I64(v) => {
                numpy::ndarray::ArrayD::from_shape_vec(a.shape.clone(), v.into_owned())
                    .map_err(|e| invalid(format!("plan array {}: {e}", a.name)))?
                    .into_pyarray(py)
                    .into_any()
            }
            ArrayData::F32(v) => {
                numpy::ndarray::ArrayD::from_shape_vec(a.shape.clone(), v.into_owned())
                    .map_err(|e| invalid(format!("plan array {}: {e}", a.name)))?
                    .into_pyarray(py)
                    .into_any()
            }
        };
        d.set_item(a.name, arr)?;
    }
    Ok(d)
}

pub(crate) fn pair_to_dict<'py>(py: Python<'py>, pair: &Pair) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let n = pair.points.len();
    d.set_item("image", image_to_numpy(py, &pair.image))?;
    d.set_item("points", points_to_numpy(py, &pair.points))?;
    d.set_item(
        "features",
        Array2::from_shape_vec((n, 7), pair.point_features()).expect("Nx7").into_pyarray(py),
    )?;
    d.set_item("intensity", Array1::from_vec(pair.intensity.clone()).into_pyarray(py))?;
    d.set_item("normals", points_to_numpy(py, &pair.normals))?;
    d.set_item(
        "point_cell",
        Array1::from_iter(pair.point_cell.iter().map(|&c| c as i64)).into_pyarray(py),
    )?;
    d.set_item("cell_in_overlap", Array1::from_vec(pair.cell_in_overlap.clone()).into_pyarray(py))?;
    d.set_item("cam_from_perturbed", rigid_to_numpy(py, &pair.cam_from_perturbed))?;
    d.set_item("K", k_to_numpy(py, &pair.intrinsics))?;
    d.set_item("grid_K", k_to_numpy(py, &pair.grid_intrinsics))?;
    d.set_item("grid_size", (pair.grid_intrinsics.height(), pair.grid_intrinsics.width()))?;
    d.set_item("crop_offset", pair.crop_offset)?;
    Ok(d)
}
