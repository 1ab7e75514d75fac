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

/// glibc raises its mmap threshold each time a large block is freed (up to 32 MB); buffers of
/// that size then come from the heap, which is not given back to the system. After the
/// network's inference that left about 135 MB (32 bytes a pixel at 4 Mpx) of dead heap under
/// the solver's peak. A fixed 1 MB threshold keeps every field-sized buffer in a mapping of its
/// own, returned when freed: peak memory at 4 Mpx 1179 → 1044 MB, no measurable time cost.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn fix_mmap_threshold() {
    // SAFETY: mallopt only changes allocator tuning; called first thing in main, before
    // any thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn fix_mmap_threshold() {}

fn main() {
    fix_mmap_threshold();
    let cli = Cli::parse();
    // Every command runs on a rayon worker, so that its many small parallel loops (the
    // network's layers as much as the solver's sweeps) start without a futex round trip from
    // an outside thread each (`solver::refine` does the same for library callers).
    let result = rayon::scope(|_| match &cli.command {
        Command::Refine(a) => cli::refine::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Synth(a) => cli::synth::run(a),
        Command::Segment(a) => cli::segment::run(a),
        Command::Distill(a) => cli::distill::run(a),
        Command::DistillData(a) => cli::distill_data::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Adapt(a) => cli::adapt::run(a),
    });
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
