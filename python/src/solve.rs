//! `epiflow.flow` and `epiflow.segment`: two frames in, the solve's outputs out, with the GIL
//! released while the solver runs.

use crate::arrays::{flow_array, frames, plane_array};
use crate::settings::{config, released, start};
use epiflow::segment::frames::{segment_config, segment_frames, GivenFlow};
use epiflow::segment::SegmentParams;
use epiflow::solver::refine_owned;
use epiflow::train::teacher::confidence;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::time::Instant;

/// The solve of `epiflow.flow`: a dict with "forward" and, as asked, "backward", "occlusion",
/// "confidence" and "report" (the JSON of `refine --report`).
#[pyfunction]
#[pyo3(signature = (first, second, settings, init=None, model=None, backward=false, occlusion=false, confidence=false, report=false, threads=None))]
#[allow(clippy::too_many_arguments)]
pub fn solve<'py>(
    py: Python<'py>,
    first: &Bound<'py, PyAny>,
    second: &Bound<'py, PyAny>,
    settings: &Bound<'py, PyDict>,
    init: Option<&Bound<'py, PyAny>>,
    model: Option<&Bound<'py, PyAny>>,
    backward: bool,
    occlusion: bool,
    confidence: bool,
    report: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let mut cfg = config(settings)?;
    // As `refine --backward/--occ` does: the outputs asked decide whether the backward flow is solved.
    cfg.backward = backward || occlusion || confidence;
    let (a, b) = frames(first, second, &cfg)?;
    let (start, init_name) = start(init, model)?;
    let want_confidence = confidence;
    // The sizes and the memory were checked by `frames`; `refine_owned` checks the rest.
    let (r, conf, init_seconds) = released(py, threads, || {
        let t0 = Instant::now();
        let init = start.flow(&a, &b)?;
        let init_seconds = t0.elapsed().as_secs_f64();
        let mut r = refine_owned(&a, &b, &cfg, init)?;
        r.report.seconds += init_seconds;
        let conf = want_confidence.then(|| self::confidence(&a, &b, &r.forward, &r.backward));
        Ok((r, conf, init_seconds))
    })?;
    let out = PyDict::new(py);
    let (w, h) = (a.width, a.height);
    out.set_item("forward", flow_array(py, &r.forward))?;
    if backward {
        out.set_item("backward", flow_array(py, &r.backward))?;
    }
    if occlusion {
        out.set_item("occlusion", plane_array(py, w, h, r.visible.iter().map(|&v| v < 0.5).collect()))?;
    }
    if let Some(c) = conf {
        out.set_item("confidence", plane_array(py, w, h, c))?;
    }
    if report {
        let doc = serde_json::json!({ "config": cfg, "init": init_name, "init_seconds": init_seconds, "phases": r.report.phases(), "report": r.report });
        out.set_item("report", doc.to_string())?;
    }
    Ok(out)
}

/// `epiflow.segment`'s work: a dict with "labels", "fundamentals" (a list of 3×3 arrays),
/// "pixels" and "flow".
#[pyfunction]
#[pyo3(signature = (first, second, settings, params, epipolar_given, flow=None, flow_backward=None, init=None, model=None, threads=None))]
#[allow(clippy::too_many_arguments)]
pub fn segment<'py>(
    py: Python<'py>,
    first: &Bound<'py, PyAny>,
    second: &Bound<'py, PyAny>,
    settings: &Bound<'py, PyDict>,
    params: &Bound<'py, PyDict>,
    epipolar_given: bool,
    flow: Option<&Bound<'py, PyAny>>,
    flow_backward: Option<&Bound<'py, PyAny>>,
    init: Option<&Bound<'py, PyAny>>,
    model: Option<&Bound<'py, PyAny>>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = segment_config(&config(settings)?, epipolar_given);
    let mut p = SegmentParams::default();
    for (k, v) in params.iter() {
        let k: String = k.extract()?;
        if v.is_none() {
            continue;
        }
        match k.as_str() {
            "motions" => p.motions = Some(v.extract()?),
            "samples" => p.samples = v.extract()?,
            "lambda_" => p.lambda = v.extract()?,
            "motion_cost" => p.motion_cost = v.extract()?,
            "boundary" => p.boundary = v.extract()?,
            "max_pixels" => p.max_pixels = v.extract()?,
            "interior_px" => p.interior_px = v.extract()?,
            other => return Err(crate::errors::value(format!("segment: unknown setting {other:?}"))),
        }
    }
    let (a, b) = frames(first, second, &cfg)?;
    let fwd = flow.filter(|f| !f.is_none()).map(|f| crate::arrays::flow(f, "flow")).transpose()?;
    let bwd = flow_backward.filter(|f| !f.is_none()).map(|f| crate::arrays::flow(f, "flow_backward")).transpose()?;
    if bwd.is_some() && fwd.is_none() {
        return Err(crate::errors::value("flow_backward goes with flow"));
    }
    if fwd.is_some() && (init.is_some_and(|i| !i.is_none()) || model.is_some_and(|m| !m.is_none())) {
        return Err(crate::errors::value("init and model start a solve, and flow segments a given flow without one: give one or the other"));
    }
    let (start, _) = if fwd.is_some() { (epiflow::Start::Zero, String::new()) } else { start(init, model)? };
    let (forward, s) = released(py, threads, || {
        let given = fwd.as_ref().map(|forward| GivenFlow { forward, backward: bwd.as_ref() });
        segment_frames(&a, &b, given, &cfg, &start, &p)
    })?;
    let out = PyDict::new(py);
    let counts: Vec<usize> = (0..s.fundamentals.len()).map(|k| s.labels.iter().filter(|&&l| l as usize == k).count()).collect();
    out.set_item("labels", plane_array(py, a.width, a.height, s.labels))?;
    let fs: Vec<Vec<Vec<f64>>> = s.fundamentals.iter().map(|f| (0..3).map(|r| (0..3).map(|c| f[(r, c)]).collect()).collect()).collect();
    out.set_item("fundamentals", fs)?;
    out.set_item("pixels", counts)?;
    out.set_item("flow", flow_array(py, &forward))?;
    Ok(out)
}
