//! Flow files, frames and flow pictures: the command line's readers, writers and colour wheel.

use crate::arrays::{flow, flow_array, image_array};
use crate::errors::guarded;
use numpy::{IntoPyArray, PyArray3};
use pyo3::prelude::*;
use std::path::PathBuf;

/// A flow and its per-pixel validity, as arrays.
type FlowAndValidity<'py> = (Bound<'py, PyArray3<f32>>, Bound<'py, numpy::PyArray2<bool>>);

/// A flow file (.flo, KITTI .png, .npy) as H×W×2 float32, and its per-pixel validity.
#[pyfunction]
pub fn read_flow<'py>(py: Python<'py>, path: PathBuf) -> PyResult<FlowAndValidity<'py>> {
    let (f, valid) = py.detach(|| guarded(|| epiflow::io::read_flow(&path)))?;
    let (w, h) = (f.width, f.height);
    Ok((flow_array(py, &f), crate::arrays::plane_array(py, w, h, valid)))
}

/// Writes an H×W×2 flow in the format of the path's extension, whole or not at all.
#[pyfunction]
pub fn write_flow(py: Python<'_>, path: PathBuf, array: &Bound<'_, PyAny>) -> PyResult<()> {
    let f = flow(array, "flow")?;
    py.detach(|| guarded(|| epiflow::io::write_flow(&path, &f)))
}

/// How many of the flow's vectors the path's format cannot hold (KITTI PNG: beyond ±512 px).
#[pyfunction]
pub fn unrepresentable(path: PathBuf, array: &Bound<'_, PyAny>) -> PyResult<usize> {
    Ok(epiflow::io::unrepresentable(&path, &flow(array, "flow")?))
}

/// A frame file (PNG, JPEG, PPM) as `epiflow refine` decodes it: H×W or H×W×C, uint8 or uint16.
#[pyfunction]
pub fn read_image<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let img = py.detach(|| guarded(|| epiflow::io::image::decode(&path)))?;
    Ok(image_array(py, &img))
}

/// Writes an 8- or 16-bit image array as a PNG, whole or not at all.
#[pyfunction]
pub fn write_image(py: Python<'_>, path: PathBuf, array: &Bound<'_, PyAny>) -> PyResult<()> {
    epiflow::io::outputs::check_extension("image", &path, epiflow::io::outputs::Kind::Png).map_err(crate::errors::to_py)?;
    let img = crate::arrays::image(array, "image")?;
    py.detach(|| guarded(|| epiflow::io::image::write_png(&path, &img)))
}

/// The colour-wheel picture of a flow, H×W×3 uint8 (`max_flow`: the magnitude of full
/// saturation; None: the flow's largest).
#[pyfunction]
#[pyo3(signature = (array, max_flow=None))]
pub fn flow_to_color<'py>(py: Python<'py>, array: &Bound<'py, PyAny>, max_flow: Option<f32>) -> PyResult<Bound<'py, PyArray3<u8>>> {
    if let Some(m) = max_flow {
        if !(m.is_finite() && m > 0.0) {
            return Err(crate::errors::value(format!("max_flow must be a positive number, got {m}")));
        }
    }
    let f = flow(array, "flow")?;
    let img = epiflow::viz::colorize(&f, max_flow).to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok(numpy::ndarray::Array3::from_shape_vec((h, w, 3), img.into_raw()).expect("RGB samples").into_pyarray(py))
}
