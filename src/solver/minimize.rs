//! One L-BFGS run on one level and direction, with either optimiser, under argmin's executor.

use super::config::{Optimizer, RefineConfig};
use super::lbfgs::Lbfgs;
use super::problem::{FlowProblem, StockProblem};
use super::report::SolveReport;
use super::precondition::Preconditioner;
use crate::energy::{Curvature, Energy, Level};
use crate::error::{Error, Result};
use crate::flow::Flow;
use argmin::core::{Executor, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use std::time::Instant;

/// Minimises `energy` on `level` from `init` for at most `iterations` iterations.
pub fn minimize(energy: &Energy, level: &Level, init: Flow, cfg: &RefineConfig, iterations: u64) -> Result<(Flow, SolveReport)> {
    let t0 = Instant::now();
    let (w, h) = (init.width, init.height);
    let problem = FlowProblem::new(energy, level);
    let mut scratch = Flow::zeros(w, h);
    let energy_start = problem.cost_gradient(&init, &mut scratch);
    let (flow, iters, evals, reason, energy_s) = match cfg.optimizer {
        Optimizer::InPlace => {
            let mut solver = Lbfgs::new(cfg.memory).with_tolerance_cost(cfg.tol_cost).with_max_step(4.0);
            if cfg.precondition {
                solver = solver.with_preconditioner(preconditioner(energy, level, &init, cfg.precondition_iterations));
            }
            let res = Executor::new(problem, solver)
                .configure(|s| s.param(init).max_iters(iterations))
                .run()
                .map_err(|e| Error::Solver(e.to_string()))?;
            let evals = res.problem.counts.get("cost_gradient").copied().unwrap_or(0);
            let energy_s = res.problem.problem.as_ref().map(|p| p.seconds()).unwrap_or(0.0);
            let reason = res.state.get_termination_reason().map(|r| r.text().to_string()).unwrap_or_default();
            let iters = res.state.get_iter();
            let mut state = res.state;
            let flow = state.take_param().ok_or_else(|| Error::Solver("no result".into()))?;
            (flow, iters, evals, reason, energy_s)
        }
        Optimizer::Stock => {
            let stock = StockProblem::new(problem, w, h);
            let x0: Vec<f64> = init.data.iter().map(|&x| x as f64).collect();
            let solver = LBFGS::new(MoreThuenteLineSearch::new(), cfg.memory)
                .with_tolerance_cost(cfg.tol_cost)
                .map_err(|e| Error::Solver(e.to_string()))?;
            let res = Executor::new(stock, solver)
                .configure(|s| s.param(x0).max_iters(iterations))
                .run()
                .map_err(|e| Error::Solver(e.to_string()))?;
            let evals = res.problem.counts.get("cost_count").copied().unwrap_or(0);
            let energy_s = res.problem.problem.as_ref().map(|p| p.inner.seconds()).unwrap_or(0.0);
            let reason = res.state.get_termination_reason().map(|r| r.text().to_string()).unwrap_or_default();
            let iters = res.state.get_iter();
            let best = res.state.get_best_param().cloned().ok_or_else(|| Error::Solver("no result".into()))?;
            (Flow::from_vec(w, h, best.iter().map(|&x| x as f32).collect()), iters, evals, reason, energy_s)
        }
    };
    if !flow.is_finite() {
        return Err(Error::Solver("the flow became non-finite".into()));
    }
    let terms = energy.eval_terms(level, &flow);
    let energy_end = terms.iter().map(|t| t.1).sum();
    let report = SolveReport {
        direction: "",
        stage: 0,
        iterations: iters,
        evaluations: evals,
        energy_start,
        energy_end,
        terms: terms.into_iter().map(|(n, v)| (n.to_string(), v)).collect(),
        termination: reason,
        seconds: t0.elapsed().as_secs_f64(),
        seconds_in_energy: energy_s,
    };
    Ok((flow, report))
}

/// H₀ from the energy's Hessian model at the level's starting flow: Jacobi, or `iterations`
/// red-black Gauss–Seidel iterations (see `precondition`).
fn preconditioner(energy: &Energy, level: &Level, flow: &Flow, iterations: usize) -> Preconditioner {
    let mut c = Curvature::zeros(flow.width, flow.height);
    energy.curvature(level, flow, &mut c);
    if iterations == 0 {
        Preconditioner::diagonal(&c)
    } else {
        Preconditioner::red_black(&c, iterations)
    }
}
