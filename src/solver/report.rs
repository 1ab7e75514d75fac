//! What a solve did, per level and direction: the energy per term, iterations, evaluations and
//! time — the content of `--report report.json`.

use serde::Serialize;

/// One L-BFGS run (one stage, one direction).
#[derive(Clone, Debug, Default, Serialize)]
pub struct SolveReport {
    /// "forward" or "backward".
    pub direction: &'static str,
    /// Warping stage within the level.
    pub stage: usize,
    /// Iterations run.
    pub iterations: u64,
    /// Energy-and-gradient evaluations.
    pub evaluations: u64,
    /// Energy before.
    pub energy_start: f64,
    /// Energy after.
    pub energy_end: f64,
    /// Each term's weighted value at the end.
    pub terms: Vec<(String, f64)>,
    /// Why the run stopped.
    pub termination: String,
    /// Seconds spent.
    pub seconds: f64,
    /// Seconds spent inside energy evaluations (the rest is the optimiser and the framework).
    pub seconds_in_energy: f64,
    /// Applications of the preconditioner (each `precondition_iterations` symmetric red-black
    /// sweeps, one multigrid V-cycle, or one Jacobi scaling); 0 without it.
    #[serde(default)]
    pub preconditioner_applications: u64,
    /// Seconds spent applying the preconditioner (its set-up, from the Hessian model, is in
    /// the solve's other seconds).
    #[serde(default)]
    pub preconditioner_seconds: f64,
}

/// One pyramid level.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LevelReport {
    /// 0 = full resolution.
    pub level: usize,
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Fraction of forward-flow pixels marked occluded at the last stage.
    pub occluded_fraction: f64,
    /// The L-BFGS runs.
    pub solves: Vec<SolveReport>,
    /// Seconds for the level.
    pub seconds: f64,
    /// Of which the median filters between stages took this many.
    pub median_seconds: f64,
}

/// The whole solve.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Report {
    /// Per level, coarsest first.
    pub levels: Vec<LevelReport>,
    /// Seconds for everything.
    pub seconds: f64,
    /// Seconds spent building the two image pyramids.
    #[serde(default)]
    pub pyramid_seconds: f64,
    /// Optimiser used.
    pub optimizer: String,
    /// Where the solve started: "zero", "init", or "zero (init rejected)" when the fallback
    /// solve from zero ended at the lower energy.
    #[serde(default)]
    pub start: String,
    /// `--epipolar auto`'s verdict: whether the scene was found rigid (F applied); None when
    /// not asked or not reached.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rigid: Option<bool>,
    /// `--epipolar auto`'s verdict: whether the pair was found to be a rectified stereo pair (the
    /// rectified F applied); None when not asked or not reached.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rectified: Option<bool>,
    /// With `rematch`: what the second solve gave, and whether it was kept (the levels above are
    /// those of the kept solve).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rematch: Option<RematchReport>,
    /// With `--epipolar motions`: the segmentation the finest levels were solved again under
    /// (the levels above are the second solve's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motions: Option<MotionsReport>,
    /// In a descent with a guide (the re-match's second solve): the share of the stop level's
    /// pixels that the fusion took from the guide, forward then backward.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guided: Option<[f64; 2]>,
}

/// The outcome of mode `motions`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct MotionsReport {
    /// Rigid motions the segmentation found (0: nothing could be segmented).
    pub motions: usize,
    /// Whether the finest levels were solved again under them (only for more than one motion).
    pub solved_again: bool,
    /// Seconds of the segmentation and the second solve.
    pub seconds: f64,
}

/// The outcome of `RefineConfig::rematch`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RematchReport {
    /// Fraction of the pixels whose flow the pass moved by more than `matching::MOVED_PX`.
    pub moved: f64,
    /// Whether the second solve ran (`moved` reached `RefineConfig::rematch_trigger`).
    pub solved_again: bool,
    /// Whether the re-matched solve was kept.
    pub taken: bool,
    /// Whether it was kept at the join level (`RefineConfig::rematch_join`), where the finer
    /// levels were then solved from it alone.
    #[serde(default)]
    pub taken_at_join: bool,
    /// Whether the second solve's backward flow started from the pass run on the first solve's
    /// backward flow (`RefineConfig::rematch_backward`), not from the negated forward start.
    pub backward_searched: bool,
    /// Data energy of the first solve's forward flow at full resolution, on the pixels visible
    /// under both solves (when both were solved to the finest level).
    pub energy_first: Option<f64>,
    /// The same for the re-matched solve.
    pub energy_rematched: Option<f64>,
    /// The same two at the join level, when the second solve ran with one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub join_energy_first: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub join_energy_rematched: Option<f64>,
    /// When the re-matched solve was not taken whole: the share of the pixels (of the join level
    /// with `fused_at_join`, else of full size) that the fusion (`solver::fusion`) took from each
    /// candidate's forward flow, the first solve's then the re-matched one's.
    pub fusion: Option<[f64; 2]>,
    /// Whether that fusion was done at the join level (`RefineConfig::rematch_fuse_at_join`),
    /// where the finer levels were then solved once, from the fused flows; else at full size.
    #[serde(default)]
    pub fused_at_join: bool,
    /// With a fusion at the join: the same shares for the backward flow.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fusion_backward: Option<[f64; 2]>,
    /// With `RefineConfig::rematch_guide`: the share of the join level's pixels that the second
    /// solve took from the pass's flows there, forward then backward.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guide: Option<[f64; 2]>,
    /// Seconds of the re-match pass, the second solve and the judging (the fusion included); when
    /// the second solve is taken or fused at the join, the levels below it count as the solve's.
    pub seconds: f64,
}

/// Where a solve's seconds went, summed over the levels of the solve the report describes: the
/// levels the returned flow came through. With a kept re-match those are the second solve's
/// (and the levels solved on from it), the first solve's levels are left out, and `rematch`
/// counts the pass and the second solve's own levels again; the whole is `Report::seconds`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Phases {
    /// Building the two image pyramids.
    pub pyramid: f64,
    /// The forward L-BFGS runs, of which `forward_energy` in energy evaluations and
    /// `forward_preconditioner` applying the preconditioner.
    pub forward: f64,
    pub forward_energy: f64,
    pub forward_preconditioner: f64,
    /// The backward runs (for the occlusion masks), the same way.
    pub backward: f64,
    pub backward_energy: f64,
    pub backward_preconditioner: f64,
    /// The median and guided median filters.
    pub median: f64,
    /// The rest of the levels: occlusion masks, the energy's set-up, resizing the flows.
    pub other_levels: f64,
    /// The re-match: its search pass, and its second solve when it ran.
    pub rematch: f64,
    /// Evaluations and L-BFGS iterations, and preconditioner applications, in all.
    pub evaluations: u64,
    pub iterations: u64,
    pub preconditioner_applications: u64,
}

impl Report {
    /// The report's seconds by phase.
    pub fn phases(&self) -> Phases {
        let mut p = Phases { pyramid: self.pyramid_seconds, ..Default::default() };
        for l in &self.levels {
            let mut solves = 0.0;
            for s in &l.solves {
                let (all, energy, pre) = if s.direction == "backward" { (&mut p.backward, &mut p.backward_energy, &mut p.backward_preconditioner) } else { (&mut p.forward, &mut p.forward_energy, &mut p.forward_preconditioner) };
                *all += s.seconds;
                *energy += s.seconds_in_energy;
                *pre += s.preconditioner_seconds;
                solves += s.seconds;
                p.evaluations += s.evaluations;
                p.iterations += s.iterations;
                p.preconditioner_applications += s.preconditioner_applications;
            }
            p.median += l.median_seconds;
            p.other_levels += (l.seconds - solves - l.median_seconds).max(0.0);
        }
        p.rematch = self.rematch.as_ref().map_or(0.0, |r| r.seconds);
        p
    }
}
