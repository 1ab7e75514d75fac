//! `epiflow segment --pair a.png b.png`: rigid-motion segmentation by epipolar subspaces
//! (paper Fig. 2): a label PNG (0 = largest motion, every pixel labelled), an overlay, and each
//! motion's fundamental matrix as JSON.

use super::init_args::InitArgs;
use super::solver_args::SolverArgs;
use anyhow::{Context, Result};
use clap::Args;
use epiflow::io;
use epiflow::io::outputs::{Kind, Outputs};
use super::pair_args::load_pair;
use epiflow::segment::frames::{segment_config, segment_frames, GivenFlow};
use epiflow::segment::SegmentParams;
use epiflow::solver;
use image::{DynamicImage, GrayImage, RgbImage};
use std::path::{Path, PathBuf};

/// Arguments of `segment`.
#[derive(Args, Debug)]
pub struct SegmentArgs {
    #[command(flatten)]
    pub frames: super::pair_args::Frames,
    /// Segment this forward flow as it is instead of refining one (.flo, KITTI .png, .npy).
    #[arg(long)]
    pub flow: Option<PathBuf>,
    /// With --flow: the backward flow, for the forward-backward occlusion check (without it,
    /// every pixel whose flow stays in the frame is segmented).
    #[arg(long, requires = "flow")]
    pub flow_backward: Option<PathBuf>,
    /// Label image (PNG, gray level = motion id, 0 the largest; occluded pixels take their
    /// neighbours' motion).
    #[arg(short, long, default_value = "labels.png")]
    pub out: PathBuf,
    /// Colour overlay of the labels on the first frame.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Each motion's F (and pixel count) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Number of motions (default: from the eigengap).
    #[arg(long)]
    pub motions: Option<usize>,
    /// Sampled points for the self-expression.
    #[arg(long, default_value_t = 800)]
    pub samples: usize,
    /// λ of the self-expression C* = (I + λHᵀH)⁻¹λHᵀH.
    #[arg(long, default_value_t = 10.0)]
    pub lambda: f64,
    /// Cost of a motion, as the mean Sampson residual (px) over the labelled pixels it must
    /// save to be kept (when --motions is not given).
    #[arg(long, default_value_t = SegmentParams::default().motion_cost)]
    pub motion_cost: f64,
    /// Price (px of residual) of a label boundary between two pixels of equal intensity; an
    /// image edge makes it cheaper.
    #[arg(long, default_value_t = SegmentParams::default().boundary)]
    pub boundary: f64,
    /// Largest frame (pixels) whose motions are searched at full resolution; a larger one
    /// searches them on a grid of every s-th pixel (at most this many nodes), then labels
    /// every pixel.
    #[arg(long, default_value_t = SegmentParams::default().max_pixels)]
    pub max_pixels: usize,
    /// Each motion's F is refitted to its pixels at least this far (px) from another motion's,
    /// away from the flow's halos along the boundaries (0: to all of its pixels).
    #[arg(long, default_value_t = SegmentParams::default().interior_px)]
    pub interior_px: f64,
    #[command(flatten)]
    pub init: InitArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
}

const COLOURS: [[u8; 3]; 8] = [[230, 25, 75], [60, 180, 75], [0, 130, 200], [245, 130, 48], [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60]];

pub fn run(a: &SegmentArgs) -> Result<()> {
    let params = SegmentParams { samples: a.samples, lambda: a.lambda, motions: a.motions, motion_cost: a.motion_cost, boundary: a.boundary, max_pixels: a.max_pixels, interior_px: a.interior_px, ..Default::default() };
    params.validate()?;
    let cfg = segment_config(&a.solver.config()?, a.solver.epipolar.is_some());
    if a.flow.is_some() && a.init.given() {
        anyhow::bail!("--init and --model start a solve, and --flow segments a given flow without one: give one or the other");
    }
    let (f1, f2) = a.frames.get()?;
    let mut inputs: Vec<&Path> = [f1, f2].into_iter().chain([&a.flow, &a.flow_backward].into_iter().flatten().map(|p| p.as_path())).collect();
    inputs.extend(a.init.inputs());
    let outputs: Vec<(&str, &Path, Kind)> = [("-o", Some(&a.out)), ("--overlay", a.overlay.as_ref())]
        .into_iter()
        .filter_map(|(f, p)| p.map(|p| (f, p.as_path(), Kind::Png)))
        .chain(a.json.as_deref().map(|p| ("--json", p, Kind::Json)))
        .collect();
    let mut outs = Outputs::plan(&inputs, &outputs)?;
    let (first, second) = load_pair(f1, f2, &cfg)?;
    // A given flow passes the checks refine makes of an initial flow (the frames' size, finite).
    let read = |p: &PathBuf, what: &str| -> Result<epiflow::flow::Flow> {
        let f = io::read_flow(p).with_context(|| format!("reading {what}"))?.0;
        solver::check_inputs(&first, &second, Some(&f)).with_context(|| what.to_string())?;
        Ok(f)
    };
    let forward = a.flow.as_ref().map(|p| read(p, "--flow")).transpose()?;
    let backward = a.flow_backward.as_ref().map(|p| read(p, "--flow-backward")).transpose()?;
    let given = forward.as_ref().map(|forward| GivenFlow { forward, backward: backward.as_ref() });
    let start = if given.is_some() { epiflow::Start::Zero } else { a.init.resolve()? };
    let (_, s) = segment_frames(&first, &second, given, &cfg, &start, &params)?;
    let (w, h) = (first.width as u32, first.height as u32);
    let gray = GrayImage::from_raw(w, h, s.labels.clone()).context("label image size")?;
    outs.write(&a.out, &io::image::encode_png(&DynamicImage::ImageLuma8(gray))?)?;
    if let Some(p) = &a.overlay {
        let mut img = RgbImage::new(w, h);
        for (i, px) in img.pixels_mut().enumerate() {
            let g = first.data[i].clamp(0.0, 1.0) * 255.0;
            let c = COLOURS[s.labels[i] as usize % COLOURS.len()];
            *px = image::Rgb(std::array::from_fn(|k| (0.5 * g + 0.5 * c[k] as f32) as u8));
        }
        outs.write(p, &io::image::encode_png(&DynamicImage::ImageRgb8(img))?)?;
    }
    let counts: Vec<usize> = (0..s.fundamentals.len()).map(|k| s.labels.iter().filter(|&&l| l as usize == k).count()).collect();
    if let Some(p) = &a.json {
        let motions: Vec<_> = s
            .fundamentals
            .iter()
            .zip(&counts)
            .enumerate()
            .map(|(k, (f, c))| serde_json::json!({"label": k, "pixels": c, "F": [[f[(0,0)], f[(0,1)], f[(0,2)]], [f[(1,0)], f[(1,1)], f[(1,2)]], [f[(2,0)], f[(2,1)], f[(2,2)]]]}))
            .collect();
        let doc = serde_json::json!({"motions": motions, "laplacian_spectrum": &s.spectrum[..s.spectrum.len().min(8)]});
        outs.write(p, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    outs.commit()?;
    say!("{} motions; pixels per motion {:?}; wrote {}", s.fundamentals.len(), counts, a.out.display());
    Ok(())
}
