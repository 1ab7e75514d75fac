//! Finite-difference check of a term's analytic gradient, shared by every term's tests.
//!
//! Central differences D(h) = (E(V + h e_j) − E(V − h e_j)) / 2h, Richardson-extrapolated
//! (4·D(h/2) − D(h))/3 with h = 1e-3 px, every sum in f64. Flow vectors are drawn so that x + V(x) stays ≥ 0.05 px away from pixel grid lines, where
//! bilinear sampling has kinks and the derivative is one-sided.

use super::{Frame, Level, Term};
use crate::flow::Flow;
use crate::plane::Plane;
use crate::pyramid;
use data_synth::rng::Rng;

/// A smooth random frame of `w × h` pixels in [0, 1].
pub fn random_frame(rng: &mut Rng, w: usize, h: usize) -> Frame {
    let noise = Plane::from_vec(w, h, (0..w * h).map(|_| rng.uniform() as f32).collect());
    let mut img = pyramid::gaussian_blur(&noise, 0.8);
    let (lo, hi) = img.data.iter().fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    img.data.iter_mut().for_each(|x| *x = (*x - lo) / (hi - lo + 1e-6));
    Frame::new(img)
}

/// A random flow whose targets avoid the grid lines.
pub fn random_flow(rng: &mut Rng, w: usize, h: usize, amplitude: f64) -> Flow {
    let n = w * h;
    let mut data = vec![0.0f32; 2 * n];
    for d in data.iter_mut() {
        let mut x = rng.uniform_in(-amplitude, amplitude);
        let frac = x - x.floor();
        if !(0.05..=0.95).contains(&frac) {
            x += 0.5;
        }
        *d = x as f32;
    }
    Flow::from_vec(w, h, data)
}

/// A level of `f1` onto `f2` with a random visibility mask (about 10 % occluded).
fn random_level<'a>(rng: &mut Rng, f1: &'a Frame, f2: &'a Frame) -> Level<'a> {
    let mut level = Level::new(f1, f2);
    level.set_visible((0..f1.image.len()).map(|_| if rng.uniform() < 0.1 { 0.0 } else { 1.0 }).collect());
    level
}

/// Relative error ‖g − g_fd‖₂ / ‖g_fd‖₂ of the term built by `make` on a random 14×11 level with
/// a random visibility mask (about 10 % occluded).
pub fn term_gradient_error(make: &dyn Fn(&Level) -> Box<dyn Term>, seed: u64) -> f64 {
    let mut rng = Rng::new(seed);
    let (w, h) = (14, 11);
    let (f1, f2) = (random_frame(&mut rng, w, h), random_frame(&mut rng, w, h));
    let level = random_level(&mut rng, &f1, &f2);
    let flow = random_flow(&mut rng, w, h, 1.5);
    let mut term = make(&level);
    term.restage(&level, &flow);
    gradient_error(term.as_ref(), &level, &flow)
}

/// `term`'s pixel costs (`Term::add_pixel_costs`) against its value, on a random 23×17 level
/// whose every 7th pixel is occluded, at a random flow of up to 4 px (some targets outside the
/// frame): the costs' f64 sum, the value, and whether every occluded pixel costs nothing.
pub fn pixel_costs_check(term: &dyn Term, seed: u64) -> (f64, f64, bool) {
    let mut rng = Rng::new(seed);
    let (w, h) = (23, 17);
    let (a, b) = (random_frame(&mut rng, w, h), random_frame(&mut rng, w, h));
    let mut level = Level::new(&a, &b);
    level.set_visible((0..w * h).map(|i| if i % 7 == 0 { 0.0 } else { 1.0 }).collect());
    let flow = random_flow(&mut rng, w, h, 4.0);
    let value = term.eval(&level, &flow, &mut Flow::zeros(w, h));
    let mut costs = vec![0.0f32; w * h];
    term.add_pixel_costs(&level, &flow, &mut costs);
    let sum = costs.iter().map(|&c| c as f64).sum();
    (sum, value, costs.iter().step_by(7).all(|&c| c == 0.0))
}

/// Relative error of `term`'s gradient at `flow`.
pub fn gradient_error(term: &dyn Term, level: &Level, flow: &Flow) -> f64 {
    let mut grad = Flow::zeros(flow.width, flow.height);
    term.eval(level, flow, &mut grad);
    let mut scratch = Flow::zeros(flow.width, flow.height);
    let mut probe = flow.clone();
    // Central difference of step h at component j, with the step actually representable in f32.
    let mut central = |j: usize, h: f32| -> f64 {
        let x0 = probe.data[j];
        probe.data[j] = x0 + h;
        let ep = term.eval(level, &probe, &mut scratch);
        probe.data[j] = x0 - h;
        let em = term.eval(level, &probe, &mut scratch);
        probe.data[j] = x0;
        (ep - em) / (((x0 + h) as f64) - ((x0 - h) as f64))
    };
    let h = 1e-3f32;
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for j in 0..flow.data.len() {
        // Richardson extrapolation (4·D(h/2) − D(h))/3 cancels the O(h²) error of the steep
        // census transform, leaving O(h⁴) truncation and f32 rounding.
        let fd = (4.0 * central(j, 0.5 * h) - central(j, h)) / 3.0;
        num += (grad.data[j] as f64 - fd).powi(2);
        den += fd * fd;
    }
    assert!(den > 0.0, "gradient is identically zero: the check would be vacuous");
    (num / den).sqrt()
}

/// A linearised term (`make(true)`, see `photometric::Linear`) against the exact one
/// (`make(false)`) on a random 14×11 level (about 10 % occluded), both staged at a random V₀:
/// (relative difference of the values at V₀, relative difference of the gradients at V₀,
/// relative finite-difference error of the linearised term's own gradient at V₀ + δ, |δ| ≤ ¼ px).
pub fn linearised_errors(make: &dyn Fn(bool) -> Box<dyn Term>, seed: u64) -> (f64, f64, f64) {
    let mut rng = Rng::new(seed);
    let (w, h) = (14, 11);
    let (f1, f2) = (random_frame(&mut rng, w, h), random_frame(&mut rng, w, h));
    let level = random_level(&mut rng, &f1, &f2);
    let v0 = random_flow(&mut rng, w, h, 1.5);
    let (mut exact, mut linear) = (make(false), make(true));
    exact.restage(&level, &v0);
    linear.restage(&level, &v0);
    let (mut ge, mut gl) = (Flow::zeros(w, h), Flow::zeros(w, h));
    let (ee, el) = (exact.eval(&level, &v0, &mut ge), linear.eval(&level, &v0, &mut gl));
    let value = (ee - el).abs() / ee.abs();
    let (num, den) = ge.data.iter().zip(&gl.data).fold((0.0f64, 0.0f64), |(n, d), (&a, &b)| (n + (a as f64 - b as f64).powi(2), d + (a as f64).powi(2)));
    assert!(den > 0.0, "gradient is identically zero: the comparison would be vacuous");
    let delta = Flow::from_vec(w, h, v0.data.iter().map(|&x| x + rng.uniform_in(-0.25, 0.25) as f32).collect());
    (value, (num / den).sqrt(), gradient_error(linear.as_ref(), &level, &delta))
}

/// Whether `term`'s one-pass `eval_with_curvature` gives `eval`'s value and gradient and
/// `curvature`'s blocks to the bit, on a random 23×17 level with a random visibility mask and a
/// flow large enough that some targets leave the frame (those pixels must add exactly 0).
pub fn one_pass_matches_two(term: &dyn Term, seed: u64) -> bool {
    let mut rng = Rng::new(seed);
    let (w, h) = (23, 17);
    let (f1, f2) = (random_frame(&mut rng, w, h), random_frame(&mut rng, w, h));
    let level = random_level(&mut rng, &f1, &f2);
    let flow = random_flow(&mut rng, w, h, 4.0);
    let (mut g1, mut g2) = (Flow::zeros(w, h), Flow::zeros(w, h));
    let (mut c1, mut c2) = (super::Curvature::zeros(w, h), super::Curvature::zeros(w, h));
    let v1 = term.eval(&level, &flow, &mut g1);
    term.curvature(&level, &flow, &mut c1);
    let v2 = term.eval_with_curvature(&level, &flow, &mut g2, &mut c2);
    let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    v1.to_bits() == v2.to_bits() && bits(&g1.data) == bits(&g2.data) && bits(&c1.diag.data) == bits(&c2.diag.data) && bits(&c1.cross) == bits(&c2.cross)
}
