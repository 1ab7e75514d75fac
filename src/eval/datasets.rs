//! The benchmark layouts under a data root (as in `../shared/data`), discovered into pairs with
//! the same ids, ground truth and masks that `peers.py` uses:
//! Middlebury (`frame10/11.png`, `flow10.flo`), Flying Chairs (`N-img0/1.ppm`, `N-gt.flo`),
//! Sintel (`training/{clean,final}/SEQ/frame_K.png`, `flow/`, `occlusions/`, `invalid/`),
//! KITTI flow (`image_0` or `colored_0`, `flow_occ`/`flow_noc`), KITTI stereo (`image_2`→`image_3`,
//! `disp_occ_0`, flow = (−d, 0), non-occlusion from a z-buffer of the disparity), Yosemite, and any
//! folder with two frames, one `.flo` and optionally an `occ` mask (the data_synth layout).

use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::io::{self, kitti};
use crate::plane::Plane;
use std::fs;
use std::path::{Path, PathBuf};

/// How the ground truth is stored.
#[derive(Clone, Debug, PartialEq)]
pub enum GroundTruth {
    /// A flow file (`.flo` or KITTI PNG).
    Flow(PathBuf),
    /// A KITTI disparity PNG (flow = (−d, 0)).
    Disparity(PathBuf),
}

/// Where the non-occlusion mask comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum NonOcclusion {
    /// None known.
    None,
    /// An occlusion image: non-occluded where the value is 0 (Sintel, data_synth).
    OcclusionImage(PathBuf),
    /// The validity of a `flow_noc` file.
    FlowValidity(PathBuf),
    /// Derived from the disparity (z-buffer test).
    FromDisparity,
}

/// One evaluation pair.
#[derive(Clone, Debug, PartialEq)]
pub struct Pair {
    /// Id relative to the root, e.g. `middlebury/Grove2` (the peers' id).
    pub id: String,
    /// First frame.
    pub frame1: PathBuf,
    /// Second frame.
    pub frame2: PathBuf,
    /// Ground truth.
    pub gt: GroundTruth,
    /// Non-occlusion mask.
    pub noc: NonOcclusion,
    /// Pixels to exclude (Sintel `invalid`, nonzero = excluded).
    pub invalid: Option<PathBuf>,
}

impl Pair {
    /// File-name stem for outputs: the id with `/` replaced by `__` (the peers' convention).
    pub fn stem(&self) -> String {
        self.id.replace('/', "__")
    }

    /// The data group: the first path component, and the pass for Sintel (`sintel/clean`).
    pub fn group(&self) -> String {
        let parts: Vec<&str> = self.id.split('/').collect();
        if parts[0] == "sintel" && parts.len() > 2 {
            format!("sintel/{}", parts[2])
        } else {
            parts[0].to_string()
        }
    }
}

/// A pair loaded into memory.
pub struct Loaded {
    /// First frame (luma in [0, 1]).
    pub first: Plane,
    /// Second frame.
    pub second: Plane,
    /// Ground-truth flow.
    pub gt: Flow,
    /// Where the ground truth is known (and not excluded).
    pub valid: Vec<bool>,
    /// Non-occluded pixels, if known.
    pub noc: Option<Vec<bool>>,
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = fs::read_dir(dir).map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default();
    v.sort();
    v
}

fn name(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Sort key that compares runs of digits by value ("yos9" < "yos10").
pub(crate) fn natural_key(s: &str) -> Vec<(u64, String)> {
    let mut out = Vec::new();
    let mut chars = s.chars().peekable();
    while chars.peek().is_some() {
        let mut text = String::new();
        while let Some(&c) = chars.peek().filter(|c| !c.is_ascii_digit()) {
            text.push(c.to_ascii_lowercase());
            chars.next();
        }
        let mut num = String::new();
        while let Some(&c) = chars.peek().filter(|c| c.is_ascii_digit()) {
            num.push(c);
            chars.next();
        }
        out.push((0, text));
        if !num.is_empty() {
            out.push((num.parse().unwrap_or(u64::MAX), String::new()));
        }
    }
    out
}

pub(crate) fn is_image(p: &Path) -> bool {
    matches!(p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(), Some("png" | "ppm" | "pgm" | "jpg" | "jpeg"))
}

fn rel(root: &Path, p: &Path) -> String {
    let r = p.strip_prefix(root).unwrap_or(p).to_string_lossy().replace('\\', "/");
    if r.is_empty() { ".".into() } else { r }
}

/// Finds every pair under `root`, sorted by id.
pub fn discover(root: &Path) -> Result<Vec<Pair>> {
    if !root.is_dir() {
        return Err(Error::Invalid(format!("{}: not a folder", root.display())));
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort_by(|a, b| a.id.cmp(&b.id));
    if let Some(bad) = out.iter().find_map(incomplete_synth) {
        return Err(Error::Invalid(bad));
    }
    Ok(out)
}

/// The files of a pair folder that `epiflow synth` writes.
pub const SYNTH_FILES: [&str; 6] = ["frame1.png", "frame2.png", "flow.flo", "occ.png", "scene.json", "pair.json"];

/// Why a pair in a data_synth folder (one with `scene.json`, `pair.json` or `extra/`) cannot be
/// scored: a run of `synth` from before its folders were written whole, stopped midway, left
/// some of its files out. Such a pair is refused, not scored without its occlusion mask.
fn incomplete_synth(p: &Pair) -> Option<String> {
    let dir = p.frame1.parent()?;
    let synth = dir.join("scene.json").is_file() || dir.join("pair.json").is_file() || dir.join("extra").is_dir();
    let missing: Vec<&str> = SYNTH_FILES.iter().copied().filter(|f| !dir.join(f).is_file()).collect();
    (synth && !missing.is_empty()).then(|| {
        format!("{}: an incomplete data_synth pair (no {}); remove it or write it again with `epiflow synth --resume`", dir.display(), missing.join(", "))
    })
}

fn walk(root: &Path, dir: &Path, out: &mut Vec<Pair>) {
    // Hidden folders are skipped: a pair that `synth` is still writing lives under a dot-name.
    let subdirs: Vec<PathBuf> = files(dir).into_iter().filter(|p| p.is_dir() && !name(p).starts_with('.')).collect();
    let has = |n: &str| dir.join(n).is_dir();
    if has("flow") && (has("clean") || has("final")) {
        sintel(root, dir, out);
        return;
    }
    if has("flow_occ") || has("flow_noc") || (has("image_2") && has("image_3")) {
        kitti_dir(root, dir, out);
        return;
    }
    flat(root, dir, out);
    for d in subdirs {
        walk(root, &d, out);
    }
}

fn sintel(root: &Path, dir: &Path, out: &mut Vec<Pair>) {
    let prefix = rel(root, dir);
    for pass in ["clean", "final"] {
        if !dir.join(pass).is_dir() {
            continue;
        }
        for seq in files(&dir.join("flow")).into_iter().filter(|p| p.is_dir()) {
            let seqn = name(&seq);
            for fl in files(&seq).into_iter().filter(|p| name(p).ends_with(".flo")) {
                let stem = name(&fl).trim_end_matches(".flo").to_string();
                let digits: String = stem.chars().rev().take_while(|c| c.is_ascii_digit()).collect::<Vec<_>>().into_iter().rev().collect();
                let Ok(k) = digits.parse::<u64>() else { continue };
                let next = format!("{}{:0width$}", &stem[..stem.len() - digits.len()], k + 1, width = digits.len());
                let f1 = dir.join(pass).join(&seqn).join(format!("{stem}.png"));
                let f2 = dir.join(pass).join(&seqn).join(format!("{next}.png"));
                if !(f1.is_file() && f2.is_file()) {
                    continue;
                }
                let occ = dir.join("occlusions").join(&seqn).join(format!("{stem}.png"));
                let inv = dir.join("invalid").join(&seqn).join(format!("{stem}.png"));
                out.push(Pair {
                    id: format!("{prefix}/{pass}/{seqn}/{stem}").trim_start_matches("./").to_string(),
                    frame1: f1,
                    frame2: f2,
                    gt: GroundTruth::Flow(fl.clone()),
                    noc: if occ.is_file() { NonOcclusion::OcclusionImage(occ) } else { NonOcclusion::None },
                    invalid: inv.is_file().then_some(inv),
                });
            }
        }
    }
}

fn kitti_dir(root: &Path, dir: &Path, out: &mut Vec<Pair>) {
    let prefix = rel(root, dir);
    let j = |a: &str, b: &str| dir.join(a).join(b);
    let mut ids: Vec<String> = ["flow_occ", "flow_noc"]
        .iter()
        .flat_map(|s| files(&dir.join(s)))
        .filter_map(|p| name(&p).strip_suffix("_10.png").map(str::to_string))
        .collect();
    ids.sort();
    ids.dedup();
    for n in &ids {
        let frames = ["image_0", "colored_0", "image_2"].iter().find(|s| j(s, &format!("{n}_10.png")).is_file() && j(s, &format!("{n}_11.png")).is_file());
        let Some(fs_) = frames else { continue };
        let occ = j("flow_occ", &format!("{n}_10.png"));
        let noc = j("flow_noc", &format!("{n}_10.png"));
        let gt = if occ.is_file() { occ } else { noc.clone() };
        out.push(Pair {
            id: format!("{prefix}/{n}"),
            frame1: j(fs_, &format!("{n}_10.png")),
            frame2: j(fs_, &format!("{n}_11.png")),
            gt: GroundTruth::Flow(gt),
            noc: if noc.is_file() { NonOcclusion::FlowValidity(noc) } else { NonOcclusion::None },
            invalid: None,
        });
    }
    for (left, right, disp) in [("image_2", "image_3", "disp_occ_0"), ("image_0", "image_1", "disp_occ")] {
        for d in files(&dir.join(disp)) {
            let Some(n) = name(&d).strip_suffix("_10.png").map(str::to_string) else { continue };
            let (l, r) = (j(left, &format!("{n}_10.png")), j(right, &format!("{n}_10.png")));
            if l.is_file() && r.is_file() {
                out.push(Pair {
                    id: format!("{prefix}/stereo_{n}"),
                    frame1: l,
                    frame2: r,
                    gt: GroundTruth::Disparity(d),
                    noc: NonOcclusion::FromDisparity,
                    invalid: None,
                });
            }
        }
    }
}

/// Middlebury, Chairs, Yosemite and the generic two-frames-plus-.flo folder.
fn flat(root: &Path, dir: &Path, out: &mut Vec<Pair>) {
    let fs_ = files(dir);
    let prefix = rel(root, dir);
    let join_id = |tail: &str| if prefix == "." { tail.to_string() } else if tail.is_empty() { prefix.clone() } else { format!("{prefix}/{tail}") };
    // Chairs: N-img0.ppm, N-img1.ppm, N-gt.flo (several pairs in one folder).
    let mut chairs = false;
    for f in fs_.iter().filter(|p| name(p).ends_with("-gt.flo")) {
        let n = name(f).trim_end_matches("-gt.flo").to_string();
        let ext = ["ppm", "png"].into_iter().find(|e| dir.join(format!("{n}-img0.{e}")).is_file());
        if let Some(e) = ext {
            chairs = true;
            out.push(Pair {
                id: join_id(&n),
                frame1: dir.join(format!("{n}-img0.{e}")),
                frame2: dir.join(format!("{n}-img1.{e}")),
                gt: GroundTruth::Flow(f.clone()),
                noc: NonOcclusion::None,
                invalid: None,
            });
        }
    }
    if chairs {
        return;
    }
    let flos: Vec<&PathBuf> = fs_.iter().filter(|p| name(p).ends_with(".flo")).collect();
    if flos.len() != 1 {
        return;
    }
    let lower = |p: &PathBuf| name(p).to_ascii_lowercase();
    let masks = |p: &PathBuf| ["occ", "noc", "mask", "valid", "invalid", "viz", "flow"].iter().any(|w| lower(p).contains(w));
    let (m1, m2) = (dir.join("frame10.png"), dir.join("frame11.png"));
    let frames: Vec<PathBuf> = if m1.is_file() && m2.is_file() {
        vec![m1, m2]
    } else {
        let mut v: Vec<PathBuf> = fs_.iter().filter(|p| is_image(p) && !masks(p) && !lower(p).contains("color")).cloned().collect();
        // Natural order, as peers.py: yos9 before yos10.
        v.sort_by_key(|p| natural_key(&name(p)));
        v
    };
    if frames.len() != 2 {
        return;
    }
    let occ = fs_.iter().find(|p| is_image(p) && lower(p).contains("occ") && !lower(p).contains("noc")).cloned();
    out.push(Pair {
        id: join_id(""),
        frame1: frames[0].clone(),
        frame2: frames[1].clone(),
        gt: GroundTruth::Flow(flos[0].clone()),
        noc: occ.map(NonOcclusion::OcclusionImage).unwrap_or(NonOcclusion::None),
        invalid: None,
    });
}

/// First channel of an 8/16-bit mask image as it would be read by OpenCV (B of BGR for colour).
fn mask_channel(path: &Path) -> Result<(Vec<u16>, usize, usize)> {
    let img = crate::io::image::decode(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let ch = img.color().channel_count() as usize;
    let raw: Vec<u16> = img.to_rgba16().into_raw();
    let pick = if ch >= 3 { 2 } else { 0 };
    Ok((raw.chunks_exact(4).map(|p| p[pick]).collect(), w, h))
}

/// Non-occlusion of a left view from its disparity: visible unless the pixel lands outside the
/// right view or behind a pixel with larger disparity (z-buffer, 1 px tolerance), as peers.py.
fn stereo_noc(disp: &[f32], valid: &[bool], w: usize, h: usize) -> Vec<bool> {
    let mut zbuf = vec![f64::NEG_INFINITY; w * h];
    let target = |i: usize| -> Option<usize> {
        if !valid[i] {
            return None;
        }
        let xr = ((i % w) as f64 - disp[i] as f64).round_ties_even();
        (xr >= 0.0 && xr < w as f64).then(|| (i / w) * w + xr as usize)
    };
    for i in 0..w * h {
        if let Some(t) = target(i) {
            zbuf[t] = zbuf[t].max(disp[i] as f64);
        }
    }
    (0..w * h).map(|i| target(i).is_some_and(|t| disp[i] as f64 >= zbuf[t] - 1.0)).collect()
}

/// Loads a pair's frames, ground truth and masks.
pub fn load(pair: &Pair) -> Result<Loaded> {
    let first = io::image::load_gray(&pair.frame1)?;
    let second = io::image::load_gray(&pair.frame2)?;
    let (gt, mut valid, disp) = match &pair.gt {
        GroundTruth::Flow(p) => {
            let (f, v) = io::read_flow(p)?;
            (f, v, None)
        }
        GroundTruth::Disparity(p) => {
            let (d, v, w, h) = kitti::read_disparity(p)?;
            let mut f = Flow::zeros(w, h);
            f.planes_mut().0.iter_mut().zip(&d).for_each(|(u, &di)| *u = -di);
            (f, v, Some(d))
        }
    };
    if (gt.width, gt.height) != (first.width, first.height) {
        return Err(Error::Invalid(format!("{}: ground truth {}x{} but frames {}x{}", pair.id, gt.width, gt.height, first.width, first.height)));
    }
    if let Some(inv) = &pair.invalid {
        let (m, _, _) = mask_channel(inv)?;
        valid.iter_mut().zip(&m).for_each(|(v, &x)| *v &= x == 0);
    }
    let noc = match &pair.noc {
        NonOcclusion::None => None,
        NonOcclusion::OcclusionImage(p) => Some(mask_channel(p)?.0.iter().map(|&x| x == 0).collect()),
        NonOcclusion::FlowValidity(p) => Some(io::read_flow(p)?.1),
        NonOcclusion::FromDisparity => disp.as_ref().map(|d| stereo_noc(d, &valid, gt.width, gt.height)),
    };
    Ok(Loaded { first, second, gt, valid, noc })
}

#[cfg(test)]
mod tests {
    use super::natural_key;

    #[test]
    fn natural_order() {
        assert!(natural_key("yos9.png") < natural_key("yos10.png"));
        assert!(natural_key("frame_0002.png") < natural_key("frame_0003.png"));
    }
}
