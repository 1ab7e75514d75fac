//! numpy arrays in and out: frames of any accepted dtype and layout to the solver's luma plane
//! (as `epiflow refine` takes its files), flows to and from H×W×2 float32.

use crate::errors::value;
use epiflow::flow::Flow;
use epiflow::io::image::to_gray;
use epiflow::plane::Plane;
use image::{DynamicImage, ImageBuffer};
use numpy::ndarray::{Array2, Array3, ArrayViewD, Axis};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

const FRAME_TYPES: &str = "uint8, uint16, float32 or float64 (floats in [0, 1])";

/// Height, width and channels of a frame array: H×W, or H×W×C with C of 1 (grey), 2 (grey and
/// alpha), 3 (RGB) or 4 (RGBA).
fn frame_shape(shape: &[usize], what: &str) -> PyResult<(usize, usize, usize)> {
    let (h, w, c) = match *shape {
        [h, w] => (h, w, 1),
        [h, w, c] if (1..=4).contains(&c) => (h, w, c),
        _ => return Err(value(format!("{what}: a frame is H×W (grey) or H×W×3 (RGB; ×1, ×2 and ×4 are taken too), this array is {}", dims(shape)))),
    };
    if h == 0 || w == 0 {
        return Err(value(format!("{what}: the frame is empty ({})", dims(shape))));
    }
    Ok((h, w, c))
}

fn dims(shape: &[usize]) -> String {
    if shape.is_empty() {
        return "a scalar".into();
    }
    shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("×")
}

/// Row-major samples of an array view of any memory order.
fn samples<T: Copy>(a: ArrayViewD<'_, T>) -> Vec<T> {
    a.iter().copied().collect()
}

/// An integer frame as the `image` buffer a decoder would have returned for it.
macro_rules! integer_image {
    ($w:expr, $h:expr, $c:expr, $data:expr) => {{
        let (w, h, data) = ($w as u32, $h as u32, $data);
        match $c {
            1 => ImageBuffer::<image::Luma<_>, _>::from_raw(w, h, data).map(DynamicImage::from),
            2 => ImageBuffer::<image::LumaA<_>, _>::from_raw(w, h, data).map(DynamicImage::from),
            3 => ImageBuffer::<image::Rgb<_>, _>::from_raw(w, h, data).map(DynamicImage::from),
            _ => ImageBuffer::<image::Rgba<_>, _>::from_raw(w, h, data).map(DynamicImage::from),
        }
    }};
}

/// A float frame (values in [0, 1]) to luma, with the weights `to_gray` gives colour.
fn float_plane(w: usize, h: usize, c: usize, data: Vec<f32>, what: &str) -> PyResult<Plane> {
    if let Some(bad) = data.iter().find(|v| !(0.0..=1.0).contains(*v)) {
        return Err(value(format!("{what}: float frames hold intensities in [0, 1], this one has {bad} (divide 8-bit values by 255)")));
    }
    let luma: Vec<f32> = match c {
        1 => data,
        2 => data.chunks_exact(2).map(|p| p[0]).collect(),
        _ => data.chunks_exact(c).map(|p| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]).collect(),
    };
    Plane::new(w, h, luma).map_err(crate::errors::to_py)
}

/// Refuses a frame array of a dtype other than [`FRAME_TYPES`].
fn accepted_dtype(obj: &Bound<'_, PyAny>, array: &Bound<'_, numpy::PyUntypedArray>, what: &str) -> PyResult<()> {
    let accepted = obj.cast::<PyArrayDyn<u8>>().is_ok() || obj.cast::<PyArrayDyn<u16>>().is_ok() || obj.cast::<PyArrayDyn<f32>>().is_ok() || obj.cast::<PyArrayDyn<f64>>().is_ok();
    if accepted {
        Ok(())
    } else {
        Err(PyTypeError::new_err(format!("{what}: frames are {FRAME_TYPES}, this array is {}", array.dtype())))
    }
}

/// Width and height of a frame array, checked against the frame limits of the command's files
/// (`io::image::MAX_SIDE`, `MAX_PIXELS`) before anything is copied.
pub fn frame_size(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(usize, usize)> {
    use epiflow::io::image::{MAX_PIXELS, MAX_SIDE};
    let Ok(array) = obj.cast::<numpy::PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!("{what}: expected a numpy array ({FRAME_TYPES}), got {}", obj.get_type().name()?)));
    };
    accepted_dtype(obj, array, what)?;
    let (h, w, _) = frame_shape(array.shape(), what)?;
    if w > MAX_SIDE as usize || h > MAX_SIDE as usize || (w as u64) * (h as u64) > MAX_PIXELS {
        return Err(value(format!("{what}: a frame of {w}x{h} is too large: at most {MAX_SIDE} pixels a side and {MAX_PIXELS} pixels")));
    }
    Ok((w, h))
}

/// Two frames as luma planes, their sizes and the solve's memory checked first (`memory::check`
/// against `cfg`'s bound), so that nothing is copied for a solve that would be refused.
pub fn frames(first: &Bound<'_, PyAny>, second: &Bound<'_, PyAny>, cfg: &epiflow::RefineConfig) -> PyResult<(Plane, Plane)> {
    let (a, b) = (frame_size(first, "first")?, frame_size(second, "second")?);
    if a != b {
        return Err(value(format!("frames differ in size: {}x{} and {}x{}", a.0, a.1, b.0, b.1)));
    }
    epiflow::solver::memory::check(a.0, a.1, cfg).map_err(crate::errors::to_py)?;
    Ok((frame(first, "first")?, frame(second, "second")?))
}

/// A frame array (any of [`FRAME_TYPES`], C- or F-ordered) as the solver's luma plane in [0, 1].
pub fn frame(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Plane> {
    let Ok(array) = obj.cast::<numpy::PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!("{what}: expected a numpy array ({FRAME_TYPES}), got {}", obj.get_type().name()?)));
    };
    accepted_dtype(obj, array, what)?;
    let (u8s, u16s, f32s, f64s) = (obj.cast::<PyArrayDyn<u8>>(), obj.cast::<PyArrayDyn<u16>>(), obj.cast::<PyArrayDyn<f32>>(), obj.cast::<PyArrayDyn<f64>>());
    let (h, w, c) = frame_shape(array.shape(), what)?;
    let bad_size = || value(format!("{what}: the array's size does not match its shape"));
    if let Ok(a) = u8s {
        let img = integer_image!(w, h, c, samples(a.readonly().as_array())).ok_or_else(bad_size)?;
        return Ok(to_gray(&img));
    }
    if let Ok(a) = u16s {
        let img = integer_image!(w, h, c, samples(a.readonly().as_array())).ok_or_else(bad_size)?;
        return Ok(to_gray(&img));
    }
    if let Ok(a) = f32s {
        return float_plane(w, h, c, samples(a.readonly().as_array()), what);
    }
    let a = f64s.expect("one of the four dtypes");
    float_plane(w, h, c, a.readonly().as_array().iter().map(|&v| v as f32).collect(), what)
}

/// An 8- or 16-bit image array (H×W, or H×W×C with C of 1 to 4) as an image buffer, for writing.
pub fn image(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<DynamicImage> {
    let Ok(array) = obj.cast::<numpy::PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!("{what}: expected a numpy array of uint8 or uint16, got {}", obj.get_type().name()?)));
    };
    let (h, w, c) = frame_shape(array.shape(), what)?;
    let bad_size = || value(format!("{what}: the array's size does not match its shape"));
    if let Ok(a) = obj.cast::<PyArrayDyn<u8>>() {
        return integer_image!(w, h, c, samples(a.readonly().as_array())).ok_or_else(bad_size);
    }
    if let Ok(a) = obj.cast::<PyArrayDyn<u16>>() {
        return integer_image!(w, h, c, samples(a.readonly().as_array())).ok_or_else(bad_size);
    }
    Err(PyTypeError::new_err(format!("{what}: a PNG holds uint8 or uint16 samples, this array is {} (for floats in [0, 1], scale by 255 and round)", array.dtype())))
}

/// A flow array H×W×2 (float32 or float64, any memory order) as a flow.
pub fn flow(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Flow> {
    let Ok(array) = obj.cast::<numpy::PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!("{what}: expected a numpy array H×W×2 of float32, got {}", obj.get_type().name()?)));
    };
    let shape = array.shape().to_vec();
    if shape.len() != 3 || shape[2] != 2 {
        return Err(value(format!("{what}: a flow is H×W×2, this array is {}", dims(&shape))));
    }
    let view = if let Ok(a) = obj.cast::<PyArray3<f32>>() {
        a.readonly().as_array().to_owned()
    } else if let Ok(a) = obj.cast::<PyArray3<f64>>() {
        a.readonly().as_array().mapv(|v| v as f32)
    } else {
        return Err(PyTypeError::new_err(format!("{what}: flows are float32 (or float64), this array is {}", array.dtype())));
    };
    Flow::from_array(view.view()).map_err(crate::errors::to_py)
}

/// A flow as an H×W×2 float32 array.
pub fn flow_array<'py>(py: Python<'py>, f: &Flow) -> Bound<'py, PyArray3<f32>> {
    f.to_array().into_pyarray(py)
}

/// Per-pixel values as an H×W array.
pub fn plane_array<'py, T: numpy::Element>(py: Python<'py>, w: usize, h: usize, data: Vec<T>) -> Bound<'py, PyArray2<T>> {
    Array2::from_shape_vec((h, w), data).expect("one value per pixel").into_pyarray(py)
}

/// A decoded image as the array a Python image library would give: H×W, or H×W×C.
pub fn image_array<'py>(py: Python<'py>, img: &DynamicImage) -> Bound<'py, PyAny> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    fn shaped<'py, T: numpy::Element>(py: Python<'py>, h: usize, w: usize, c: usize, data: Vec<T>) -> Bound<'py, PyAny> {
        let a = Array3::from_shape_vec((h, w, c), data).expect("the buffer holds every sample");
        if c == 1 {
            a.index_axis_move(Axis(2), 0).into_pyarray(py).into_any()
        } else {
            a.into_pyarray(py).into_any()
        }
    }
    match img {
        DynamicImage::ImageLuma8(b) => shaped(py, h, w, 1, b.as_raw().clone()),
        DynamicImage::ImageLumaA8(b) => shaped(py, h, w, 2, b.as_raw().clone()),
        DynamicImage::ImageRgb8(b) => shaped(py, h, w, 3, b.as_raw().clone()),
        DynamicImage::ImageRgba8(b) => shaped(py, h, w, 4, b.as_raw().clone()),
        DynamicImage::ImageLuma16(b) => shaped(py, h, w, 1, b.as_raw().clone()),
        DynamicImage::ImageLumaA16(b) => shaped(py, h, w, 2, b.as_raw().clone()),
        DynamicImage::ImageRgb16(b) => shaped(py, h, w, 3, b.as_raw().clone()),
        DynamicImage::ImageRgba16(b) => shaped(py, h, w, 4, b.as_raw().clone()),
        DynamicImage::ImageRgb32F(b) => shaped(py, h, w, 3, b.as_raw().clone()),
        DynamicImage::ImageRgba32F(b) => shaped(py, h, w, 4, b.as_raw().clone()),
        other => shaped(py, h, w, 4, other.to_rgba8().into_raw()),
    }
}
