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

/// The two frames of a command that works on one pair: `FIRST SECOND`, or `--pair FIRST SECOND`.
#[derive(Args, Debug)]
pub struct Frames {
    /// The two frames: the flow maps FIRST onto SECOND (PNG, JPEG, PPM/PGM; colour is taken to
    /// luma).
    #[arg(value_names = ["FIRST", "SECOND"], num_args = 2, help_heading = "Input/output")]
    pub frames: Vec<PathBuf>,
    /// The two frames, as a flag (the same as giving them first).
    #[arg(long, num_args = 2, value_names = ["FIRST", "SECOND"], conflicts_with = "frames", help_heading = "Input/output")]
    pub pair: Vec<PathBuf>,
}

impl Frames {
    /// The two frames given, whichever way.
    pub fn get(&self) -> Result<(&Path, &Path)> {
        match (self.frames.as_slice(), self.pair.as_slice()) {
            ([a, b], []) | ([], [a, b]) => Ok((a, b)),
            _ => anyhow::bail!("give the two frames: `FIRST SECOND` (or `--pair FIRST SECOND`)"),
        }
    }

    /// Whether any frame was given.
    pub fn given(&self) -> bool {
        !self.frames.is_empty() || !self.pair.is_empty()
    }
}

/// Frames in, flow (and its picture) out.
#[derive(Args, Debug)]
pub struct PairArgs {
    #[command(flatten)]
    pub frames: Frames,
    /// Output flow: .flo (Middlebury), .png (KITTI 16-bit) or .npy (float32 H×W×2) [default:
    /// flow.flo].
    #[arg(short, long, value_name = "FILE", help_heading = "Input/output")]
    pub out: Option<PathBuf>,
    /// Colour-wheel picture of the flow (.png; with --sequence or --video, no name: one
    /// `<frame>_viz.png` per flow).
    #[arg(long, value_name = "FILE", num_args = 0..=1, help_heading = "Input/output")]
    pub viz: Option<Option<PathBuf>>,
    /// Add a key under the --viz picture: the colour wheel and its scale in pixels.
    #[arg(long, requires = "viz", help_heading = "Input/output")]
    pub viz_key: bool,
    /// Flow magnitude at full saturation in --viz, for a fixed scale across frames [default:
    /// the flow's own largest].
    #[arg(long, value_name = "PX", help_heading = "Input/output")]
    pub max_flow: Option<f32>,
}

impl PairArgs {
    /// The flow's path (-o, or flow.flo).
    pub fn out(&self) -> &Path {
        self.out.as_deref().unwrap_or(Path::new("flow.flo"))
    }

    /// The picture's path, if one was asked for (a bare --viz names none: an error here).
    pub fn viz(&self) -> Result<Option<&Path>> {
        match &self.viz {
            None => Ok(None),
            Some(Some(p)) => Ok(Some(p)),
            Some(None) => anyhow::bail!("--viz needs a file name (FILE.png) for one pair; a bare --viz goes with --sequence or --video"),
        }
    }

    /// Checks every output of the command (-o, --viz and the command's `extra`) against the
    /// inputs (the frames and the command's `inputs`) and each other, before any work.
    pub fn plan(&self, inputs: &[&Path], extra: &[(&str, Option<&PathBuf>, Kind)]) -> Result<Outputs> {
        if let Some(m) = self.max_flow.filter(|m| !(m.is_finite() && *m > 0.0)) {
            anyhow::bail!("--max-flow must be a positive number of pixels, got {m}");
        }
        let (a, b) = self.frames.get()?;
        let mut all: Vec<&Path> = vec![a, b];
        all.extend_from_slice(inputs);
        let mut outs: Vec<(&str, &Path, Kind)> = vec![("-o", self.out(), Kind::Flow)];
        outs.extend(self.viz()?.map(|p| ("--viz", p, Kind::Png)));
        outs.extend(extra.iter().filter_map(|(flag, p, kind)| p.map(|p| (*flag, p.as_path(), *kind))));
        Ok(Outputs::plan(&all, &outs)?)
    }

    /// The two frames as luma: their headers are read first, and frames of different sizes, or
    /// too large for `cfg`'s memory bound, are refused before either is decoded.
    pub fn load(&self, cfg: &RefineConfig) -> Result<(Plane, Plane)> {
        let (a, b) = self.frames.get()?;
        load_pair(a, b, cfg)
    }

    /// Writes the flow to -o and its picture to --viz, staged in `outs` (renamed into place by its
    /// commit, with the command's other outputs).
    pub fn write(&self, outs: &mut Outputs, flow: &Flow) -> Result<()> {
        write_flow(outs, self.out(), flow)?;
        if let Some(p) = self.viz()? {
            outs.write(p, &picture(flow, self.max_flow, self.viz_key)?)?;
        }
        Ok(())
    }
}

/// The PNG bytes of a flow's colour-wheel picture, with its key under it if asked.
pub fn picture(flow: &Flow, max_flow: Option<f32>, key: bool) -> Result<Vec<u8>> {
    let img = viz::colorize(flow, max_flow);
    if !key {
        return Ok(io::image::encode_png(&img)?);
    }
    let scale = max_flow.unwrap_or_else(|| viz::max_magnitude(flow));
    Ok(io::image::encode_png(&image::DynamicImage::ImageRgb8(epiflow::viz_key::with_key(&img.to_rgb8(), scale)))?)
}

/// The PNG bytes of the occlusion mask of a solve's visibility (255 = occluded).
pub fn occlusion_png(width: usize, height: usize, visible: &[f32]) -> Result<Vec<u8>> {
    let occ = Plane::new(width, height, visible.iter().map(|&v| 1.0 - v).collect())?;
    Ok(io::image::encode_gray_png(&occ)?)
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
    if lost > 0 && super::verbosity::normal() {
        eprintln!("warning: {}: {lost} vectors are beyond the ±512 px a KITTI PNG holds and are written as invalid (use .flo or .npy to keep them)", path.display());
    }
    outs.write(path, &io::encode_flow(path, flow)?)?;
    Ok(())
}
