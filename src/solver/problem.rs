//! The flow objective as an optimisation problem: argmin's problem side (problem and solver are
//! separate roles, as in argmin). `FlowProblem` evaluates E and ∂E/∂V in one pass into the
//! caller's buffer; `StockProblem` adapts it to argmin's `CostFunction` + `Gradient` on
//! `Vec<f64>` so argmin's own L-BFGS can serve as a test oracle and a speed baseline.

use crate::energy::{Curvature, Energy, Level};
use crate::flow::Flow;
use argmin::core::{CostFunction, Error as ArgminError, Gradient};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// E(V) at one level for one direction.
pub struct FlowProblem<'a> {
    /// The terms (mutable so that linearised data terms can linearise again mid-solve).
    pub energy: &'a mut Energy,
    /// Frames and masks.
    pub level: &'a Level<'a>,
    /// Nanoseconds spent in evaluations, to measure what the optimiser itself costs.
    pub nanos: AtomicU64,
    /// The first and the latest evaluation, so that the report's starting energy and final
    /// per-term energies cost no evaluations of their own (each costs as much as an L-BFGS
    /// iteration's; two per solve were 7 % of a Middlebury `refine`).
    record: Mutex<Record>,
}

/// What [`FlowProblem`] remembers of its evaluations.
#[derive(Default)]
struct Record {
    first: Option<f64>,
    last: f64,
    last_parts: Vec<f64>,
    /// An evaluation made ahead of the solver's first call (see [`FlowProblem::prime`]): the
    /// point, E there, and ∂E/∂V.
    primed: Option<(Flow, f64, Flow)>,
}

impl<'a> FlowProblem<'a> {
    /// The problem of minimising `energy` on `level`.
    pub fn new(energy: &'a mut Energy, level: &'a Level<'a>) -> Self {
        FlowProblem { energy, level, nanos: AtomicU64::new(0), record: Mutex::default() }
    }

    /// E(V), writing ∂E/∂V into `grad`.
    pub fn cost_gradient(&self, flow: &Flow, grad: &mut Flow) -> f64 {
        let t = Instant::now();
        let mut record = self.record.lock().expect("record lock");
        let r = &mut *record;
        if let Some((at, e, g)) = r.primed.take() {
            if at.data == flow.data {
                grad.data.copy_from_slice(&g.data);
                r.last = e;
                return e;
            }
        }
        let e = self.energy.eval_parts(self.level, flow, grad, &mut r.last_parts);
        r.first.get_or_insert(e);
        r.last = e;
        self.nanos.fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
        e
    }

    /// Evaluates E at `flow` and the energy's Hessian model there (into `c`) in one pass
    /// (`Energy::eval_parts_with_curvature`), and keeps the evaluation for the solver's first
    /// call, which is at the same point: the model that builds the preconditioner then costs
    /// little more than that evaluation. The record is as if the solver had made it.
    pub fn prime(&self, flow: &Flow, c: &mut Curvature) {
        let t = Instant::now();
        let mut record = self.record.lock().expect("record lock");
        let r = &mut *record;
        let mut grad = Flow::zeros(flow.width, flow.height);
        let e = self.energy.eval_parts_with_curvature(self.level, flow, &mut grad, &mut r.last_parts, c);
        r.first.get_or_insert(e);
        r.last = e;
        r.primed = Some((flow.clone(), e, grad));
        self.nanos.fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
    }

    /// Linearises the linearised terms again at `flow` (`Energy::relinearize`); the time counts
    /// as evaluation time.
    pub fn relinearize(&mut self, flow: &Flow) {
        let t = Instant::now();
        self.energy.relinearize(self.level, flow);
        self.nanos.fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
    }

    /// Seconds spent in evaluations so far.
    pub fn seconds(&self) -> f64 {
        self.nanos.load(Ordering::Relaxed) as f64 * 1e-9
    }

    /// E at the first point evaluated (the starting flow).
    pub fn first_cost(&self) -> Option<f64> {
        self.record.lock().expect("record lock").first
    }

    /// Each term's value at the final point, whose energy is `cost`: the latest evaluation's, when
    /// that was at the final point (the line search ends on the accepted point; it does not when it
    /// found no decrease, and then the result's point is evaluated again).
    pub fn terms_at(&self, flow: &Flow, cost: f64) -> Vec<(&'static str, f64)> {
        let record = self.record.lock().expect("record lock");
        if record.last.to_bits() == cost.to_bits() && record.last_parts.len() == self.energy.names().len() {
            return self.energy.names().into_iter().zip(record.last_parts.iter().copied()).collect();
        }
        drop(record);
        self.energy.eval_terms(self.level, flow)
    }
}

/// `FlowProblem` on `Vec<f64>` for argmin's stock solvers. `cost` computes the gradient too and
/// caches it, so the `gradient` call that follows at the same point costs no second evaluation.
pub struct StockProblem<'a> {
    /// The wrapped problem.
    pub inner: FlowProblem<'a>,
    width: usize,
    height: usize,
    cache: Mutex<Option<(Vec<f64>, Vec<f64>)>>,
}

impl<'a> StockProblem<'a> {
    /// Wraps a problem of `width × height` pixels.
    pub fn new(inner: FlowProblem<'a>, width: usize, height: usize) -> Self {
        StockProblem { inner, width, height, cache: Mutex::new(None) }
    }

    fn evaluate(&self, p: &[f64]) -> (f64, Vec<f64>) {
        let flow = Flow::from_vec(self.width, self.height, p.iter().map(|&x| x as f32).collect());
        let mut grad = Flow::zeros(self.width, self.height);
        let e = self.inner.cost_gradient(&flow, &mut grad);
        let g: Vec<f64> = grad.data.iter().map(|&x| x as f64).collect();
        (e, g)
    }
}

impl CostFunction for StockProblem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Self::Param) -> Result<f64, ArgminError> {
        let (e, g) = self.evaluate(p);
        *self.cache.lock().expect("cache lock") = Some((p.clone(), g));
        Ok(e)
    }
}

impl Gradient for StockProblem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Self::Param) -> Result<Vec<f64>, ArgminError> {
        if let Some((cp, g)) = self.cache.lock().expect("cache lock").as_ref() {
            if cp == p {
                return Ok(g.clone());
            }
        }
        Ok(self.evaluate(p).1)
    }
}
