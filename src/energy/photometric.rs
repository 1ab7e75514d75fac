//! The shared body of the pointwise constancy terms (intensity, gradient):
//!   E = w/|Ω_v| Σ_x o(x)·in(x) Σ_c ρ(n(x)·(S_c(x + V(x)) − R_c(x))),
//! with the data normalisation n(x) = ζ/√(|∇I₁(x)|² + ζ²) (Zimmer et al. 2011; DeepFlow uses
//! the same): without it, textured pixels dominate the data term and flat ones are left to the
//! smoothness; ζ = 0 turns it off (n = 1).
//! with o the non-occlusion mask, in the in-frame mask, R_c a channel of the first frame and S_c
//! the same channel of the second. ∂E/∂V(x) = w/|Ω_v| o·in Σ_c ρ'(r_c) ∇S_c(x + V(x)), where
//! S_c(x + V(x)) and its ∇ come from the term's interpolation kernel (`warp::Kernel`).

use super::penalty::Charbonnier;
use super::{sum_rows, sum_rows_in, Curvature, Level, Term};
use rayon::prelude::*;
use crate::flow::Flow;
use crate::plane::Plane;
use crate::warp::{BilinearRun, CubicPlanes, CubicRun, Kernel, Stencil};

/// n(x) of the data normalisation at pixel i (1 when ζ = 0), from the frame's table when it
/// holds this ζ (`Frame::normalisation`), else computed.
#[inline]
fn normalisation(level: &Level, table: Option<&[f32]>, zeta: f32, i: usize) -> f32 {
    match table {
        Some(n) => n[i],
        None if zeta > 0.0 => normalisation_of(level.first.gx.data[i], level.first.gy.data[i], zeta),
        None => 1.0,
    }
}

/// n = ζ/√(g_x² + g_y² + ζ²) for the derivatives (g_x, g_y) of a pixel.
#[inline]
pub(super) fn normalisation_of(gx: f32, gy: f32, zeta: f32) -> f32 {
    zeta / (gx * gx + gy * gy + zeta * zeta).sqrt()
}

/// The frame's table of n(x) for ζ > 0 (see [`normalisation`]).
fn normalisation_table<'a>(level: &Level<'a>, zeta: f32) -> Option<&'a [f32]> {
    (zeta > 0.0).then(|| level.first.normalisation(zeta)).flatten()
}

/// How a constancy term compares the frames.
#[derive(Clone, Copy, Debug)]
pub(super) struct Data {
    /// Robust penalty.
    pub penalty: Charbonnier,
    /// Term weight.
    pub weight: f32,
    /// ζ of the data normalisation (0 = off).
    pub zeta: f32,
    /// How the second frame's channels are interpolated at x + V(x).
    pub kernel: Kernel,
}

/// A pointwise constancy term over C channels: `intensity::Intensity` (C = 1, the intensities)
/// and `gradient::GradientConstancy` (C = 2, ∂ₓI and ∂ᵧI) are this one term, told apart only by
/// the channels [`Compared`] picks for their count. It keeps its settings and, when linearised,
/// the linearisation of the current warp.
pub struct ConstancyTerm<const C: usize> {
    /// How the term compares the frames.
    data: Data,
    /// Linearise at each warp's flow ([`Linear`]) instead of interpolating at every evaluation.
    linearise: bool,
    /// The linearisation of the current warp (with `linearise`, after `restage`).
    linear: Option<Linear>,
}

impl<const C: usize> ConstancyTerm<C>
where
    for<'a> Channels<'a, C>: Compared<'a>,
{
    /// A term with the given weight and penalty, without data normalisation.
    pub fn new(weight: f32, penalty: Charbonnier) -> Self {
        Self::normalised(weight, penalty, 0.0, Kernel::Bilinear)
    }

    /// A term whose residuals are scaled by n(x) = ζ/√(|∇I₁|² + ζ²) (see the module's equation).
    pub fn normalised(weight: f32, penalty: Charbonnier, zeta: f32, kernel: Kernel) -> Self {
        ConstancyTerm { data: Data { penalty, weight, zeta, kernel }, linearise: false, linear: None }
    }

    /// The same term, linearised at each warping stage's flow (see [`Linear`]).
    pub fn linearised(mut self, linear: bool) -> Self {
        self.linearise = linear;
        self
    }

    /// The channels this term compares.
    fn channels<'a>(&self, level: &Level<'a>) -> Channels<'a, C> {
        Channels::of(level, self.data.kernel)
    }
}

impl<const C: usize> Term for ConstancyTerm<C>
where
    for<'a> Channels<'a, C>: Compared<'a>,
{
    fn name(&self) -> &'static str {
        <Channels<'static, C> as Compared<'static>>::NAME
    }

    /// E and ∂E/∂V: from the linearisation when there is one, else by interpolation.
    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        match &self.linear {
            Some(lin) => eval_linear::<C>(level, lin, self.data, flow, grad),
            None => eval(level, &self.channels(level), self.data, flow, grad),
        }
    }

    /// A new warp: linearise at `flow` (when linearising).
    fn restage(&mut self, level: &Level, flow: &Flow) {
        if self.linearise {
            // The old linearisation goes first: two alive at once would be the solve's peak.
            self.linear = None;
            self.linear = Some(linearize(level, &self.channels(level), self.data, flow));
        }
    }

    /// Within a warp: linearise again at `flow`, if linearised at all.
    fn relinearize(&mut self, level: &Level, flow: &Flow) {
        if self.linear.is_some() {
            self.restage(level, flow);
        }
    }

    /// Per pixel, by interpolation (the linearisation, when there is one, is not the energy).
    fn add_pixel_costs(&self, level: &Level, flow: &Flow, costs: &mut [f32]) {
        pixel_costs(level, &self.channels(level), self.data, flow, costs);
    }

    /// The Gauss–Newton blocks (see [`curvature`]).
    fn curvature(&self, level: &Level, flow: &Flow, c: &mut Curvature) {
        curvature(level, &self.channels(level), self.data, flow, c);
    }

    /// Both from one pass over the second frame's samples (see [`eval_with_curvature`]), when
    /// the term interpolates; the linearised one reads no samples, and does the two apart.
    fn eval_with_curvature(&self, level: &Level, flow: &Flow, grad: &mut Flow, c: &mut Curvature) -> f64 {
        match &self.linear {
            Some(_) => {
                let v = self.eval(level, flow, grad);
                self.curvature(level, flow, c);
                v
            }
            None => eval_with_curvature(level, &self.channels(level), self.data, flow, grad, c),
        }
    }
}

/// The channels of a constancy term with C of them, and the term's name.
pub trait Compared<'a> {
    /// The term's name in reports.
    const NAME: &'static str;
    /// The channels of `level`, the second frame's read with `kernel`.
    fn of(level: &Level<'a>, kernel: Kernel) -> Self;
}

/// The channels a constancy term compares: the first frame's, read at x, and the second
/// frame's, interpolated at x + V(x) with the term's kernel.
pub struct Channels<'a, const C: usize> {
    reference: [&'a Plane; C],
    warped: Warped<'a, C>,
}

/// The second frame's channels in the layout their kernel reads.
#[derive(Clone, Copy)]
enum Warped<'a, const C: usize> {
    Bilinear([&'a Plane; C]),
    Bicubic(&'a CubicPlanes<C>),
}

/// One channel: the intensities (brightness constancy).
impl<'a> Compared<'a> for Channels<'a, 1> {
    const NAME: &'static str = "intensity";

    fn of(level: &Level<'a>, kernel: Kernel) -> Self {
        let warped = match kernel {
            Kernel::Bilinear => Warped::Bilinear([&level.second.image]),
            Kernel::Bicubic => Warped::Bicubic(level.second.cubic_image()),
        };
        Channels { reference: [&level.first.image], warped }
    }
}

/// Two channels: the derivatives ∂ₓI, ∂ᵧI (gradient constancy).
impl<'a> Compared<'a> for Channels<'a, 2> {
    const NAME: &'static str = "gradient";

    fn of(level: &Level<'a>, kernel: Kernel) -> Self {
        let warped = match kernel {
            Kernel::Bilinear => Warped::Bilinear([&level.second.gx, &level.second.gy]),
            Kernel::Bicubic => Warped::Bicubic(level.second.cubic_gradients()),
        };
        Channels { reference: [&level.first.gx, &level.first.gy], warped }
    }
}

/// Runs `body` with the sampler of `channels`' kernel: a closure giving (value, ∂/∂x, ∂/∂y) of
/// every channel at a stencil, so that each kernel's loop is compiled on its own, without the
/// other's branch.
macro_rules! with_sampler {
    ($channels:expr, |$sample:ident| $body:expr) => {
        match $channels.warped {
            Warped::Bilinear(planes) => {
                let $sample = |st: &Stencil| planes.map(|p| st.sample(&p.data));
                $body
            }
            Warped::Bicubic(planes) => {
                let $sample = |st: &Stencil| st.cubic().sample(planes);
                $body
            }
        }
    };
}

/// Pixels per branch-free run (a stack buffer of values, no allocation).
const RUN: usize = 64;

/// Σ_x pixel(x) over a row of `w` pixels: the f32 values of a run of [`RUN`] pixels go to a
/// stack buffer and are added in f64 after the run, so the pixel loop carries no f64
/// dependency and vectorises (the same sum, in the same order, as adding them one by one).
#[inline(always)]
fn row_in_runs(w: usize, mut pixel: impl FnMut(usize) -> f32) -> f64 {
    let mut acc = 0.0f64;
    let mut values = [0.0f32; RUN];
    let mut x0 = 0;
    while x0 < w {
        let n = RUN.min(w - x0);
        for (k, value) in values[..n].iter_mut().enumerate() {
            *value = pixel(x0 + k);
        }
        for &value in &values[..n] {
            acc += value as f64;
        }
        x0 += n;
    }
    acc
}

/// Evaluates the pointwise term over `channels`.
///
/// Each row goes in runs of [`RUN`] pixels without branches: the run is sampled
/// ([`RunSamples::fill_row`]), then its penalties and slopes go across its pixels as vectors
/// ([`RunSlopes`]), which on a 584×388 level took the bicubic gradient term's evaluation from
/// 5.05 to 4.31 ms (medians of five alternated runs of `precondition_bench`). A pixel that does
/// not contribute (occluded, or its target outside the frame) is sampled at the clamped target
/// and weighted 0, which adds exactly 0 — the value is the one of summing contributing pixels
/// only. Every pixel's numbers are those of the pixel-by-pixel formulas to the bit (a test holds
/// it), so the run form changes no flow.
pub(super) fn eval<const C: usize>(level: &Level, channels: &Channels<C>, data: Data, flow: &Flow, grad: &mut Flow) -> f64 {
    let Data { weight, zeta, .. } = data;
    let scale = weight as f64 / level.visible_count;
    let s = scale as f32;
    let (u, v) = (flow.u(), flow.v());
    let table = normalisation_table(level, zeta);
    let rows = rayon::iter::repeat_n((), level.height());
    let total = sum_rows_in(grad, rows, RunScratch::new, |scratch, y, gu, gv, ()| {
        row_by_runs(level, channels, data, table, (u, v), y, scratch, |x0, n, run, slopes| {
            for (k, (gu, gv)) in gu[x0..x0 + n].iter_mut().zip(&mut gv[x0..x0 + n]).enumerate() {
                *gu += s * run.vis[k] * slopes.du[k];
                *gv += s * run.vis[k] * slopes.dv[k];
            }
        })
    });
    total * scale
}

/// Σ_x o(x)·in(x)·Σ_c ρ(r_c) over row y, run by run: each run is sampled, its slopes computed,
/// and handed to `each(x0, n, samples, slopes)` for the caller's outputs; the values are added
/// in f64 pixel by pixel, in order.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_by_runs<const C: usize>(level: &Level, channels: &Channels<C>, data: Data, table: Option<&[f32]>, uv: (&[f32], &[f32]), y: usize, scratch: &mut RunScratch<C>, mut each: impl FnMut(usize, usize, &RunSamples<C>, &RunSlopes)) -> f64 {
    let w = level.width();
    let mut acc = 0.0f64;
    let (run, slopes) = (&mut scratch.0.0, &mut scratch.0.1);
    let mut x0 = 0;
    while x0 < w {
        let n = RUN.min(w - x0);
        run.fill_row(level, channels, table, data.zeta, uv, (x0, n, y));
        slopes.compute(data.penalty, run);
        each(x0, n, run, slopes);
        for k in 0..n {
            acc += (run.vis[k] * slopes.value[k]) as f64;
        }
        x0 += n;
    }
    acc
}

/// A task's buffers for [`row_by_runs`], made once per task of rows (on the heap: some 20 KB).
/// What a run leaves in them is overwritten before it is read, but for the lanes past a short
/// run's end, whose results are never read.
struct RunScratch<const C: usize>(Box<(RunSamples<C>, RunSlopes)>);

impl<const C: usize> RunScratch<C> {
    fn new() -> Self {
        RunScratch(Box::new((RunSamples::new(), RunSlopes::new())))
    }
}

/// One run's samples ([`samples_at`] of [`RUN`] pixels), channel-major, so that the penalty and
/// the gradient, which cost a square root and a division a channel, go over the pixels as whole
/// vectors: the sampling gathers pixel by pixel, the rest of the pixel's work does not need to.
struct RunSamples<const C: usize> {
    /// The pixels' weights (visibility, 0 where the target leaves the frame).
    vis: [f32; RUN],
    /// n(x).
    nrm: [f32; RUN],
    /// Per channel: the residual, ∂S/∂x and ∂S/∂y of each pixel.
    channels: [[[f32; RUN]; 3]; C],
    /// The targets x + V(x), which the kernels locate.
    xs: [f32; RUN],
    ys: [f32; RUN],
    /// The kernels' scratch.
    bilinear: BilinearRun<C, RUN>,
    cubic: CubicRun<C, RUN>,
}

impl<const C: usize> RunSamples<C> {
    fn new() -> Self {
        RunSamples { vis: [0.0; RUN], nrm: [0.0; RUN], channels: [[[0.0; RUN]; 3]; C], xs: [0.0; RUN], ys: [0.0; RUN], bilinear: Default::default(), cubic: Default::default() }
    }

    /// [`samples_at`] of the `n` pixels from (x0, y) on (the lanes past `n` keep what they held:
    /// they are computed with the rest and never read). Each kernel samples the run at once
    /// ([`BilinearRun`], [`CubicRun`]), with each pixel's numbers those of its single-point
    /// sampler.
    #[inline(always)]
    fn fill_row(&mut self, level: &Level, channels: &Channels<C>, table: Option<&[f32]>, zeta: f32, (u, v): (&[f32], &[f32]), (x0, n, y): (usize, usize, usize)) {
        let reference = channels.reference;
        let i0 = y * level.width() + x0;
        for k in 0..n {
            self.xs[k] = (x0 + k) as f32 + u[i0 + k];
            self.ys[k] = y as f32 + v[i0 + k];
        }
        let size = (level.width(), level.height());
        let (inside, samples) = match channels.warped {
            Warped::Bilinear(planes) => {
                self.bilinear.sample(planes, size, &self.xs, &self.ys, n);
                (&self.bilinear.inside, &self.bilinear.samples)
            }
            Warped::Bicubic(planes) => {
                self.cubic.sample(planes, size, &self.xs, &self.ys, n);
                (&self.cubic.inside, &self.cubic.samples)
            }
        };
        // Each quantity in a loop of its own over the run, with [`normalisation`]'s choice made
        // once for it: the loops then vectorise.
        let pixels = i0..i0 + n;
        let nrm = &mut self.nrm[..n];
        match table {
            Some(t) => nrm.copy_from_slice(&t[pixels.clone()]),
            None if zeta > 0.0 => {
                let (gx, gy) = (&level.first.gx.data[pixels.clone()], &level.first.gy.data[pixels.clone()]);
                for ((m, &gx), &gy) in nrm.iter_mut().zip(gx).zip(gy) {
                    *m = normalisation_of(gx, gy, zeta);
                }
            }
            None => nrm.fill(1.0),
        }
        for ((o, &inside), &visible) in self.vis[..n].iter_mut().zip(&inside[..n]).zip(&level.visible[pixels.clone()]) {
            *o = if inside { visible } else { 0.0 };
        }
        for ((out, sample), r) in self.channels.iter_mut().zip(samples).zip(reference) {
            for ((o, &s), (&m, &r)) in out[0][..n].iter_mut().zip(&sample[0][..n]).zip(self.nrm[..n].iter().zip(&r.data[pixels.clone()])) {
                *o = m * (s - r);
            }
            out[1][..n].copy_from_slice(&sample[1][..n]);
            out[2][..n].copy_from_slice(&sample[2][..n]);
        }
    }
}

/// [`value_and_slope`] of every pixel of a run, with the same operations in the same order, so
/// that each pixel's three numbers are the same to the bit.
struct RunSlopes {
    value: [f32; RUN],
    du: [f32; RUN],
    dv: [f32; RUN],
}

impl RunSlopes {
    fn new() -> Self {
        RunSlopes { value: [0.0; RUN], du: [0.0; RUN], dv: [0.0; RUN] }
    }

    #[inline(always)]
    fn compute<const C: usize>(&mut self, penalty: Charbonnier, run: &RunSamples<C>) {
        (self.value, self.du, self.dv) = ([0.0; RUN], [0.0; RUN], [0.0; RUN]);
        // The classic Charbonnier's loop has no call in it and vectorises; another exponent
        // takes a `powf` a channel either way.
        if penalty.q == 0.5 {
            self.add(run, |r| penalty.classic_value_derivative(r));
        } else {
            self.add(run, |r| penalty.value_derivative(r));
        }
    }

    #[inline(always)]
    fn add<const C: usize>(&mut self, run: &RunSamples<C>, rho: impl Fn(f32) -> (f32, f32)) {
        for [residual, sx, sy] in &run.channels {
            for k in 0..RUN {
                let (r, d) = rho(residual[k]);
                self.value[k] += r;
                self.du[k] += run.nrm[k] * d * sx[k];
                self.dv[k] += run.nrm[k] * d * sy[k];
            }
        }
    }
}

/// Adds each pixel's value of the term, w/|Ω_v|·o·in·Σ_c ρ(r_c), into `costs`.
pub(super) fn pixel_costs<const C: usize>(level: &Level, channels: &Channels<C>, data: Data, flow: &Flow, costs: &mut [f32]) {
    with_sampler!(channels, |sample| pixel_costs_with(level, channels.reference, sample, data, flow, costs))
}

fn pixel_costs_with<const C: usize>(level: &Level, reference: [&Plane; C], sample: impl Fn(&Stencil) -> [(f32, f32, f32); C] + Sync, data: Data, flow: &Flow, costs: &mut [f32]) {
    let Data { penalty, weight, zeta, .. } = data;
    let s = (weight as f64 / level.visible_count) as f32;
    let (u, v) = (flow.u(), flow.v());
    let table = normalisation_table(level, zeta);
    costs.par_chunks_mut(level.width()).enumerate().for_each(|(y, row)| {
        for (x, c) in row.iter_mut().enumerate() {
            let (vis, nrm, ch) = samples_at(level, reference, &sample, table, zeta, (u, v), x, y);
            *c += s * vis * value_and_slope(penalty, nrm, &ch).0;
        }
    });
}

/// Pixel (x, y): its weight (the visibility, 0 where x + V(x) leaves the frame), n(x), and per
/// channel the residual n(x)(S_c(x + V(x)) − R_c(x)) with ∇S_c there. Branch-free: a pixel that
/// does not contribute is sampled at the clamped target and weighted 0, which adds exactly 0.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn samples_at<const C: usize>(level: &Level, reference: [&Plane; C], sample: &impl Fn(&Stencil) -> [(f32, f32, f32); C], table: Option<&[f32]>, zeta: f32, (u, v): (&[f32], &[f32]), x: usize, y: usize) -> (f32, f32, [(f32, f32, f32); C]) {
    let (w, h) = (level.width(), level.height());
    let i = y * w + x;
    let (inside, st) = Stencil::locate_clamped(w, h, x as f32 + u[i], y as f32 + v[i]);
    let vis = if inside { level.visible[i] } else { 0.0 };
    let nrm = normalisation(level, table, zeta, i);
    let mut out = [(0.0f32, 0.0f32, 0.0f32); C];
    for (o, ((value, sx, sy), r)) in out.iter_mut().zip(sample(&st).into_iter().zip(reference)) {
        *o = (nrm * (value - r.data[i]), sx, sy);
    }
    (vis, nrm, out)
}

/// Σ_c ρ(r_c) and Σ_c n ρ'(r_c) ∇S_c over one pixel's channels (see [`samples_at`]).
#[inline(always)]
fn value_and_slope<const C: usize>(penalty: Charbonnier, nrm: f32, channels: &[(f32, f32, f32); C]) -> (f32, f32, f32) {
    let mut pixel_value = 0.0f32;
    let (mut du, mut dv) = (0.0f32, 0.0f32);
    for &(residual, sx, sy) in channels {
        let (r, d) = penalty.value_derivative(residual);
        pixel_value += r;
        du += nrm * d * sx;
        dv += nrm * d * sy;
    }
    (pixel_value, du, dv)
}

/// Adds one pixel's Gauss–Newton blocks s·vis·n²·w(r_c)∇S_c∇S_cᵀ, channel by channel, w the IRLS
/// weight floored at [`PRECOND_RESIDUAL`] (see [`curvature`]).
#[inline(always)]
fn add_blocks<const C: usize>(penalty: Charbonnier, s: f32, vis: f32, nrm: f32, channels: &[(f32, f32, f32); C], (duu, duv, dvv): (&mut f32, &mut f32, &mut f32)) {
    for &(residual, sx, sy) in channels {
        let k = s * vis * nrm * nrm * penalty.irls_weight_at_least(residual, PRECOND_RESIDUAL);
        *duu += k * sx * sx;
        *duv += k * sx * sy;
        *dvv += k * sy * sy;
    }
}

/// The constancy term linearised at the flow V₀ of its warping stage (`Term::restage`), as the
/// warping schemes of Brox et al. (2004) and DeepFlow do within a warp:
///   S_c(x + V) ≈ S_c(x + V₀) + ∇S_c(x + V₀)·(V − V₀),
/// so r_c(V) = n(x)·(S_c(x + V₀) − R_c(x)) + n(x)∇S_c(x + V₀)·(V − V₀), and
///   E = w/|Ω_v| Σ_x m(x) Σ_c ρ(r_c(V)),  ∂E/∂V(x) = w/|Ω_v| m(x) Σ_c ρ'(r_c) n∇S_c(x + V₀),
/// with m the visibility times the in-frame mask at V₀. At V = V₀ the value and the gradient are
/// the exact term's; an evaluation reads 1 + 3C floats a pixel instead of interpolating the second
/// frame (the bicubic gradient channels: 16 taps of two channels), which is most of a solve's
/// time. Within one level of a fine pyramid the flow moves by a fraction of a pixel, where the
/// linear model holds.
pub(super) struct Linear {
    /// Per pixel [m, b_1, g_x1, g_y1, …, b_C, g_xC, g_yC], b_c = n(S_c(x + V₀) − R_c), g = n∇S_c.
    coef: Vec<f32>,
    /// V₀.
    at: Flow,
}

impl Linear {
    /// Floats per pixel for C channels.
    const fn stride(c: usize) -> usize {
        1 + 3 * c
    }
}

/// Linearises the term over `channels` at `flow` (see [`Linear`]).
pub(super) fn linearize<const C: usize>(level: &Level, channels: &Channels<C>, data: Data, flow: &Flow) -> Linear {
    with_sampler!(channels, |sample| linearize_with(level, channels.reference, sample, data, flow))
}

fn linearize_with<const C: usize>(level: &Level, reference: [&Plane; C], sample: impl Fn(&Stencil) -> [(f32, f32, f32); C] + Sync, data: Data, flow: &Flow) -> Linear {
    let (w, h) = (level.width(), level.height());
    let stride = Linear::stride(C);
    let (u, v) = (flow.u(), flow.v());
    let table = normalisation_table(level, data.zeta);
    let mut coef = vec![0.0f32; stride * w * h];
    coef.par_chunks_mut(stride * w).enumerate().for_each(|(y, row)| {
        for (x, c) in row.chunks_exact_mut(stride).enumerate() {
            let i = y * w + x;
            let (inside, st) = Stencil::locate_clamped(w, h, x as f32 + u[i], y as f32 + v[i]);
            let nrm = normalisation(level, table, data.zeta, i);
            c[0] = if inside { level.visible[i] } else { 0.0 };
            for (k, ((value, sx, sy), r)) in sample(&st).into_iter().zip(reference).enumerate() {
                c[1 + 3 * k] = nrm * (value - r.data[i]);
                c[2 + 3 * k] = nrm * sx;
                c[3 + 3 * k] = nrm * sy;
            }
        }
    });
    Linear { coef, at: flow.clone() }
}

/// Evaluates the linearised term (see [`Linear`]); branch-free runs as in [`eval`].
pub(super) fn eval_linear<const C: usize>(level: &Level, lin: &Linear, data: Data, flow: &Flow, grad: &mut Flow) -> f64 {
    let Data { penalty, weight, .. } = data;
    let w = level.width();
    let stride = Linear::stride(C);
    let scale = weight as f64 / level.visible_count;
    let s = scale as f32;
    let (u, v) = (flow.u(), flow.v());
    let (u0, v0) = (lin.at.u(), lin.at.v());
    let total = sum_rows(grad, |y, gu, gv| {
        let row = y * w;
        let coef = &lin.coef[row * stride..(row + w) * stride];
        row_in_runs(w, |x| {
            let i = row + x;
            let c = &coef[x * stride..(x + 1) * stride];
            let (du, dv) = (u[i] - u0[i], v[i] - v0[i]);
            let mut pixel_value = 0.0f32;
            let (mut gsu, mut gsv) = (0.0f32, 0.0f32);
            for ch in 0..C {
                let (b, sx, sy) = (c[1 + 3 * ch], c[2 + 3 * ch], c[3 + 3 * ch]);
                let (r, d) = penalty.value_derivative(b + sx * du + sy * dv);
                pixel_value += r;
                gsu += d * sx;
                gsv += d * sy;
            }
            let m = c[0];
            gu[x] += s * m * gsu;
            gv[x] += s * m * gsv;
            m * pixel_value
        })
    });
    total * scale
}

/// Residual (intensity units) below which the preconditioner's IRLS weight stops growing.
const PRECOND_RESIDUAL: f32 = 0.02;

/// Gauss–Newton blocks of the pointwise term: w/|Ω_v| o·in Σ_c n² ρ'(n r_c)/(n r_c) ∇S_c ∇S_cᵀ
/// (the IRLS weight floored, see `PRECOND_RESIDUAL`), added into `c.diag` (uu, vv) and `c.cross` (uv).
pub(super) fn curvature<const C: usize>(level: &Level, channels: &Channels<C>, data: Data, flow: &Flow, c: &mut Curvature) {
    with_sampler!(channels, |sample| curvature_with(level, channels.reference, sample, data, flow, c))
}

fn curvature_with<const C: usize>(level: &Level, reference: [&Plane; C], sample: impl Fn(&Stencil) -> [(f32, f32, f32); C] + Sync, data: Data, flow: &Flow, c: &mut Curvature) {
    let Data { penalty, weight, zeta, .. } = data;
    let w = level.width();
    let s = (weight as f64 / level.visible_count) as f32;
    let (u, v) = (flow.u(), flow.v());
    let table = normalisation_table(level, zeta);
    let (duu, dvv) = c.diag.planes_mut();
    // Branch-free, as in `eval` (2.5× faster than skipping the pixels that do not contribute).
    duu.par_chunks_mut(w).zip(dvv.par_chunks_mut(w)).zip(c.cross.par_chunks_mut(w)).enumerate().for_each(|(y, ((duu, dvv), duv))| {
        for x in 0..w {
            let (vis, nrm, ch) = samples_at(level, reference, &sample, table, zeta, (u, v), x, y);
            add_blocks(penalty, s, vis, nrm, &ch, (&mut duu[x], &mut duv[x], &mut dvv[x]));
        }
    });
}

/// [`eval`] and [`curvature`] at one flow in one pass: each pixel's samples serve both, with the
/// same operations in the same order as the two functions, so the value, the gradient and the
/// blocks are theirs to the bit. The solver's first evaluation of each solve is at the flow whose
/// blocks build its preconditioner; the bicubic samples are most of the cost of either.
pub(super) fn eval_with_curvature<const C: usize>(level: &Level, channels: &Channels<C>, data: Data, flow: &Flow, grad: &mut Flow, c: &mut Curvature) -> f64 {
    let Data { penalty, weight, zeta, .. } = data;
    let w = level.width();
    let scale = weight as f64 / level.visible_count;
    let s = scale as f32;
    let (u, v) = (flow.u(), flow.v());
    let table = normalisation_table(level, zeta);
    let (duu, dvv) = c.diag.planes_mut();
    let blocks = duu.par_chunks_mut(w).zip(dvv.par_chunks_mut(w)).zip(c.cross.par_chunks_mut(w));
    let total = sum_rows_in(grad, blocks, RunScratch::new, |scratch, y, gu, gv, ((duu, dvv), duv)| {
        row_by_runs(level, channels, data, table, (u, v), y, scratch, |x0, n, run, slopes| {
            for k in 0..n {
                let (x, vis) = (x0 + k, run.vis[k]);
                let ch: [(f32, f32, f32); C] = std::array::from_fn(|c| (run.channels[c][0][k], run.channels[c][1][k], run.channels[c][2][k]));
                add_blocks(penalty, s, vis, run.nrm[k], &ch, (&mut duu[x], &mut duv[x], &mut dvv[x]));
                gu[x] += s * vis * slopes.du[k];
                gv[x] += s * vis * slopes.dv[k];
            }
        })
    });
    total * scale
}

#[cfg(test)]
mod tests {
    use crate::energy::check;
    use crate::energy::gradient::GradientConstancy;
    use crate::energy::intensity::Intensity;
    use crate::energy::penalty::Charbonnier;
    use crate::warp::Kernel;

    /// The solve's first evaluation computes value, gradient and Hessian model in one pass
    /// (`Term::eval_with_curvature`); it must be the separate calls' to the bit, for both terms,
    /// both kernels, and with and without ζ.
    #[test]
    fn one_pass_evaluation_and_model_are_the_separate_ones() {
        let penalty = Charbonnier::new(0.01, 0.45);
        for kernel in [Kernel::Bilinear, Kernel::Bicubic] {
            for zeta in [0.0, 0.05] {
                assert!(check::one_pass_matches_two(&Intensity::normalised(1.0, penalty, zeta, kernel), 17), "intensity, {kernel:?}, ζ = {zeta}");
                assert!(check::one_pass_matches_two(&GradientConstancy::normalised(1.0, penalty, zeta, kernel), 16), "gradient, {kernel:?}, ζ = {zeta}");
            }
        }
    }

    /// The evaluation, and the one pass that adds the Hessian model, go over runs of pixels, the
    /// penalty (and the bicubic kernel's weights and row sums) across the run's pixels; each
    /// pixel's numbers must be those of the pixel-by-pixel formulas ([`super::samples_at`],
    /// [`super::value_and_slope`], [`super::curvature`]) to the bit. On rows of three runs
    /// (the last one short), with occluded pixels, targets outside the frame and a non-finite one,
    /// for both kernels, ζ on and off, and both penalties (q = ½ has its own loop).
    #[test]
    fn evaluation_in_runs_is_the_pixel_by_pixel_one() {
        use super::{samples_at, value_and_slope, Channels, Compared, Data, Warped, RUN};
        use crate::energy::{Curvature, Level};
        use crate::flow::Flow;
        use crate::warp::Stencil;
        let mut rng = data_synth::rng::Rng::new(31);
        let (w, h) = (2 * RUN + 21, 5);
        let (a, b) = (check::random_frame(&mut rng, w, h), check::random_frame(&mut rng, w, h));
        let mut level = Level::new(&a, &b);
        level.set_visible((0..w * h).map(|i| if i % 5 == 0 { 0.0 } else { 1.0 }).collect());
        let mut flow = check::random_flow(&mut rng, w, h, 12.0);
        flow.data[3 * w + 70] = f32::NAN;
        // What the evaluation was before it went by runs: pixel by pixel, the values summed in f64.
        fn pixelwise<const C: usize>(level: &Level, channels: &Channels<C>, data: Data, flow: &Flow) -> (f64, Vec<u32>) {
            with_sampler!(channels, |sample| pixelwise_with(level, channels, &sample, data, flow))
        }
        fn pixelwise_with<const C: usize>(level: &Level, channels: &Channels<C>, sample: &impl Fn(&Stencil) -> [(f32, f32, f32); C], data: Data, flow: &Flow) -> (f64, Vec<u32>) {
            let (w, h) = (level.width(), level.height());
            let s = (data.weight as f64 / level.visible_count) as f32;
            let table = super::normalisation_table(level, data.zeta);
            let mut grad = Flow::zeros(w, h);
            let mut total = 0.0f64;
            for y in 0..h {
                for x in 0..w {
                    let (vis, nrm, ch) = samples_at(level, channels.reference, sample, table, data.zeta, (flow.u(), flow.v()), x, y);
                    let (value, du, dv) = value_and_slope(data.penalty, nrm, &ch);
                    grad.data[y * w + x] += s * vis * du;
                    grad.data[w * h + y * w + x] += s * vis * dv;
                    total += (vis * value) as f64;
                }
            }
            (total * (data.weight as f64 / level.visible_count), grad.data.iter().map(|g| g.to_bits()).collect())
        }
        fn compare<'a, const C: usize>(level: &Level<'a>, flow: &Flow, data: Data)
        where
            Channels<'a, C>: Compared<'a>,
        {
            let channels = Channels::<C>::of(level, data.kernel);
            let mut grad = Flow::zeros(flow.width, flow.height);
            let value = super::eval(level, &channels, data, flow, &mut grad);
            let (expected, expected_grad) = pixelwise(level, &channels, data, flow);
            assert_eq!(value.to_bits(), expected.to_bits(), "C = {C}, {data:?}: {value} against {expected}");
            assert!(grad.data.iter().map(|g| g.to_bits()).eq(expected_grad.iter().copied()), "C = {C}, {data:?}: the gradients differ");
            // The one-pass evaluation with the Hessian model goes by runs too; its model must be
            // the pixel-by-pixel `curvature`'s.
            let (mut c1, mut c2) = (Curvature::zeros(flow.width, flow.height), Curvature::zeros(flow.width, flow.height));
            super::curvature(level, &channels, data, flow, &mut c1);
            let mut grad = Flow::zeros(flow.width, flow.height);
            let value = super::eval_with_curvature(level, &channels, data, flow, &mut grad, &mut c2);
            assert_eq!(value.to_bits(), expected.to_bits(), "C = {C}, {data:?}, with the model");
            assert!(grad.data.iter().map(|g| g.to_bits()).eq(expected_grad), "C = {C}, {data:?}: the gradients with the model differ");
            let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert!(bits(&c1.diag.data) == bits(&c2.diag.data) && bits(&c1.cross) == bits(&c2.cross), "C = {C}, {data:?}: the models differ");
        }
        for kernel in [Kernel::Bilinear, Kernel::Bicubic] {
            for zeta in [0.0, 0.01] {
                for penalty in [Charbonnier::new(0.001, 0.5), Charbonnier::new(0.01, 0.45)] {
                    let data = Data { penalty, weight: 0.7, zeta, kernel };
                    compare::<1>(&level, &flow, data);
                    compare::<2>(&level, &flow, data);
                }
            }
        }
    }

    /// Each pixel's cost sums to the term's value (f32 costs against the f64 sum: a relative
    /// 1e-5), for both terms and kernels, with occluded pixels and targets outside the frame.
    #[test]
    fn pixel_costs_sum_to_the_value() {
        use crate::energy::Term;
        let penalty = Charbonnier::new(0.01, 0.5);
        for kernel in [Kernel::Bilinear, Kernel::Bicubic] {
            let terms: [Box<dyn Term>; 2] = [Box::new(Intensity::normalised(0.5, penalty, 0.01, kernel)), Box::new(GradientConstancy::normalised(1.0, penalty, 0.01, kernel))];
            for t in &terms {
                let (sum, value, occluded_free) = check::pixel_costs_check(t.as_ref(), 12);
                assert!((sum - value).abs() <= 1e-5 * value.abs(), "{} {kernel:?}: {sum} against {value}", t.name());
                assert!(occluded_free, "an occluded pixel has a cost");
            }
        }
    }
}
