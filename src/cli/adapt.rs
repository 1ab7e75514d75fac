//! `epiflow adapt --pair a.png b.png [--steps K]`: test-time adaptation — a copy of the network
//! is fine-tuned on this pair with the unsupervised energy for K steps, then the solver refines
//! from its prediction.

use super::init_args::load_model;
use super::pair_args::PairArgs;
use super::solver_args::SolverArgs;
use anyhow::Result;
use clap::Args;
use epiflow::io::outputs::Kind;
use epiflow::net::weights;
use epiflow::solver;
use epiflow::train::adapt::{adapt, AdaptConfig};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `adapt`.
#[derive(Args, Debug)]
pub struct AdaptArgs {
    #[command(flatten)]
    pub io: PairArgs,
    /// Adaptation steps.
    #[arg(long, default_value_t = 50)]
    pub steps: u64,
    /// Learning rate of the adaptation.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Network weights to start from (default: the built-in model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Also write the adapted weights here.
    #[arg(long)]
    pub save_model: Option<PathBuf>,
    /// Write the adapted network's flow without refining it.
    #[arg(long)]
    pub no_refine: bool,
    /// JSON report: energy per adaptation step, seconds.
    #[arg(long)]
    pub report: Option<PathBuf>,
    #[command(flatten)]
    pub solver: SolverArgs,
}

pub fn run(a: &AdaptArgs) -> Result<()> {
    let cfg = a.solver.config()?;
    anyhow::ensure!(a.lr.is_finite() && a.lr > 0.0, "--lr must be a finite number > 0, got {}", a.lr);
    let inputs: Vec<&Path> = a.model.iter().map(|p| p.as_path()).collect();
    let mut outs = a.io.plan(&inputs, &[("--save-model", a.save_model.as_ref(), Kind::Model), ("--report", a.report.as_ref(), Kind::Json)])?;
    let (first, second) = a.io.load(&cfg)?;
    let model = load_model(a.model.as_deref())?;
    let t0 = Instant::now();
    let ac = AdaptConfig { steps: a.steps, lr: a.lr, energy: cfg.energy.clone() };
    let (adapted, energies) = adapt(&model, &first, &second, &ac)?;
    let adapt_seconds = t0.elapsed().as_secs_f64();
    let init = adapted.net.infer(&adapted.params, &first, &second)?;
    let flow = if a.no_refine { init } else { solver::refine(&first, &second, &cfg, Some(&init))?.forward };
    a.io.write(&mut outs, &flow)?;
    if let Some(p) = &a.save_model {
        outs.write(p, &weights::encode(&adapted, &[])?)?;
    }
    if let Some(p) = &a.report {
        let doc = serde_json::json!({ "steps": a.steps, "lr": a.lr, "energy": energies, "adapt_seconds": adapt_seconds, "seconds": t0.elapsed().as_secs_f64() });
        outs.write(p, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    outs.commit()?;
    let energy = match (energies.first(), energies.last()) {
        (Some(e0), Some(e1)) => format!(" (energy {e0:.5} -> {e1:.5})"),
        _ => String::new(), // --steps 0: the network as it is
    };
    say!("{}x{}: adapted {} steps{energy} in {adapt_seconds:.2} s, total {:.2} s, wrote {}", first.width, first.height, a.steps, t0.elapsed().as_secs_f64(), a.io.out().display());
    Ok(())
}
