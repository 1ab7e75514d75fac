//! The coarse-to-fine driver, in the shape of OpenCV's DIS `calc()`: validate the inputs, build
//! both pyramids once, then walk from the coarsest level to the finest; at each level run the
//! warping stages (occlusion masks from the forward-backward check, then L-BFGS on the forward
//! and on the backward flow), and upsample both flows (×2, vectors rescaled) into the next level.

use super::config::RefineConfig;
use super::median::median_filter;
use super::minimize::minimize;
use super::report::{LevelReport, Report};
use crate::energy::occlusion::visibility;
use crate::energy::{Energy, Frame, Level};
use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::plane::Plane;
use crate::pyramid::{level_count, Pyramid};
use std::time::Instant;

/// Smallest frame side the solver accepts.
pub const MIN_SIDE: usize = 8;

/// The result of `refine`.
#[derive(Clone, Debug)]
pub struct Refined {
    /// Flow from the first frame to the second.
    pub forward: Flow,
    /// Flow from the second frame to the first (zero if `backward` was off).
    pub backward: Flow,
    /// Visibility of the first frame's pixels (1 visible, 0 occluded by the forward-backward check).
    pub visible: Vec<f32>,
    /// What the solve did.
    pub report: Report,
}

fn check_inputs(first: &Plane, second: &Plane, init: Option<&Flow>) -> Result<()> {
    if (first.width, first.height) != (second.width, second.height) {
        return Err(Error::Invalid(format!(
            "frames differ in size: {}x{} and {}x{}",
            first.width, first.height, second.width, second.height
        )));
    }
    if first.width < MIN_SIDE || first.height < MIN_SIDE {
        return Err(Error::Invalid(format!(
            "frames of {}x{} are too small: both sides must be at least {MIN_SIDE} pixels",
            first.width, first.height
        )));
    }
    if first.data.iter().chain(&second.data).any(|x| !x.is_finite()) {
        return Err(Error::Invalid("frames contain non-finite values".into()));
    }
    if let Some(f) = init {
        if (f.width, f.height) != (first.width, first.height) {
            return Err(Error::Invalid(format!(
                "initial flow is {}x{}, frames are {}x{}",
                f.width, f.height, first.width, first.height
            )));
        }
        if !f.is_finite() || f.data.iter().any(|x| x.abs() > 1e6) {
            return Err(Error::Invalid("initial flow contains unknown or non-finite vectors".into()));
        }
    }
    Ok(())
}

/// Computes forward (and backward) flow between `first` and `second` (luma in [0, 1]).
pub fn refine(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Option<&Flow>) -> Result<Refined> {
    cfg.validate()?;
    check_inputs(first, second, init)?;
    let t0 = Instant::now();
    let count = cfg.levels.unwrap_or_else(|| level_count(first.width, first.height, cfg.min_side));
    let p1 = Pyramid::build(first, count);
    let p2 = Pyramid::build(second, count);
    let coarsest = &p1.levels[count - 1];
    let (mut fwd, mut bwd) = match init {
        Some(f) => {
            let c = f.resized(coarsest.width, coarsest.height);
            let mut b = c.clone();
            b.data.iter_mut().for_each(|x| *x = -*x);
            (c, b)
        }
        None => (Flow::zeros(coarsest.width, coarsest.height), Flow::zeros(coarsest.width, coarsest.height)),
    };
    let mut report = Report { optimizer: format!("{:?}", cfg.optimizer), ..Default::default() };
    let finest = cfg.skip_finest.min(count - 1);
    let mut visible = vec![1.0; fwd.pixels()];
    for l in (finest..count).rev() {
        let (w, h) = (p1.levels[l].width, p1.levels[l].height);
        if (fwd.width, fwd.height) != (w, h) {
            fwd = fwd.resized(w, h);
            bwd = bwd.resized(w, h);
        }
        let scale = w as f32 / first.width as f32;
        let iterations = if l == finest { cfg.finest_iterations } else { cfg.iterations };
        let lr;
        (fwd, bwd, visible, lr) = solve_level(&p1.levels[l], &p2.levels[l], fwd, bwd, cfg, iterations, scale, l)?;
        report.levels.push(lr);
    }
    if finest > 0 {
        fwd = fwd.resized(first.width, first.height);
        bwd = bwd.resized(first.width, first.height);
        visible = visibility(&fwd, &bwd, cfg.occlusion, 1.0);
    }
    report.seconds = t0.elapsed().as_secs_f64();
    Ok(Refined { forward: fwd, backward: bwd, visible, report })
}

type LevelResult = (Flow, Flow, Vec<f32>, LevelReport);

/// The warping stages of one level.
#[allow(clippy::too_many_arguments)]
fn solve_level(i1: &Plane, i2: &Plane, mut fwd: Flow, mut bwd: Flow, cfg: &RefineConfig, iterations: u64, scale: f32, index: usize) -> Result<LevelResult> {
    let t0 = Instant::now();
    let (f1, f2) = (Frame::new(i1.clone()), Frame::new(i2.clone()));
    let mut lr = LevelReport { level: index, width: i1.width, height: i1.height, ..Default::default() };
    let mut vis_f = vec![1.0; fwd.pixels()];
    for stage in 0..cfg.stages {
        // Masks from the current pair of flows, fixed for this stage.
        vis_f = visibility(&fwd, &bwd, cfg.occlusion, scale);
        let mut level_f = Level::new(&f1, &f2);
        level_f.set_visible(vis_f.clone());
        let mut energy_f = Energy::from_params(&cfg.energy, &level_f);
        energy_f.restage(&level_f, &fwd);
        let (nf, mut rep) = minimize(&energy_f, &level_f, fwd, cfg, iterations)?;
        fwd = nf;
        rep.direction = "forward";
        rep.stage = stage;
        lr.solves.push(rep);
        if cfg.backward {
            let vis_b = visibility(&bwd, &fwd, cfg.occlusion, scale);
            let mut level_b = Level::new(&f2, &f1);
            level_b.set_visible(vis_b);
            let mut energy_b = Energy::from_params(&cfg.energy, &level_b);
            energy_b.restage(&level_b, &bwd);
            let (nb, mut rep) = minimize(&energy_b, &level_b, bwd, cfg, iterations)?;
            bwd = nb;
            rep.direction = "backward";
            rep.stage = stage;
            lr.solves.push(rep);
        }
        median_filter(&mut fwd, cfg.median_radius);
        median_filter(&mut bwd, cfg.median_radius);
    }
    if cfg.backward {
        vis_f = visibility(&fwd, &bwd, cfg.occlusion, scale);
    }
    lr.occluded_fraction = vis_f.iter().filter(|&&v| v == 0.0).count() as f64 / vis_f.len() as f64;
    lr.seconds = t0.elapsed().as_secs_f64();
    Ok((fwd, bwd, vis_f, lr))
}
