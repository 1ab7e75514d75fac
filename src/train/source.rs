//! Where training pairs come from: data_synth scenes generated on the fly (exact flow), or the
//! solver's pseudo-labels written by `epiflow distill-data` (flow and confidence).

use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::io;
use crate::plane::Plane;
use data_synth::photo::Photo;
use data_synth::rng::Rng;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One training pair.
#[derive(Clone, Debug)]
pub struct Pair {
    /// First frame (luma in [0, 1]).
    pub first: Plane,
    /// Second frame.
    pub second: Plane,
    /// Flow to learn (exact, or the teacher's), if the objective is supervised.
    pub target: Option<Flow>,
    /// Per-pixel weight of the target in [0, 1] (None: all 1).
    pub weight: Option<Vec<f32>>,
}

/// A deterministic, indexable stream of pairs.
pub trait Source: Sync {
    /// The `index`-th pair (sources of finite size wrap around).
    fn get(&self, index: u64) -> Result<Pair>;
    /// One line for logs and the model card.
    fn describe(&self) -> String;
}

/// data_synth scenes with exact forward flow; each index draws its own motion scale and
/// whether photometric nuisances are applied.
#[derive(Clone, Debug)]
pub struct SynthSource {
    /// Scene size and ranges (motion at scale 1).
    pub config: data_synth::Config,
    /// Stream seed.
    pub seed: u64,
    /// Range of the per-scene motion scale.
    pub motion: (f64, f64),
    /// Probability of photometric nuisances.
    pub nuisances: f64,
    /// Photo textures (dead-leaves tiles, `--synth-leaves`), given to about half of the
    /// surfaces; empty: the procedural textures only.
    pub photos: Vec<Arc<Photo>>,
}

impl Source for SynthSource {
    fn get(&self, index: u64) -> Result<Pair> {
        let mut rng = Rng::for_item(self.seed ^ 0x5EED_5CA1E, index);
        let mut cfg = self.config.clone();
        cfg.scene.scale_motion(rng.uniform_in(self.motion.0, self.motion.1));
        cfg.nuisances = rng.uniform() < self.nuisances;
        let s = data_synth::generate_with_photos(&cfg, self.seed, index, &self.photos);
        let (w, h) = (cfg.scene.width, cfg.scene.height);
        Ok(Pair { first: Plane::from_vec(w, h, s.frame1), second: Plane::from_vec(w, h, s.frame2), target: Some(Flow::from_vec(w, h, s.forward)), weight: None })
    }

    fn describe(&self) -> String {
        let s = &self.config.scene;
        let photos = if self.photos.is_empty() { String::new() } else { format!(", {} dead-leaves tiles", self.photos.len()) };
        format!("data_synth {}x{} seed {}, motion scale {}–{}, nuisances p={}{photos}", s.width, s.height, self.seed, self.motion.0, self.motion.1, self.nuisances)
    }
}

pub use super::teacher::ManifestEntry;

/// The teacher's flows from one or more distill-data folders.
#[derive(Clone, Debug)]
pub struct TeacherSource {
    entries: Vec<(PathBuf, ManifestEntry)>,
    roots: Vec<PathBuf>,
}

/// Every manifest line under `root` (all shards), sorted by id; torn last lines (a killed
/// writer) are skipped.
pub fn read_manifests(root: &Path) -> Result<Vec<ManifestEntry>> {
    let mut out = Vec::new();
    let dir = std::fs::read_dir(root).map_err(|e| Error::io(root, e))?;
    let mut files: Vec<PathBuf> = dir.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "jsonl")).collect();
    files.sort();
    for f in files {
        let text = std::fs::read_to_string(&f).map_err(|e| Error::io(&f, e))?;
        out.extend(text.lines().filter_map(|l| serde_json::from_str::<ManifestEntry>(l).ok()));
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out.dedup_by(|a, b| a.id == b.id);
    Ok(out)
}

impl TeacherSource {
    /// Reads the manifests of `roots`.
    pub fn open(roots: &[PathBuf]) -> Result<Self> {
        let mut entries = Vec::new();
        for r in roots {
            entries.extend(read_manifests(r)?.into_iter().map(|e| (r.clone(), e)));
        }
        if entries.is_empty() {
            return Err(Error::Invalid(format!("no distill-data manifest entries under {roots:?}")));
        }
        Ok(TeacherSource { entries, roots: roots.to_vec() })
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether there are none (never, after `open`).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

impl Source for TeacherSource {
    fn get(&self, index: u64) -> Result<Pair> {
        let (root, e) = &self.entries[(index % self.entries.len() as u64) as usize];
        let first = io::image::load_gray(&e.frame1)?;
        let second = io::image::load_gray(&e.frame2)?;
        let (target, _) = io::read_flow(&root.join(&e.forward))?;
        let conf = io::image::load_gray(&root.join(&e.confidence))?;
        if (target.width, target.height) != (first.width, first.height) || conf.data.len() != first.data.len() {
            return Err(Error::Invalid(format!("{}: teacher outputs do not match the frames' size", e.id)));
        }
        Ok(Pair { first, second, target: Some(target), weight: Some(conf.data) })
    }

    fn describe(&self) -> String {
        format!("teacher flows of {} pairs from {:?}", self.entries.len(), self.roots)
    }
}

/// Unlabeled pairs found under a folder (the same discovery as `distill-data`), for
/// unsupervised training.
#[derive(Clone, Debug)]
pub struct FolderSource {
    pairs: Vec<super::teacher::PairPaths>,
    root: PathBuf,
}

impl FolderSource {
    /// The pairs under `root`.
    pub fn open(root: &Path) -> Result<Self> {
        let pairs = super::teacher::discover(root)?;
        if pairs.is_empty() {
            return Err(Error::Invalid(format!("{}: no image pairs found", root.display())));
        }
        Ok(FolderSource { pairs, root: root.to_path_buf() })
    }
}

impl Source for FolderSource {
    fn get(&self, index: u64) -> Result<Pair> {
        let p = &self.pairs[(index % self.pairs.len() as u64) as usize];
        let first = io::image::load_gray(&p.first)?;
        let second = io::image::load_gray(&p.second)?;
        if (first.width, first.height) != (second.width, second.height) {
            return Err(Error::Invalid(format!("{}: frames differ in size", p.id)));
        }
        Ok(Pair { first, second, target: None, weight: None })
    }

    fn describe(&self) -> String {
        format!("{} unlabeled pairs under {}", self.pairs.len(), self.root.display())
    }
}
