//! `epiflow refine --pair a.png b.png`: flow between two frames. Every output is checked before
//! the solve and written whole, all of them together, or none.

use super::init_args::InitArgs;
use super::pair_args::{write_flow, PairArgs};
use super::solver_args::{EpipolarArg, SolverArgs};
use anyhow::Result;
use clap::Args;
use epiflow::energy::epipolar::motions::Motions;
use epiflow::energy::epipolar::EpipolarParams;
use epiflow::io::outputs::Kind;
use epiflow::solver;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Arguments of `refine`.
#[derive(Args, Debug)]
pub struct RefineArgs {
    #[command(flatten)]
    pub io: PairArgs,
    /// Occlusion mask PNG (255 = occluded; with --sequence or --video, no name: one
    /// `<frame>_occ.png` per flow).
    #[arg(long, value_name = "FILE", num_args = 0..=1, help_heading = "Input/output")]
    pub occ: Option<Option<PathBuf>>,
    /// Backward flow (second frame onto the first), same formats as --out.
    #[arg(long, help_heading = "Input/output")]
    pub backward: Option<PathBuf>,
    /// JSON report: per level, energy per term, iterations, evaluations, seconds.
    #[arg(long, help_heading = "Input/output")]
    pub report: Option<PathBuf>,
    /// With --motions-json: the motion of every pixel of the first frame (8-bit grayscale,
    /// 255 = none), e.g. `epiflow segment`'s labels or a caller's own masks. Mode `motions` then
    /// holds each pixel to its motion's F on every level, instead of segmenting the flow.
    #[arg(long, requires = "motions_json", help_heading = "Energy")]
    pub motion_labels: Option<PathBuf>,
    /// With --motion-labels: each motion's F, as `epiflow segment --json` writes it.
    #[arg(long, requires = "motion_labels", help_heading = "Energy")]
    pub motions_json: Option<PathBuf>,
    /// A sequence of frames: a folder (its image files whose names hold a number, in the
    /// number's order; other files are skipped) or a pattern such as 'frames/img_*.png'. One flow
    /// per consecutive pair goes to --out-dir, named after the pair's first frame.
    #[arg(long, value_name = "DIR|GLOB", help_heading = "Sequences and video")]
    pub sequence: Option<PathBuf>,
    /// A video (anything FFmpeg reads; needs ffmpeg and ffprobe on PATH), decoded to gray
    /// frames: one flow per consecutive pair to --out-dir, as frame_000000.flo, ….
    #[arg(long, value_name = "FILE", conflicts_with = "sequence", help_heading = "Sequences and video")]
    pub video: Option<PathBuf>,
    /// Folder of the flows of --sequence or --video (made if missing).
    #[arg(long, value_name = "DIR", help_heading = "Sequences and video")]
    pub out_dir: Option<PathBuf>,
    /// With --sequence or --video: skip the pairs whose outputs are all in --out-dir already.
    #[arg(long, help_heading = "Sequences and video")]
    pub resume: bool,
    /// With --sequence or --video: start each pair from the previous pair's flow where that has
    /// the lower energy than the --init start (off by default: see docs/findings.md).
    #[arg(long, help_heading = "Sequences and video")]
    pub warm_start: bool,
    #[command(flatten)]
    pub init: InitArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
}

pub fn run(a: &RefineArgs) -> Result<()> {
    let mut cfg = a.solver.config()?;
    if a.sequence.is_some() || a.video.is_some() {
        return super::sequence::run(a, cfg);
    }
    if a.out_dir.is_some() || a.resume || a.warm_start {
        anyhow::bail!("--out-dir, --resume and --warm-start go with --sequence or --video; one pair's outputs are -o, --viz, --occ, --backward and --report");
    }
    let occ = match &a.occ {
        Some(None) => anyhow::bail!("--occ needs a file name (FILE.png) for one pair; a bare --occ goes with --sequence or --video"),
        Some(Some(p)) => Some(p),
        None => None,
    };
    cfg.backward = a.backward.is_some() || occ.is_some();
    let mut inputs: Vec<&Path> = [&a.motion_labels, &a.motions_json].into_iter().flatten().map(|p| p.as_path()).collect();
    inputs.extend(a.init.inputs());
    let t_read = std::time::Instant::now();
    let mut outs = a.io.plan(&inputs, &[("--backward", a.backward.as_ref(), Kind::Flow), ("--occ", occ, Kind::Png), ("--report", a.report.as_ref(), Kind::Json)])?;
    let (first, second) = a.io.load(&cfg)?;
    let read_seconds = t_read.elapsed().as_secs_f64();
    if let (Some(labels), Some(json)) = (&a.motion_labels, &a.motions_json) {
        // Given motions mean mode `motions`; any other mode asked for is a contradiction.
        anyhow::ensure!(matches!(a.solver.epipolar, None | Some(EpipolarArg::Motions)), "--motion-labels and --motions-json go with --epipolar motions");
        let m = Motions::load(labels, json)?;
        anyhow::ensure!((m.width, m.height) == (first.width, first.height), "{}: the labels are {}x{}, the frames {}x{}", labels.display(), m.width, m.height, first.width, first.height);
        let ep = &mut cfg.energy.epipolar;
        // (`--epipolar-weight` and `--sampson-cut` were applied to the settings already.)
        *ep = EpipolarParams { weight: ep.weight, sampson_cut: ep.sampson_cut, motions: Some(Arc::new(m)), ..EpipolarParams::motions() };
    }
    let (init, init_seconds) = super::init_args::timed(&a.init.resolve()?, &first, &second)?;
    // The levels as they are solved, on a terminal (a 4000×3000 pair takes over a minute).
    let bar = super::verbosity::bar(1, "{msg:>12} {bar:40} {percent:>3}% {elapsed}");
    if !bar.is_hidden() {
        let b = bar.clone();
        cfg.progress = solver::Progress::new(move |phase, done, total| {
            b.set_length(total.max(1));
            b.set_position(done);
            b.set_message(phase.to_string());
        });
    }
    let solved = solver::refine_owned(&first, &second, &cfg, init);
    bar.finish_and_clear();
    let mut r = solved?;
    r.report.seconds += init_seconds;
    let t_write = std::time::Instant::now();
    a.io.write(&mut outs, &r.forward)?;
    if let Some(p) = &a.backward {
        write_flow(&mut outs, p, &r.backward)?;
    }
    if let Some(p) = occ {
        outs.write(p, &super::pair_args::occlusion_png(first.width, first.height, &r.visible)?)?;
    }
    if let Some(p) = &a.report {
        // The write's seconds are those before the report itself (the other outputs' encoding).
        let io = serde_json::json!({ "read_seconds": read_seconds, "write_seconds": t_write.elapsed().as_secs_f64() });
        let doc = serde_json::json!({ "config": cfg, "init": a.init.name(), "init_seconds": init_seconds, "io": io, "phases": r.report.phases(), "report": r.report });
        outs.write(p, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    outs.commit()?;
    // What the re-match did, in a few words: a user who sees the time double learns why.
    let rematch = match &r.report.rematch {
        None => String::new(),
        Some(m) if !m.solved_again => format!(", re-match moved {:.1} % of the pixels (no second solve)", 100.0 * m.moved),
        Some(m) => format!(
            ", re-match moved {:.1} % of the pixels, second solve {}",
            100.0 * m.moved,
            match m.fusion {
                _ if m.taken_at_join => "kept at the join level".to_string(),
                _ if m.taken => "kept".to_string(),
                Some([_, taken]) => format!("fused in ({:.0} % of the pixels{})", 100.0 * taken, if m.fused_at_join { " at the join level" } else { "" }),
                None => "not kept".to_string(),
            }
        ),
    };
    let motions = match &r.report.motions {
        None => String::new(),
        Some(m) if m.motions == 0 => ", no motions to segment (the first solve stands)".into(),
        Some(m) if !m.solved_again => format!(", {} motion segmented (the first solve stands)", m.motions),
        Some(m) => format!(", {} motions segmented, the finest levels solved again under them ({:.2} s)", m.motions, m.seconds),
    };
    let featureless = if r.report.levels.is_empty() { ", featureless frames: zero flow" } else { "" };
    if !super::verbosity::normal() {
        return Ok(());
    }
    eprintln!(
        "{}x{}: {:.3} s, {} levels{rematch}{motions}{featureless}, wrote {}",
        first.width,
        first.height,
        r.report.seconds,
        r.report.levels.len(),
        a.io.out().display()
    );
    Ok(())
}
