//! `epiflow refine --pair a.png b.png`: flow between two frames, written whole or not at all.

use super::init_args::InitArgs;
use super::solver_args::SolverArgs;
use anyhow::Result;
use clap::Args;
use epiflow::io::{self, atomic};
use epiflow::plane::Plane;
use epiflow::{solver, viz};
use std::path::PathBuf;

/// Arguments of `refine`.
#[derive(Args, Debug)]
pub struct RefineArgs {
    /// The two frames: the flow maps the first onto the second.
    #[arg(long, num_args = 2, value_names = ["FIRST", "SECOND"], required = true)]
    pub pair: Vec<PathBuf>,
    /// Output flow: .flo (Middlebury), .png (KITTI 16-bit) or .npy (float32 H×W×2).
    #[arg(short, long, default_value = "flow.flo")]
    pub out: PathBuf,
    /// Colour-wheel picture of the flow.
    #[arg(long)]
    pub viz: Option<PathBuf>,
    /// Flow magnitude at full saturation in --viz (fixed scale across frames).
    #[arg(long)]
    pub max_flow: Option<f32>,
    /// Occlusion mask PNG (255 = occluded).
    #[arg(long)]
    pub occ: Option<PathBuf>,
    /// Backward flow (second frame onto the first), same formats as --out.
    #[arg(long)]
    pub backward: Option<PathBuf>,
    /// JSON report: per level, energy per term, iterations, evaluations, seconds.
    #[arg(long)]
    pub report: Option<PathBuf>,
    #[command(flatten)]
    pub init: InitArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
}

pub fn run(a: &RefineArgs) -> Result<()> {
    let mut cfg = a.solver.config()?;
    cfg.backward = a.backward.is_some() || a.occ.is_some();
    let first = io::image::load_gray(&a.pair[0])?;
    let second = io::image::load_gray(&a.pair[1])?;
    let (init, init_seconds) = a.init.resolve()?.flow(&first, &second)?;
    let mut r = solver::refine(&first, &second, &cfg, init.as_ref())?;
    r.report.seconds += init_seconds;
    io::write_flow(&a.out, &r.forward)?;
    if let Some(p) = &a.backward {
        io::write_flow(p, &r.backward)?;
    }
    if let Some(p) = &a.viz {
        io::image::write_png(p, &viz::colorize(&r.forward, a.max_flow))?;
    }
    if let Some(p) = &a.occ {
        let occ = Plane::from_vec(first.width, first.height, r.visible.iter().map(|&v| 1.0 - v).collect());
        io::image::write_gray_png(p, &occ)?;
    }
    if let Some(p) = &a.report {
        let doc = serde_json::json!({ "config": cfg, "init": a.init.init, "init_seconds": init_seconds, "report": r.report });
        atomic::write_bytes(p, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    eprintln!(
        "{}x{}: {:.3} s, {} levels, wrote {}",
        first.width,
        first.height,
        r.report.seconds,
        r.report.levels.len(),
        a.out.display()
    );
    Ok(())
}
