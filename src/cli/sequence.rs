//! `epiflow refine --sequence DIR|GLOB --out-dir D` and `--video FILE --out-dir D`: one flow for
//! each consecutive pair of frames, named after the pair's first frame. Each pair's outputs are
//! one transaction (`io::outputs`), so `--resume` skips exactly the pairs whose outputs are all
//! there.

use super::pair_args::write_flow;
use super::refine::RefineArgs;
use super::verbosity;
use anyhow::{bail, Context, Result};
use epiflow::io::outputs::{Kind, Outputs};
use epiflow::io::{self, sequence};
use epiflow::plane::Plane;
use epiflow::solver::{self, memory, RefineConfig};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// Where the frames come from.
enum Source {
    /// Image files, in order.
    Files(Vec<PathBuf>),
    /// A video decoded by ffmpeg to 8-bit gray frames of this size.
    Video { child: Child, width: usize, height: usize },
}

/// One pair's output files.
struct PairOutputs {
    flow: PathBuf,
    viz: Option<PathBuf>,
    occ: Option<PathBuf>,
}

impl PairOutputs {
    fn new(dir: &Path, name: &str, a: &RefineArgs) -> PairOutputs {
        PairOutputs {
            flow: dir.join(format!("{name}.flo")),
            viz: a.io.viz.is_some().then(|| dir.join(format!("{name}_viz.png"))),
            occ: a.occ.is_some().then(|| dir.join(format!("{name}_occ.png"))),
        }
    }

    fn all(&self) -> Vec<(&'static str, &Path, Kind)> {
        let mut v = vec![("flow", self.flow.as_path(), Kind::Flow)];
        v.extend(self.viz.as_deref().map(|p| ("--viz", p, Kind::Png)));
        v.extend(self.occ.as_deref().map(|p| ("--occ", p, Kind::Png)));
        v
    }

    fn done(&self) -> bool {
        self.all().iter().all(|(_, p, _)| p.is_file())
    }
}

pub fn run(a: &RefineArgs, mut cfg: RefineConfig) -> Result<()> {
    let out_dir = a.out_dir.as_deref().context("--sequence and --video write one flow per pair into --out-dir DIR")?;
    if a.io.frames.given() || a.io.out.is_some() || a.backward.is_some() || a.report.is_some() || a.motion_labels.is_some() {
        bail!("--sequence and --video name each pair's outputs after its first frame in --out-dir; FIRST SECOND, -o, --backward, --report and --motion-labels are for one pair");
    }
    if matches!(a.io.viz, Some(Some(_))) || matches!(a.occ, Some(Some(_))) {
        bail!("with --sequence or --video, --viz and --occ take no file name: each pair gets <frame>_viz.png and <frame>_occ.png in --out-dir");
    }
    cfg.backward = a.occ.is_some();
    let init = a.init.resolve()?;
    let mut source = match (&a.sequence, &a.video) {
        (Some(s), None) => Source::Files(sequence::resolve(s)?),
        (None, Some(v)) => open_video(v)?,
        _ => bail!("give --sequence or --video, not both"),
    };
    std::fs::create_dir_all(out_dir).with_context(|| format!("--out-dir {}", out_dir.display()))?;
    let (names, count): (Vec<String>, Option<usize>) = match &source {
        Source::Files(f) => (f.iter().map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()).collect(), Some(f.len() - 1)),
        Source::Video { .. } => (Vec::new(), None),
    };
    let name = |i: usize| names.get(i).cloned().unwrap_or_else(|| format!("frame_{i:06}"));
    let bar = verbosity::bar(count.unwrap_or(0) as u64, "{bar:40} {pos}/{len} pairs, {elapsed} (eta {eta}) {msg}");
    let (mut solved, mut skipped, mut warmed) = (0usize, 0usize, 0usize);
    let mut previous: Option<Plane> = None;
    // The previous pair's flow, for --warm-start (None after a pair skipped by --resume).
    let mut carried: Option<epiflow::flow::Flow> = None;
    let mut index = 0usize;
    loop {
        let Some(frame) = next_frame(&mut source, index, &cfg, previous.as_ref(), a)? else { break };
        if let Some(first) = previous.take() {
            let i = index - 1;
            let outs = PairOutputs::new(out_dir, &name(i), a);
            bar.set_message(name(i));
            if a.resume && outs.done() {
                skipped += 1;
                carried = None;
            } else {
                let t0 = std::time::Instant::now();
                let (flow, warm) = solve_pair(a, &cfg, &init, &first, &frame, &outs, carried.take()).with_context(|| format!("pair {} → {}", name(i), name(index)))?;
                carried = a.warm_start.then_some(flow);
                if warm {
                    warmed += 1;
                }
                solved += 1;
                if verbosity::verbose() {
                    bar.suspend(|| eprintln!("{} → {}: {:.2} s, wrote {}", name(i), name(index), t0.elapsed().as_secs_f64(), outs.flow.display()));
                }
            }
            bar.inc(1);
        }
        previous = Some(frame);
        index += 1;
    }
    bar.finish_and_clear();
    if let Source::Video { mut child, .. } = source {
        let status = child.wait()?;
        if !status.success() {
            bail!("ffmpeg stopped with {status} after {index} frames");
        }
    }
    if index < 2 {
        bail!("{index} frame(s) read: a sequence needs at least 2");
    }
    if verbosity::normal() {
        let warm = if a.warm_start { format!(" ({warmed} from the previous pair's flow)") } else { String::new() };
        eprintln!("{} pairs: {solved} solved{warm}, {skipped} already done; wrote {}", index - 1, out_dir.display());
    }
    Ok(())
}

/// Solves one pair and writes its outputs; returns its flow and whether it started from
/// `previous` (the previous pair's flow, when it has the lower energy than `init`'s start).
#[allow(clippy::too_many_arguments)]
fn solve_pair(a: &RefineArgs, cfg: &RefineConfig, init: &super::init_args::Init, first: &Plane, second: &Plane, outs: &PairOutputs, previous: Option<epiflow::flow::Flow>) -> Result<(epiflow::flow::Flow, bool)> {
    let mut o = Outputs::plan(&[], &outs.all())?;
    let mut start = init.flow(first, second)?;
    let mut warm = false;
    if let Some(p) = previous {
        let e = |f: &epiflow::flow::Flow| solver::start_energy(first, second, f, cfg);
        let zero = epiflow::flow::Flow::zeros(first.width, first.height);
        if e(&p) < e(start.as_ref().unwrap_or(&zero)) {
            (start, warm) = (Some(p), true);
        }
    }
    let r = solver::refine_owned(first, second, cfg, start)?;
    write_flow(&mut o, &outs.flow, &r.forward)?;
    if let Some(p) = &outs.viz {
        o.write(p, &super::pair_args::picture(&r.forward, a.io.max_flow, a.io.viz_key)?)?;
    }
    if let Some(p) = &outs.occ {
        o.write(p, &super::pair_args::occlusion_png(first.width, first.height, &r.visible)?)?;
    }
    o.commit()?;
    Ok((r.forward, warm))
}

/// Frame `index` of the source (None at its end). A file is checked from its header against the
/// previous frame's size and the memory bound before it is decoded.
fn next_frame(source: &mut Source, index: usize, cfg: &RefineConfig, previous: Option<&Plane>, a: &RefineArgs) -> Result<Option<Plane>> {
    match source {
        Source::Files(files) => {
            let Some(path) = files.get(index) else { return Ok(None) };
            let (w, h) = io::image::dimensions(path)?;
            if let Some(p) = previous.filter(|p| (p.width, p.height) != (w, h)) {
                bail!("{}: {w}x{h}, the frames before it are {}x{}", path.display(), p.width, p.height);
            }
            if previous.is_none() {
                memory::check(w, h, cfg)?;
            }
            Ok(Some(io::image::load_gray(path)?))
        }
        Source::Video { child, width, height } => {
            if index == 0 {
                memory::check(*width, *height, cfg)?;
            }
            let n = *width * *height;
            let mut buf = vec![0u8; n];
            let out = child.stdout.as_mut().context("ffmpeg's output")?;
            let mut got = 0;
            while got < n {
                match out.read(&mut buf[got..])? {
                    0 if got == 0 => return Ok(None),
                    0 => bail!("{}: the video ended inside frame {index}", a.video.as_deref().unwrap_or(Path::new("")).display()),
                    k => got += k,
                }
            }
            // The same scale as an 8-bit PNG frame's luma (`io::image::to_gray`).
            Ok(Some(Plane::new(*width, *height, buf.iter().map(|&b| b as f32 / 255.0).collect())?))
        }
    }
}

/// Starts ffmpeg decoding `path` to raw 8-bit gray frames on a pipe, after ffprobe has read the
/// size (checked against the memory bound before the first frame is decoded, in `next_frame`).
fn open_video(path: &Path) -> Result<Source> {
    if !path.is_file() {
        bail!("--video {}: no such file", path.display());
    }
    let missing = |tool: &str| format!("{tool} was not found on PATH: video input needs FFmpeg (for example `apt-get install ffmpeg`, or `brew install ffmpeg`)");
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries", "stream=width,height", "-of", "csv=p=0:s=x"])
        .arg(path)
        .output()
        .map_err(|e| if e.kind() == std::io::ErrorKind::NotFound { anyhow::anyhow!(missing("ffprobe")) } else { e.into() })?;
    let text = String::from_utf8_lossy(&probe.stdout);
    let dims = text.trim().split_once('x').and_then(|(w, h)| Some((w.trim().parse::<usize>().ok()?, h.trim().parse::<usize>().ok()?)));
    let Some((width, height)) = dims.filter(|_| probe.status.success()) else {
        bail!("--video {}: ffprobe found no video stream ({})", path.display(), String::from_utf8_lossy(&probe.stderr).trim());
    };
    if width < solver::coarse_to_fine::MIN_SIDE || height < solver::coarse_to_fine::MIN_SIDE || width * height > io::image::MAX_PIXELS as usize {
        bail!("--video {}: frames of {width}x{height} are outside what the solver takes", path.display());
    }
    let child = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args(["-map", "0:v:0", "-f", "rawvideo", "-pix_fmt", "gray", "-"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| if e.kind() == std::io::ErrorKind::NotFound { anyhow::anyhow!(missing("ffmpeg")) } else { e.into() })?;
    Ok(Source::Video { child, width, height })
}
