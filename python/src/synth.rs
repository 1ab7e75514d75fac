//! `epiflow.synth`: the `data_synth` stream of `epiflow synth`, pair by pair, as arrays.

use crate::arrays::plane_array;
use crate::errors::guarded;
use crate::settings::json;
use data_synth::photo::Photo;
use data_synth::{generate_with_photos, Config};
use epiflow::flow::Flow;
use epiflow::synth::{SynthSettings, MAX_INDEX};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

/// A stream of synthetic pairs: its settings, seed and textures (loaded once).
#[pyclass(frozen, module = "epiflow._epiflow")]
pub struct SynthStream {
    cfg: Config,
    photos: Vec<Arc<Photo>>,
    seed: u64,
}

#[pymethods]
impl SynthStream {
    #[new]
    fn new(settings: &Bound<'_, PyDict>, seed: u64) -> PyResult<SynthStream> {
        let s: SynthSettings = serde_json::from_value(json(settings.as_any(), "synth")?).map_err(|e| crate::errors::value(format!("synth: {e}")))?;
        let (cfg, photos) = guarded(|| s.config(seed))?;
        Ok(SynthStream { cfg, photos, seed })
    }

    /// Pair `index` of the stream: a dict of "frame1", "frame2" (H×W float32 in [0, 1]),
    /// "flow", "flow_backward" (H×W×2), "occlusion", "occlusion_backward" (bool), "labels"
    /// (uint8 motion ids) and "meta" (the JSON of `scene.json`).
    fn pair<'py>(&self, py: Python<'py>, index: u64) -> PyResult<Bound<'py, PyDict>> {
        if index > MAX_INDEX {
            return Err(crate::errors::value(format!("index {index} is past the last pair index, {MAX_INDEX}")));
        }
        let s = py.detach(|| guarded(|| Ok(generate_with_photos(&self.cfg, self.seed, index, &self.photos))))?;
        let (w, h) = (s.meta.width, s.meta.height);
        let flow = |data: Vec<f32>| -> PyResult<_> { Ok(crate::arrays::flow_array(py, &Flow::new(w, h, data).map_err(crate::errors::to_py)?)) };
        let out = PyDict::new(py);
        out.set_item("meta", serde_json::to_string(&s.meta).expect("plain data"))?;
        out.set_item("frame1", plane_array(py, w, h, s.frame1))?;
        out.set_item("frame2", plane_array(py, w, h, s.frame2))?;
        out.set_item("flow", flow(s.forward)?)?;
        out.set_item("flow_backward", flow(s.backward)?)?;
        out.set_item("occlusion", plane_array(py, w, h, s.occluded))?;
        out.set_item("occlusion_backward", plane_array(py, w, h, s.occluded_backward))?;
        out.set_item("labels", plane_array(py, w, h, s.labels))?;
        Ok(out)
    }
}
