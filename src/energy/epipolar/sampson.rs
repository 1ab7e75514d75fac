//! Sampson distance to a fundamental matrix (paper Eq. 2), robustly penalised:
//!   rᵢ = x'ᵢᵀFxᵢ / √((Fxᵢ)₁² + (Fxᵢ)₂² + (Fᵀx'ᵢ)₁² + (Fᵀx'ᵢ)₂²)      (pixels, signed),
//!   E_F = μ/Σw Σᵢ wᵢ ρ(rᵢ),   ρ(r) = √(r² + ε²)  (Charbonnier), or c·ln(1 + ρ/c) with a cut-off c
//!   ([`Sampson::with_cut`], mode `auto`'s default),
//! with F either refitted to the flow at every stage (mode `f`, [`super::eight_point`]), given
//! (mode `gtf`), or one per motion with each pixel's from its label (mode `motions`,
//! [`super::motions`]). The refit weighs each pixel by its texture as well
//! (`Correspondences::with_texture`): in flat regions the flow is the smoothness term's
//! interpolation, not a measurement. F is in the level's pixel coordinates; x' = x + V(x).

use super::eight_point;
pub use super::distance::{distance_and_denominator, residual};
use super::gram::Correspondences;
use super::motions::Motions;
use super::calib;
use std::sync::Arc;
use crate::energy::{sum_rows, Frame, Level, Term};
use crate::flow::Flow;
use nalgebra::Matrix3;
use wide::f64x4;
use super::distance::DEN_EPS;

/// Largest |flow| component below which mode `f` does not fit F (the fit would be arbitrary).
const MIN_FLOW_PX: f32 = 0.5;

/// F fitted to `flow` as mode `f` fits it (robust 8-point on `corr`'s pixels, each also weighted
/// by its texture), with the texture-weighted correspondences it was fitted to; None when no
/// pixel moves more than [`MIN_FLOW_PX`] (a still flow fits every skew-symmetric F) or nothing
/// can be fitted. The term and the rigidity test of mode `auto` share it.
pub(crate) fn fit_textured(flow: &Flow, first: &Frame, corr: &Correspondences) -> Option<(Matrix3<f64>, Correspondences)> {
    if !flow.data.iter().any(|x| x.abs() > MIN_FLOW_PX) {
        return None;
    }
    let textured = corr.with_texture(first);
    eight_point::fit(flow, &textured).map(|f| (f, textured))
}

/// The Sampson term.
pub struct Sampson {
    weight: f64,
    eps: f64,
    /// Cut-off c (level px) of the log penalty; 0: the Charbonnier alone.
    cut: f64,
    /// Refit F at every stage (mode `f`) or keep the given one.
    refit: bool,
    /// The F's in use (level px); none: the term is inactive.
    fs: Vec<Matrix3<f64>>,
    /// Mode `motions`: the motions, whether this is the backward flow's term, and the level's
    /// scale.
    motions: Option<(Arc<Motions>, bool, f64)>,
    /// Mode `motions`: the index into `fs` of each level pixel (255: no constraint), set per stage.
    which: Vec<u8>,
    corr: Option<Correspondences>,
}

/// No F for this pixel (mode `motions`: a label without a motion).
const NO_MOTION: u8 = u8::MAX;

impl Sampson {
    fn new(weight: f64, eps: f64, refit: bool, fs: Vec<Matrix3<f64>>, motions: Option<(Arc<Motions>, bool, f64)>) -> Self {
        Sampson { weight, eps, cut: 0.0, refit, fs, motions, which: Vec::new(), corr: None }
    }

    /// Mode `f`: F refitted to the flow at every stage.
    pub fn fitted(weight: f64, eps: f64) -> Self {
        Sampson::new(weight, eps, true, Vec::new(), None)
    }

    /// Mode `gtf`: a given F (level pixel coordinates).
    pub fn given(weight: f64, eps: f64, f: Matrix3<f64>) -> Self {
        Sampson::new(weight, eps, false, vec![f], None)
    }

    /// Mode `motions` at a level of `scale`: each pixel held to its own motion's F. The forward
    /// flow's pixel p takes the label at p; the backward flow's (frame 2 onto frame 1) takes the
    /// label where its flow lands in frame 1, p + b(p), looked up at every stage, with Fᵀ
    /// (x₁ᵀFᵀx₂ = 0).
    pub fn motions(weight: f64, eps: f64, motions: Arc<Motions>, scale: f64, backward: bool) -> Self {
        let fs = motions.fundamentals.iter().map(|f| calib::to_level(&if backward { f.transpose() } else { *f }, scale)).collect();
        Sampson::new(weight, eps, false, fs, Some((motions, backward, scale)))
    }

    /// The same term with the log penalty of cut-off `cut` (level px; 0 keeps the Charbonnier):
    /// ρ(r) = c ln(1 + s/c), s = √(r² + ε²), ρ'(r) = (r/s) · c/(c + s). It is the Charbonnier
    /// s where s ≪ c, and its pull falls as c/s beyond c: a pixel far off the epipolar lines (a
    /// small moving object the rigidity test did not see) is let go rather than dragged onto them.
    /// With `auto`'s c = 0.25 px below ε = 0.5 px, every pixel is on the second branch: the pull
    /// near the lines is c/(c + ε) = ⅓ of the Charbonnier's, and it fades from there (measured
    /// against the Charbonnier at a third of the weight in the README).
    pub fn with_cut(mut self, cut: f64) -> Self {
        self.cut = cut.max(0.0);
        self
    }

    /// The F in use (the first motion's in mode `motions`).
    pub fn f(&self) -> Option<&Matrix3<f64>> {
        self.fs.first()
    }
}

impl Term for Sampson {
    fn name(&self) -> &'static str {
        "sampson"
    }

    fn restage(&mut self, level: &Level, flow: &Flow) {
        let corr = Correspondences::new(flow, &level.visible);
        if self.refit {
            self.fs = fit_textured(flow, level.first, &corr).map(|(f, _)| f).into_iter().collect();
        }
        if let Some((m, backward, s)) = &self.motions {
            // p_full = (p + ½)/scale − ½ of the pixel (forward) or of where its flow lands in
            // frame 1 (backward), held for the stage so that the energy stays smooth in the flow.
            let (w, s) = (flow.width, *s);
            let k = self.fs.len();
            self.which = (0..flow.pixels())
                .map(|i| {
                    let (mut x, mut y) = ((i % w) as f64, (i / w) as f64);
                    if *backward {
                        (x, y) = (x + flow.u()[i] as f64, y + flow.v()[i] as f64);
                    }
                    let l = m.label_at((x + 0.5) / s - 0.5, (y + 0.5) / s - 0.5);
                    if (l as usize) < k { l } else { NO_MOTION }
                })
                .collect();
        }
        self.corr = Some(corr);
    }

    fn eval(&self, _level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        let Some(corr) = &self.corr else {
            // Not staged yet: the term is inactive.
            return 0.0;
        };
        if self.fs.is_empty() {
            // Nothing to fit to.
            return 0.0;
        }
        if corr.w_sum <= 0.0 {
            return 0.0;
        }
        let width = flow.width;
        let k = self.weight / corr.w_sum;
        let eps2 = self.eps * self.eps;
        let cut = self.cut;
        // c ln(1 + s/c) = c (ln(c + s) − ln c): ln is about twice as fast as ln_1p (15 → 8 ns),
        // and this term's share of `auto`'s time was mostly ln_1p. The two differ by rounding of
        // order 1e-16 c, and s ≥ ε keeps s/c ≥ 0.5 at `auto`'s settings (ε 0.5, c ≤ 1 px), far
        // from the s/c → 0 where ln_1p is needed.
        let ln_cut = if cut > 0.0 { cut.ln() } else { 0.0 };
        let (u, v) = (flow.u(), flow.v());
        let penalty = Penalty { eps2, cut, ln_cut };
        let lanes = self.which.is_empty().then(|| Lanes::new(&self.fs[0]));
        let total = sum_rows(grad, |y, gu, gv| {
            let row = Row { y, u: &u[y * width..(y + 1) * width], v: &v[y * width..(y + 1) * width], w: &corr.w[y * width..(y + 1) * width], k, penalty };
            match &lanes {
                // One F for every pixel: four pixels at a time.
                Some(lanes) => lanes.row(&row, gu, gv),
                None => row.scalar(|x| match self.which[y * width + x] {
                    NO_MOTION => None,
                    j => Some(&self.fs[j as usize]),
                }, gu, gv),
            }
        });
        k * total
    }
}

/// One row of the term's sum: the flow's and the weights' row `y`, the factor k = μ/Σw and the
/// penalty.
struct Row<'a> {
    y: usize,
    u: &'a [f32],
    v: &'a [f32],
    w: &'a [f32],
    k: f64,
    penalty: Penalty,
}

impl Row<'_> {
    /// Σ wᵢρ(rᵢ) over the row, with k·wᵢ·ρ'(rᵢ)·∂rᵢ added to the gradient's row, pixel by
    /// pixel, each under its own F (`f_at(x)`; None: no constraint). Pixels of zero weight are
    /// skipped.
    fn scalar<'f>(&self, f_at: impl Fn(usize) -> Option<&'f Matrix3<f64>>, gu: &mut [f32], gv: &mut [f32]) -> f64 {
        let mut acc = 0.0;
        let yf = self.y as f64;
        for x in 0..self.u.len() {
            let wi = self.w[x] as f64;
            if wi == 0.0 {
                continue;
            }
            let Some(f) = f_at(x) else { continue };
            let xf = x as f64;
            let (r, dx, dy) = residual(f, xf, yf, xf + self.u[x] as f64, yf + self.v[x] as f64);
            let (rho, drho) = self.penalty.scalar(r);
            acc += wi * rho;
            let dr = self.k * wi * drho;
            gu[x] += (dr * dx) as f32;
            gv[x] += (dr * dy) as f32;
        }
        acc
    }
}

/// ρ and ρ' of the term's penalty (see [`Sampson::with_cut`]).
#[derive(Clone, Copy)]
struct Penalty {
    eps2: f64,
    cut: f64,
    ln_cut: f64,
}

impl Penalty {
    #[inline]
    fn scalar(self, r: f64) -> (f64, f64) {
        let s = (r * r + self.eps2).sqrt();
        if self.cut > 0.0 {
            (self.cut * ((self.cut + s).ln() - self.ln_cut), (r / s) * self.cut / (self.cut + s))
        } else {
            (s, r / s)
        }
    }

    /// [`Penalty::scalar`] of four residuals, with the same operations in the same order: ρ' is
    /// the scalar's to the bit, ρ its value to rounding, since `wide`'s logarithm is not libm's.
    #[inline(always)]
    fn lanes(self, r: f64x4) -> (f64x4, f64x4) {
        let s = (r * r + f64x4::splat(self.eps2)).sqrt();
        if self.cut > 0.0 {
            let c = f64x4::splat(self.cut);
            (c * ((c + s).ln() - f64x4::splat(self.ln_cut)), (r / s) * c / (c + s))
        } else {
            (s, r / s)
        }
    }
}

/// The Sampson distance of four pixels at a time under one F, with the same operations in the
/// same order as [`residual`] (so the same bits): the term's hot loop on rigid scenes, where
/// the scalar loop took about as long as the photometric terms together (KITTI 2012).
struct Lanes {
    f: [[f64x4; 3]; 3],
}

impl Lanes {
    fn new(f: &Matrix3<f64>) -> Self {
        Lanes { f: std::array::from_fn(|i| std::array::from_fn(|j| f64x4::splat(f[(i, j)]))) }
    }

    /// r and (∂r/∂x', ∂r/∂y') of four correspondences (x, y) ↦ (xp, yp).
    #[inline(always)]
    fn residual(&self, x: f64x4, y: f64x4, xp: f64x4, yp: f64x4) -> (f64x4, f64x4, f64x4) {
        let f = &self.f;
        let fp = [0, 1, 2].map(|i| f[i][0] * x + f[i][1] * y + f[i][2]);
        let ftq = [0, 1, 2].map(|j| f[0][j] * xp + f[1][j] * yp + f[2][j]);
        let a = xp * fp[0] + yp * fp[1] + fp[2];
        let b = fp[0] * fp[0] + fp[1] * fp[1] + ftq[0] * ftq[0] + ftq[1] * ftq[1] + f64x4::splat(DEN_EPS);
        let inv_sb = f64x4::ONE / b.sqrt();
        let r = a * inv_sb;
        let d = |j: usize| (fp[j] - r * inv_sb * (ftq[0] * f[j][0] + ftq[1] * f[j][1])) * inv_sb;
        (r, d(0), d(1))
    }

    /// [`Row::scalar`] under this F, four pixels at a time: the same gradient to the bit, and
    /// the same sum to rounding (added in the scalar loop's order).
    fn row(&self, row: &Row, gu: &mut [f32], gv: &mut [f32]) -> f64 {
        let mut acc = 0.0;
        let yv = f64x4::splat(row.y as f64);
        let len = row.u.len();
        for x0 in (0..len).step_by(4) {
            let n = (len - x0).min(4);
            if row.w[x0..x0 + n].iter().all(|&wi| wi == 0.0) {
                continue;
            }
            // A short last block repeats its last pixel, whose extra lanes are not read.
            let lane = |s: &[f32]| match s.get(x0..x0 + 4) {
                Some(&[a, b, c, d]) => f64x4::from([a as f64, b as f64, c as f64, d as f64]),
                _ => f64x4::from(std::array::from_fn::<f64, 4, _>(|l| s[x0 + l.min(n - 1)] as f64)),
            };
            let xv = f64x4::from(std::array::from_fn::<f64, 4, _>(|l| (x0 + l.min(n - 1)) as f64));
            let wv = lane(row.w);
            let (r, dx, dy) = self.residual(xv, yv, xv + lane(row.u), yv + lane(row.v));
            let (rho, drho) = row.penalty.lanes(r);
            let dr = f64x4::splat(row.k) * wv * drho;
            let (wrho, gx, gy) = ((wv * rho).to_array(), (dr * dx).to_array(), (dr * dy).to_array());
            let wa = wv.to_array();
            if n == 4 && wa.iter().all(|&wi| wi != 0.0) {
                // The common block, without a test per pixel.
                for l in 0..4 {
                    acc += wrho[l];
                    gu[x0 + l] += gx[l] as f32;
                    gv[x0 + l] += gy[l] as f32;
                }
                continue;
            }
            for l in 0..n {
                if wa[l] == 0.0 {
                    continue;
                }
                acc += wrho[l];
                gu[x0 + l] += gx[l] as f32;
                gv[x0 + l] += gy[l] as f32;
            }
        }
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;

    /// The four-lane row under one F is the scalar row's: the same gradient bits, and the same
    /// sum to 1e-14 relative (only the logarithm differs, `wide`'s against libm's), for rows of
    /// every length mod 4, with zero weights among them, both penalties.
    #[test]
    fn lanes_are_the_scalar_row() {
        let mut rng = data_synth::rng::Rng::new(21);
        let f = Matrix3::from_fn(|_, _| rng.uniform_in(-1.0, 1.0)) * 0.01;
        let lanes = Lanes::new(&f);
        for len in [1, 2, 3, 4, 5, 7, 8, 13, 64] {
            for cut in [0.0, 0.25] {
                let mut field = |s: f64| (0..len).map(|_| (rng.normal() * s) as f32).collect::<Vec<f32>>();
                let (u, v) = (field(6.0), field(6.0));
                let w: Vec<f32> = (0..len).map(|x| if x % 3 == 1 { 0.0 } else { (x as f32 * 0.37).sin().abs() + 0.1 }).collect();
                let row = Row { y: 17, u: &u, v: &v, w: &w, k: 0.3, penalty: Penalty { eps2: 0.25, cut, ln_cut: if cut > 0.0 { f64::ln(cut) } else { 0.0 } } };
                let (mut gu, mut gv) = (field(1.0), field(1.0));
                let (mut hu, mut hv) = (gu.clone(), gv.clone());
                let a = row.scalar(|_| Some(&f), &mut gu, &mut gv);
                let b = lanes.row(&row, &mut hu, &mut hv);
                assert!((a - b).abs() <= 1e-14 * a.abs(), "len {len} cut {cut}: {a} against {b}");
                assert_eq!(gu.iter().map(|g| g.to_bits()).collect::<Vec<_>>(), hu.iter().map(|g| g.to_bits()).collect::<Vec<_>>(), "len {len} cut {cut}");
                assert_eq!(gv.iter().map(|g| g.to_bits()).collect::<Vec<_>>(), hv.iter().map(|g| g.to_bits()).collect::<Vec<_>>(), "len {len} cut {cut}");
                if cut == 0.0 {
                    assert_eq!(a.to_bits(), b.to_bits(), "len {len}: without the logarithm the sums are the same bits");
                }
            }
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let f = Matrix3::new(0.0, -0.02, 0.3, 0.021, 0.001, -0.5, -0.25, 0.45, 0.02);
        for (name, make) in [
            ("gtF", Box::new(move |_: &Level| Box::new(Sampson::given(1.0, 0.5, f)) as Box<dyn Term>) as Box<dyn Fn(&Level) -> Box<dyn Term>>),
            ("F (refitted)", Box::new(|_: &Level| Box::new(Sampson::fitted(1.0, 0.5)) as Box<dyn Term>)),
            ("gtF, log penalty", Box::new(move |_: &Level| Box::new(Sampson::given(1.0, 0.5, f).with_cut(0.7)) as Box<dyn Term>)),
            ("F (refitted), log penalty", Box::new(|_: &Level| Box::new(Sampson::fitted(1.0, 0.5).with_cut(0.7)) as Box<dyn Term>)),
        ] {
            let err = check::term_gradient_error(&*make, 33);
            println!("sampson {name}: relative gradient error {err:.2e}");
            assert!(err < 1e-3, "relative error {err}");
        }
    }

    /// Three motions at a level of half resolution (labels at full resolution, some without a
    /// motion), forward and backward, Charbonnier and log penalty.
    #[test]
    fn motions_gradient_matches_finite_differences() {
        let mut rng = data_synth::rng::Rng::new(8);
        let fs: Vec<Matrix3<f64>> = (0..3).map(|_| Matrix3::from_fn(|_, _| rng.uniform_in(-1.0, 1.0)) * 0.1).collect();
        // The check's level is 14×11: full resolution 28×22 at scale 0.5.
        let labels: Vec<u8> = (0..28 * 22).map(|_| [0u8, 1, 2, 2, 255][(rng.uniform() * 5.0) as usize % 5]).collect();
        let m = Arc::new(Motions::new(28, 22, labels, fs).unwrap());
        for backward in [false, true] {
            for cut in [0.0, 0.7] {
                let mm = m.clone();
                let make = move |_: &Level| Box::new(Sampson::motions(1.0, 0.5, mm.clone(), 0.5, backward).with_cut(cut)) as Box<dyn Term>;
                let err = check::term_gradient_error(&make, 34);
                println!("sampson, motions (backward {backward}, cut-off {cut}): relative gradient error {err:.2e}");
                assert!(err < 1e-3, "relative error {err}");
            }
        }
    }

    /// Each pixel is measured against its own motion's F: a flow that obeys each label's F
    /// (rectified horizontal lines for motion 0, vertical ones for motion 1) costs only the
    /// Charbonnier floor ε; the same flow under the swapped labels costs more, and a pixel
    /// labelled with no motion costs nothing.
    #[test]
    fn motions_hold_each_pixel_to_its_own_f() {
        let (w, h) = (12, 10);
        let mut rng = data_synth::rng::Rng::new(9);
        let f1 = check::random_frame(&mut rng, w, h);
        let f2 = check::random_frame(&mut rng, w, h);
        let level = Level::new(&f1, &f2);
        let horizontal = Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0); // y' = y
        let vertical = Matrix3::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0); // x' = x
        let labels: Vec<u8> = (0..w * h).map(|i| ((i % w) >= w / 2) as u8).collect();
        // Motion 0 (left half) moves along x, motion 1 (right half) along y.
        let mut flow = Flow::zeros(w, h);
        for i in 0..w * h {
            if labels[i] == 0 { flow.data[i] = 1.5 } else { flow.data[w * h + i] = -1.25 }
        }
        let energy = |labels: Vec<u8>| {
            let m = Arc::new(Motions::new(w, h, labels, vec![horizontal, vertical]).unwrap());
            let mut t = Sampson::motions(1.0, 0.5, m, 1.0, false);
            t.restage(&level, &flow);
            t.eval(&level, &flow, &mut Flow::zeros(w, h))
        };
        let right = energy(labels.clone());
        assert!((right - 0.5).abs() < 1e-9, "{right}");
        let swapped = energy(labels.iter().map(|&l| 1 - l).collect());
        assert!(swapped > right + 0.3, "{swapped} against {right}");
        // Pixels without a motion drop out (the weights' sum still counts them).
        let none = energy(vec![255; w * h]);
        assert_eq!(none, 0.0);
    }

    #[test]
    fn residual_is_zero_on_the_epipolar_line_and_a_distance_off_it() {
        // Rectified stereo: F = [[0,0,0],[0,0,-1],[0,1,0]], x'ᵀFx = y − y'.
        let f = Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
        assert!(residual(&f, 10.0, 5.0, 3.0, 5.0).0.abs() < 1e-12);
        // Off by 2 px vertically: Sampson distance is |Δy|/√2 (the error split over both images).
        let (r, _, dy) = residual(&f, 10.0, 5.0, 3.0, 7.0);
        assert!((r.abs() - 2.0 / 2f64.sqrt()).abs() < 1e-12, "{r}");
        assert!(dy.abs() > 0.0);
        // F = 0 (degenerate): finite.
        let (r, a, b) = residual(&Matrix3::zeros(), 1.0, 2.0, 3.0, 4.0);
        assert!(r.is_finite() && a.is_finite() && b.is_finite());
    }
}
