//! `epiflow train`: unsupervised training of the network with the solver's energy
//! (photometric + smoothness + epipolar, set by the same flags as `refine`): ∂E/∂flow from the
//! analytic terms is backpropagated through the network. Data: unlabeled pairs under --pairs,
//! or data_synth scenes (--synth; their exact flow is not used).

use super::distill::{synth_source, train_model, SynthArgs};
use super::solver_args::SolverArgs;
use super::train_args::TrainArgs;
use anyhow::{bail, Result};
use clap::Args;
use epiflow::train::{FolderSource, Unsupervised};
use std::path::PathBuf;

/// Arguments of `train`.
#[derive(Args, Debug)]
pub struct TrainCmdArgs {
    /// Folder of unlabeled pairs or sequences.
    #[arg(long)]
    pub pairs: Option<PathBuf>,
    #[command(flatten)]
    pub synth: SynthArgs,
    #[command(flatten)]
    pub train: TrainArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
}

pub fn run(a: &TrainCmdArgs) -> Result<()> {
    let objective = Unsupervised { energy: a.solver.config()?.energy };
    match (&a.pairs, a.synth.synth) {
        (Some(p), false) => train_model(&a.train, &FolderSource::open(p)?, &objective),
        (None, true) => train_model(&a.train, &synth_source(&a.synth, a.train.seed)?, &objective),
        _ => bail!("give either --pairs DIR or --synth"),
    }
}
