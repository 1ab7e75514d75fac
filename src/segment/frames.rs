//! Segmentation of two frames: the flow (given, or solved with the backward flow for the
//! occlusion test) and its rigid motions. `epiflow segment` and Python's `epiflow.segment` run
//! this.

use super::{segment, SegmentParams, Segmentation};
use crate::energy::epipolar::EpipolarParams;
use crate::energy::occlusion;
use crate::error::{Error, Result};
use crate::estimator::Start;
use crate::flow::Flow;
use crate::plane::Plane;
use crate::solver::{self, RefineConfig};

impl SegmentParams {
    /// Refuses settings outside their ranges, naming the command line's flags.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::Invalid(m.to_string()));
        if let Some(k) = self.motions {
            if !(1..=20).contains(&k) {
                return bad("--motions must be within 1..=20");
            }
        }
        if !(16..=4000).contains(&self.samples) {
            return bad("--samples must be within 16..=4000");
        }
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            return bad("--lambda must be positive");
        }
        if !(self.motion_cost.is_finite() && self.motion_cost >= 0.0) {
            return bad("--motion-cost must be finite and ≥ 0");
        }
        if !(self.boundary.is_finite() && self.boundary >= 0.0) {
            return bad("--boundary must be finite and ≥ 0");
        }
        if self.max_pixels < 1024 {
            return bad("--max-pixels must be at least 1024");
        }
        if !(self.interior_px.is_finite() && self.interior_px >= 0.0) {
            return bad("--interior-px must be finite and ≥ 0");
        }
        Ok(())
    }
}

/// The solver's settings for a segmentation: the backward flow solved (the forward-backward test
/// decides which pixels are segmented) and, unless `epipolar_given`, no epipolar term, since no
/// camera F should pull a flow that may hold several motions.
pub fn segment_config(cfg: &RefineConfig, epipolar_given: bool) -> RefineConfig {
    let mut cfg = cfg.clone();
    cfg.backward = true;
    if !epipolar_given {
        cfg.energy.epipolar = EpipolarParams::default();
    }
    cfg
}

/// A flow to segment as it is, with its backward flow for the occlusion test (without one, every
/// pixel is segmented).
pub struct GivenFlow<'a> {
    /// The forward flow.
    pub forward: &'a Flow,
    /// The backward flow.
    pub backward: Option<&'a Flow>,
}

/// Segments the motion from `first` to `second`: of `given`, or of the flow solved with `cfg`
/// (see [`segment_config`]) from `start`.
pub fn segment_frames(first: &Plane, second: &Plane, given: Option<GivenFlow>, cfg: &RefineConfig, start: &Start, params: &SegmentParams) -> Result<(Flow, Segmentation)> {
    params.validate()?;
    let (forward, visible) = match given {
        Some(g) => {
            solver::check_inputs(first, second, Some(g.forward))?;
            let visible = match g.backward {
                Some(b) => {
                    solver::check_inputs(first, second, Some(b))?;
                    occlusion::visibility(g.forward, b, cfg.occlusion, 1.0)
                }
                None => vec![1.0; g.forward.pixels()],
            };
            (g.forward.clone(), visible)
        }
        None => {
            let init = start.flow(first, second)?;
            let r = solver::refine_owned(first, second, cfg, init)?;
            (r.forward, r.visible)
        }
    };
    let s = segment(&forward, &visible, first, params)?;
    Ok((forward, s))
}
