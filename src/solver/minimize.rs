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

/// Minimises `energy` on `level` from `init` for at most `iterations` iterations. With
/// linearised data terms (`EnergyParams::linearize`) the in-place solver linearises them again
/// `cfg.linearizations − 1` times, at evenly spaced iterations, where the flow then is (keeping
/// its correction pairs and preconditioner): a warp of the second frame every few iterations
/// instead of one per evaluation.
pub fn minimize(energy: &mut Energy, level: &Level, init: Flow, cfg: &RefineConfig, iterations: u64) -> Result<(Flow, SolveReport)> {
    let t0 = Instant::now();
    let (w, h) = (init.width, init.height);
    let relinearize_at: Vec<u64> = if cfg.linearizes_at(level.scale) {
        let k = cfg.linearizations as u64;
        (1..k).map(|i| i * iterations / k).filter(|&i| i > 0).collect()
    } else {
        Vec::new()
    };
    let problem = FlowProblem::new(energy, level);
    let mut precond_use = (0u64, 0f64);
    let (flow, iters, evals, reason, energy_s, energy_start, terms) = match cfg.optimizer {
        Optimizer::InPlace => {
            let mut solver = Lbfgs::new(cfg.memory).with_tolerance_cost(cfg.tol_cost).with_max_step(4.0).with_relinearization(relinearize_at);
            if cfg.precondition {
                // The Hessian model comes with the first evaluation, which the solver then reuses.
                let mut c = Curvature::zeros(w, h);
                problem.prime(&init, &mut c);
                solver = solver.with_preconditioner(preconditioner(&c, cfg));
            }
            let res = Executor::new(problem, solver)
                .configure(|s| s.param(init).max_iters(iterations))
                .run()
                .map_err(|e| Error::Solver(e.to_string()))?;
            precond_use = res.solver.preconditioner_use();
            let evals = res.problem.counts.get("cost_gradient").copied().unwrap_or(0);
            let reason = res.state.get_termination_reason().map(|r| r.text().to_string()).unwrap_or_default();
            let iters = res.state.get_iter();
            let cost = res.state.get_cost();
            let mut state = res.state;
            let flow = state.take_param().ok_or_else(|| Error::Solver("no result".into()))?;
            let p = res.problem.problem.as_ref().ok_or_else(|| Error::Solver("no problem".into()))?;
            let start = p.first_cost().ok_or_else(|| Error::Solver("no evaluation".into()))?;
            let terms = p.terms_at(&flow, cost);
            (flow, iters, evals, reason, p.seconds(), start, terms)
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
            let reason = res.state.get_termination_reason().map(|r| r.text().to_string()).unwrap_or_default();
            let iters = res.state.get_iter();
            let best = res.state.get_best_param().cloned().ok_or_else(|| Error::Solver("no result".into()))?;
            let flow = Flow::from_vec(w, h, best.iter().map(|&x| x as f32).collect());
            let p = res.problem.problem.as_ref().ok_or_else(|| Error::Solver("no problem".into()))?;
            let start = p.inner.first_cost().ok_or_else(|| Error::Solver("no evaluation".into()))?;
            // The f64 best point rounded to f32 is not a point argmin evaluated: evaluate it.
            let terms = p.inner.energy.eval_terms(level, &flow);
            (flow, iters, evals, reason, p.inner.seconds(), start, terms)
        }
    };
    if !flow.is_finite() {
        return Err(Error::Solver("the flow became non-finite".into()));
    }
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
        preconditioner_applications: precond_use.0,
        preconditioner_seconds: precond_use.1,
    };
    Ok((flow, report))
}

/// H₀ from the energy's Hessian model `c` at the level's starting flow: a multigrid V-cycle on
/// the levels narrower than `multigrid_below_width`, else Jacobi or `precondition_iterations`
/// red-black Gauss–Seidel iterations (see `precondition`).
fn preconditioner(c: &Curvature, cfg: &RefineConfig) -> Preconditioner {
    if cfg.multigrid_at(c.width) {
        Preconditioner::multigrid(c, cfg.multigrid_smoothing)
    } else if cfg.precondition_iterations == 0 {
        Preconditioner::diagonal(c)
    } else {
        Preconditioner::red_black(c, cfg.precondition_iterations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::{check, EnergyParams};
    use data_synth::rng::Rng;

    /// The report's starting and final energies, and each term's, are the energy's own values at
    /// the starting and the returned flow (taken from the solve's evaluations, not recomputed).
    #[test]
    fn report_energies_are_those_of_the_start_and_the_result() {
        let mut rng = Rng::new(21);
        let (w, h) = (20, 16);
        let (f1, f2) = (check::random_frame(&mut rng, w, h), check::random_frame(&mut rng, w, h));
        let level = Level::new(&f1, &f2);
        let energy = Energy::from_params(&EnergyParams::default(), &level);
        let init = check::random_flow(&mut rng, w, h, 1.0);
        let mut grad = Flow::zeros(w, h);
        for optimizer in [Optimizer::InPlace, Optimizer::Stock] {
            let cfg = RefineConfig { optimizer, ..RefineConfig::default() };
            let (flow, rep) = minimize(&mut Energy::from_params(&EnergyParams::default(), &level), &level, init.clone(), &cfg, 5).unwrap();
            assert!(rep.iterations > 0 && rep.energy_end < rep.energy_start, "{optimizer:?}: {rep:?}");
            assert_eq!(rep.energy_start.to_bits(), energy.eval(&level, &init, &mut grad).to_bits(), "{optimizer:?}");
            assert_eq!(rep.energy_end.to_bits(), energy.eval(&level, &flow, &mut grad).to_bits(), "{optimizer:?}");
            let terms: Vec<(String, f64)> = energy.eval_terms(&level, &flow).into_iter().map(|(n, v)| (n.to_string(), v)).collect();
            assert_eq!(rep.terms, terms, "{optimizer:?}");
        }
        // Started at a minimum (flat frames, zero flow: ∇E = 0), the solve stops at once and
        // reports the starting point's energy.
        let flat = crate::energy::Frame::new(crate::plane::Plane::from_vec(w, h, vec![0.5; w * h]));
        let still = Level::new(&flat, &flat);
        let energy = Energy::from_params(&EnergyParams::default(), &still);
        let (flow, rep) = minimize(&mut Energy::from_params(&EnergyParams::default(), &still), &still, Flow::zeros(w, h), &RefineConfig::default(), 5).unwrap();
        assert!(flow.data.iter().all(|&x| x == 0.0));
        assert_eq!(rep.energy_start.to_bits(), rep.energy_end.to_bits());
        assert_eq!(rep.energy_end.to_bits(), energy.eval(&still, &flow, &mut grad).to_bits());
    }
}
