//! `epiflow synth`: synthetic pairs with exact ground truth, one folder per pair in the layout
//! `eval` reads: `frame1.png`, `frame2.png`, `flow.flo`, `occ.png` (255 = occluded), `scene.json`
//! (K, R, t and every F), `pair.json` (file roles, for other tools), and `extra/` with the backward
//! flow, its occlusion mask and the motion labels.

use anyhow::{bail, Result};
use clap::Args;
use data_synth::generate_with_photos;
pub use epiflow::synth::{leaves_bank, MAX_INDEX};
use epiflow::synth::SynthSettings;
use epiflow::flow::Flow;
use epiflow::eval::datasets;
use epiflow::io::{self, atomic, flo};
use epiflow::io::atomic::TempFolder;
use epiflow::plane::Plane;
use image::{DynamicImage, GrayImage};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Arguments of `synth`.
#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output folder.
    #[arg(short, long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of pairs.
    #[arg(long, default_value_t = 10)]
    pub count: u64,
    /// Width.
    #[arg(long, default_value_t = 512)]
    pub width: usize,
    /// Height.
    #[arg(long, default_value_t = 384)]
    pub height: usize,
    /// Seed of the stream (pair i is the same for a seed whatever --count is).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Moving objects per scene: "K" or "MIN-MAX".
    #[arg(long, default_value = "0-3")]
    pub objects: String,
    /// Scale of camera and object motion (1 = default ranges).
    #[arg(long, default_value_t = 1.0)]
    pub motion: f64,
    /// Apply photometric nuisances (gain, bias, vignetting, blur, noise).
    #[arg(long)]
    pub nuisances: bool,
    /// Index of the first pair.
    #[arg(long, default_value_t = 0)]
    pub start: u64,
    /// Keep the pair folders already complete under --out (a stopped run continued); without
    /// it, existing pair folders are replaced.
    #[arg(long)]
    pub resume: bool,
    /// Folder of photographs (PNG, JPEG, PPM) to texture about half of the surfaces with.
    #[arg(long)]
    pub textures: Option<PathBuf>,
    /// Add N dead-leaves tiles (sharp-edged occluding discs, `data_synth::leaves`) to the
    /// photo textures; with no --textures, about half of the surfaces get one of them.
    #[arg(long, default_value_t = 0)]
    pub leaves: usize,
    /// Distance range of the background wall, "MIN-MAX" in world units (the camera moves up to
    /// 0.4 units, so nearer walls mean larger flow).
    #[arg(long, default_value = "8-14")]
    pub depth: String,
    /// Rectified stereo pairs: the second camera moved sideways along its x axis, no rotation,
    /// nothing moving (the objects stand still), so the flow is (−disparity, 0).
    #[arg(long)]
    pub stereo: bool,
}

fn depth_range(s: &str) -> Result<(f64, f64)> {
    let bad = || anyhow::anyhow!("--depth: '{s}' is not MIN-MAX with 3 <= MIN <= MAX <= 1000");
    let (a, b) = s.split_once('-').ok_or_else(bad)?;
    let (a, b): (f64, f64) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
    if !(3.0..=1000.0).contains(&a) || !(a..=1000.0).contains(&b) {
        return Err(bad());
    }
    Ok((a, b))
}

fn range(s: &str) -> Result<(usize, usize)> {
    let parse = |x: &str| x.trim().parse::<usize>().map_err(|_| anyhow::anyhow!("--objects: '{s}' is not K or MIN-MAX"));
    let r = match s.split_once('-') {
        Some((a, b)) => (parse(a)?, parse(b)?),
        None => (parse(s)?, parse(s)?),
    };
    if r.0 > r.1 || r.1 > 20 {
        bail!("--objects: range {s} must satisfy MIN <= MAX <= 20");
    }
    Ok(r)
}

/// The 8-bit gray PNG of a mask or label image.
fn gray_png(w: usize, h: usize, data: Vec<u8>) -> Result<Vec<u8>> {
    let img = GrayImage::from_raw(w as u32, h as u32, data).ok_or_else(|| anyhow::anyhow!("image size"))?;
    Ok(io::image::encode_png(&DynamicImage::ImageLuma8(img))?)
}

/// The files of a pair folder besides [`datasets::SYNTH_FILES`].
const EXTRA_FILES: [&str; 3] = ["extra/flow_backward.flo", "extra/occ_backward.png", "extra/labels.png"];

/// Whether `dir` holds every file of a pair.
fn complete(dir: &Path) -> bool {
    datasets::SYNTH_FILES.iter().chain(&EXTRA_FILES).all(|f| dir.join(f).is_file())
}

/// Writes one pair's files into its temporary folder (unsynced: [`TempFolder::commit`] syncs).
fn write_pair(dir: &mut TempFolder, s: data_synth::Sample, w: usize, h: usize) -> Result<()> {
    let mask = |m: &[bool]| m.iter().map(|&o| if o { 255 } else { 0 }).collect::<Vec<u8>>();
    dir.write("frame1.png", &io::image::encode_gray_png(&Plane::new(w, h, s.frame1)?)?)?;
    dir.write("frame2.png", &io::image::encode_gray_png(&Plane::new(w, h, s.frame2)?)?)?;
    dir.write("flow.flo", &flo::encode(&Flow::new(w, h, s.forward)?))?;
    dir.write("extra/flow_backward.flo", &flo::encode(&Flow::new(w, h, s.backward)?))?;
    dir.write("occ.png", &gray_png(w, h, mask(&s.occluded))?)?;
    dir.write("extra/occ_backward.png", &gray_png(w, h, mask(&s.occluded_backward))?)?;
    dir.write("extra/labels.png", &gray_png(w, h, s.labels)?)?;
    dir.write("scene.json", serde_json::to_string_pretty(&s.meta)?.as_bytes())?;
    let pair = serde_json::json!({"frame1": "frame1.png", "frame2": "frame2.png", "gt": "flow.flo", "noc": "occ.png", "noc_kind": "occ"});
    dir.write("pair.json", serde_json::to_string_pretty(&pair)?.as_bytes())?;
    Ok(())
}

pub fn run(a: &SynthArgs) -> Result<()> {
    let settings = SynthSettings {
        width: a.width,
        height: a.height,
        objects: range(&a.objects)?,
        motion: a.motion,
        nuisances: a.nuisances,
        depth: depth_range(&a.depth)?,
        stereo: a.stereo,
        textures: a.textures.clone(),
        leaves: a.leaves,
    };
    // The library names its settings; here they are flags.
    let (cfg, photos) = settings.config(a.seed).map_err(|e| match e {
        epiflow::Error::Invalid(m) => anyhow::anyhow!("--{}", m.replace("width and height", "width and --height")),
        e => e.into(),
    })?;
    let end = a.start.checked_add(a.count).filter(|&e| e <= MAX_INDEX + 1).ok_or_else(|| anyhow::anyhow!("--start {} --count {} runs past the last pair index, {MAX_INDEX}", a.start, a.count))?;
    std::fs::create_dir_all(&a.out).map_err(|e| anyhow::anyhow!("--out {}: {e}", a.out.display()))?;
    let bar = super::verbosity::bar(a.count, "{bar:40} {pos}/{len} pairs, {elapsed} (eta {eta})");
    let kept = std::sync::atomic::AtomicU64::new(0);
    // A stopped run's hidden temporaries are removed once, here, not per pair.
    atomic::sweep_folder(&a.out);
    // The pairs are rendered and encoded on the thread pool; one more thread syncs each finished
    // folder and renames it into place, so that no core waits for the disk. A folder is renamed
    // only once whole (a stopped run leaves no half pair for `eval` to score). The queue is
    // bounded: rendering runs at most a few pairs ahead of the disk.
    let (send, receive) = std::sync::mpsc::sync_channel::<TempFolder>(2 * rayon::current_num_threads());
    let failed = std::sync::atomic::AtomicBool::new(false);
    let committed = std::thread::scope(|scope| -> Result<()> {
        let committer = scope.spawn(|| -> Result<()> {
            let mut first_error = None;
            for folder in receive {
                // After an error, the folders still queued are dropped (removed), not committed.
                if first_error.is_none() {
                    match folder.commit() {
                        Ok(()) => bar.inc(1),
                        Err(e) => {
                            failed.store(true, std::sync::atomic::Ordering::Relaxed);
                            first_error = Some(e);
                        }
                    }
                }
            }
            first_error.map_or(Ok(()), |e| Err(e.into()))
        });
        let rendered = (a.start..end).into_par_iter().try_for_each_with(send, |send, i| -> Result<()> {
            if failed.load(std::sync::atomic::Ordering::Relaxed) {
                bail!("stopped after a write error");
            }
            let dir = a.out.join(format!("{i:06}"));
            if a.resume && complete(&dir) {
                kept.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                bar.inc(1);
                return Ok(());
            }
            let s = generate_with_photos(&cfg, a.seed, i, &photos);
            let mut folder = TempFolder::new(&dir)?;
            write_pair(&mut folder, s, a.width, a.height)?;
            send.send(folder).map_err(|_| anyhow::anyhow!("stopped after a write error"))?;
            Ok(())
        });
        // The committer's error is the cause; the renderers' "stopped" follows from it.
        let committed = committer.join().map_err(|_| anyhow::anyhow!("the folder committer panicked"))?;
        committed.and(rendered)
    });
    committed?;
    bar.finish_and_clear();
    let kept = kept.into_inner();
    say!("wrote {} pairs to {}{}", a.count - kept, a.out.display(), if kept > 0 { format!(" ({kept} complete ones kept)") } else { String::new() });
    Ok(())
}
