//! Python keywords to the library's named settings: a dict of names and values becomes the JSON
//! object that `epiflow::solver::settings::Settings` (or `SynthSettings`) reads, so that the names,
//! values and checks are the command line's.

use crate::errors::value;
use epiflow::estimator::Start;
use epiflow::net::weights::Model;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;
use std::sync::OnceLock;

/// A Python value as JSON: None, bool, int, float, str, path-like, and lists, tuples and dicts
/// of them.
pub fn json(v: &Bound<'_, PyAny>, name: &str) -> PyResult<Value> {
    if v.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = v.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if v.cast::<PyInt>().is_ok() {
        if let Ok(i) = v.extract::<i64>() {
            return Ok(Value::from(i));
        }
        return Ok(Value::from(v.extract::<u64>().map_err(|_| value(format!("{name}: {v} is out of range")))?));
    }
    if let Ok(f) = v.cast::<PyFloat>() {
        let x = f.value();
        return serde_json::Number::from_f64(x).map(Value::Number).ok_or_else(|| value(format!("{name}: {x} is not a finite number")));
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(Value::String(s.to_str()?.to_owned()));
    }
    if v.hasattr("__fspath__")? {
        return Ok(Value::String(v.call_method0("__fspath__")?.extract::<String>()?));
    }
    if let Ok(t) = v.cast::<PyTuple>() {
        return t.iter().map(|x| json(&x, name)).collect::<PyResult<Vec<_>>>().map(Value::Array);
    }
    if let Ok(l) = v.cast::<PyList>() {
        return l.iter().map(|x| json(&x, name)).collect::<PyResult<Vec<_>>>().map(Value::Array);
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut m = serde_json::Map::new();
        for (k, x) in d.iter() {
            let k: String = k.extract().map_err(|_| PyTypeError::new_err(format!("{name}: setting names are strings")))?;
            m.insert(k.clone(), json(&x, &k)?);
        }
        return Ok(Value::Object(m));
    }
    Err(PyTypeError::new_err(format!("{name}: a setting is a bool, number, string or path, got {}", v.get_type().name()?)))
}

/// The solver's configuration from a dict of settings (the preset among them).
pub fn config(settings: &Bound<'_, PyDict>) -> PyResult<epiflow::RefineConfig> {
    let s = epiflow::solver::settings::Settings::from_json(json(settings.as_any(), "settings")?).map_err(crate::errors::to_py)?;
    s.config().map_err(crate::errors::to_py)
}

/// The built-in model, decoded once per process.
fn built_in() -> PyResult<&'static Model> {
    static MODEL: OnceLock<Model> = OnceLock::new();
    if let Some(m) = MODEL.get() {
        return Ok(m);
    }
    let m = epiflow::net::default_model::default_model().map_err(crate::errors::to_py)?;
    Ok(MODEL.get_or_init(|| m))
}

/// Where a solve starts: `None` or "net" (the network: the built-in model, or `model`), "zero",
/// a flow file's path, or an H×W×2 flow array.
pub fn start(init: Option<&Bound<'_, PyAny>>, model: Option<&Bound<'_, PyAny>>) -> PyResult<(Start, String)> {
    let model_path = model.filter(|m| !m.is_none()).map(|m| json(m, "model")).transpose()?;
    let model_path = match model_path {
        Some(Value::String(s)) => Some(s),
        Some(_) => return Err(PyTypeError::new_err("model: the path of a .safetensors file")),
        None => None,
    };
    let init = init.filter(|i| !i.is_none());
    let name = match init {
        None => "net".to_string(),
        Some(i) if i.cast::<PyString>().is_ok() || i.hasattr("__fspath__")? => match json(i, "init")? {
            Value::String(s) => s,
            _ => unreachable!("a string or path-like is JSON text"),
        },
        Some(i) => {
            if model_path.is_some() {
                return Err(value("model is used only with init=\"net\", not with a given flow"));
            }
            return Ok((Start::Flow(crate::arrays::flow(i, "init")?), "flow".into()));
        }
    };
    if let (Some(m), false) = (&model_path, name == "net") {
        return Err(value(format!("model {m} is used only with init=\"net\", not with init={name:?}")));
    }
    let start = match name.as_str() {
        "zero" => Start::Zero,
        "net" => match &model_path {
            Some(p) => Start::Network(Box::new(epiflow::net::weights::load(std::path::Path::new(p)).map_err(crate::errors::to_py)?)),
            None => Start::Network(Box::new(built_in()?.clone())),
        },
        path => Start::Flow(epiflow::io::read_flow(std::path::Path::new(path)).map_err(crate::errors::to_py)?.0),
    };
    Ok((start, name))
}

/// Runs `f` on a pool of `threads` workers (None: rayon's global pool, one per core).
pub fn on_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> PyResult<T> {
    match threads {
        None => Ok(f()),
        Some(0) => Err(value("threads must be at least 1")),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().map_err(|e| value(format!("threads: {e}")))?;
            Ok(pool.install(f))
        }
    }
}

/// Runs `f` with the GIL released, on a pool of `threads` workers (`on_threads`), its error and
/// a panic raised as exceptions (`errors::guarded`): every call that solves goes through here.
pub fn released<T: Send>(py: Python<'_>, threads: Option<usize>, f: impl FnOnce() -> epiflow::Result<T> + Send) -> PyResult<T> {
    py.detach(|| on_threads(threads, || crate::errors::guarded(f)))?
}
