//! Settings of the coarse-to-fine solver, with defaults in one place and named presets.

use crate::energy::occlusion::OcclusionCheck;
use crate::energy::EnergyParams;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which L-BFGS implementation runs the levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Optimizer {
    /// The in-place f32 L-BFGS (`solver::lbfgs`), run by argmin's executor.
    InPlace,
    /// argmin's stock `LBFGS` with its More–Thuente line search on `Vec<f64>` (oracle, baseline).
    Stock,
}

/// Settings of `refine`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineConfig {
    /// The energy's weights and constants.
    pub energy: EnergyParams,
    /// Shorter side of the coarsest pyramid level, in pixels.
    pub min_side: usize,
    /// Size ratio between consecutive pyramid levels, in [0.5, 0.95].
    pub scale_factor: f32,
    /// Pyramid levels; `None` = as many as `min_side` allows.
    pub levels: Option<usize>,
    /// Levels below full resolution at which to stop (0 = solve the finest level too). Skipped
    /// levels are filled by upsampling.
    pub skip_finest: usize,
    /// Warping stages per level (occlusion masks are recomputed between stages).
    pub stages: usize,
    /// Warping stages at the finest solved level. `Preset::Accurate` solves the other levels in
    /// two stages and this one in one: measured at e2c7741, a second stage there took a sixth
    /// more time, for Middlebury 0.222 → 0.219 and Chairs 2.342 → 2.329 while Sintel
    /// clean, KITTI 2012 and the stereo pair lost as much (see `docs/findings.md`).
    #[serde(default = "one")]
    pub finest_stages: usize,
    /// With linearised data terms (`EnergyParams::linearize`): how many times each solve
    /// linearises them, at evenly spaced iterations (the first at its start). 3 by measurement
    /// (Middlebury, every level linearised, 10 iterations: 1 → 0.260, 2 → 0.252, 3 → 0.251;
    /// 3 with 12 iterations → 0.245; exact 0.248).
    #[serde(default = "three")]
    pub linearizations: usize,
    /// Levels below this fraction of full size keep the exact data terms even with
    /// `EnergyParams::linearize`: there a level's update can span pixels (the coarse levels
    /// resolve the large motions), and they cost little.
    /// 0.3 by measurement: linearised on every level, Chairs 2.648 and Sintel clean 5.369
    /// (market_5 lost), against 2.490 and 3.692 from 0.3 on and 2.502 and 3.631 exact.
    #[serde(default = "three_tenths")]
    pub linearize_min_scale: f32,
    /// L-BFGS iterations per stage and direction.
    pub iterations: u64,
    /// Iterations at the finest solved level (it dominates the cost).
    pub finest_iterations: u64,
    /// Levels just below the finest solved one that are left unsolved (the flow passes through
    /// their grid to the finest), so that the pyramid's last step is this many steps longer:
    /// with 1, 0.72 at the scale factor 0.85. The level below them is solved longer instead
    /// (`penultimate_iterations`). Measured at 21451ca, against 0: Middlebury 0.2481 → 0.2470, KITTI 2012
    /// 0.4679 → 0.4622, the stereo pair 1.754 → 1.750, held-out data_synth 1.907 → 1.908,
    /// Chairs 2.518 → 2.530, Sintel clean 3.712 → 3.828 and final 10.476 → 12.442 (market_5
    /// flips with nearly any change), 3.54× → 3.30× DeepFlow's time on Middlebury.
    #[serde(default = "one")]
    pub skip_below_finest: usize,
    /// Forward iterations of the level that precedes the finest solved one (its backward solve
    /// keeps `iterations`: it only feeds the occlusion masks).
    #[serde(default = "twenty")]
    pub penultimate_iterations: u64,
    /// L-BFGS memory.
    pub memory: usize,
    /// Relative cost decrease in one iteration below which a stage stops, in [0, 1). 1e-6, so
    /// that the runs take their whole budgets: the budgets were tuned with them, and an earlier
    /// stop moves the re-match's decisions (1e-4: Sintel final 9.243 → 9.756; 1e-3: Middlebury
    /// 0.237 → 0.253, Sintel clean 3.046 → 4.481) with no time saved beyond the noise
    /// (docs/findings.md, "An earlier stop, and the budgets within the speed target's bounds").
    pub tol_cost: f64,
    /// Forward-backward occlusion test. On by default (τ = 3 px, the paper's): with the
    /// Gauss–Seidel preconditioner it lowers the error on Chairs (3.08 → 2.81), Sintel clean
    /// (6.03 → 5.15), the KITTI stereo pair and Middlebury, at twice the time (the backward flow
    /// is solved too); only Sintel final is worse (15.3 → 16.1). `--occlusion none` is the fast
    /// setting.
    pub occlusion: OcclusionCheck,
    /// Median filter radius applied to the flow after each stage (0 = off), as in Classic+NL.
    pub median_radius: usize,
    /// The backward flow is solved on every this many levels (counting from the finest) and
    /// carried up from the coarser level on the others (1 = on every level).
    #[serde(default = "two")]
    pub backward_every: usize,
    /// Image-guided weighted median near motion boundaries after each stage (Classic+NL's
    /// non-local term; radius 0 = off).
    #[serde(default)]
    pub guided_median: super::median::GuidedMedian,
    /// Optimiser.
    pub optimizer: Optimizer,
    /// Diagonal (Gauss–Newton/IRLS) preconditioning of the in-place L-BFGS.
    pub precondition: bool,
    /// Symmetric red-black Gauss–Seidel iterations of the preconditioner on the energy's
    /// Hessian model (0 = its diagonal only, Jacobi).
    #[serde(default)]
    pub precondition_iterations: usize,
    /// On the levels narrower than `multigrid_below_width`, a multigrid V-cycle replaces the
    /// red-black iterations as the preconditioner (`solver::multigrid`), with this many
    /// red-black iterations before and after each coarse correction (0 = no multigrid).
    #[serde(default)]
    pub multigrid_smoothing: usize,
    /// The level width (pixels) from which up the red-black iterations precondition again.
    #[serde(default)]
    pub multigrid_below_width: usize,
    /// Solve the backward flow even when the energy's occlusion test does not need it (for
    /// `--backward` and `--occ` outputs).
    pub backward: bool,
    /// With an initial flow (the network's, or a file): solve only the finest this many pyramid
    /// levels (0 = all). The coarse levels exist to find large motions, which the initial flow
    /// already has.
    #[serde(default)]
    pub init_levels: usize,
    /// With an initial flow: also solve the coarsest level from zero and continue from whichever
    /// ends at the lower energy (a wrong initial flow then costs one small solve, not the result).
    #[serde(default = "yes")]
    pub init_fallback: bool,
    /// The two paths of the fallback run side by side up to the first level at least this size
    /// relative to full resolution (0 = decide at the coarsest level). 0.1 by measurement: at the
    /// coarsest level Sintel market_5 kept the network's start and ended worse than from zero
    /// (Sintel clean 6.416 against 6.191); deciding at 0.1 gives 6.180, at +6 % time on Chairs.
    #[serde(default)]
    pub init_fallback_scale: f32,
    /// One pass of inverse search at half resolution started from the solve's flow
    /// (`matching::rematch`; at level `rematch_join`), then (see `rematch_trigger`) a second
    /// solve of the finest `rematch_levels` levels from that; the flow of clearly lower data
    /// energy is kept, or the two are fused. For large motions that the coarse levels lose
    /// (Sintel clean 5.279 → 3.631).
    #[serde(default = "yes")]
    pub rematch: bool,
    /// Levels the second solve of `rematch` runs.
    #[serde(default = "eight")]
    pub rematch_levels: usize,
    /// The level (counted from the finest, 0) where `rematch` meets the first solve: the pass
    /// starts from the first solve's flow there, the second solve runs down to it, and where its
    /// data energy is clearly lower there (by 2 %, as at the finest level) it is taken and the
    /// levels below are solved once, from it alone. Otherwise the two are fused there
    /// (`rematch_fuse_at_join`), or both go on to the finest level and are judged there, as
    /// wholes or fused (0: always the latter). Used where the pyramid has
    /// a level above it within `rematch_levels` and a solved level lies between it and the
    /// levels passed through unsolved (`skip_below_finest`), else 0. 4 by measurement on the 32
    /// real pairs (mean EPE Middlebury / Chairs / Sintel clean / final / KITTI 2012 / stereo):
    /// 0.242 / 2.457 / 3.283 / 9.657 / 0.449 / 1.442 at 0, 0.242 / 2.486 / 3.167 / 9.468 /
    /// 0.445 / 1.257 at 4, with 11 of the 18 second solves taken at the join, whose finer levels
    /// are then solved once: 0.74 of the time on those pairs (docs/findings.md).
    #[serde(default = "four")]
    pub rematch_join: usize,
    /// The second solve of `rematch` runs only if the pass moved at least this fraction of the
    /// pixels by more than `matching::MOVED_PX` (0 = always). Where the pass only jitters a
    /// flow that was right, the second solve cannot win and would double the time. 0.05 by
    /// measurement on the 32 real pairs (docs/findings.md, "A lower re-match trigger"): with the
    /// pass's random search, Chairs 0000002 (a table leaving the frame, 8.1 % moved) gains
    /// 3.283 → 2.680 px and Urban2 (5.5 %) 0.269 → 0.237; at 0.03 Grove3 (3.9 %) is solved
    /// again for nothing, and 7 of 8 Middlebury pairs move under 4 %.
    #[serde(default = "twentieth")]
    pub rematch_trigger: f32,
    /// At the join (`rematch_join`), the pass's forward flow and the same pass's backward flow
    /// (on the first solve's backward flow) are fused into the second solve's two flows
    /// (`solver::fusion`, each direction under its own data terms and first-order smoothness)
    /// before the join level is solved. The levels above the join smooth away a fast object
    /// that the pass found, and the fusion takes it back where the data terms can tell: Chairs
    /// 0000002, a table moving (21, −70) px and mostly leaving the frame, 2.680 → 1.779 px. On
    /// the 32 real pairs (docs/findings.md, "The pass's flows fused in at the join"): Chairs
    /// 2.388 → 2.275, the stereo pair 1.222 → 1.202, Sintel final 9.152 → 9.243 (temple_3 26.57 →
    /// 27.11), Middlebury 0.237 → 0.239. Needs a join and the backward flow (not in the fast
    /// preset).
    #[serde(default = "yes")]
    pub rematch_guide: bool,
    /// Where the second solve of `rematch` does not win clearly at the join (`rematch_join`),
    /// the two solves' flows are fused there, each direction under its own data terms and
    /// first-order smoothness (`solver::fusion`), and the finer levels are solved once, from the
    /// fused flows. Else (false) both are solved on to the finest level and judged there, as
    /// wholes or fused. On the 32 real pairs at cb1076f (docs/findings.md, "The two solves fused
    /// at the join"): Chairs 2.275 → 2.249, Middlebury 0.239 → 0.237, KITTI 2012 0.441 → 0.459,
    /// the other groups' flows unchanged, and the 7 pairs it changes take 0.74 of their time
    /// (median, alternated with the old build); under `Preset::Accurate` Chairs 2.341 → 2.305, no
    /// group worse.
    #[serde(default = "yes")]
    pub rematch_fuse_at_join: bool,
    /// The second solve of `rematch` starts its backward flow from the same pass run on the first
    /// solve's backward flow, where that agrees with the pass's forward flow on clearly more pixels
    /// than the negated forward flow does (else from the negation). Measured on the 32 real pairs:
    /// Sintel clean 3.803 → 3.230, final 10.644 → 9.764, Chairs 2.439 → 2.441.
    #[serde(default = "yes")]
    pub rematch_backward: bool,
    /// The second solve of `rematch` runs this fraction of the first solve's iterations on each
    /// level but its finest (`iterations`, `penultimate_iterations`; rounded, at least 1), in
    /// (0, 1]. It starts from the pass's flow, on levels the first solve has already shaped, and
    /// fewer iterations reach nearly the same flow. 0.7 by measurement on the 32 real pairs at
    /// bad5cef (mean EPE Middlebury / Chairs / Sintel clean / final / KITTI 2012 / stereo): at 1,
    /// 0.240 / 2.441 / 3.230 / 9.764 / 0.451 / 1.461; at 0.7, 0.242 / 2.457 / 3.283 / 9.657 /
    /// 0.449 / 1.442. At 0.3 and 0.4 the whole-image judge takes Middlebury's Urban3 whole
    /// (0.37 → 1.24 px); 0.5 and 0.6 keep it with its energy ratio within 0.2 % of the judge's
    /// 2 % tie, 0.7 with 1.2 % lower energy, short of the tie by a margin of 0.8 %.
    #[serde(default = "seven_tenths")]
    pub rematch_iteration_scale: f32,
    /// The re-match's pass runs its random search for the patches that still match poorly
    /// (`matching::RandomSearch`), and the second solve follows the pass's flow alone, with no
    /// path from zero beside it. Measured together on the 32 real pairs (docs/findings.md,
    /// "Random search in the re-match's pass"): Chairs 2.486 → 2.455, Sintel clean 3.167 →
    /// 3.044, final 9.468 → 9.152, the stereo pair 1.257 → 1.222. Off in the fast and accurate
    /// presets, where Sintel final lost (12.098 → 12.604 and 8.997 → 9.215).
    #[serde(default = "yes")]
    pub rematch_search: bool,
    /// Bytes the solve may take at its peak ([`super::memory::estimate`]); a larger frame is
    /// refused before anything is allocated. `None`: the memory available when the solve starts.
    #[serde(default)]
    pub max_memory: Option<u64>,
    /// Called as the solve goes (see [`Progress`]); not a setting: it never changes the flow.
    #[serde(skip)]
    pub progress: Progress,
}

/// The function a [`Progress`] calls: (phase, pixels done, pixels in all).
pub type ProgressHook = std::sync::Arc<dyn Fn(&str, u64, u64) + Send + Sync>;

/// A caller's view of a solve as it goes: after each pyramid level, the hook gets the phase
/// ("levels", then "second solve" for the re-match's), the pixels of the levels done so far and
/// those of all the phase's levels.
#[derive(Clone, Default)]
pub struct Progress {
    hook: Option<ProgressHook>,
    phase: &'static str,
}

impl Progress {
    /// A hook called with (phase, pixels done, pixels in all).
    pub fn new(hook: impl Fn(&str, u64, u64) + Send + Sync + 'static) -> Progress {
        Progress { hook: Some(std::sync::Arc::new(hook)), phase: "levels" }
    }

    /// The same hook under another phase's name.
    pub fn phase(&self, phase: &'static str) -> Progress {
        Progress { hook: self.hook.clone(), phase }
    }

    /// Reports `done` of `total`.
    pub fn tick(&self, done: u64, total: u64) {
        if let Some(h) = &self.hook {
            h(if self.phase.is_empty() { "levels" } else { self.phase }, done, total);
        }
    }
}

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.hook.is_some() { "Progress(hook)" } else { "Progress(none)" })
    }
}

/// Two settings are equal whatever their hooks: a hook is not a setting.
impl PartialEq for Progress {
    fn eq(&self, _: &Progress) -> bool {
        true
    }
}

/// Upper bounds on the settings whose cost grows without limit, so that no setting turns a solve
/// into one that never ends: each is well past where a larger value stops paying.
pub mod limits {
    /// Warping stages per level.
    pub const STAGES: usize = 10;
    /// L-BFGS iterations of any one solve.
    pub const ITERATIONS: u64 = 1000;
    /// Median filter radius (a (2r+1)² window per pixel).
    pub const MEDIAN_RADIUS: usize = 10;
    /// Guided median radius.
    pub const GUIDED_RADIUS: usize = 20;
    /// Gauss–Seidel sweeps of the preconditioner per application.
    pub const PRECONDITION_ITERATIONS: usize = 200;
    /// L-BFGS memory.
    pub const MEMORY: usize = 50;
    /// Linearisations per solve.
    pub const LINEARIZATIONS: usize = 100;
}

fn eight() -> usize {
    8
}

fn four() -> usize {
    4
}

fn twentieth() -> f32 {
    0.05
}

fn seven_tenths() -> f32 {
    0.7
}

fn three() -> usize {
    3
}

fn three_tenths() -> f32 {
    0.3
}

fn two() -> usize {
    2
}

fn one() -> usize {
    1
}

fn twenty() -> u64 {
    20
}

fn yes() -> bool {
    true
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            energy: EnergyParams::default(),
            min_side: 16,
            scale_factor: 0.85,
            levels: None,
            skip_finest: 0,
            stages: 1,
            finest_stages: 1,
            linearizations: 3,
            linearize_min_scale: 0.3,
            iterations: 10,
            finest_iterations: 6,
            skip_below_finest: one(),
            penultimate_iterations: twenty(),
            memory: 5,
            tol_cost: 1e-6,
            occlusion: OcclusionCheck::Absolute { tau: 3.0 },
            median_radius: 1,
            guided_median: Default::default(),
            backward_every: 2,
            optimizer: Optimizer::InPlace,
            precondition: true,
            precondition_iterations: 16,
            multigrid_smoothing: 0,
            multigrid_below_width: 0,
            backward: false,
            init_levels: 0,
            init_fallback: true,
            init_fallback_scale: 0.1,
            rematch: true,
            rematch_levels: 8,
            rematch_join: 4,
            rematch_trigger: 0.05,
            rematch_backward: true,
            rematch_iteration_scale: seven_tenths(),
            rematch_search: true,
            rematch_guide: true,
            rematch_fuse_at_join: true,
            max_memory: None,
            progress: Progress::default(),
        }
    }
}

/// A named set of the solver's settings.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The defaults: the best accuracy this solver gives on the benchmark groups.
    #[default]
    Default,
    /// For video and bulk work: a coarser pyramid (0.8), 5 iterations a level (1 at the finest,
    /// 8 before it), no occlusion test (so no backward flow), no guided median, a multigrid
    /// V-cycle as the preconditioner on the levels under 250 px wide and 6 red-black iterations
    /// on the others; the re-match stays. About two fifths of the default's time, and more
    /// accurate than DIS-medium on every benchmark group (0.75 and 0.7 lose to it on the stereo
    /// pair, 0.7 on KITTI 2012 too); its accuracy per group is in the README.
    Fast,
    /// The defaults with two warping stages on every level but the finest (the occlusion masks
    /// recomputed between them). Better on Middlebury, Sintel final and KITTI 2012, level on
    /// Yosemite, worse on Flying Chairs, Sintel clean and the stereo pair; its accuracy and time
    /// per group are in the README.
    Accurate,
}

impl RefineConfig {
    /// The settings of a preset.
    pub fn preset(p: Preset) -> RefineConfig {
        let d = RefineConfig::default();
        match p {
            Preset::Default => d,
            Preset::Fast => RefineConfig {
                occlusion: OcclusionCheck::None,
                scale_factor: 0.8,
                iterations: 5,
                penultimate_iterations: 8,
                guided_median: super::median::GuidedMedian { radius: 0, ..d.guided_median },
                precondition_iterations: 6,
                // The V-cycle on the levels under 250 px wide (all the levels of small frames)
                // buys what the finest level's second iteration did: Middlebury 0.448 → 0.349,
                // Chairs 3.115 → 2.949, at about the same time (docs/findings.md, "The multigrid
                // preconditioner").
                multigrid_smoothing: 1,
                multigrid_below_width: 250,
                finest_iterations: 1,
                rematch_iteration_scale: 1.0,
                rematch_join: 0,
                rematch_search: false,
                // At 0.05 two more pairs are solved again and Chairs goes 3.115 → 3.117 (docs/findings.md, "A
                // lower re-match trigger").
                rematch_trigger: 0.1,
                ..d
            },
            // The guide cost it Sintel final 8.997 → 9.310 (docs/findings.md, "The pass's flows fused
            // in at the join").
            Preset::Accurate => RefineConfig { stages: 2, finest_stages: 1, rematch_search: false, rematch_guide: false, ..d },
        }
    }

    /// Whether the multigrid V-cycle preconditions a level `width` pixels wide
    /// (`multigrid_smoothing`, `multigrid_below_width`).
    pub fn multigrid_at(&self, width: usize) -> bool {
        self.multigrid_smoothing > 0 && width < self.multigrid_below_width
    }

    /// The second solve's iterations on a level where the first solve runs `first`
    /// (`rematch_iteration_scale`).
    pub fn rematch_iterations(&self, first: u64) -> u64 {
        ((first as f64 * self.rematch_iteration_scale as f64).round() as u64).max(1)
    }

    /// Whether the backward flow is solved: it is when asked for, and whenever the occlusion
    /// test needs it.
    pub fn solves_backward(&self) -> bool {
        self.backward || self.occlusion != OcclusionCheck::None
    }

    /// Whether the data terms are linearised on a level of this size relative to full
    /// resolution (`energy.linearize`, from `linearize_min_scale` on).
    pub fn linearizes_at(&self, scale: f64) -> bool {
        self.energy.linearize && scale >= self.linearize_min_scale as f64
    }

    /// Rejects settings that cannot work.
    pub fn validate(&self) -> Result<()> {
        let e = &self.energy;
        if self.linearizations == 0 {
            return Err(Error::Invalid("linearizations must be at least 1".into()));
        }
        if !(0.0..=1.0).contains(&self.linearize_min_scale) {
            return Err(Error::Invalid(format!("linearize min scale {} outside [0, 1]", self.linearize_min_scale)));
        }
        let weights = [e.intensity, e.gradient, e.census, e.smooth1, e.smooth2, e.alpha1, e.alpha2, e.zeta];
        if weights.iter().any(|w| !w.is_finite() || *w < 0.0) {
            return Err(Error::Invalid("energy weights must be finite and non-negative".into()));
        }
        if e.intensity + e.gradient + e.census == 0.0 {
            return Err(Error::Invalid("at least one photometric term needs a positive weight".into()));
        }
        if e.census_radius == 0 || e.census_radius > 7 {
            return Err(Error::Invalid(format!("census radius {} outside 1..=7", e.census_radius)));
        }
        for p in [e.data_penalty, e.census_penalty, e.smooth_penalty] {
            if !(p.eps > 0.0 && p.eps.is_finite() && p.q > 0.0 && p.q <= 1.0) {
                return Err(Error::Invalid(format!("penalty needs eps > 0 and 0 < q <= 1, got {p:?}")));
            }
        }
        if !(0.5..=0.95).contains(&self.scale_factor) {
            return Err(Error::Invalid(format!("scale factor {} outside [0.5, 0.95]", self.scale_factor)));
        }
        if self.min_side < 4 {
            return Err(Error::Invalid("min_side must be at least 4".into()));
        }
        if self.stages == 0 || self.finest_stages == 0 || self.memory == 0 || self.backward_every == 0 || self.rematch_levels == 0 {
            return Err(Error::Invalid("stages, finest stages, memory, backward_every and rematch_levels must be positive".into()));
        }
        if self.rematch_join > 0 && self.rematch_join + 1 >= self.rematch_levels {
            return Err(Error::Invalid(format!(
                "rematch_join {} must lie below the second solve's coarsest level ({} levels: at most {}), or be 0",
                self.rematch_join,
                self.rematch_levels,
                self.rematch_levels.saturating_sub(2)
            )));
        }
        if !(self.rematch_iteration_scale > 0.0 && self.rematch_iteration_scale <= 1.0) {
            return Err(Error::Invalid(format!("rematch_iteration_scale is a fraction of the first solve's iterations, in (0, 1], got {}", self.rematch_iteration_scale)));
        }
        if !(0.0..=1.0).contains(&self.rematch_trigger) {
            return Err(Error::Invalid(format!("rematch_trigger is a fraction of the pixels, in [0, 1], got {}", self.rematch_trigger)));
        }
        let g = &self.guided_median;
        if g.stride == 0 || !(g.sigma_space > 0.0 && g.sigma_space.is_finite() && g.sigma_intensity > 0.0 && g.sigma_intensity.is_finite() && g.edge >= 0.0 && g.edge.is_finite() && g.min_scale.is_finite()) {
            return Err(Error::Invalid(format!("guided median needs stride ≥ 1, σ > 0 and edge ≥ 0, got {g:?}")));
        }
        let thresholds_ok = match self.occlusion {
            OcclusionCheck::None => true,
            OcclusionCheck::Absolute { tau } => tau.is_finite() && tau > 0.0,
            OcclusionCheck::Relative { alpha1, alpha2 } => alpha1.is_finite() && alpha1 >= 0.0 && alpha2.is_finite() && alpha2 > 0.0,
        };
        if !thresholds_ok {
            // τ ≤ 0 would call every pixel occluded and leave the data term empty.
            return Err(Error::Invalid(format!("occlusion thresholds must be finite and positive, got {:?}", self.occlusion)));
        }
        if self.levels == Some(0) {
            return Err(Error::Invalid("levels must be positive".into()));
        }
        let bounded: [(&str, u64, u64); 11] = [
            ("stages", self.stages as u64, limits::STAGES as u64),
            ("finest stages", self.finest_stages as u64, limits::STAGES as u64),
            ("iterations", self.iterations, limits::ITERATIONS),
            ("finest iterations", self.finest_iterations, limits::ITERATIONS),
            ("penultimate iterations", self.penultimate_iterations, limits::ITERATIONS),
            ("median radius", self.median_radius as u64, limits::MEDIAN_RADIUS as u64),
            ("guided median radius", self.guided_median.radius as u64, limits::GUIDED_RADIUS as u64),
            ("precondition iterations", self.precondition_iterations as u64, limits::PRECONDITION_ITERATIONS as u64),
            ("multigrid smoothing", self.multigrid_smoothing as u64, limits::PRECONDITION_ITERATIONS as u64),
            ("L-BFGS memory", self.memory as u64, limits::MEMORY as u64),
            ("linearizations", self.linearizations as u64, limits::LINEARIZATIONS as u64),
        ];
        if let Some((name, value, most)) = bounded.iter().find(|(_, v, most)| v > most) {
            return Err(Error::Invalid(format!("{name} {value} is more than the {most} this solver allows")));
        }
        if !(self.init_fallback_scale.is_finite() && (0.0..=1.0).contains(&self.init_fallback_scale)) {
            return Err(Error::Invalid(format!("init fallback scale {} outside [0, 1]", self.init_fallback_scale)));
        }
        if !self.rematch_trigger.is_finite() || !self.linearize_min_scale.is_finite() {
            return Err(Error::Invalid("rematch trigger and linearize min scale must be finite".into()));
        }
        if !(self.tol_cost.is_finite() && (0.0..1.0).contains(&self.tol_cost)) {
            return Err(Error::Invalid(format!("tol_cost is a relative decrease of the energy, in [0, 1), got {}", self.tol_cost)));
        }
        if self.max_memory == Some(0) {
            return Err(Error::Invalid("max memory must be positive".into()));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The second solve's iterations are the first's scaled and rounded, never 0; the fast
    /// preset, which keeps the whole budget, gives the first solve's own.
    #[test]
    fn the_second_solve_runs_a_fraction_of_the_iterations() {
        let d = RefineConfig::default();
        assert_eq!((d.rematch_iterations(d.iterations), d.rematch_iterations(d.penultimate_iterations)), (7, 14));
        let few = RefineConfig { rematch_iteration_scale: 0.1, ..d.clone() };
        assert_eq!((few.rematch_iterations(1), few.rematch_iterations(4), few.rematch_iterations(16)), (1, 1, 2));
        let c = RefineConfig::preset(Preset::Fast);
        assert_eq!((c.rematch_iterations(c.iterations), c.rematch_iterations(c.penultimate_iterations)), (c.iterations, c.penultimate_iterations));
        for bad in [0.0, -0.5, 1.01, f32::NAN] {
            assert!(RefineConfig { rematch_iteration_scale: bad, ..d.clone() }.validate().is_err(), "{bad}");
        }
    }

    /// The stop tolerance is a relative decrease: 0 (never stop early) up to, not including, 1.
    #[test]
    fn the_stop_tolerance_is_a_fraction() {
        let d = RefineConfig::default();
        for good in [0.0, 1e-6, 1e-3, 0.5] {
            assert!(RefineConfig { tol_cost: good, ..d.clone() }.validate().is_ok(), "{good}");
        }
        for bad in [-1e-6, 1.0, 2.0, f64::NAN, f64::INFINITY] {
            let e = RefineConfig { tol_cost: bad, ..d.clone() }.validate().expect_err("refused");
            assert!(e.to_string().contains("tol_cost"), "{bad}: {e}");
        }
    }
}
