//! The coarse-to-fine driver, in the shape of OpenCV's DIS `calc()`: validate the inputs, build
//! both pyramids once, then walk from the coarsest level to the finest; at each level run the
//! warping stages (occlusion masks from the forward-backward check, then L-BFGS on the forward
//! and on the backward flow), and upsample both flows (×2, vectors rescaled) into the next level.

use super::config::RefineConfig;
use super::median::{guided_median_filter, median_filter};
use super::minimize::minimize;
use super::report::{LevelReport, MotionsReport, RematchReport, Report, SolveReport};
use crate::energy::epipolar::motions::Motions;
use crate::energy::epipolar::{calib, rigidity, EpipolarMode, EpipolarParams, AUTO_RECTIFIED_CUT_PX};
use crate::matching;
use crate::segment::{self, SegmentParams};
use std::sync::Arc;
use crate::energy::occlusion::{occluded_fraction, visibility, OcclusionCheck};
use crate::energy::{Energy, EnergyParams, Frame, Level};
use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::plane::Plane;
use crate::pyramid::{level_count, level_sizes, Pyramid};
use std::borrow::Cow;
use std::time::Instant;

/// Smallest frame side the solver accepts.
pub const MIN_SIDE: usize = 8;

/// The result of `refine`.
#[derive(Clone, Debug)]
pub struct Refined {
    /// Flow from the first frame to the second.
    pub forward: Flow,
    /// Flow from the second frame to the first (−init, or zero, if it was not solved:
    /// see `RefineConfig::solves_backward`). Solved on every `cfg.backward_every`-th level and
    /// carried up on the others; the finest level solves it only with `cfg.backward`, otherwise
    /// this is a coarser level's, upsampled (nothing uses it).
    pub backward: Flow,
    /// Visibility of the first frame's pixels (1 visible, 0 occluded by the forward-backward check
    /// of `forward` and `backward`; all 1 if the backward flow was not solved).
    pub visible: Vec<f32>,
    /// What the solve did.
    pub report: Report,
}

/// The checks `refine` makes of its inputs (same size, large enough, finite; an initial flow of
/// their size and finite), shared by everything else that works on a pair (`adapt`).
pub fn check_inputs(first: &Plane, second: &Plane, init: Option<&Flow>) -> Result<()> {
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
            return Err(Error::Invalid("the flow contains vectors that are non-finite, unknown or longer than 10⁶ px".into()));
        }
    }
    Ok(())
}

/// Computes forward (and backward) flow between `first` and `second` (luma in [0, 1]).
pub fn refine(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Option<&Flow>) -> Result<Refined> {
    on_worker(first, second, cfg, init.map(Cow::Borrowed))
}

/// As [`refine`], with the initial flow handed over: the solve drops it once it is resized to
/// the coarsest level, where a borrowed one stays alive through the finer levels, where the
/// memory peaks (a full-size flow is 8 bytes a pixel).
pub fn refine_owned(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Option<Flow>) -> Result<Refined> {
    on_worker(first, second, cfg, init.map(Cow::Owned))
}

fn on_worker(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Option<Cow<'_, Flow>>) -> Result<Refined> {
    cfg.validate()?;
    check_inputs(first, second, None)?;
    // Before anything of the solve's size is allocated.
    super::memory::check(first.width, first.height, cfg)?;
    let init = match init {
        Some(f) => Some(Cow::Owned(super::start::prepare(f.into_owned(), first.width, first.height)?.0)),
        None => None,
    };
    if super::start::featureless(first) || super::start::featureless(second) {
        // Every flow explains a constant frame equally: the answer is no motion, not the
        // start's (the network's bias on two black frames was a uniform (2.25, −4.25) px).
        let (w, h) = (first.width, first.height);
        let report = Report { optimizer: format!("{:?}", cfg.optimizer), start: "none (featureless frames: zero flow)".into(), ..Default::default() };
        return Ok(Refined { forward: Flow::zeros(w, h), backward: Flow::zeros(w, h), visible: vec![1.0; w * h], report });
    }
    // Run on a rayon worker: a parallel loop started from any other thread is injected into the
    // pool and the caller sleeps until it ends, a futex round trip per loop, and the solver
    // starts thousands of small loops (every sweep of every iteration of the coarse levels).
    if rayon::current_thread_index().is_none() {
        return rayon::scope(|_| refine_on_worker(first, second, cfg, init));
    }
    refine_on_worker(first, second, cfg, init)
}

fn refine_on_worker(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Option<Cow<'_, Flow>>) -> Result<Refined> {
    let p = &cfg.energy.epipolar;
    if !matches!(p.mode, EpipolarMode::Motions { .. }) || p.motions.is_some() || p.weight <= 0.0 {
        return solve_and_rematch(first, second, cfg, init);
    }
    // Mode `motions` without given motions: solve as `auto` does, segment the flow into rigid
    // motions, and where there are several, solve the finest levels again with each pixel held
    // to its own motion's F. One motion is `auto`'s case, and its verdict stands: a single F
    // fitted to a scene that moves without being rigid hurts (Middlebury's Dimetrodon 0.108 →
    // 0.251, RubberWhale 0.092 → 0.274), and a rectified pair has its exact F (Venus 0.221 → 0.274).
    let auto = RefineConfig { energy: EnergyParams { epipolar: EpipolarParams::auto(), ..cfg.energy.clone() }, ..cfg.clone() };
    let solved = solve_and_rematch(first, second, &auto, init)?;
    let t0 = Instant::now();
    let seg = match segment::segment(&solved.forward, &solved.visible, first, &SegmentParams::default()) {
        Ok(seg) if seg.fundamentals.len() > 1 => seg,
        // One motion, or nothing to segment (too few usable pixels, no cluster that an F fits):
        // the first solve stands, and the report says how many motions there were.
        found => {
            let (mut solved, seconds) = (solved, t0.elapsed().as_secs_f64());
            solved.report.motions = Some(MotionsReport { motions: found.map_or(0, |s| s.fundamentals.len()), seconds, solved_again: false });
            solved.report.seconds += seconds;
            return Ok(solved);
        }
    };
    let count = seg.fundamentals.len();
    let motions = Motions::new(first.width, first.height, seg.labels, seg.fundamentals)?;
    let mut again = cfg.clone();
    (again.init_levels, again.init_fallback, again.rematch) = (MOTIONS_LEVELS, false, false);
    again.energy.epipolar.motions = Some(Arc::new(motions));
    let mut refined = descend(first, second, &again, Some(Cow::Borrowed(&solved.forward)), None, Span::WHOLE)?;
    let seconds = t0.elapsed().as_secs_f64();
    (refined.report.rigid, refined.report.rectified, refined.report.rematch) = (solved.report.rigid, solved.report.rectified, solved.report.rematch.clone());
    refined.report.motions = Some(MotionsReport { motions: count, seconds, solved_again: true });
    refined.report.seconds = solved.report.seconds + seconds;
    Ok(refined)
}

/// Mode `motions` solves this many of the finest levels again under the segmentation's motions.
pub const MOTIONS_LEVELS: usize = 3;

/// Where a descent stops, and the `--epipolar auto` verdicts it starts with.
#[derive(Clone, Copy, Default)]
struct Span<'g> {
    /// The last level solved, once `auto`'s rectified-stereo verdict is taken (else the descent
    /// goes on to the finest). Above the configured finest level, the flows are handed over at
    /// that level's grid, to be solved on by [`solve_on`].
    stop: usize,
    /// (rigid, rectified), as the descent that went before found them.
    verdict: (Option<bool>, Option<bool>),
    /// Forward and backward flows at the grid of level `stop`, fused into the flows that enter
    /// it (`fusion::fuse_flows`, each direction under its own energy) before it is solved, when
    /// it is not the coarsest.
    guide: Option<(&'g Flow, &'g Flow)>,
}

impl Span<'_> {
    /// Every level, down to the configured finest.
    const WHOLE: Span<'static> = Span { stop: 0, verdict: (None, None), guide: None };
}

fn solve_and_rematch(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Option<Cow<'_, Flow>>) -> Result<Refined> {
    if !cfg.rematch {
        return descend(first, second, cfg, init, None, Span::WHOLE);
    }
    // Re-match, solve the finest levels again from that, keep the flow whose data terms are
    // clearly lower: a fast object that the coarse levels lost is brought back by the patch
    // search's propagation (Sintel market_5: 19.3 px → 13.8 after the pass → 12.8 after the
    // second solve), and where the pass only adds noise the first solve stays. With a join
    // level, the pass starts from the first solve's flow at that level, the second solve stops
    // there too, and a clear win is decided there: the finer levels, most of a solve's cost, are
    // then solved once, from the winner.
    let t_all = Instant::now();
    let join = join_level(first, cfg);
    let (upper, handover) = descend_with(first, second, cfg, init, None, Span { stop: join, verdict: (None, None), guide: None }, None)?;
    let (pyramids, frames_at_join) = handover.map_or((None, None), |h| (Some(h.pyramids), h.frames));
    fn full<'a>(f: &'a Flow, first: &Plane) -> Cow<'a, Flow> {
        if (f.width, f.height) == (first.width, first.height) { Cow::Borrowed(f) } else { Cow::Owned(f.resized(first.width, first.height)) }
    }
    let t0 = Instant::now();
    let (start, moved) = {
        let forward = full(&upper.forward, first);
        let start = matching::rematch(first, second, &forward, &random_search(cfg));
        let moved = matching::moved_fraction(&forward, &start);
        (start, moved)
    };
    let mut rematch_seconds = t0.elapsed().as_secs_f64();
    let finish = |mut kept: Refined, report: RematchReport, seconds: f64| {
        kept.report.rematch = Some(RematchReport { seconds, ..report });
        kept.report.seconds = t_all.elapsed().as_secs_f64();
        Ok(kept)
    };
    // A pass that moved few pixels far found nothing the first solve lost (Middlebury: under 6 %
    // moved by more than 3 px on seven of eight pairs, and no second solve won there).
    if moved < cfg.rematch_trigger as f64 {
        // The join level's frames would otherwise be held through the finer levels (592×444:
        // 3.5 MB of the heap's peak).
        drop((start, frames_at_join));
        return finish(solve_on(first, second, cfg, upper, join, pyramids)?, RematchReport { moved, ..Default::default() }, rematch_seconds);
    }
    let t1 = Instant::now();
    let again_cfg = RefineConfig {
        init_levels: cfg.rematch_levels,
        rematch: false,
        // The second solve follows the pass's flow: a path from zero beside it would redo the
        // first solve's fallback, and where it won it dropped what the pass found (measured on
        // every group, docs/findings.md, "Random search in the re-match's pass").
        init_fallback: cfg.init_fallback && !cfg.rematch_search,
        iterations: cfg.rematch_iterations(cfg.iterations),
        penultimate_iterations: cfg.rematch_iterations(cfg.penultimate_iterations),
        progress: cfg.progress.phase("second solve"),
        ..cfg.clone()
    };
    // The same pass on the first solve's backward flow: the second solve's backward start where
    // it agrees better, and the backward guide.
    let at_join = |r: &Refined| r.forward.pixels() < first.width * first.height;
    let guided = cfg.rematch_guide && cfg.solves_backward() && join > 0 && at_join(&upper);
    let searched = (cfg.solves_backward() && (cfg.rematch_backward || guided)).then(|| matching::rematch(second, first, &full(&upper.backward, first), &random_search(cfg)));
    // The guide ([`RefineConfig::rematch_guide`]): the pass's two flows at the join's grid.
    let (w, h) = (upper.forward.width, upper.forward.height);
    let guide = searched.as_ref().filter(|_| guided).map(|backward| (start.resized(w, h), backward.resized(w, h)));
    let backward_start = searched.filter(|_| cfg.rematch_backward).and_then(|searched| better_backward_start(&start, searched, cfg));
    let backward_searched = backward_start.is_some();
    // The pass's flow is moved in: the solve keeps only its coarsest level's copy, so that the
    // peak is the first solve's plus the flows it returned (1184×888: 286 B/px, 315 with the
    // full-size start held and the finest frames copied).
    let span = Span { stop: join, verdict: (None, None), guide: guide.as_ref().map(|(f, b)| (f, b)) };
    let again = descend(first, second, &again_cfg, Some(Cow::Owned(start)), backward_start, span)?;
    drop(guide);
    let mut report = RematchReport { moved, solved_again: true, backward_searched, guide: again.report.guided, ..Default::default() };
    if let (Some(frames), true) = (&frames_at_join, at_join(&upper) && at_join(&again)) {
        let scale = frames.0.image.width as f32 / first.width as f32;
        let (energy_first, energy_rematched) = judge_energies(frames, &upper, &again, cfg, scale);
        (report.join_energy_first, report.join_energy_rematched) = (Some(energy_first), Some(energy_rematched));
        if energy_rematched < (1.0 - ENERGY_TIE) * energy_first {
            // A clear win at the join: the first solve's flow is dropped there, and the second
            // solve's is solved on alone (the finer levels' time counts as the solve's, in its
            // levels).
            (report.taken, report.taken_at_join) = (true, true);
            rematch_seconds += t1.elapsed().as_secs_f64();
            drop((upper, frames_at_join));
            return finish(solve_on(first, second, cfg, again, join, pyramids)?, report, rematch_seconds);
        }
        if cfg.rematch_fuse_at_join {
            // No clear win at the join: the two solves are fused there pixel by pixel, each
            // direction under its own data terms, and the finer levels are solved once, from the
            // fused flows, which smooths the seams. Where neither wins whole, each has regions the
            // other lost (Chairs 0000005 4.555 → 4.478 px, Urban2 0.252 → 0.239), and the finer
            // levels, most of a solve's cost, are not solved twice.
            let (forward, shares) = fuse_direction(frames, cfg, false, [&upper.forward, &again.forward]);
            (report.fusion, report.fused_at_join) = (Some(shares), true);
            let mut joined = Refined { forward, ..upper };
            // Without the occlusion test nothing solved the backward flows: nothing to fuse.
            if cfg.solves_backward() {
                let (backward, shares) = fuse_direction(frames, cfg, true, [&joined.backward, &again.backward]);
                (joined.backward, report.fusion_backward) = (backward, Some(shares));
            }
            rematch_seconds += t1.elapsed().as_secs_f64();
            drop((again, frames_at_join));
            return finish(solve_on(first, second, cfg, joined, join, pyramids)?, report, rematch_seconds);
        }
    }
    // No clear win at the join (or no join): both flows are solved on to the finest level and
    // judged there, as wholes or pixel by pixel.
    drop(frames_at_join);
    let again = solve_on(first, second, &again_cfg, again, join, pyramids.clone())?;
    rematch_seconds += t1.elapsed().as_secs_f64();
    let solved = solve_on(first, second, cfg, upper, join, pyramids)?;
    let t2 = Instant::now();
    let frames = (Frame::new(first.clone()), Frame::new(second.clone()));
    let (energy_first, energy_rematched) = judge_energies(&frames, &solved, &again, cfg, 1.0);
    (report.energy_first, report.energy_rematched) = (Some(energy_first), Some(energy_rematched));
    // Taken whole only on a clear win, as the fallback breaks ties (Urban3: 1.4 % lower, and worse,
    // 0.41 → 0.78 px; market_5: 5.7 % lower).
    report.taken = energy_rematched < (1.0 - ENERGY_TIE) * energy_first;
    if report.taken {
        return finish(again, report, rematch_seconds + t2.elapsed().as_secs_f64());
    }
    // Not a clear win for the whole image: the two flows are fused pixel by pixel. Where the
    // second solve found what the first lost locally (Chairs, the stereo pair), those regions
    // are taken; a clear win stays whole, since a fast object's textureless inside gives the
    // data terms nothing to choose by, and a fusion would give it back to the first solve
    // (market_5 13.5 → 18.4). The backward flow and the occlusion mask stay the first solve's.
    let (fused, shares) = fuse_direction(&frames, cfg, false, [&solved.forward, &again.forward]);
    report.fusion = Some(shares);
    finish(Refined { forward: fused, ..solved }, report, rematch_seconds + t2.elapsed().as_secs_f64())
}

/// The level at which the re-match's pass starts and the second solve is first judged
/// ([`RefineConfig::rematch_join`]), or 0 (at the finest level, after both solves) where the
/// pyramid is too short for the second solve to reach it from above, it is not above the levels
/// passed through unsolved (`skip_finest`, `skip_below_finest`) by at least one solved level, or
/// the start's fallback is still undecided there. (A descent also passes the
/// join while `auto`'s rectified-stereo verdict is open: see [`descend`].)
fn join_level(first: &Plane, cfg: &RefineConfig) -> usize {
    let count = cfg.levels.unwrap_or_else(|| level_count(first.width, first.height, cfg.min_side, cfg.scale_factor));
    let join = cfg.rematch_join;
    // The start's fallback path from zero must be decided above the join (at the first level of
    // at least `init_fallback_scale`), since the descent hands over one path.
    let width = level_sizes(first.width, first.height, join + 1, cfg.scale_factor)[join].0;
    let decided = width as f32 / first.width as f32 >= cfg.init_fallback_scale;
    // The levels passed through unsolved below it must lie inside the levels solved on from
    // it, which then skip them as a whole descent does.
    let below = cfg.skip_finest.min(count.saturating_sub(1)) + cfg.skip_below_finest + 1;
    let usable = join > below && join + 1 < cfg.rematch_levels.min(count) && decided;
    if usable { join } else { 0 }
}

/// Solves the levels below `join` (none when 0) from a descent that stopped there, its verdicts
/// kept; one report, the upper levels' first.
fn solve_on(first: &Plane, second: &Plane, cfg: &RefineConfig, upper: Refined, join: usize, pyramids: Option<Pyramids>) -> Result<Refined> {
    if join == 0 || upper.forward.pixels() == first.width * first.height {
        return Ok(upper);
    }
    let cfg = RefineConfig { init_levels: join, init_fallback: false, rematch: false, progress: cfg.progress.phase("finest levels"), ..cfg.clone() };
    let verdict = (upper.report.rigid, upper.report.rectified);
    let (mut lower, _) = descend_with(first, second, &cfg, Some(Cow::Owned(upper.forward)), Some(upper.backward), Span { stop: 0, verdict, guide: None }, pyramids)?;
    let mut report = upper.report;
    (report.rigid, report.rectified) = (lower.report.rigid, lower.report.rectified);
    report.levels.append(&mut lower.report.levels);
    report.pyramid_seconds += lower.report.pyramid_seconds;
    report.seconds += lower.report.seconds;
    Ok(Refined { report, ..lower })
}

/// The data energies of the two solves' forward flows (on `frames`' grid), on the pixels both
/// call visible. A fast object's correct flow occludes what it moves over, and counting those
/// pixels would favour the flow that missed the object; each flow's own mask would favour the
/// flow that calls more pixels occluded. The data terms alone judge (no smoothness, no epipolar
/// term, which would be refitted to each flow): the smoothness term prefers the flow that
/// smoothed the fast object away (market_5, jointly visible pixels: full energy 0.0161 first
/// against 0.0182 re-matched, data terms 0.0122 against 0.0115, EPE 19.3 against 12.8).
fn judge_energies(frames: &(Frame, Frame), first: &Refined, again: &Refined, cfg: &RefineConfig, scale: f32) -> (f64, f64) {
    let visible: Vec<f32> = first.visible.iter().zip(&again.visible).map(|(a, b)| a * b).collect();
    let mut judge = cfg.clone();
    (judge.energy.smooth1, judge.energy.smooth2, judge.energy.epipolar.weight) = (0.0, 0.0, 0.0);
    let energy = |f: &Flow| {
        let (level, energy) = direction_energy(&frames.0, &frames.1, f, Some(visible.clone()), &judge, scale, false);
        energy.eval(&level, f, &mut Flow::zeros(f.width, f.height))
    };
    (energy(&first.forward), energy(&again.forward))
}
/// The backward flow the second solve starts from, when it is not the negated forward start:
/// `searched`, the same pass run on the first solve's backward flow, where that agrees with the pass's
/// forward flow on clearly more pixels under the occlusion test ([`AGREEMENT_MARGIN`]). A fast object that the first solve
/// lost is lost in both directions, and the negated forward flow puts the object's backward
/// vectors where the object was, not where it went; the pass brings the object back in the
/// backward flow as in the forward one (Sintel market_5, final: 12.48 → 11.37 px). Where the
/// negated start agrees better, it stays (Flying Chairs 0000000, where the pass's backward flow
/// gives 5.03 px against 4.33).
fn better_backward_start(forward: &Flow, searched: Flow, cfg: &RefineConfig) -> Option<Flow> {
    let negated = forward.negated();
    let agreeing = |backward: &Flow| visibility(forward, backward, cfg.occlusion, 1.0).iter().map(|&v| v as f64).sum::<f64>();
    (agreeing(&searched) > agreeing(&negated) + AGREEMENT_MARGIN * forward.pixels() as f64).then_some(searched)
}

/// The re-match pass's random search under `cfg` ([`RefineConfig::rematch_search`]).
fn random_search(cfg: &RefineConfig) -> matching::RandomSearch {
    if cfg.rematch_search { matching::RandomSearch::DEFAULT } else { matching::RandomSearch::NONE }
}

/// How many more of the pixels (a fraction) the searched backward start must agree on than the
/// negated one, as [`ENERGY_TIE`] asks of a clear win in energy. Measured on the 32 pairs: the
/// searched start won by 5.7–22 % of the pixels on the pairs it helps (all of Sintel's), and by
/// 0.7 % and 1.3 % on Flying Chairs 0000003 and 0000007, which it made worse (0.876 → 0.899,
/// 1.705 → 1.945 px).
const AGREEMENT_MARGIN: f64 = 0.02;

/// One coarse-to-fine solve. An initial flow that the solve owns (the re-match's) is dropped once
/// it is resized to the coarsest level: at full size it would be held through the finest level's
/// solve, where the memory peaks. A borrowed one (the caller's) is only read. The backward flow
/// starts from `init`'s negation, or from `init_backward` when given (with `init`).
fn descend(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Option<Cow<'_, Flow>>, init_backward: Option<Flow>, span: Span<'_>) -> Result<Refined> {
    descend_with(first, second, cfg, init, init_backward, span, None).map(|(refined, _)| refined)
}

/// The two frames' pyramids; level 0 is left empty (the caller's frames stand for it).
type Pyramids = (Pyramid, Pyramid);

/// What a descent that stopped above the finest level hands over: its pyramids' levels below
/// the stop, and the frames of the level it stopped at (with their derivatives).
struct Handover {
    pyramids: Pyramids,
    frames: Option<(Frame, Frame)>,
}

/// [`descend`], on the pyramids given (a descent that stopped above has its levels below the
/// stop left, the same bytes as built again), or built here. A descent that stops early hands
/// over its unused levels and its last frames.
fn descend_with(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Option<Cow<'_, Flow>>, init_backward: Option<Flow>, span: Span<'_>, pyramids: Option<Pyramids>) -> Result<(Refined, Option<Handover>)> {
    cfg.validate()?;
    // A partial descent's continuation starts from the grid of the level it stopped at.
    let at_level = init.as_deref().is_some_and(|f| (f.width, f.height) != (first.width, first.height));
    check_inputs(first, second, if at_level { None } else { init.as_deref() })?;
    let t0 = Instant::now();
    // Levels below 2 px a side cannot be sampled (the bilinear cell is 2×2); an explicit count
    // that would need them is an error, not a panic deep in the solve.
    let most = level_count(first.width, first.height, 2, cfg.scale_factor);
    if let Some(n) = cfg.levels.filter(|&n| n > most) {
        return Err(Error::Invalid(format!(
            "{n} pyramid levels asked, but frames of {}x{} at scale factor {} have at most {most} levels of at least 2 pixels a side",
            first.width, first.height, cfg.scale_factor
        )));
    }
    let mut count = cfg.levels.unwrap_or_else(|| level_count(first.width, first.height, cfg.min_side, cfg.scale_factor));
    if init.is_some() && cfg.init_levels > 0 {
        count = count.min(cfg.init_levels);
    }
    // Side by side: a pyramid is a chain of levels, each made from the one before, and its
    // coarse levels are too small to keep two cores busy.
    let tp = Instant::now();
    let (mut p1, mut p2) = match pyramids {
        Some((mut a, mut b)) if a.levels.len() >= count && b.levels.len() >= count => {
            a.levels.truncate(count);
            b.levels.truncate(count);
            (a, b)
        }
        _ => rayon::join(|| Pyramid::build(first, count, cfg.scale_factor), || Pyramid::build(second, count, cfg.scale_factor)),
    };
    let pyramid_seconds = tp.elapsed().as_secs_f64();
    // The levels' sizes by the pyramid's own rule, not from its planes: some are dropped below,
    // or were by the descent that handed the pyramids over.
    let sizes = level_sizes(first.width, first.height, count, cfg.scale_factor);
    debug_assert!(p1.levels.iter().zip(&sizes).all(|(p, &s)| p.data.is_empty() || (p.width, p.height) == s));
    let finest = cfg.skip_finest.min(count - 1);
    // The levels just below the finest are passed through unsolved (`skip_below_finest`), as long
    // as a coarser level was solved before them.
    let passed = |l: usize| l > finest && l <= finest + cfg.skip_below_finest && l + 1 < count;
    // Level 0 is the caller's frames: the pyramid's copies are dropped here and taken again at the
    // finest level, so that they are not held through the coarser ones (592×444: 2.1 MB). The
    // levels passed through are never read (not even after a restart, which passes them too):
    // dropped now, since they would otherwise be held through the levels above them, the
    // penultimate's two solves among them, where the memory peaks (592×444: 1.5 MB).
    for l in (0..count).filter(|&l| l == 0 || passed(l)) {
        (p1.levels[l], p2.levels[l]) = (Plane::zeros(0, 0), Plane::zeros(0, 0));
    }
    let (cw, ch) = sizes[count - 1];
    let init = init.map(|f| f.resized(cw, ch));
    let init_backward = init_backward.filter(|_| init.is_some()).map(|b| b.resized(cw, ch));
    // The flows that enter the coarsest level: the initial flow's (backward `init_backward`, or
    // −init), or zero.
    // With an initial flow, a second path from zero runs beside it up to the first level of at
    // least `init_fallback_scale` (the coarsest if 0); there the lower energy wins.
    let entering = || {
        let zero = || (Flow::zeros(cw, ch), Flow::zeros(cw, ch));
        let paths = match &init {
            Some(c) => (c.clone(), init_backward.clone().unwrap_or_else(|| c.negated())),
            None => zero(),
        };
        (paths, (init.is_some() && cfg.init_fallback).then(zero))
    };
    let start = if init.is_some() { "init" } else { "zero" };
    let mut report = Report { optimizer: format!("{:?}", cfg.optimizer), start: start.into(), pyramid_seconds, rigid: span.verdict.0, rectified: span.verdict.1, ..Default::default() };
    let stop = span.stop.clamp(finest, count - 1);
    // A descent stops early only once `auto`'s rectified-stereo verdict is taken: one taken
    // below would restart the solve from the coarsest level, which a continuation from `stop`
    // cannot do. Until then it goes on, to the finest level if need be.
    let settled = |report: &Report| cfg.energy.epipolar.mode != EpipolarMode::Auto || report.rectified.is_some();
    let ((mut fwd, mut bwd), mut alt) = entering();
    let level_px = |l: usize| (sizes[l].0 * sizes[l].1) as u64;
    let total_px: u64 = (stop..count).map(level_px).sum();
    let mut done_px = 0u64;
    let mut l = count;
    let mut held: Option<(Frame, Frame)> = None;
    while l > finest && !(l == stop && settled(&report)) {
        if l < count {
            done_px += level_px(l);
            cfg.progress.tick(done_px, total_px);
        }
        l -= 1;
        let (w, h) = sizes[l];
        if (fwd.width, fwd.height) != (w, h) {
            fwd = fwd.resized(w, h);
            bwd = bwd.resized(w, h);
        }
        let scale = w as f32 / first.width as f32;
        // A level passed through unsolved: the flows have been resized to its grid above, and
        // the next level resizes them on from it.
        if passed(l) {
            // No frames of this level: a descent that stops here hands none over.
            held = None;
            continue;
        }
        let penultimate = l == finest + cfg.skip_below_finest + 1;
        // The level's work: (forward, backward) iterations per stage, and its stages.
        let budget = if l == finest {
            ((cfg.finest_iterations, cfg.finest_iterations), cfg.finest_stages)
        } else if penultimate {
            ((cfg.penultimate_iterations, cfg.iterations), cfg.stages)
        } else {
            ((cfg.iterations, cfg.iterations), cfg.stages)
        };
        // The frames (with their derivatives) of this level, shared by both paths and the
        // comparison between them. A level is moved out of its pyramid once no restart can come
        // back to it (only an undecided `auto` test restarts), which saves a copy of both frames;
        // the finest level's are copied from the caller's (the pyramid dropped its own).
        let restartable = cfg.energy.epipolar.mode == EpipolarMode::Auto && report.rectified.is_none();
        let level_of = |p: &mut Pyramid, base: &Plane| match l {
            0 => base.clone(),
            _ if restartable => p.levels[l].clone(),
            _ => std::mem::replace(&mut p.levels[l], Plane::zeros(0, 0)),
        };
        // Held past the loop, where a descent that stops early hands them over; the previous
        // level's are dropped first, as they would be at the end of its iteration.
        drop(held.take());
        let frames = &*held.insert((Frame::new(level_of(&mut p1, first)), Frame::new(level_of(&mut p2, second))));
        let undecided = report.rectified.is_none();
        let level_cfg = epipolar_for_level(cfg, &mut report, &frames.0, &fwd, &bwd, scale);
        if undecided && report.rectified == Some(true) && l + 1 < count {
            // A rectified pair: start again from the coarsest level with the rectified model,
            // where it pays most (the levels solved so far are those below the test's, a few
            // per cent of the time).
            (((fwd, bwd), alt), report.levels, report.start) = (entering(), Vec::new(), start.into());
            l = count;
            continue;
        }
        let cfg = level_cfg.as_ref().unwrap_or(cfg);
        if let Some((forward, backward)) = span.guide.filter(|_| l == stop && l + 1 < count) {
            debug_assert_eq!((forward.width, forward.height, backward.width, backward.height), (w, h, w, h));
            let (f, forward_shares) = fuse_direction(frames, cfg, false, [&fwd, forward]);
            let (b, backward_shares) = fuse_direction(frames, cfg, true, [&bwd, backward]);
            (fwd, bwd, report.guided) = (f, b, Some([forward_shares[1], backward_shares[1]]));
        }
        // The backward flow only feeds the occlusion masks (and the fallback's consistency
        // test). It is solved on every `backward_every`-th level and carried up from the
        // coarser level on the others: neighbouring levels' masks differ little, and it is
        // half of each level's work (measured, every 2nd level: Middlebury EPE 0.280 → 0.282,
        // a quarter less time). The finest level's last one would feed no later solve: it is
        // solved only when the caller wants it (`cfg.backward`).
        let deciding = alt.is_some() && !(scale < cfg.init_fallback_scale && l > finest);
        let backward = match (l == finest, cfg.backward) {
            (true, true) => Backward::Output,
            (true, false) => Backward::Drop,
            (false, _) if deciding || (l - finest).is_multiple_of(cfg.backward_every) => Backward::Solve,
            (false, _) => Backward::Carry,
        };
        let lr;
        let solve = |f, b| solve_level(frames, f, b, cfg, budget, scale, l, backward);
        let other;
        ((fwd, bwd, lr), other) = match alt.take() {
            // The two paths are independent until they are compared: side by side, since their
            // levels are small enough to keep one core each busy (the coarsest run their loops
            // as one task).
            Some((zf, zb)) => {
                let (zf, zb) = if (zf.width, zf.height) != (w, h) { (zf.resized(w, h), zb.resized(w, h)) } else { (zf, zb) };
                let (a, b) = rayon::join(|| solve(fwd, bwd), || solve(zf, zb));
                (a?, Some(b?))
            }
            None => (solve(fwd, bwd)?, None),
        };
        if let Some(other) = other {
            if scale < cfg.init_fallback_scale && l > finest {
                alt = Some((other.0, other.1));
            } else {
                if zero_path_wins(frames, (&fwd, &bwd), (&other.0, &other.1), cfg, scale) {
                    (fwd, bwd) = (other.0, other.1);
                    report.start = "zero (init rejected)".into();
                    report.levels.push(other.2);
                    continue;
                }
            }
        }
        report.levels.push(lr);
    }
    cfg.progress.tick(total_px, total_px);
    if l > finest {
        // A partial descent hands its flows over at the grid of its last level.
        let visible = if cfg.solves_backward() { visibility(&fwd, &bwd, cfg.occlusion, 1.0) } else { vec![1.0; fwd.pixels()] };
        report.seconds = t0.elapsed().as_secs_f64();
        p1.levels.truncate(l);
        p2.levels.truncate(l);
        return Ok((Refined { forward: fwd, backward: bwd, visible, report }, Some(Handover { pyramids: (p1, p2), frames: held })));
    }
    drop(held);
    if finest > 0 {
        fwd = fwd.resized(first.width, first.height);
        bwd = bwd.resized(first.width, first.height);
    }
    // The reported mask uses the configured test, or the paper's when the energy used none.
    let visible = if cfg.solves_backward() {
        let check = if cfg.occlusion == OcclusionCheck::None { OcclusionCheck::PAPER } else { cfg.occlusion };
        visibility(&fwd, &bwd, check, 1.0)
    } else {
        vec![1.0; fwd.pixels()]
    };
    report.seconds = t0.elapsed().as_secs_f64();
    Ok((Refined { forward: fwd, backward: bwd, visible, report }, None))
}

type LevelResult = (Flow, Flow, LevelReport);

/// With `--epipolar auto`, the settings of this level (None: `cfg` as it is). Two verdicts are
/// taken, each once per pair and kept in `report`:
/// - rectified stereo ([`rigidity::looks_rectified`]), on the flow that enters the first level of
///   at least [`rigidity::RECTIFIED_SCALE`] where it can be told: from there on the rectified
///   F = [[0,0,0],[0,0,−1],[0,1,0]] (x'ᵀFx = y − y'), a model with nothing to fit, so it can act
///   on the coarse levels, where a fitted F would follow the blurred flow;
/// - otherwise rigid or not ([`rigidity::looks_rigid`]), on the flow that enters the first level
///   of at least `min_scale` (solved without the term up to there, so F has not yet pulled it onto
///   epipolar lines): F from there on where rigid, no term where not.
fn epipolar_for_level(cfg: &RefineConfig, report: &mut Report, first: &Frame, fwd: &Flow, bwd: &Flow, scale: f32) -> Option<RefineConfig> {
    if cfg.energy.epipolar.mode != EpipolarMode::Auto {
        return None;
    }
    let scale = scale as f64;
    let deciding_rigid = report.rigid.is_none() && scale >= cfg.energy.epipolar.min_scale;
    if report.rectified.is_none() && (scale >= rigidity::RECTIFIED_SCALE || deciding_rigid) {
        let visible = visibility(fwd, bwd, cfg.occlusion, 1.0);
        // Undecided (too little horizontal motion yet) is asked again on the next level, up to the
        // rigidity test's level, where it counts as not rectified.
        report.rectified = rigidity::looks_rectified(fwd, first, &visible, scale).or(deciding_rigid.then_some(false));
    }
    let mut c = cfg.clone();
    if report.rectified == Some(true) {
        report.rigid = Some(true);
        c.energy.epipolar.mode = EpipolarMode::GtF(calib::rectified());
        c.energy.epipolar.sampson_cut = AUTO_RECTIFIED_CUT_PX;
        return Some(c);
    }
    if deciding_rigid {
        let visible = visibility(fwd, bwd, cfg.occlusion, 1.0);
        report.rigid = Some(rigidity::looks_rigid(fwd, first, &visible, scale));
    }
    c.energy.epipolar.mode = if report.rigid == Some(true) { EpipolarMode::F } else { EpipolarMode::None };
    Some(c)
}

/// Paths whose forward and backward flows disagree on fractions of the pixels this far apart
/// are told apart by that when their energies nearly tie (see [`ENERGY_TIE`]).
const FB_MARGIN: f64 = 0.005;

/// Energies within this relative difference count as a tie.
const ENERGY_TIE: f64 = 0.02;

/// Whether the path from zero should replace the path from the initial flow. The lower energy
/// wins, compared under one mask (none): each path's energy at the end of its solve is
/// normalised over its own non-occluded pixels, so a path that calls more pixels occluded would
/// look better for it (measured: with occlusion masking on, the rough start of the 24 px test
/// lost to zero this way). When the energies tie within [`ENERGY_TIE`] and both flows are
/// solved, the path whose forward and backward flows agree (|V_f + V_b(x + V_f)| ≤ 3 px) on more
/// pixels wins instead, if the two differ by more than [`FB_MARGIN`]. Measured: on Sintel clean
/// market_5 the network's path has the lower energy by 1.8 % (0.02604 against 0.02651), is
/// consistent on 0.7 % fewer pixels, and ends 21.8 px off, against 18.7 from zero. Letting
/// consistency decide whatever the energies broke two held-out data_synth scenes, where the
/// network's path had 5 % and 16 % less energy and was right (4.3 → 13.4 and 2.8 → 7.3 px).
fn zero_path_wins(frames: &(Frame, Frame), init: (&Flow, &Flow), zero: (&Flow, &Flow), cfg: &RefineConfig, scale: f32) -> bool {
    let (e_init, e_zero) = (unmasked_energy(frames, init.0, init.1, cfg, scale), unmasked_energy(frames, zero.0, zero.1, cfg, scale));
    if cfg.solves_backward() && (e_init - e_zero).abs() <= ENERGY_TIE * e_init.min(e_zero) {
        let inconsistent = |(f, b): (&Flow, &Flow)| occluded_fraction(&visibility(f, b, OcclusionCheck::PAPER, 1.0));
        let (o_init, o_zero) = (inconsistent(init), inconsistent(zero));
        if (o_init - o_zero).abs() > FB_MARGIN {
            return o_zero < o_init;
        }
    }
    // An exact tie (frames with nothing to match where the start differs) goes to zero: no
    // evidence for the start's motion.
    e_zero <= e_init
}

/// The energy of `flow` as a start of `first` → `second`: the data and smoothness terms at full
/// resolution, every pixel counted (no epipolar term, which would be refitted to each flow). What
/// a sequence's warm start picks its start by.
pub fn start_energy(first: &Plane, second: &Plane, flow: &Flow, cfg: &RefineConfig) -> f64 {
    let frames = (Frame::new(first.clone()), Frame::new(second.clone()));
    let mut c = cfg.clone();
    c.energy.epipolar.weight = 0.0;
    let (level, energy) = direction_energy(&frames.0, &frames.1, flow, None, &c, 1.0, false);
    energy.eval(&level, flow, &mut Flow::zeros(flow.width, flow.height))
}

/// E(forward) + E(backward, when solved) on one level with every in-frame pixel counted.
fn unmasked_energy((f1, f2): &(Frame, Frame), fwd: &Flow, bwd: &Flow, cfg: &RefineConfig, scale: f32) -> f64 {
    let one = |from: &Frame, to: &Frame, flow: &Flow, backward: bool| {
        let (level, energy) = direction_energy(from, to, flow, None, cfg, scale, backward);
        let mut g = Flow::zeros(flow.width, flow.height);
        energy.eval(&level, flow, &mut g)
    };
    one(f1, f2, fwd, false) + if cfg.solves_backward() { one(f2, f1, bwd, true) } else { 0.0 }
}

/// The level and energy of one direction at `flow`: `from` onto `to`, with the visibility mask
/// (None: every pixel visible), the stage's fitted terms refitted.
fn direction_energy<'a>(from: &'a Frame, to: &'a Frame, flow: &Flow, visible: Option<Vec<f32>>, cfg: &RefineConfig, scale: f32, backward: bool) -> (Level<'a>, Energy) {
    let mut level = Level::new(from, to);
    level.scale = scale as f64;
    if let Some(v) = visible {
        level.set_visible(v);
    }
    let mut params = direction_params(cfg, backward);
    // Linearised data terms only where the level's updates are small (see `linearize_min_scale`).
    params.linearize = cfg.linearizes_at(level.scale);
    let mut energy = Energy::from_params(&params, &level);
    energy.restage(&level, flow);
    (level, energy)
}

/// The energy's settings for one direction (the backward flow's epipolar geometry is
/// transposed).
fn direction_params(cfg: &RefineConfig, backward: bool) -> EnergyParams {
    let mut p = cfg.energy.clone();
    if backward {
        p.epipolar = p.epipolar.reversed();
    }
    p
}

/// Two candidate flows of one direction fused pixel by pixel (`fusion::fuse_flows`, under that
/// direction's energy, on `frames`: the backward flows map the second frame onto the first): the
/// fused flow and each candidate's share of its pixels.
fn fuse_direction(frames: &(Frame, Frame), cfg: &RefineConfig, backward: bool, [a, b]: [&Flow; 2]) -> (Flow, [f64; 2]) {
    let (from, to) = if backward { (&frames.1, &frames.0) } else { (&frames.0, &frames.1) };
    let (fused, shares) = super::fusion::fuse_flows((from, to), &direction_params(cfg, backward), &[a, b]);
    (fused, [shares[0], shares[1]])
}

/// One L-BFGS run of one direction: `flow` maps `from` onto `to`, `other` is the opposite flow
/// that the occlusion mask of this stage is checked against; `backward` selects the transposed
/// epipolar geometry and names the solve in the report.
#[allow(clippy::too_many_arguments)]
fn solve_direction(from: &Frame, to: &Frame, flow: Flow, other: &Flow, cfg: &RefineConfig, iterations: u64, scale: f32, stage: usize, backward: bool) -> Result<(Flow, SolveReport)> {
    // Thresholds in this level's pixels: scaled to full resolution (τ·scale) they fall to a
    // tenth of a pixel at the coarse levels, below what those levels' flow can be trusted to,
    // and mask most of the data there (measured: data_synth EPE-noc 0.71 against 0.34).
    let visible = visibility(&flow, other, cfg.occlusion, 1.0);
    let (level, mut energy) = direction_energy(from, to, &flow, Some(visible), cfg, scale, backward);
    let (flow, mut rep) = minimize(&mut energy, &level, flow, cfg, iterations)?;
    rep.direction = if backward { "backward" } else { "forward" };
    rep.stage = stage;
    Ok((flow, rep))
}

/// What a level's last stage does with the backward flow (earlier stages always solve it, for
/// the next stage's masks).
#[derive(Clone, Copy, PartialEq)]
enum Backward {
    /// Solve it.
    Solve,
    /// Leave it unsolved; it is carried up to the next level as it is.
    Carry,
    /// Leave it unsolved and skip its guided median: nothing uses it after this level but
    /// the reported mask.
    Drop,
    /// The finest level, when the caller wants the backward flow: solve it after the forward
    /// flow's filtering, so that the forward flow is the one `Drop` gives, bit for bit (asking
    /// for more outputs must not change the forward flow: `refine --backward`, `distill-data`).
    Output,
}

/// The `stages` warping stages of one level (the masks are recomputed between stages);
/// `iterations` are the (forward, backward) L-BFGS iterations per stage.
#[allow(clippy::too_many_arguments)]
fn solve_level((f1, f2): &(Frame, Frame), mut fwd: Flow, mut bwd: Flow, cfg: &RefineConfig, ((iterations, backward_iterations), stages): ((u64, u64), usize), scale: f32, index: usize, backward: Backward) -> Result<LevelResult> {
    let t0 = Instant::now();
    let mut lr = LevelReport { level: index, width: f1.image.width, height: f1.image.height, ..Default::default() };
    let guided = cfg.guided_median.radius > 0 && scale >= cfg.guided_median.min_scale;
    for stage in 0..stages {
        let last = stage + 1 == stages;
        // `Output`: the stage runs as `Drop` does, so the forward flow is Drop's to the bit; the
        // backward flow is then solved from the level's carried one (see `Output`).
        let output = (last && backward == Backward::Output && cfg.solves_backward()).then(|| bwd.clone());
        let backward = if output.is_some() { Backward::Drop } else { backward };
        if cfg.solves_backward() && (backward == Backward::Solve || !last) {
            // Both directions from the stage's masks, which the flows entering it define
            // (o_f from V_f against V_b, o_b from V_b against V_f), so the two solves are
            // independent and run side by side: at the coarse levels one solve keeps the two
            // cores only 1.0–1.5× busy (RubberWhale, one thread against two).
            let (f, b) = rayon::join(
                || solve_direction(f1, f2, fwd.clone(), &bwd, cfg, iterations, scale, stage, false),
                || solve_direction(f2, f1, bwd.clone(), &fwd, cfg, backward_iterations, scale, stage, true),
            );
            let ((f, rf), (b, rb)) = (f?, b?);
            (fwd, bwd) = (f, b);
            lr.solves.extend([rf, rb]);
        } else {
            let rep;
            (fwd, rep) = solve_direction(f1, f2, fwd, &bwd, cfg, iterations, scale, stage, false)?;
            lr.solves.push(rep);
        }
        let tm = Instant::now();
        // The backward flow is filtered where it was solved: one carried up is left as the level
        // that solved it filtered it (filtering it again on every carrying level cost a quarter
        // of the filters' time, Grove2 0.253 → 0.195 s, for Middlebury 0.2482 → 0.2481). One
        // dropped still gets its 3×3 pass: the finest level's masks (the reported one, the
        // re-match's judge) are taken against it.
        let backward_carried = last && backward == Backward::Carry;
        // The two directions' filters are independent (the masks are taken between the 3×3 and
        // the guided pass): side by side, since parts of the guided filter run on one thread.
        rayon::join(
            || median_filter(&mut fwd, cfg.median_radius),
            || {
                if !backward_carried {
                    median_filter(&mut bwd, cfg.median_radius)
                }
            },
        );
        if guided {
            let vf = visibility(&fwd, &bwd, cfg.occlusion, 1.0);
            let vb = (!(backward_carried || (last && backward == Backward::Drop))).then(|| visibility(&bwd, &fwd, cfg.occlusion, 1.0));
            rayon::join(
                || guided_median_filter(&mut fwd, &f1.image, &vf, &cfg.guided_median),
                || {
                    if let Some(vb) = vb {
                        guided_median_filter(&mut bwd, &f2.image, &vb, &cfg.guided_median);
                    }
                },
            );
        }
        lr.median_seconds += tm.elapsed().as_secs_f64();
        if let Some(carried) = output {
            let rep;
            (bwd, rep) = solve_direction(f2, f1, carried, &fwd, cfg, backward_iterations, scale, stage, true)?;
            lr.solves.push(rep);
            let tm = Instant::now();
            median_filter(&mut bwd, cfg.median_radius);
            if guided {
                let vb = visibility(&bwd, &fwd, cfg.occlusion, 1.0);
                guided_median_filter(&mut bwd, &f2.image, &vb, &cfg.guided_median);
            }
            lr.median_seconds += tm.elapsed().as_secs_f64();
        }
    }
    let vis = visibility(&fwd, &bwd, cfg.occlusion, 1.0);
    lr.occluded_fraction = occluded_fraction(&vis);
    lr.seconds = t0.elapsed().as_secs_f64();
    Ok((fwd, bwd, lr))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;
    use data_synth::rng::Rng;

    /// More levels than the frames allow (the coarsest under 2 px a side) is a clear error; the
    /// most they allow works.
    #[test]
    fn too_many_levels_is_an_error_not_a_panic() {
        let mut rng = Rng::new(3);
        let (a, b) = (check::random_frame(&mut rng, 40, 24), check::random_frame(&mut rng, 40, 24));
        let most = level_count(40, 24, 2, 0.5);
        assert_eq!(most, 5); // 24 → 12 → 6 → 3 → 2
        let cfg = |levels| RefineConfig { levels: Some(levels), scale_factor: 0.5, ..RefineConfig::default() };
        assert!(refine(&a.image, &b.image, &cfg(most), None).is_ok());
        match refine(&a.image, &b.image, &cfg(most + 1), None) {
            Err(Error::Invalid(m)) => assert!(m.contains("at most 5 levels"), "{m}"),
            other => panic!("expected an error, got {:?}", other.map(|r| r.report.levels.len())),
        }
    }

    /// `finest_stages` warping stages on the finest level and `stages` on the others (the
    /// accurate preset's two and one), each stage a forward run of its own.
    #[test]
    fn the_finest_level_runs_its_own_number_of_stages() {
        let mut rng = Rng::new(5);
        let (a, b) = (check::random_frame(&mut rng, 48, 40), check::random_frame(&mut rng, 48, 40));
        for (stages, finest_stages) in [(2, 1), (1, 2), (3, 3)] {
            let cfg = RefineConfig { stages, finest_stages, rematch: false, ..RefineConfig::default() };
            let report = refine(&a.image, &b.image, &cfg, None).unwrap().report;
            let forward_stages = |l: &LevelReport| l.solves.iter().filter(|s| s.direction == "forward").map(|s| s.stage + 1).collect::<Vec<_>>();
            let (finest, coarser) = report.levels.split_last().expect("levels");
            assert_eq!((finest.level, forward_stages(finest)), (0, (1..=finest_stages).collect()), "{stages}/{finest_stages}");
            assert!(coarser.len() >= 2);
            for l in coarser {
                assert_eq!(forward_stages(l), (1..=stages).collect::<Vec<_>>(), "level {}, {stages}/{finest_stages}", l.level);
            }
        }
    }

    /// The join is used where the second solve reaches it from above and the solve ends below
    /// it, and set to 0 (judged at the finest level) elsewhere; a join the second solve can
    /// never reach is refused.
    #[test]
    fn the_join_level_is_used_only_where_both_solves_reach_it() {
        let (big, small) = (crate::plane::Plane::zeros(512, 384), crate::plane::Plane::zeros(40, 28));
        let cfg = RefineConfig::default();
        assert_eq!(cfg.rematch_join, 4);
        assert_eq!(join_level(&big, &cfg), 4);
        assert_eq!(join_level(&big, &RefineConfig::preset(crate::solver::Preset::Fast)), 0);
        assert_eq!(join_level(&big, &RefineConfig::preset(crate::solver::Preset::Accurate)), 4);
        // 40×28 at 0.85 down to 16 px a side: short sides 28, 24, 21, 18, 16, five levels, so none
        // above the join.
        assert_eq!(level_count(40, 28, cfg.min_side, cfg.scale_factor), 5);
        assert_eq!(join_level(&small, &cfg), 0);
        assert_eq!(join_level(&small, &RefineConfig { rematch_join: 3, ..cfg.clone() }), 3);
        // Above the finest level (at `skip_finest`), the level skipped below it and one solved
        // level before the join.
        assert_eq!(join_level(&big, &RefineConfig { skip_finest: 2, ..cfg.clone() }), 0);
        assert_eq!(join_level(&big, &RefineConfig { skip_finest: 1, ..cfg.clone() }), 4);
        assert_eq!(join_level(&big, &RefineConfig { skip_below_finest: 2, ..cfg.clone() }), 4);
        assert_eq!(join_level(&big, &RefineConfig { skip_below_finest: 3, ..cfg.clone() }), 0);
        assert_eq!(join_level(&big, &RefineConfig { skip_below_finest: 0, rematch_join: 2, ..cfg.clone() }), 2);
        assert_eq!(join_level(&big, &RefineConfig { rematch_join: 2, ..cfg.clone() }), 0);
        assert_eq!(join_level(&big, &RefineConfig { rematch_levels: 5, ..cfg.clone() }), 0);
        // The start's fallback decided at 0.6 of full size, finer than the join (0.52): not there.
        assert_eq!(join_level(&big, &RefineConfig { init_fallback_scale: 0.6, ..cfg.clone() }), 0);
        assert_eq!(join_level(&big, &RefineConfig { init_fallback_scale: 0.5, ..cfg.clone() }), 4);
        for (join, levels, ok) in [(6, 8, true), (7, 8, false), (8, 8, false), (0, 1, true), (1, 2, false)] {
            let c = RefineConfig { rematch_join: join, rematch_levels: levels, ..cfg.clone() };
            match c.validate() {
                Ok(()) => assert!(ok, "join {join} of {levels} levels accepted"),
                Err(Error::Invalid(m)) => assert!(!ok && m.contains("rematch_join"), "join {join} of {levels}: {m}"),
                Err(e) => panic!("{e}"),
            }
        }
    }

    /// The frames a stopped descent hands over for the judge at the join are the pyramid's own
    /// level, to the bit; so are the handed-over levels below it.
    #[test]
    fn a_stopped_descent_hands_over_the_pyramid_as_built() {
        let mut rng = Rng::new(11);
        let (a, b) = (check::random_frame(&mut rng, 96, 64), check::random_frame(&mut rng, 96, 64));
        let cfg = RefineConfig { energy: EnergyParams { epipolar: EpipolarParams::default(), ..RefineConfig::default().energy }, ..RefineConfig::default() };
        let count = level_count(96, 64, cfg.min_side, cfg.scale_factor);
        let built = Pyramid::build(&a.image, count, cfg.scale_factor);
        for join in [1, 2, 4] {
            let (upper, handover) = descend_with(&a.image, &b.image, &cfg, None, None, Span { stop: join, verdict: (None, None), guide: None }, None).unwrap();
            assert_eq!((upper.forward.width, upper.forward.height), (built.levels[join].width, built.levels[join].height));
            let handover = handover.expect("a stopped descent hands its pyramids over");
            let p = handover.pyramids;
            assert_eq!(p.0.levels.len(), join);
            for l in 1..join {
                assert!(p.0.levels[l].data.iter().zip(&built.levels[l].data).all(|(x, y)| x.to_bits() == y.to_bits()), "level {l}");
            }
            // Level 1 is passed through unsolved (`skip_below_finest`): no frames of it exist.
            if join == 1 {
                assert!(handover.frames.is_none());
                continue;
            }
            let (f1, _) = handover.frames.expect("the frames of the level it stopped at");
            assert!(f1.image.data.iter().zip(&built.levels[join].data).all(|(x, y)| x.to_bits() == y.to_bits()) && f1.image.data.len() == built.levels[join].data.len(), "join {join}");
        }
    }

    /// A descent stopped at the join and solved on from there is the whole descent, to the bit,
    /// wherever the join is used, with the levels below the finest passed through or not.
    #[test]
    fn a_descent_stopped_at_the_join_and_solved_on_is_the_whole_descent() {
        let mut rng = Rng::new(12);
        let (a, b) = (check::random_frame(&mut rng, 96, 64), check::random_frame(&mut rng, 96, 64));
        let base = RefineConfig { energy: EnergyParams { epipolar: EpipolarParams::default(), ..RefineConfig::default().energy }, ..RefineConfig::default() };
        for (skip, join) in [(0, 2), (1, 3), (1, 4), (2, 4), (2, 6)] {
            let cfg = RefineConfig { skip_below_finest: skip, rematch_join: join, ..base.clone() };
            assert_eq!(join_level(&a.image, &cfg), join, "skip {skip}, join {join}");
            let whole = descend(&a.image, &b.image, &cfg, None, None, Span::WHOLE).unwrap();
            let (upper, handover) = descend_with(&a.image, &b.image, &cfg, None, None, Span { stop: join, verdict: (None, None), guide: None }, None).unwrap();
            let on = solve_on(&a.image, &b.image, &cfg, upper, join, handover.map(|h| h.pyramids)).unwrap();
            let same = |x: &[f32], y: &[f32]| x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
            assert!(same(&whole.forward.data, &on.forward.data) && same(&whole.backward.data, &on.backward.data), "skip {skip}, join {join}");
            assert_eq!(whole.report.levels.len(), on.report.levels.len());
        }
    }

    /// The guide is fused in at the level a descent stops at. On a scene that the descent from
    /// zero loses (data_synth seed 1, motion ×6: 22.8 px at the join's grid, in its pixels), a
    /// guide that is the true motion brings it back (2.4 px). On one it recovers (seed 3: 0.70
    /// px), the true guide gains (0.46 px) and a wrong one (the truth shifted by 12 px) is left
    /// out (0.70 px).
    #[test]
    fn the_guide_is_fused_in_at_the_join_where_the_data_agree() {
        let (w, h) = (192, 144);
        let cfg = RefineConfig { energy: EnergyParams { epipolar: EpipolarParams::default(), ..RefineConfig::default().energy }, ..RefineConfig::default() };
        let join = 2;
        let (jw, jh) = level_sizes(w, h, join + 1, cfg.scale_factor)[join];
        let epes = |seed: u64| {
            let mut sc = data_synth::Config::default();
            (sc.scene.width, sc.scene.height) = (w, h);
            sc.scene.scale_motion(6.0);
            let s = data_synth::generate(&sc, seed, 0);
            let plane = |d: &[f32]| crate::plane::Plane::new(w, h, d.to_vec()).unwrap();
            let (a, b) = (plane(&s.frame1), plane(&s.frame2));
            let truth = (Flow::new(w, h, s.forward.clone()).unwrap().resized(jw, jh), Flow::new(w, h, s.backward.clone()).unwrap().resized(jw, jh));
            let shifted = |f: &Flow| Flow::new(jw, jh, f.data.iter().map(|&x| x + 12.0).collect()).unwrap();
            let wrong = (shifted(&truth.0), shifted(&truth.1));
            let epe = |guide: Option<(&Flow, &Flow)>| {
                let (upper, _) = descend_with(&a, &b, &cfg, None, None, Span { stop: join, verdict: (None, None), guide }, None).unwrap();
                let n = jw * jh;
                (0..n).map(|p| ((upper.forward.data[p] - truth.0.data[p]).hypot(upper.forward.data[n + p] - truth.0.data[n + p])) as f64).sum::<f64>() / n as f64
            };
            let e = (epe(None), epe(Some((&truth.0, &truth.1))), epe(Some((&wrong.0, &wrong.1))));
            println!("seed {seed}, EPE at the join: no guide {:.3}, the truth as guide {:.3}, a wrong guide {:.3}", e.0, e.1, e.2);
            e
        };
        let (none, right, _) = epes(1);
        assert!(none > 10.0 && right < 0.2 * none, "a lost scene: no guide {none}, the truth {right}");
        let (none, right, wrong) = epes(3);
        assert!(none < 1.0 && right <= none && wrong <= 1.02 * none, "a recovered scene: no guide {none}, the truth {right}, a wrong guide {wrong}");
    }

    /// Between paths of tied energy the consistent one wins; otherwise, and between equally
    /// consistent paths, the energy decides.
    #[test]
    fn fallback_prefers_the_consistent_path_then_the_lower_energy() {
        let mut rng = Rng::new(8);
        let (w, h) = (24, 20);
        let frames = (check::random_frame(&mut rng, w, h), check::random_frame(&mut rng, w, h));
        let cfg = RefineConfig::default();
        assert!(cfg.solves_backward());
        let zero = (Flow::zeros(w, h), Flow::zeros(w, h));
        // Flat frames: every constant flow has the same energy (zero), a tie. Of two paths with
        // the same forward flow, the one whose backward flow contradicts it (|V_f + V_b| = 4 px
        // > 3 px everywhere) loses to the consistent one.
        let flat = Frame::new(crate::plane::Plane::from_vec(w, h, vec![0.5; w * h]));
        let same = (flat.clone(), flat);
        let consistent = (Flow::constant(w, h, 2.0, 0.0), Flow::constant(w, h, -2.0, 0.0));
        let contradicting = (Flow::constant(w, h, 2.0, 0.0), Flow::constant(w, h, 2.0, 0.0));
        let es = |p: &(Flow, Flow)| unmasked_energy(&same, &p.0, &p.1, &cfg, 1.0);
        assert_eq!(es(&consistent), es(&contradicting));
        assert!(zero_path_wins(&same, (&contradicting.0, &contradicting.1), (&consistent.0, &consistent.1), &cfg, 1.0));
        assert!(!zero_path_wins(&same, (&consistent.0, &consistent.1), (&contradicting.0, &contradicting.1), &cfg, 1.0));
        // A textured frame against itself, energies far apart: the energy decides, here for
        // zero flow against a consistent 3 px shift.
        let still = (frames.0.clone(), frames.0.clone());
        let es = |p: &(Flow, Flow)| unmasked_energy(&still, &p.0, &p.1, &cfg, 1.0);
        let shift = (Flow::constant(w, h, 3.0, 0.0), Flow::constant(w, h, -3.0, 0.0));
        assert!(es(&shift) > (1.0 + ENERGY_TIE) * es(&zero));
        assert!(zero_path_wins(&still, (&shift.0, &shift.1), (&zero.0, &zero.1), &cfg, 1.0));
        assert!(!zero_path_wins(&still, (&zero.0, &zero.1), (&shift.0, &shift.1), &cfg, 1.0));
        let e = |p: &(Flow, Flow)| unmasked_energy(&frames, &p.0, &p.1, &cfg, 1.0);
        // Both consistent: a 1 px shift against zero, decided by the energies.
        let shifted = (Flow::constant(w, h, 1.0, 0.0), Flow::constant(w, h, -1.0, 0.0));
        let inconsistent = occluded_fraction(&visibility(&shifted.0, &shifted.1, OcclusionCheck::PAPER, 1.0));
        assert!(inconsistent <= FB_MARGIN, "{inconsistent} of the pixels inconsistent");
        assert_ne!(e(&zero), e(&shifted));
        assert_eq!(zero_path_wins(&frames, (&shifted.0, &shifted.1), (&zero.0, &zero.1), &cfg, 1.0), e(&zero) < e(&shifted));
        assert_eq!(zero_path_wins(&frames, (&zero.0, &zero.1), (&shifted.0, &shifted.1), &cfg, 1.0), e(&shifted) < e(&zero));
    }

    /// The second solve's backward start, on data_synth scenes (320×240, a moving camera and
    /// objects) with their exact forward and backward flows. With the motion doubled (seed 2), the
    /// negated forward flow contradicts the forward flow on 57 % of the pixels (measured) and the
    /// pass on the exact backward flow on 34 %: the pass is taken. With the default motion (seed
    /// 3), the negation contradicts it on 0.5 % and the pass, which adds its own noise, on 2.8 %:
    /// the negation stays. So does a frame against itself with zero flow, where the two tie.
    #[test]
    fn the_searched_backward_start_is_taken_only_where_it_agrees_better() {
        let (w, h) = (320, 240);
        let cfg = RefineConfig::default();
        let start = |motion: f64, seed: u64| {
            let mut c = data_synth::Config::default();
            (c.scene.width, c.scene.height) = (w, h);
            c.scene.scale_motion(motion);
            let s = data_synth::generate(&c, seed, 0);
            let plane = |d: &[f32]| crate::plane::Plane::new(w, h, d.to_vec()).unwrap();
            let (fwd, bwd) = (Flow::new(w, h, s.forward.clone()).unwrap(), Flow::new(w, h, s.backward.clone()).unwrap());
            let negated = fwd.negated();
            let contradicting = |back: &Flow| occluded_fraction(&visibility(&fwd, back, cfg.occlusion, 1.0));
            let searched = matching::rematch(&plane(&s.frame2), &plane(&s.frame1), &bwd, &matching::RandomSearch::DEFAULT);
            let taken = better_backward_start(&fwd, searched.clone(), &cfg);
            (taken.map(|b| contradicting(&b)), contradicting(&searched), contradicting(&negated))
        };
        let (taken, searched, negated) = start(2.0, 2);
        assert!(searched < negated - 0.1, "searched {searched}, negated {negated}");
        assert_eq!(taken, Some(searched));
        let (taken, searched, negated) = start(1.0, 3);
        assert!(negated < searched, "searched {searched}, negated {negated}");
        assert_eq!(taken, None);
        let mut rng = Rng::new(5);
        let a = check::random_frame(&mut rng, w, h).image;
        let zero = Flow::zeros(w, h);
        let searched = matching::rematch(&a, &a, &zero, &matching::RandomSearch::DEFAULT);
        assert!(better_backward_start(&zero, searched, &cfg).is_none());
    }
}
