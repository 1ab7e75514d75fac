//! The input pair and the flow outputs shared by `refine` and `adapt`.

use anyhow::Result;
use clap::Args;
use epiflow::flow::Flow;
use epiflow::io;
use epiflow::plane::Plane;
use epiflow::viz;
use std::path::PathBuf;

/// Frames in, flow (and its picture) out.
#[derive(Args, Debug)]
pub struct PairArgs {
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
}

impl PairArgs {
    /// The two frames as luma (after checking the other arguments, so that a bad one costs no
    /// solve).
    pub fn load(&self) -> Result<(Plane, Plane)> {
        if let Some(m) = self.max_flow.filter(|m| !(m.is_finite() && *m > 0.0)) {
            anyhow::bail!("--max-flow must be a positive number of pixels, got {m}");
        }
        Ok((io::image::load_gray(&self.pair[0])?, io::image::load_gray(&self.pair[1])?))
    }

    /// Writes the flow to --out and its picture to --viz (each file whole or not at all).
    pub fn write(&self, flow: &Flow) -> Result<()> {
        io::write_flow(&self.out, flow)?;
        if let Some(p) = &self.viz {
            io::image::write_png(p, &viz::colorize(flow, self.max_flow))?;
        }
        Ok(())
    }
}
