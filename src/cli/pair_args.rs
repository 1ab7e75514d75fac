//! The input pair and the flow outputs shared by `refine` and `adapt`.

use anyhow::Result;
use clap::Args;
use epiflow::flow::Flow;
use epiflow::io;
use epiflow::io::outputs::{Kind, Outputs};
use epiflow::plane::Plane;
use epiflow::solver::{memory, RefineConfig};
use epiflow::viz;
use std::path::{Path, PathBuf};

/// Frames in, flow (and its picture) out.
#[derive(Args, Debug)]
pub struct PairArgs {
    /// The two frames: the flow maps the first onto the second.
    #[arg(long, num_args = 2, value_names = ["FIRST", "SECOND"], required = true)]
    pub pair: Vec<PathBuf>,
    /// Output flow: .flo (Middlebury), .png (KITTI 16-bit) or .npy (float32 H×W×2).
    #[arg(short, long, default_value = "flow.flo")]
    pub out: PathBuf,
    /// Colour-wheel picture of the flow (.png).
    #[arg(long)]
    pub viz: Option<PathBuf>,
    /// Flow magnitude at full saturation in --viz (fixed scale across frames).
    #[arg(long)]
    pub max_flow: Option<f32>,
}

impl PairArgs {
    /// Checks every output of the command (-o, --viz and the command's `extra`) against the
    /// inputs (the frames and the command's `inputs`) and each other, before any work.
    pub fn plan(&self, inputs: &[&Path], extra: &[(&str, Option<&PathBuf>, Kind)]) -> Result<Outputs> {
        if let Some(m) = self.max_flow.filter(|m| !(m.is_finite() && *m > 0.0)) {
            anyhow::bail!("--max-flow must be a positive number of pixels, got {m}");
        }
        let mut all: Vec<&Path> = self.pair.iter().map(|p| p.as_path()).collect();
        all.extend_from_slice(inputs);
        let mut outs: Vec<(&str, &Path, Kind)> = vec![("-o", self.out.as_path(), Kind::Flow)];
        outs.extend(self.viz.as_deref().map(|p| ("--viz", p, Kind::Png)));
        outs.extend(extra.iter().filter_map(|(flag, p, kind)| p.map(|p| (*flag, p.as_path(), *kind))));
        Ok(Outputs::plan(&all, &outs)?)
    }

    /// The two frames as luma: their headers are read first, and frames of different sizes, or
    /// too large for `cfg`'s memory bound, are refused before either is decoded.
    pub fn load(&self, cfg: &RefineConfig) -> Result<(Plane, Plane)> {
        load_pair(&self.pair[0], &self.pair[1], cfg)
    }

    /// Writes the flow to -o and its picture to --viz, staged in `outs` (renamed into place by its
    /// commit, with the command's other outputs).
    pub fn write(&self, outs: &mut Outputs, flow: &Flow) -> Result<()> {
        write_flow(outs, &self.out, flow)?;
        if let Some(p) = &self.viz {
            outs.write(p, &io::image::encode_png(&viz::colorize(flow, self.max_flow))?)?;
        }
        Ok(())
    }
}

/// Two frames, checked from their headers (same size, within `cfg`'s memory bound) before either
/// is decoded.
pub fn load_pair(first: &Path, second: &Path, cfg: &RefineConfig) -> Result<(Plane, Plane)> {
    let (a, b) = (io::image::dimensions(first)?, io::image::dimensions(second)?);
    anyhow::ensure!(a == b, "frames differ in size: {} is {}x{}, {} is {}x{}", first.display(), a.0, a.1, second.display(), b.0, b.1);
    memory::check(a.0, a.1, cfg)?;
    Ok((io::image::load_gray(first)?, io::image::load_gray(second)?))
}

/// Stages a flow in `outs`, saying how many vectors the format could not hold (KITTI PNG keeps
/// ±512 px: those are written as invalid).
pub fn write_flow(outs: &mut Outputs, path: &Path, flow: &Flow) -> Result<()> {
    let lost = io::unrepresentable(path, flow);
    if lost > 0 {
        eprintln!("warning: {}: {lost} vectors are beyond the ±512 px a KITTI PNG holds and are written as invalid (use .flo or .npy to keep them)", path.display());
    }
    outs.write(path, &io::encode_flow(path, flow)?)?;
    Ok(())
}
