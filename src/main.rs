//! `epiflow`: dense optical flow on the CPU.

mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "epiflow", version, about = "Dense optical flow on the CPU (coarse-to-fine variational solver)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Flow between two frames.
    Refine(cli::refine::RefineArgs),
    /// Refine and score every pair of the benchmark layouts under a data root.
    Eval(cli::eval::EvalArgs),
    /// Rigid-motion segmentation by epipolar subspaces.
    Segment(cli::segment::SegmentArgs),
    /// Synthetic pairs with exact flow, occlusion and camera geometry.
    Synth(cli::synth::SynthArgs),
    /// Train the network on the solver's flows (or data_synth's exact flow).
    Distill(cli::distill::DistillArgs),
    /// Run the solver as a teacher over a folder of unlabeled pairs (shardable, resumable).
    DistillData(cli::distill_data::DistillDataArgs),
    /// Unsupervised training of the network with the solver's energy.
    Train(cli::train::TrainCmdArgs),
    /// Test-time adaptation of the network on one pair, then refine.
    Adapt(cli::adapt::AdaptArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Refine(a) => cli::refine::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Synth(a) => cli::synth::run(a),
        Command::Segment(a) => cli::segment::run(a),
        Command::Distill(a) => cli::distill::run(a),
        Command::DistillData(a) => cli::distill_data::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Adapt(a) => cli::adapt::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
