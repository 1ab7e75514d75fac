//! `epiflow`: dense optical flow on the CPU.

mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "epiflow",
    version,
    about = "Dense optical flow on the CPU (coarse-to-fine variational solver)",
    after_help = "Each command's developer settings are listed by `epiflow COMMAND --help-all`."
)]
struct Cli {
    /// Worker threads (default: one per core).
    #[arg(long, global = true, value_name = "N")]
    threads: Option<usize>,
    /// Print only errors.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// Print more of what each step does.
    #[arg(short, long, global = true)]
    verbose: bool,
    #[command(subcommand)]
    command: Command,
}

/// `epiflow COMMAND --help-all` (or `epiflow help COMMAND --all`): the command's help with its
/// hidden developer settings shown. Handled before parsing, since those settings stay hidden from
/// `--help`.
fn help_all(args: &[String]) -> Option<String> {
    let all = args.iter().any(|a| a == "--help-all") || (args.get(1).map(String::as_str) == Some("help") && args.iter().any(|a| a == "--all"));
    if !all {
        return None;
    }
    let name = args.iter().skip(1).find(|a| !a.starts_with('-') && *a != "help")?;
    let mut cmd = <Cli as clap::CommandFactory>::command();
    let sub = cmd.find_subcommand_mut(name)?.clone();
    let mut sub = sub.mut_args(|a| a.hide(false)).bin_name(format!("epiflow {name}"));
    Some(sub.render_long_help().to_string())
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

/// glibc's tuning for the solver's allocation pattern: every level allocates its fields afresh,
/// and each freed buffer's pages, handed back to the system, are faulted in again (zeroed) by the
/// next level's. Set first thing in main, before any thread exists:
/// - a fixed 1 MB mmap threshold (glibc raises it each time a large block is freed, up to
///   32 MB): every field-sized buffer lives in a mapping of its own, returned when freed. With the
///   raised threshold the network's inference left about 135 MB (32 bytes a pixel at 4 Mpx) of
///   dead heap under the solver's peak: peak memory at 4 Mpx 1179 → 1044 MB, no measurable time
///   cost;
/// - 64 MB of top pad: the heap (the buffers under 1 MB: the coarse levels' fields, the
///   row-sized scratch) keeps that much free memory at its top instead of trimming it back at
///   each free. Urban2 took 124 k page faults, 0.25–0.34 s of system time in a 1.7 s run;
/// - one arena: rayon's workers share the main heap, so that memory freed by one is reused by
///   the other. With the top pad on two arenas, each kept its own: 592×444 peak 76 → 102 MB.
///
/// Measured by GLIBC_TUNABLES on the same settings, median of 3 runs each: data_synth 592×444
/// 1.26 → 1.13 s (system time 0.22 → 0.07 s, peak 76 → 76 MB); Urban2 1.70 → 1.52 s. In the
/// binary, interleaved with the one before, median of 4–6 runs: RubberWhale 1.070 → 1.020 s,
/// Grove3 1.825 → 1.665 s; Urban2's page faults 124 k → 20.7 k. A program that calls
/// `solver::refine` as a library gets none of this unless its own main sets the same.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn tune_allocator() {
    // SAFETY: mallopt only changes allocator tuning; called first thing in main, before
    // any thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
        libc::mallopt(libc::M_ARENA_MAX, 1);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn tune_allocator() {}

fn main() {
    tune_allocator();
    let args: Vec<String> = std::env::args().collect();
    if let Some(text) = help_all(&args) {
        print!("{text}");
        return;
    }
    let cli = Cli::parse();
    cli::verbosity::set(if cli.quiet { 0 } else if cli.verbose { 2 } else { 1 });
    if let Some(n) = cli.threads {
        if n == 0 || n > 1024 {
            eprintln!("error: --threads must be within 1..=1024, got {n}");
            std::process::exit(1);
        }
        if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
            eprintln!("error: cannot start {n} threads: {e}");
            std::process::exit(1);
        }
    }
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
