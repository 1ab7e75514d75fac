//! The solver's settings by name, as a user gives them: the command line's flags (`--smooth1
//! 0.02`), the Python keywords (`smooth1=0.02`) and a JSON object all fill one [`Settings`], whose
//! [`Settings::config`] applies them over a preset. Every name here is a promise to a user: the
//! ones under the "Advanced" heading are hidden from the command's short help.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use crate::energy::occlusion::OcclusionCheck;
use crate::energy::epipolar::{calib, EpipolarMode, EpipolarParams};
use crate::solver::{Optimizer, Preset, RefineConfig};
use crate::warp::Kernel;

/// Weight μ₂ used when `--epipolar` is given without `--epipolar-weight` (chosen by measurement,
/// see the README's benchmark section).
fn default_epipolar_weight(mode: EpipolarMode) -> f32 {
    match mode {
        EpipolarMode::F | EpipolarMode::GtF(_) | EpipolarMode::Motions { .. } => 0.1,
        EpipolarMode::Auto => EpipolarParams::auto().weight,
        EpipolarMode::LowRank => 0.001,
        EpipolarMode::Subspace => 0.03,
        EpipolarMode::None => 0.0,
    }
}

/// Forward-backward occlusion test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum OccMode {
    /// |V_f + V_b| > τ (paper).
    Abs,
    /// UnFlow's relative test.
    Rel,
    /// No occlusion masking.
    None,
}

/// Epipolar term.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum EpipolarArg {
    /// None.
    None,
    /// Sampson distance to F refitted from the flow every stage (robust 8-point).
    F,
    /// F where the scene looks rigid (the default; decided once per pair, F from level 0.7 on).
    Auto,
    /// Sampson distance to the F of --calib.
    Gtf,
    /// Nuclear norm of H.
    Lowrank,
    /// Union of subspaces.
    Subspace,
    /// As auto, then segment the flow into rigid motions (as `epiflow segment` does) and, where
    /// there are several, solve the finest levels again with each pixel held to its motion's F.
    Motions,
}

/// Interpolation of the second frame in a data term.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum KernelArg {
    /// 2×2 neighbours (C⁰).
    Bilinear,
    /// 4×4 neighbours, Keys' cubic convolution (C¹).
    Bicubic,
}

impl From<KernelArg> for Kernel {
    fn from(k: KernelArg) -> Self {
        match k {
            KernelArg::Bilinear => Kernel::Bilinear,
            KernelArg::Bicubic => Kernel::Bicubic,
        }
    }
}

/// Which L-BFGS runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum OptimizerArg {
    /// In-place f32 L-BFGS under argmin's executor.
    Inplace,
    /// argmin's stock LBFGS + More–Thuente on `Vec<f64>`.
    Stock,
}

/// Energy and solver settings.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// A named set of the settings below, which the flags given then override.
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value = "default", help_heading = "Pyramid and solver"))]
    pub preset: Preset,
    /// Weight of brightness constancy. [default: 0.5]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Energy"))]
    pub intensity: Option<f32>,
    /// Weight of gradient constancy. [default: 1]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Energy"))]
    pub gradient: Option<f32>,
    /// Weight of the soft census term. [default: 0]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Energy"))]
    pub census: Option<f32>,
    /// Census window radius (3 = 7×7). [default: 3]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub census_radius: Option<usize>,
    /// ζ of the data normalisation ζ/√(|∇I|² + ζ²) (0 = off). [default: 0.01]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub zeta: Option<f32>,
    /// Weight of first-order smoothness. [default: 0.01]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Energy"))]
    pub smooth1: Option<f32>,
    /// Weight of second-order smoothness. [default: 0]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub smooth2: Option<f32>,
    /// Edge sensitivity of the first-order weight exp(−α|∇I|). [default: 10]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub alpha1: Option<f32>,
    /// Edge sensitivity of the second-order weight. [default: 10]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub alpha2: Option<f32>,
    /// ε of the smoothness Charbonnier (px). [default: 0.01]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub smooth_eps: Option<f32>,
    /// Exponent q of the smoothness penalty (x² + ε²)^q (½: Charbonnier; below ½: non-convex). [default: 0.5]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub smooth_q: Option<f32>,
    /// Interpolation of the second frame in brightness constancy (default bilinear).
    #[cfg_attr(feature = "cli", arg(long, value_enum, help_heading = "Advanced", hide = true))]
    pub intensity_kernel: Option<KernelArg>,
    /// Interpolation of the second frame's gradients in gradient constancy (default bicubic).
    #[cfg_attr(feature = "cli", arg(long, value_enum, help_heading = "Advanced", hide = true))]
    pub gradient_kernel: Option<KernelArg>,
    /// Linearise the intensity and gradient terms at each warping stage's flow instead of
    /// interpolating the second frame at every evaluation.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub linearize: bool,
    /// With --linearize: how many times each solve linearises the data terms, at evenly
    /// spaced iterations (default 3).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub linearizations: Option<usize>,
    /// With --linearize: levels below this fraction of full size keep the exact data terms
    /// (default 0.3).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub linearize_min_scale: Option<f32>,
    /// ε of the intensity and gradient constancy penalty. [default: 0.001]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub data_eps: Option<f32>,
    /// Exponent q of the intensity and gradient constancy penalty. [default: 0.5]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub data_q: Option<f32>,
    /// Size ratio between pyramid levels (0.5 … 0.95). [default: 0.85]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Pyramid and solver"))]
    pub scale_factor: Option<f32>,
    /// Pyramid levels (default: down to a 16-pixel side).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Pyramid and solver"))]
    pub levels: Option<usize>,
    /// Warping stages per level. [default: 1]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub stages: Option<usize>,
    /// Warping stages at the finest level. [default: 1]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub finest_stages: Option<usize>,
    /// L-BFGS iterations per stage at the coarser levels. [default: 10]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Pyramid and solver"))]
    pub iterations: Option<u64>,
    /// L-BFGS iterations per stage at the finest level. [default: 6]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Pyramid and solver"))]
    pub finest_iterations: Option<u64>,
    /// Levels just below the finest left unsolved, so that the last pyramid step is longer (0 or more). [default: 1]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub skip_below_finest: Option<usize>,
    /// Forward iterations of the level before the finest solved one. [default: 20]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub penultimate_iterations: Option<u64>,
    /// Stop this many levels above full resolution and upsample (faster, coarser). [default: 0]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub skip_finest: Option<usize>,
    /// Median filter radius between stages (0 = off). [default: 1]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Pyramid and solver"))]
    pub median: Option<usize>,
    /// Radius of the image-guided weighted median applied near motion boundaries after each
    /// stage (0 = off). [default: 6]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub guided_median: Option<usize>,
    /// Solve the backward flow (for the occlusion masks) on every K-th level only (1 = all). [default: 2]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub backward_every: Option<usize>,
    /// Spacing of the guided median's window samples. [default: 2]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub guided_stride: Option<usize>,
    /// σ of the guided median's intensity weight (intensities in [0, 1]). [default: 0.015]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub guided_sigma: Option<f32>,
    /// σ of the guided median's spatial weight (px). [default: 7]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub guided_sigma_space: Option<f32>,
    /// The guided median acts only on pyramid levels of at least this fraction of full resolution. [default: 0.25]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub guided_min_scale: Option<f32>,
    /// Flow jump (px) that marks a motion boundary for the guided median. [default: 0.5]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub guided_edge: Option<f32>,
    /// Occlusion test [default: abs].
    #[cfg_attr(feature = "cli", arg(long, value_enum, help_heading = "Pyramid and solver"))]
    #[serde(alias = "occlusion_test")]
    pub occlusion: Option<OccMode>,
    /// Occlusion threshold τ in pixels (with --occlusion abs). [default: 3]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Pyramid and solver"))]
    pub tau: Option<f32>,
    /// Optimiser.
    #[cfg_attr(feature = "cli", arg(long, value_enum, help_heading = "Advanced", hide = true))]
    pub optimizer: Option<OptimizerArg>,
    /// Epipolar term (default: auto, F where the scene looks rigid; `segment`: none).
    #[cfg_attr(feature = "cli", arg(long, value_enum, help_heading = "Energy"))]
    pub epipolar: Option<EpipolarArg>,
    /// Weight μ₂ of the epipolar term. [default: 0.1 with f, auto, gtf and motions; 0.001 lowrank; 0.03 subspace]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Energy"))]
    pub epipolar_weight: Option<f32>,
    /// Cut-off (px) beyond which the Sampson penalty of f, auto and gtf lets go of a pixel (log
    /// penalty; 0: Charbonnier). [default: 0.25]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub sampson_cut: Option<f64>,
    /// λ of the subspace loss. [default: 10]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub subspace_lambda: Option<f64>,
    /// The epipolar models fitted to the flow (f, lowrank, subspace) act only on pyramid levels of
    /// at least this fraction of full resolution (a given F, gtf, acts on all). [default: 0.7]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub epipolar_min_scale: Option<f64>,
    /// Calibration for --epipolar gtf: `rectified`, a JSON file (F, or K, R, t; a data_synth
    /// scene.json) or a KITTI calibration file.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Energy"))]
    pub calib: Option<String>,
    /// L-BFGS memory (correction pairs). [default: 5]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub memory: Option<usize>,
    /// Relative energy decrease in one L-BFGS iteration below which a run stops early. [default: 1e-6]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub tol_cost: Option<f64>,
    /// Turn off the preconditioning of the in-place L-BFGS.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub no_precondition: bool,
    /// Red-black Gauss–Seidel iterations of the preconditioner (0 = diagonal only). [default: 16]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub precondition_iterations: Option<usize>,
    /// Multigrid preconditioner: red-black iterations before and after each coarse correction,
    /// on the levels narrower than --multigrid-below-width (0 = off). [default: 0; fast: 1]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub multigrid_smoothing: Option<usize>,
    /// Level width (px) from which up red-black iterations precondition instead of the
    /// multigrid cycle. [default: 0; fast: 250]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub multigrid_below_width: Option<usize>,
    /// With an initial flow (--init): solve only the finest N pyramid levels (0 = all). [default: 0]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub init_levels: Option<usize>,
    /// With an initial flow: do not also solve the coarsest level from zero (see the README).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub no_init_fallback: bool,
    /// Size (relative to full resolution) of the level where the fallback decides (0 = coarsest). [default: 0.1]
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub init_fallback_scale: Option<f32>,
    /// Do not re-match: by default, one pass of inverse search at half resolution starts from
    /// the solve's flow at a level near half size, and where it moved at least --rematch-trigger
    /// of the pixels by more than 3 px the finest levels are solved again from its result. A
    /// clear win of the data terms at that level is kept and solved on alone; otherwise the two
    /// solves are fused there, pixel by pixel, and solved on once (large motions; about 1.4×
    /// the time on the pairs solved again, about 2.5 % on the rest).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Pyramid and solver"))]
    pub no_rematch: bool,
    /// Re-match (the default; kept so that older command lines still run).
    #[cfg_attr(feature = "cli", arg(long, hide = true, conflicts_with = "no_rematch", help_heading = "Advanced"))]
    pub rematch: bool,
    /// Levels the second solve of the re-match runs (default 8).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub rematch_levels: Option<usize>,
    /// The level (0 the finest) where the re-match's pass starts from the first solve's flow and a
    /// clear win of the second solve is taken, its finer levels then solved once (default 4; 0 in
    /// --preset fast: both solves always go on to the finest level).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub rematch_join: Option<usize>,
    /// The second solve of the re-match runs only if the pass moved at least this fraction of
    /// the pixels by more than 3 px (0 = always; default 0.05; 0.1 in --preset fast).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub rematch_trigger: Option<f32>,
    /// Whether the second solve of the re-match may start its backward flow from the same pass
    /// run on the first solve's backward flow, where that agrees better with the forward flow
    /// than its negation (default true).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub rematch_backward: Option<bool>,
    /// The fraction of the first solve's iterations that the second solve of the re-match runs
    /// on each level but its finest, in (0, 1] (default 0.7; 1 in --preset fast).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub rematch_iteration_scale: Option<f32>,
    /// Whether the re-match's pass searches at random for the patches that still match poorly,
    /// and its second solve follows the pass's flow alone (default true; false in --preset fast
    /// and accurate).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub rematch_search: Option<bool>,
    /// Whether the re-match's pass's flows (forward and backward) are fused into the second
    /// solve's at the join level, before it is solved (default true; without effect where there
    /// is no join or no backward flow, as in --preset fast).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub rematch_guide: Option<bool>,
    /// Whether the re-match's two solves are fused at the join level where the second does not
    /// win clearly there, and the finer levels solved once (default true); false solves both to
    /// full size and judges them there.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Advanced", hide = true))]
    pub rematch_fuse_at_join: Option<bool>,
    /// Refuse a solve whose estimated peak memory exceeds this (e.g. 8G, 512M), before the
    /// frames are decoded (default: the memory available).
    #[cfg_attr(feature = "cli", arg(long, value_parser = crate::solver::memory::parse_size, value_name = "SIZE", help_heading = "Pyramid and solver"))]
    #[serde(deserialize_with = "size")]
    pub max_memory: Option<u64>,
}

impl Settings {
    /// The configuration: the preset's, overridden by the flags given; fails on a bad --calib.
    pub fn config(&self) -> Result<RefineConfig> {
        let mut c = RefineConfig::preset(self.preset);
        let e = &mut c.energy;
        macro_rules! set {
            ($field:expr, $opt:expr) => {
                if let Some(v) = $opt {
                    $field = v;
                }
            };
        }
        set!(e.intensity, self.intensity);
        set!(e.gradient, self.gradient);
        set!(e.census, self.census);
        set!(e.census_radius, self.census_radius);
        set!(e.smooth1, self.smooth1);
        set!(e.zeta, self.zeta);
        set!(e.smooth2, self.smooth2);
        set!(e.alpha1, self.alpha1);
        set!(e.alpha2, self.alpha2);
        set!(e.smooth_penalty.eps, self.smooth_eps);
        set!(e.smooth_penalty.q, self.smooth_q);
        set!(e.data_penalty.eps, self.data_eps);
        set!(e.data_penalty.q, self.data_q);
        set!(e.intensity_kernel, self.intensity_kernel.map(Kernel::from));
        set!(e.gradient_kernel, self.gradient_kernel.map(Kernel::from));
        if self.linearize {
            e.linearize = true;
        }
        set!(c.linearizations, self.linearizations);
        set!(c.linearize_min_scale, self.linearize_min_scale);
        set!(c.stages, self.stages);
        set!(c.finest_stages, self.finest_stages);
        set!(c.iterations, self.iterations);
        set!(c.finest_iterations, self.finest_iterations);
        set!(c.skip_below_finest, self.skip_below_finest);
        set!(c.penultimate_iterations, self.penultimate_iterations);
        set!(c.skip_finest, self.skip_finest);
        set!(c.median_radius, self.median);
        set!(c.guided_median.radius, self.guided_median);
        set!(c.guided_median.stride, self.guided_stride);
        set!(c.guided_median.sigma_intensity, self.guided_sigma);
        set!(c.guided_median.sigma_space, self.guided_sigma_space);
        set!(c.guided_median.edge, self.guided_edge);
        set!(c.guided_median.min_scale, self.guided_min_scale);
        set!(c.backward_every, self.backward_every);
        set!(c.memory, self.memory);
        set!(c.tol_cost, self.tol_cost);
        set!(c.scale_factor, self.scale_factor);
        set!(c.init_levels, self.init_levels);
        set!(c.init_fallback_scale, self.init_fallback_scale);
        set!(c.rematch_levels, self.rematch_levels);
        set!(c.rematch_join, self.rematch_join);
        set!(c.rematch_trigger, self.rematch_trigger);
        set!(c.rematch_backward, self.rematch_backward);
        set!(c.rematch_iteration_scale, self.rematch_iteration_scale);
        set!(c.rematch_search, self.rematch_search);
        set!(c.rematch_guide, self.rematch_guide);
        set!(c.rematch_fuse_at_join, self.rematch_fuse_at_join);
        c.rematch = !self.no_rematch;
        if self.levels.is_some() {
            c.levels = self.levels;
        }
        let tau = self.tau.unwrap_or(3.0);
        match self.occlusion {
            Some(OccMode::Abs) => c.occlusion = OcclusionCheck::Absolute { tau },
            Some(OccMode::Rel) => c.occlusion = OcclusionCheck::RELATIVE,
            Some(OccMode::None) => c.occlusion = OcclusionCheck::None,
            None => {
                if let (Some(t), OcclusionCheck::Absolute { .. }) = (self.tau, c.occlusion) {
                    c.occlusion = OcclusionCheck::Absolute { tau: t };
                }
            }
        }
        if self.no_init_fallback {
            c.init_fallback = false;
        }
        if self.no_precondition {
            c.precondition = false;
        }
        if let Some(k) = self.precondition_iterations {
            c.precondition_iterations = k;
        }
        set!(c.multigrid_smoothing, self.multigrid_smoothing);
        set!(c.multigrid_below_width, self.multigrid_below_width);
        match self.optimizer {
            Some(OptimizerArg::Inplace) => c.optimizer = Optimizer::InPlace,
            Some(OptimizerArg::Stock) => c.optimizer = Optimizer::Stock,
            None => {}
        }
        let ep = &mut c.energy.epipolar;
        if let Some(mode) = self.epipolar {
            // A mode given replaces the default (auto) whole: its weight, levels and penalty.
            let fixed = |mode: EpipolarMode| EpipolarParams { mode, weight: default_epipolar_weight(mode), ..EpipolarParams::default() };
            *ep = match mode {
                EpipolarArg::Auto => EpipolarParams::auto(),
                EpipolarArg::None => fixed(EpipolarMode::None),
                EpipolarArg::F => fixed(EpipolarMode::F),
                EpipolarArg::Lowrank => fixed(EpipolarMode::LowRank),
                EpipolarArg::Subspace => fixed(EpipolarMode::Subspace),
                EpipolarArg::Motions => EpipolarParams::motions(),
                EpipolarArg::Gtf => {
                    let spec = self.calib.as_deref().ok_or_else(|| Error::Invalid("--epipolar gtf needs --calib".into()))?;
                    fixed(EpipolarMode::GtF(calib::load(spec)?))
                }
            };
        }
        // (Ignored, it would leave the caller believing the calibration was used.)
        if self.calib.is_some() && self.epipolar != Some(EpipolarArg::Gtf) {
            return Err(Error::Invalid("--calib is used only with --epipolar gtf".into()));
        }
        if let Some(w) = self.epipolar_weight {
            if !(w.is_finite() && w >= 0.0) {
                return Err(Error::Invalid(format!("--epipolar-weight must be a finite number ≥ 0, got {w}")));
            }
            ep.weight = w;
        }
        if let Some(l) = self.subspace_lambda {
            if !(l.is_finite() && l > 0.0) {
                return Err(Error::Invalid(format!("--subspace-lambda must be a finite number > 0, got {l}")));
            }
        }
        if let Some(c) = self.sampson_cut {
            if !(c.is_finite() && c >= 0.0) {
                return Err(Error::Invalid(format!("--sampson-cut must be a finite number of pixels ≥ 0, got {c}")));
            }
            ep.sampson_cut = c;
        }
        if let Some(l) = self.subspace_lambda {
            ep.lambda = l;
        }
        if let Some(s) = self.epipolar_min_scale {
            if !((0.0..=1.0).contains(&s)) {
                return Err(Error::Invalid(format!("--epipolar-min-scale must be in [0, 1], got {s}")));
            }
            ep.min_scale = s;
        }
        c.max_memory = self.max_memory;
        // Every setting checked here, before any file is read.
        c.validate()?;
        Ok(c)
    }
}

/// A memory size given as a number of bytes or as text ("8G", "512M").
fn size<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Option<u64>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Size {
        Bytes(u64),
        Text(String),
    }
    match Option::<Size>::deserialize(d)? {
        None => Ok(None),
        Some(Size::Bytes(b)) => Ok(Some(b)),
        Some(Size::Text(t)) => crate::solver::memory::parse_size(&t).map(Some).map_err(serde::de::Error::custom),
    }
}

impl Settings {
    /// Settings from a JSON object of names and values (`{"smooth1": 0.02, "occlusion": "none"}`):
    /// the names are the command line's flags with `_` for `-`; an unknown name is refused.
    pub fn from_json(value: serde_json::Value) -> Result<Settings> {
        serde_json::from_value(value.clone()).map_err(|e| {
            // serde names the bad value, not always its setting: find the setting that fails alone.
            let culprit = value.as_object().and_then(|o| o.iter().find(|(k, v)| serde_json::from_value::<Settings>(serde_json::json!({ *k: v })).is_err()).map(|(k, _)| k.clone()));
            match culprit {
                Some(k) if !e.to_string().contains(&format!("`{k}`")) => Error::Invalid(format!("settings: {k}: {e}")),
                _ => Error::Invalid(format!("settings: {e}")),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_settings_apply_over_the_preset_and_unknown_names_are_refused() {
        let s = Settings::from_json(serde_json::json!({"preset": "fast", "smooth1": 0.02, "occlusion_test": "abs", "tau": 2.0, "no_rematch": true, "max_memory": "2G"})).unwrap();
        let c = s.config().unwrap();
        let fast = RefineConfig::preset(Preset::Fast);
        assert_eq!(c.energy.smooth1, 0.02);
        assert_eq!(c.occlusion, OcclusionCheck::Absolute { tau: 2.0 });
        assert!(!c.rematch);
        assert_eq!(c.max_memory, Some(2 << 30));
        assert_eq!(c.iterations, fast.iterations);
        assert_eq!(Settings::default().config().unwrap(), RefineConfig::default());
        let e = Settings::from_json(serde_json::json!({"smoth1": 0.02})).unwrap_err().to_string();
        assert!(e.contains("unknown field `smoth1`"), "{e}");
        let e = Settings::from_json(serde_json::json!({"smooth1": 0.02, "epipolar": "sideways"})).unwrap_err().to_string();
        assert!(e.contains("epipolar: unknown variant `sideways`"), "{e}");
        assert!(Settings::from_json(serde_json::json!({"epipolar_weight": -1.0})).unwrap().config().is_err());
    }
}
