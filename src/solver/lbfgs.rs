//! In-place limited-memory BFGS on f32 fields with f64 dot products, as an argmin `Solver`.
//!
//! Nocedal & Wright, *Numerical Optimization*, Alg. 7.4 (two-loop recursion) and Alg. 3.5/3.6
//! (line search for the strong Wolfe conditions f(x+αd) ≤ f + c₁α gᵀd, |g(x+αd)ᵀd| ≤ c₂|gᵀd|,
//! bracketing then zooming with safeguarded cubic interpolation — the same conditions
//! Moré–Thuente's search enforces). Why not argmin's stock `LBFGS`: it allocates about 36
//! full-size vectors per iteration and calls cost and gradient separately; here every buffer is
//! allocated once, one call gives E and ∇E, and the history is f32 (half the memory traffic).
//! argmin still owns the loop (executor, termination, observers, evaluation counts).

use super::problem::FlowProblem;
use super::precondition::Preconditioner;
use super::vecops::{axpy, axpy_dot, difference_pair, dot, max_abs, scale_dot, step};
use crate::flow::Flow;
use super::state::FlowState;
use argmin::core::{Error as ArgminError, Problem, Solver, State, TerminationReason, TerminationStatus, KV};


const C1: f64 = 1e-4;
const C2: f64 = 0.9;
const MAX_LINE_EVALS: usize = 12;

/// In-place L-BFGS.
pub struct Lbfgs {
    memory: usize,
    /// Stop when ‖∇E‖∞ falls below this.
    tol_grad: f64,
    /// Stop when the relative decrease (f_prev − f)/|f| falls below this.
    tol_cost: f64,
    /// Largest step of any flow component in one line-search trial, in pixels.
    max_step_px: f32,
    s: Vec<Vec<f32>>,
    y: Vec<Vec<f32>>,
    rho: Vec<f64>,
    /// yᵀH₀'y of each pair.
    ypy: Vec<f64>,
    head: usize,
    len: usize,
    alpha: Vec<f64>,
    dir: Vec<f32>,
    x_new: Option<Flow>,
    g_new: Option<Flow>,
    converged: bool,
    /// The initial inverse Hessian H₀ (scaled by γ), when not the identity.
    precond: Option<Preconditioner>,
    /// Applications of the preconditioner so far, and the seconds they took (for the report).
    precond_applications: u64,
    precond_seconds: f64,
    /// The held scaling γ of a Gauss–Seidel H₀ (set by the first correction pair).
    gamma: Option<f64>,
    /// Iterations at whose start the problem's linearised terms are linearised again.
    relinearize_at: Vec<u64>,
}

impl Lbfgs {
    /// A solver keeping `memory` correction pairs.
    pub fn new(memory: usize) -> Self {
        Lbfgs {
            memory: memory.max(1),
            tol_grad: 0.0,
            tol_cost: 0.0,
            max_step_px: f32::INFINITY,
            s: Vec::new(),
            y: Vec::new(),
            rho: vec![0.0; memory.max(1)],
            ypy: vec![0.0; memory.max(1)],
            head: 0,
            len: 0,
            alpha: vec![0.0; memory.max(1)],
            dir: Vec::new(),
            x_new: None,
            g_new: None,
            converged: false,
            precond: None,
            precond_applications: 0,
            precond_seconds: 0.0,
            gamma: None,
            relinearize_at: Vec::new(),
        }
    }

    /// How many times the preconditioner was applied, and the seconds that took.
    pub fn preconditioner_use(&self) -> (u64, f64) {
        (self.precond_applications, self.precond_seconds)
    }

    /// Uses H₀ = γP with the given preconditioner P (γ = sᵀy / yᵀPy of the newest pair, 1
    /// before the first), instead of H₀ = γI: the preconditioning that makes L-BFGS usable on
    /// the badly scaled variational energy (flat regions, strong edges).
    pub fn with_preconditioner(mut self, p: Preconditioner) -> Self {
        self.precond = Some(p);
        self
    }

    /// Linearises the problem's linearised data terms again at the start of these iterations,
    /// at the current flow (whose energy and gradient are then evaluated again). The correction
    /// pairs, γ and the preconditioner are kept: the new linear model's curvature is the old
    /// one's but for the warp's small move.
    pub fn with_relinearization(mut self, iterations: Vec<u64>) -> Self {
        self.relinearize_at = iterations;
        self
    }

    /// Sets the gradient tolerance (‖∇E‖∞).
    pub fn with_tolerance_grad(mut self, tol: f64) -> Self {
        self.tol_grad = tol;
        self
    }

    /// Sets the relative cost-decrease tolerance.
    pub fn with_tolerance_cost(mut self, tol: f64) -> Self {
        self.tol_cost = tol;
        self
    }

    /// Caps the first trial step so that no component moves more than `px` pixels.
    pub fn with_max_step(mut self, px: f32) -> Self {
        self.max_step_px = px;
        self
    }

    /// d = −H g by the two-loop recursion, H₀ = γI (γ = sᵀy / yᵀy of the newest pair) or γP
    /// with the preconditioner (γ = sᵀy / yᵀPy). Each dot product is fused with the update
    /// before it, so the recursion makes about m + 1 passes over memory per loop instead of 2m.
    fn direction(&mut self, g: &[f32]) {
        let m = self.memory;
        let idx: Vec<usize> = (0..self.len).map(|k| (self.head + m - 1 - k) % m).collect(); // newest first
        self.dir.clear();
        self.dir.extend(g.iter().map(|&x| -x));
        let mut d = idx.first().map(|&i| dot(&self.s[i], &self.dir));
        for k in 0..idx.len() {
            let i = idx[k];
            let a = self.rho[i] * d.expect("dot of this step");
            self.alpha[i] = a;
            d = match idx.get(k + 1) {
                Some(&next) => Some(axpy_dot(-a as f32, &self.y[i], &mut self.dir, &self.s[next])),
                None => {
                    axpy(-a as f32, &self.y[i], &mut self.dir);
                    None
                }
            };
        }
        let gamma = idx.first().map_or(1.0, |&i| 1.0 / (self.rho[i] * self.ypy[i])) as f32;
        let oldest = idx.last().copied();
        if let Some(p) = self.precond.as_mut() {
            let t0 = std::time::Instant::now();
            p.apply(&mut self.dir);
            self.precond_applications += 1;
            self.precond_seconds += t0.elapsed().as_secs_f64();
        }
        let mut b = oldest.map(|o| scale_dot(gamma, None, &mut self.dir, &self.y[o]));
        for k in (0..idx.len()).rev() {
            let i = idx[k];
            let c = (self.alpha[i] - self.rho[i] * b.expect("dot of this step")) as f32;
            b = if k > 0 {
                Some(axpy_dot(c, &self.s[i], &mut self.dir, &self.y[idx[k - 1]]))
            } else {
                axpy(c, &self.s[i], &mut self.dir);
                None
            };
        }
    }

    fn push_pair(&mut self, x_old: &Flow, x: &Flow, g_old: &Flow, g: &Flow) {
        let n = x.data.len();
        let m = self.memory;
        if self.s.len() < m {
            self.s.push(vec![0.0; n]);
            self.y.push(vec![0.0; n]);
        }
        let i = self.head;
        // One pass: s = x − x_old, y = g − g_old, and the sums sᵀy and yᵀH₀'y.
        let diagonal = match &self.precond {
            Some(Preconditioner::Diagonal(d)) => Some(d.as_slice()),
            _ => None,
        };
        let (sy, mut ypy) = difference_pair(&x.data, &x_old.data, &g.data, &g_old.data, diagonal, &mut self.s[i], &mut self.y[i]);
        if let Some(p @ (Preconditioner::RedBlack(_) | Preconditioner::Multigrid(_))) = self.precond.as_mut() {
            // γ = sᵀy/yᵀPy from the first pair of the solve, then held: yᵀPy costs a whole
            // application of the preconditioner, and the scale the Hessian model misses (its
            // IRLS weights are floored, so it underestimates the curvature of small residuals;
            // steps of 0.13–0.2 were accepted with γ = 1) varies little within a level.
            let t0 = std::time::Instant::now();
            let fresh = self.gamma.is_none();
            let gamma = *self.gamma.get_or_insert_with(|| Some(sy / p.quadratic(&self.y[i])).filter(|g| g.is_finite() && *g > 0.0).unwrap_or(1.0));
            if fresh {
                self.precond_applications += 1;
                self.precond_seconds += t0.elapsed().as_secs_f64();
            }
            ypy = sy / gamma;
        }
        if sy <= 1e-12 * ypy.max(1e-300) || !sy.is_finite() || !ypy.is_finite() {
            return; // curvature condition failed: keep the old pairs
        }
        self.rho[i] = 1.0 / sy;
        self.ypy[i] = ypy;
        self.head = (self.head + 1) % m;
        self.len = (self.len + 1).min(m);
    }
}

/// Evaluates E and ∇E at `x`, counted by argmin as one "cost_gradient" call.
fn evaluate(problem: &mut Problem<FlowProblem>, x: &Flow, g: &mut Flow) -> Result<f64, ArgminError> {
    problem.problem("cost_gradient", |p| Ok(p.cost_gradient(x, g)))
}

impl Solver<FlowProblem<'_>, FlowState> for Lbfgs {
    fn name(&self) -> &str {
        "L-BFGS (in-place, f32)"
    }

    fn init(&mut self, problem: &mut Problem<FlowProblem>, mut state: FlowState) -> Result<(FlowState, Option<KV>), ArgminError> {
        let x = state.take_param().ok_or_else(|| -> ArgminError { argmin::argmin_error!(NotInitialized, "initial flow required") })?;
        let mut g = Flow::zeros(x.width, x.height);
        let f = evaluate(problem, &x, &mut g)?;
        self.x_new = Some(x.clone());
        self.g_new = Some(g.clone());
        Ok((state.param(x).gradient(g).cost(f), None))
    }

    fn next_iter(&mut self, problem: &mut Problem<FlowProblem>, mut state: FlowState) -> Result<(FlowState, Option<KV>), ArgminError> {
        let x = state.take_param().expect("param set in init");
        let mut g = state.take_gradient().expect("gradient set in init");
        let mut f = state.get_cost();
        if self.relinearize_at.contains(&state.get_iter()) {
            problem.problem.as_mut().expect("problem").relinearize(&x);
            f = evaluate(problem, &x, &mut g)?;
            // The step's decrease is measured from the new model's value here.
            state = state.cost(f);
        }
        self.direction(&g.data);
        let mut dg = dot(&g.data, &self.dir);
        if dg >= 0.0 || !dg.is_finite() {
            // Not a descent direction: restart from steepest descent.
            self.len = 0;
            self.direction(&g.data);
            dg = dot(&g.data, &self.dir);
        }
        if dg == 0.0 {
            self.converged = true;
            return Ok((state.param(x).gradient(g).cost(f), None));
        }
        // First trial step: α = 1 for a quasi-Newton direction, else one that moves ≤ 1 px.
        let dmax = max_abs(&self.dir);
        // Without a preconditioner the first direction is −∇E, whose length means nothing.
        let cap = if self.len == 0 && self.precond.is_none() { 1.0f32.min(self.max_step_px) } else { self.max_step_px };
        let alpha0 = if dmax > cap { (cap / dmax) as f64 } else { 1.0 };

        let mut xn = self.x_new.take().expect("buffer");
        let mut gn = self.g_new.take().expect("buffer");
        let (alpha, fnew) = self.line_search(problem, &x, f, dg, alpha0, &mut xn, &mut gn)?;
        if alpha == 0.0 {
            // No decrease found along d: we are at a (numerical) minimum.
            self.converged = true;
            self.x_new = Some(xn);
            self.g_new = Some(gn);
            return Ok((state.param(x).gradient(g).cost(f), None));
        }
        self.push_pair(&x, &xn, &g, &gn);
        self.x_new = Some(x);
        self.g_new = Some(g);
        Ok((state.param(xn).gradient(gn).cost(fnew), None))
    }

    fn terminate(&mut self, state: &FlowState) -> TerminationStatus {
        if self.converged {
            return TerminationStatus::Terminated(TerminationReason::SolverConverged);
        }
        if let Some(g) = state.get_gradient().filter(|_| self.tol_grad > 0.0) {
            let gmax = max_abs(&g.data) as f64;
            if gmax <= self.tol_grad {
                return TerminationStatus::Terminated(TerminationReason::SolverConverged);
            }
        }
        let (f, fp) = (state.get_cost(), state.get_prev_cost());
        if state.get_iter() > 0 && fp.is_finite() && (fp - f) <= self.tol_cost * f.abs().max(1e-300) {
            return TerminationStatus::Terminated(TerminationReason::SolverConverged);
        }
        TerminationStatus::NotTerminated
    }
}

impl Lbfgs {
    /// Strong-Wolfe line search along `self.dir` from `x` (value `f`, slope `dg` < 0). On return
    /// `xn`, `gn` hold the accepted point; returns (α, f(x + αd)), α = 0 if no decrease was found.
    #[allow(clippy::too_many_arguments)]
    fn line_search(
        &self,
        problem: &mut Problem<FlowProblem>,
        x: &Flow,
        f: f64,
        dg: f64,
        alpha0: f64,
        xn: &mut Flow,
        gn: &mut Flow,
    ) -> Result<(f64, f64), ArgminError> {
        let trial = |a: f64, xn: &mut Flow, gn: &mut Flow, problem: &mut Problem<FlowProblem>| -> Result<(f64, f64), ArgminError> {
            let af = a as f32;
            step(&x.data, af, &self.dir, &mut xn.data);
            let fa = evaluate(problem, xn, gn)?;
            Ok((fa, dot(&gn.data, &self.dir)))
        };
        // A point of the search: (α, f, gᵀd).
        type Pt = (f64, f64, f64);
        let armijo = |p: Pt| p.1.is_finite() && p.1 <= f + C1 * p.0 * dg;
        let curvature = |p: Pt| p.2.abs() <= -C2 * dg;
        let mut evals = 0;
        let mut best: Pt = (0.0, f, dg);
        let mut last_a;
        // Bracketing (N&W Alg. 3.5): grow α until the interval must contain a Wolfe point.
        let mut prev: Pt = (0.0, f, dg);
        let mut a = alpha0;
        let (mut lo, mut hi): (Pt, Pt);
        loop {
            let (fa, da) = trial(a, xn, gn, problem)?;
            evals += 1;
            last_a = a;
            let cur = (a, fa, da);
            if armijo(cur) && fa < best.1 {
                best = cur;
            }
            if !armijo(cur) || (prev.0 > 0.0 && fa >= prev.1) {
                (lo, hi) = (prev, cur);
                break;
            }
            if curvature(cur) {
                return Ok((a, fa));
            }
            if da >= 0.0 {
                (lo, hi) = (cur, prev);
                break;
            }
            if evals >= MAX_LINE_EVALS {
                return Ok((a, fa));
            }
            prev = cur;
            a *= 2.5;
        }
        // Zoom (N&W Alg. 3.6) with safeguarded cubic interpolation.
        while evals < MAX_LINE_EVALS {
            let a = cubic_min(lo.0, lo.1, lo.2, hi.0, hi.1, hi.2);
            let (fa, da) = trial(a, xn, gn, problem)?;
            evals += 1;
            last_a = a;
            let cur = (a, fa, da);
            if armijo(cur) && fa < best.1 {
                best = cur;
            }
            if !armijo(cur) || fa >= lo.1 {
                hi = cur;
            } else {
                if curvature(cur) {
                    return Ok((a, fa));
                }
                if da * (hi.0 - lo.0) >= 0.0 {
                    hi = lo;
                }
                lo = cur;
            }
            if (hi.0 - lo.0).abs() < 1e-12 * lo.0.abs().max(1e-12) {
                break;
            }
        }
        // Budget exhausted: take the best sufficient-decrease point seen (α = 0 if none).
        if best.0 > 0.0 && best.0 != last_a {
            trial(best.0, xn, gn, problem)?;
        }
        Ok((best.0, best.1))
    }
}

/// Minimiser of the cubic interpolating (a, fa, da) and (b, fb, db), safeguarded to lie in the
/// middle 80 % of the interval (bisection when the cubic has no usable minimum).
fn cubic_min(a: f64, fa: f64, da: f64, b: f64, fb: f64, db: f64) -> f64 {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    let mid = 0.5 * (a + b);
    if !fb.is_finite() || !db.is_finite() {
        return a + 0.3 * (b - a);
    }
    let d1 = da + db - 3.0 * (fa - fb) / (a - b);
    let disc = d1 * d1 - da * db;
    if disc < 0.0 {
        return mid;
    }
    let d2 = (b - a).signum() * disc.sqrt();
    let t = b - (b - a) * (db + d2 - d1) / (db - da + 2.0 * d2);
    let margin = 0.1 * (hi - lo);
    if t.is_finite() && t > lo + margin && t < hi - margin {
        t
    } else {
        mid
    }
}
