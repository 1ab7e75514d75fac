//! `epiflow.Teacher`: the solver as a pseudo-label function, with `distill-data`'s outputs, and
//! the pieces of a `distill-data` run that a distributed driver (`epiflow.distributed`) needs:
//! the pairs under a folder, one pair labelled into the output tree, the manifest.

use crate::arrays::{flow_array, frames, plane_array};
use crate::errors::guarded;
use crate::settings::{config, released, start};
use epiflow::estimator::Start;
use epiflow::train::teacher::{self, PairPaths};
use epiflow::RefineConfig;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// The teacher: the solver's settings and where each solve starts.
#[pyclass(frozen, module = "epiflow._epiflow")]
pub struct Teacher {
    cfg: RefineConfig,
    start: Start,
    threads: Option<usize>,
}

#[pymethods]
impl Teacher {
    #[new]
    #[pyo3(signature = (settings, init=None, model=None, threads=None))]
    fn new(settings: &Bound<'_, PyDict>, init: Option<&Bound<'_, PyAny>>, model: Option<&Bound<'_, PyAny>>, threads: Option<usize>) -> PyResult<Teacher> {
        let (start, _) = start(init, model)?;
        Ok(Teacher { cfg: config(settings)?, start, threads })
    }

    /// The labels of two frames: a dict of "forward", "backward", "occlusion" (bool),
    /// "confidence" and "mean_confidence".
    fn label_frames<'py>(&self, py: Python<'py>, first: &Bound<'py, PyAny>, second: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let mut with_backward = self.cfg.clone();
        with_backward.backward = true;
        let (a, b) = frames(first, second, &with_backward)?;
        let init = |f: &epiflow::plane::Plane, s: &epiflow::plane::Plane| self.start.flow(f, s);
        let labels = released(py, self.threads, || teacher::teach(&a, &b, &self.cfg, &init))?;
        let out = PyDict::new(py);
        out.set_item("forward", flow_array(py, &labels.forward))?;
        out.set_item("backward", flow_array(py, &labels.backward))?;
        out.set_item("occlusion", plane_array(py, a.width, a.height, labels.occlusion.iter().map(|&o| o >= 0.5).collect()))?;
        out.set_item("mean_confidence", labels.mean_confidence())?;
        out.set_item("confidence", plane_array(py, a.width, a.height, labels.confidence))?;
        Ok(out)
    }

    /// Labels one pair of `distill-data` into the tree `out` (each file whole) and returns its
    /// manifest line, as `distill-data` writes it.
    fn label_pair(&self, py: Python<'_>, id: String, dir: PathBuf, first: PathBuf, second: PathBuf, out: PathBuf) -> PyResult<String> {
        let pair = PairPaths { id, dir, first, second };
        let init = |f: &epiflow::plane::Plane, s: &epiflow::plane::Plane| self.start.flow(f, s);
        let entry = released(py, self.threads, || teacher::label(&pair, &self.cfg, &init, &out))?;
        Ok(teacher::manifest_line(&entry))
    }
}

/// The pairs of `distill-data` under `root`, in its order: (id, output folder, first, second).
#[pyfunction]
pub fn discover(py: Python<'_>, root: PathBuf) -> PyResult<Vec<(String, PathBuf, PathBuf, PathBuf)>> {
    let pairs = py.detach(|| guarded(|| teacher::discover(&root)))?;
    Ok(pairs.into_iter().map(|p| (p.id, p.dir, p.first, p.second)).collect())
}

/// The ids and lines of the manifest's entries that stand (their four files exist under `out`).
#[pyfunction]
pub fn finished(manifest: PathBuf, out: PathBuf) -> PyResult<Vec<(String, String)>> {
    let entries = guarded(|| teacher::finished(&manifest, &out))?;
    Ok(entries.iter().map(|e| (e.id.clone(), teacher::manifest_line(e))).collect())
}

/// The manifest's file name for shard `index` of `count`.
#[pyfunction]
pub fn manifest_name(index: usize, count: usize) -> String {
    teacher::manifest_name(index, count)
}

/// Writes `text` to `path` whole (a temporary renamed into place).
#[pyfunction]
pub fn write_text(path: PathBuf, text: &str) -> PyResult<()> {
    guarded(|| epiflow::io::atomic::write_bytes(&path, text.as_bytes()))
}

/// Removes, everywhere under `root`, the temporaries that runs which no longer exist left behind.
#[pyfunction]
pub fn sweep(py: Python<'_>, root: PathBuf) {
    py.detach(|| epiflow::io::atomic::sweep_tree(&root));
}
