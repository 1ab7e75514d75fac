//! The solver as a pseudo-label factory (`epiflow distill-data`): pairs found under a folder,
//! split into shards without coordination, each pair's forward and backward flow, occlusion and
//! confidence written whole, and one manifest line per finished pair.
//!
//! Pairs: in every folder (recursively), the images in natural order, consecutive frames paired
//! (a folder of two images is one pair, a sequence of n frames gives n − 1). Images whose names
//! say they are not frames (occ, mask, flow, conf, label, disp, viz) are skipped. Shard i of n
//! takes the pairs whose position in the sorted list is ≡ i (mod n): any scheduler's array index
//! can be the shard, and the union of all shards is every pair exactly once.
//!
//! Confidence, per pixel of the first frame: the mean over the 7×7 window around it of
//!   k(y) = exp(−|δ(y)|²/2σ²) · exp(−r(y)/ρ),
//! times inside(x), with δ the forward-backward residual (σ = 1 px), r the final photometric
//! residual |I₂(y + V) − I₁(y)| (ρ = CONFIDENCE_RHO) and inside = 0 where x + V leaves the frame.
//! The window mean is what ranks the errors best (`epiflow eval --confidence`, sparsification
//! AUSE over all of ../shared/data): a wrong flow is rarely wrong at one pixel alone, while a
//! single pixel's consistency can be good by chance; see `CONFIDENCE_RADIUS`.

use serde::{Deserialize, Serialize};
use crate::energy::occlusion::{consistency, visibility, OcclusionCheck};
use crate::error::{Error, Result};
use crate::eval::datasets::{is_image, natural_key};
use crate::flow::Flow;
use crate::io;
use crate::plane::{box_sum, Plane};
use crate::solver::{refine_owned, RefineConfig};
use crate::warp::Warped;
use std::path::{Path, PathBuf};

/// One line of a distill-data manifest (paths relative to the manifest's folder, except the
/// frames, which are where they were read). It holds no time or host: the same pairs and settings
/// give the same manifest, byte for byte, however the work was spread.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ManifestEntry {
    /// The pair's id (its path under --pairs, with the frame names).
    pub id: String,
    /// First frame.
    pub frame1: PathBuf,
    /// Second frame.
    pub frame2: PathBuf,
    /// Forward flow (.flo).
    pub forward: PathBuf,
    /// Backward flow (.flo).
    pub backward: PathBuf,
    /// Occlusion mask (PNG, 255 = occluded).
    pub occlusion: PathBuf,
    /// Confidence (8-bit PNG, 255 = 1).
    pub confidence: PathBuf,
    /// Frame size.
    pub width: usize,
    /// Frame size.
    pub height: usize,
    /// Mean confidence.
    pub mean_confidence: f64,
}

/// One unlabeled pair.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PairPaths {
    /// Stable id: the folder relative to the root, and the two frames' stems.
    pub id: String,
    /// Output folder, relative to the output root.
    pub dir: PathBuf,
    /// First frame.
    pub first: PathBuf,
    /// Second frame.
    pub second: PathBuf,
}

fn not_a_frame(p: &Path) -> bool {
    let stem = p.file_stem().map(|s| s.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    ["occ", "mask", "flow", "conf", "label", "disp", "viz"].iter().any(|k| stem.contains(k))
}

fn walk(root: &Path, dir: &Path, out: &mut Vec<PairPaths>) -> Result<()> {
    let mut files = Vec::new();
    let mut dirs = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if p.is_dir() {
            dirs.push(p);
        } else if is_image(&p) && !not_a_frame(&p) {
            files.push(p);
        }
    }
    let key = |p: &PathBuf| natural_key(&p.file_name().unwrap_or_default().to_string_lossy());
    // The folder's one sequence (`io::sequence`): Middlebury's frame10_color.png is not paired
    // with frame10.png.
    let files = crate::io::sequence::frames_in(&files);
    dirs.sort_by_key(key);
    let rel = dir.strip_prefix(root).unwrap_or(dir).to_path_buf();
    for w in files.windows(2) {
        let stem = |p: &Path| p.file_stem().unwrap_or_default().to_string_lossy().into_owned();
        let (a, b) = (stem(&w[0]), stem(&w[1]));
        let reldir = rel.to_string_lossy().replace('\\', "/");
        let id = if reldir.is_empty() { format!("{a}__{b}") } else { format!("{reldir}/{a}__{b}") };
        out.push(PairPaths { id, dir: rel.join(&a), first: w[0].clone(), second: w[1].clone() });
    }
    for d in dirs {
        walk(root, &d, out)?;
    }
    Ok(())
}

/// Every pair under `root`, sorted by id.
pub fn discover(root: &Path) -> Result<Vec<PairPaths>> {
    if !root.is_dir() {
        return Err(Error::Invalid(format!("{}: not a folder", root.display())));
    }
    let mut out = Vec::new();
    walk(root, root, &mut out)?;
    out.sort_by_key(|p| natural_key(&p.id));
    Ok(out)
}

/// The pairs of shard `index` of `count`.
pub fn shard(pairs: Vec<PairPaths>, index: usize, count: usize) -> Vec<PairPaths> {
    pairs.into_iter().enumerate().filter(|(k, _)| k % count == index).map(|(_, p)| p).collect()
}

/// ρ of the photometric factor (intensities in [0, 1]). Measured with the 7×7 window, mean AUSE
/// ratio to the old pointwise confidence (ρ 0.05, no window) over the 7 data groups: ρ 0.05 0.961
/// (Yosemite +27 %), 0.1 0.921, 0.2 0.884, 0.3 0.862, 0.5 0.837 (no group worse), ∞ (forward-
/// backward alone) 0.763 but the KITTI stereo pair +18 %.
pub const CONFIDENCE_RHO: f32 = 0.5;

/// Radius of the window the per-pixel consistency is averaged over (ρ 0.2: radius 2 / 3 / 5 gave
/// mean AUSE ratios 0.892 / 0.884 / 0.875, 5 worse on Chairs; 3 kept).
pub const CONFIDENCE_RADIUS: usize = 3;

/// Per-pixel confidence of a forward flow (see the module notes).
pub fn confidence(first: &Plane, second: &Plane, fwd: &Flow, bwd: &Flow) -> Vec<f32> {
    confidence_with(first, second, fwd, bwd, CONFIDENCE_RHO, CONFIDENCE_RADIUS)
}

/// [`confidence`] with its photometric ρ (∞: forward-backward consistency alone) and window radius.
pub fn confidence_with(first: &Plane, second: &Plane, fwd: &Flow, bwd: &Flow, rho: f32, radius: usize) -> Vec<f32> {
    let (w, h) = (first.width, first.height);
    let warped = Warped::new(second, fwd);
    let k: Vec<f64> = consistency(fwd, bwd)
        .iter()
        .enumerate()
        .map(|(i, &(d2, _))| {
            let r = (warped.value[i] - first.data[i]).abs();
            ((-d2 / 2.0).exp() * (-r / rho).exp()) as f64
        })
        .collect();
    let sum = box_sum(&k, w, h, radius);
    let count = box_sum(&vec![1.0; w * h], w, h, radius);
    // A window without a single change of intensity holds nothing that measured the flow there:
    // whatever the solver returned is interpolation, and it gets no confidence.
    let d = &first.data;
    let changes: Vec<f64> = (0..w * h).map(|i| ((i % w + 1 < w && d[i + 1] != d[i]) || (i + w < w * h && d[i + w] != d[i])) as u8 as f64).collect();
    let texture = box_sum(&changes, w, h, radius);
    (0..w * h).map(|i| if texture[i] > 0.0 { warped.inside[i] * (sum[i] / count[i]) as f32 } else { 0.0 }).collect()
}

/// The solver's initial flow for a pair (None: zero).
pub type Initialiser<'a> = &'a (dyn Fn(&Plane, &Plane) -> Result<Option<Flow>> + Sync);

/// The teacher's labels for one pair: what `distill-data` writes.
#[derive(Clone, Debug)]
pub struct Labels {
    /// Forward flow.
    pub forward: Flow,
    /// Backward flow.
    pub backward: Flow,
    /// Occlusion of each pixel of the first frame, 0 or 1 (the paper's forward-backward test).
    pub occlusion: Vec<f32>,
    /// Confidence of each forward vector, in [0, 1] ([`confidence`]).
    pub confidence: Vec<f32>,
}

impl Labels {
    /// The mean confidence.
    pub fn mean_confidence(&self) -> f64 {
        self.confidence.iter().map(|&c| c as f64).sum::<f64>() / self.confidence.len() as f64
    }
}

/// Runs the teacher on two frames: `cfg` with the backward flow solved, from `init`'s start.
pub fn teach(first: &Plane, second: &Plane, cfg: &RefineConfig, init: Initialiser) -> Result<Labels> {
    let mut cfg = cfg.clone();
    cfg.backward = true;
    let start = init(first, second)?;
    let r = refine_owned(first, second, &cfg, start)?;
    let confidence = confidence(first, second, &r.forward, &r.backward);
    let occlusion: Vec<f32> = visibility(&r.forward, &r.backward, OcclusionCheck::PAPER, 1.0).iter().map(|v| 1.0 - v).collect();
    Ok(Labels { forward: r.forward, backward: r.backward, occlusion, confidence })
}

/// Runs the teacher on one pair and writes its outputs under `out` (each file whole).
pub fn label(pair: &PairPaths, cfg: &RefineConfig, init: Initialiser, out: &Path) -> Result<ManifestEntry> {
    let first = io::image::load_gray(&pair.first)?;
    let second = io::image::load_gray(&pair.second)?;
    let labels = teach(&first, &second, cfg, init)?;
    let dir = out.join(&pair.dir);
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let rel = |name: &str| pair.dir.join(name);
    io::write_flow(&out.join(rel("forward.flo")), &labels.forward)?;
    io::write_flow(&out.join(rel("backward.flo")), &labels.backward)?;
    io::image::write_gray_png(&out.join(rel("occ.png")), &Plane::from_vec(first.width, first.height, labels.occlusion.clone()))?;
    io::image::write_gray_png(&out.join(rel("confidence.png")), &Plane::from_vec(first.width, first.height, labels.confidence.clone()))?;
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    Ok(ManifestEntry {
        id: pair.id.clone(),
        frame1: abs(&pair.first),
        frame2: abs(&pair.second),
        forward: rel("forward.flo"),
        backward: rel("backward.flo"),
        occlusion: rel("occ.png"),
        confidence: rel("confidence.png"),
        width: first.width,
        height: first.height,
        mean_confidence: labels.mean_confidence(),
    })
}

/// The manifest of shard `index` of `count`, under the output folder.
pub fn manifest_name(index: usize, count: usize) -> String {
    format!("manifest-{index:04}-of-{count:04}.jsonl")
}

/// The manifest line of an entry (its JSON, without the newline).
pub fn manifest_line(entry: &ManifestEntry) -> String {
    serde_json::to_string(entry).expect("a manifest entry is plain data")
}

/// The entries of a manifest that stand: valid lines whose four outputs exist under `out`. A torn
/// last line (a run killed while writing it) is dropped, and its pair is labelled again.
pub fn finished(manifest: &Path, out: &Path) -> Result<Vec<ManifestEntry>> {
    if !manifest.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(manifest).map_err(|e| Error::io(manifest, e))?;
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str::<ManifestEntry>(l).ok())
        .filter(|e| [&e.forward, &e.backward, &e.occlusion, &e.confidence].iter().all(|p| out.join(p).is_file()))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_pairs() {
        let pairs: Vec<PairPaths> = (0..10).map(|i| PairPaths { id: format!("{i}"), dir: PathBuf::from(format!("{i}")), first: PathBuf::new(), second: PathBuf::new() }).collect();
        let mut all: Vec<String> = (0..3).flat_map(|s| shard(pairs.clone(), s, 3)).map(|p| p.id).collect();
        all.sort();
        let mut want: Vec<String> = pairs.iter().map(|p| p.id.clone()).collect();
        want.sort();
        assert_eq!(all, want);
    }

    #[test]
    fn confidence_is_high_for_a_consistent_exact_flow_and_low_for_a_wrong_one() {
        let (w, h) = (24, 20);
        let img = |dx: f32| Plane::from_vec(w, h, (0..w * h).map(|i| (((i % w) as f32 - dx) * 0.4).sin() * 0.4 + 0.5 + ((i / w) as f32 * 0.3).cos() * 0.05).collect());
        let (a, b) = (img(0.0), img(1.0));
        let good = confidence(&a, &b, &Flow::constant(w, h, 1.0, 0.0), &Flow::constant(w, h, -1.0, 0.0));
        let bad = confidence(&a, &b, &Flow::constant(w, h, 1.0, 0.0), &Flow::constant(w, h, 3.0, 0.0));
        let inner = |c: &[f32]| (2..h - 2).flat_map(|y| (2..w - 2).map(move |x| y * w + x)).map(|i| c[i]).fold(f32::MAX, f32::min);
        assert!(inner(&good) > 0.95, "{}", inner(&good));
        assert!(bad.iter().all(|&c| c < 0.01));
    }

    /// The window: a pixel whose own flow is consistent but whose neighbours' are not is not
    /// trusted; radius 0 is the pointwise formula; pixels whose target leaves the frame get 0.
    #[test]
    fn confidence_averages_over_the_window_and_is_zero_out_of_frame() {
        let (w, h) = (24, 20);
        let img = |dx: f32| Plane::from_vec(w, h, (0..w * h).map(|i| (((i % w) as f32 - dx) * 0.4).sin() * 0.4 + 0.5).collect());
        let (a, b) = (img(0.0), img(1.0));
        let fwd = Flow::constant(w, h, 1.0, 0.0);
        let mut bwd = Flow::constant(w, h, 3.0, 0.0);
        let lone = 10 * w + 12;
        // The backward flow is right only at the target of pixel `lone`: x + 1.
        bwd.data[lone + 1] = -1.0;
        let c = confidence(&a, &b, &fwd, &bwd);
        let pointwise = confidence_with(&a, &b, &fwd, &bwd, CONFIDENCE_RHO, 0);
        assert!(pointwise[lone] > 0.5, "pointwise {}", pointwise[lone]);
        assert!(c[lone] < 0.1, "windowed {}", c[lone]);
        let good = confidence(&a, &b, &fwd, &Flow::constant(w, h, -1.0, 0.0));
        assert!((0..h).all(|y| good[y * w + w - 1] == 0.0), "the last column's targets leave the frame");
        assert!(good[10 * w + 5] > 0.9);
    }
}
