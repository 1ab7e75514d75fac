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
    /// Data energy of the first solve's forward flow at full resolution, on the pixels visible
    /// under both solves (when the second solve ran).
    pub energy_first: Option<f64>,
    /// The same for the re-matched solve.
    pub energy_rematched: Option<f64>,
    /// Seconds of the re-match pass, the second solve and the judging.
    pub seconds: f64,
}
