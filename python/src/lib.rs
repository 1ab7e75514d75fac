//! The native module of the `epiflow` Python package (`epiflow._epiflow`). The package's
//! `__init__.py` gives it its Python face (keywords, result classes, docstrings); this module
//! converts arrays, releases the GIL around the work and turns errors into exceptions.

mod arrays;
mod errors;
mod files;
mod settings;
mod solve;
mod synth;
mod teacher;

use pyo3::prelude::*;

#[pymodule]
fn _epiflow(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(solve::solve, m)?)?;
    m.add_function(wrap_pyfunction!(solve::segment, m)?)?;
    m.add_function(wrap_pyfunction!(files::read_flow, m)?)?;
    m.add_function(wrap_pyfunction!(files::write_flow, m)?)?;
    m.add_function(wrap_pyfunction!(files::unrepresentable, m)?)?;
    m.add_function(wrap_pyfunction!(files::read_image, m)?)?;
    m.add_function(wrap_pyfunction!(files::write_image, m)?)?;
    m.add_function(wrap_pyfunction!(files::flow_to_color, m)?)?;
    m.add_function(wrap_pyfunction!(teacher::discover, m)?)?;
    m.add_function(wrap_pyfunction!(teacher::finished, m)?)?;
    m.add_function(wrap_pyfunction!(teacher::manifest_name, m)?)?;
    m.add_function(wrap_pyfunction!(teacher::write_text, m)?)?;
    m.add_function(wrap_pyfunction!(teacher::sweep, m)?)?;
    m.add_class::<teacher::Teacher>()?;
    m.add_class::<synth::SynthStream>()?;
    Ok(())
}
