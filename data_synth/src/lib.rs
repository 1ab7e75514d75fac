//! Synthetic optical-flow scenes with exact flow, occlusion and camera geometry.
//!
//! A scene is a static 3-D world of textured planes and boxes seen by a pinhole camera that moves
//! by (R, t) between two frames — a stationary scene with exactly one fundamental matrix — plus
//! 0–N independently moving rigid objects, each with its own motion and F. [`generate`] renders
//! both frames and computes, by construction, the forward and backward flow, the occlusion masks
//! (visibility test), per-pixel motion labels and every F. Deterministic for a given seed and index.

pub mod camera;
pub mod leaves;
pub mod nuisance;
pub mod photo;
pub mod render;
pub mod rng;
pub mod scene;
pub mod texture;

use camera::{fundamental, Intrinsics, Rigid};
use nalgebra::Matrix3;
use nuisance::Nuisances;
use rng::Rng;
use scene::{Scene, SceneParams};
use serde::{Deserialize, Serialize};

/// One object's geometry in the metadata.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ObjectMeta {
    /// Label in the motion-label image (0 = static world).
    pub id: usize,
    /// Relative motion first camera → second camera for this object's points.
    pub relative: Rigid,
    /// Its fundamental matrix (x₂ᵀ F x₁ = 0, unit Frobenius norm).
    pub f: Matrix3<f64>,
    /// Fraction of pixels of frame 1 it covers.
    pub coverage: f64,
}

/// The metadata written beside the images.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Meta {
    /// Seed of the stream.
    pub seed: u64,
    /// Index within the stream.
    pub index: u64,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Intrinsics of both views.
    pub k: Intrinsics,
    /// World (= first camera) → second camera.
    pub camera: Rigid,
    /// The static world (id 0) and every moving object.
    pub objects: Vec<ObjectMeta>,
    /// Photometric nuisances applied (None for a clean pass).
    pub nuisances: Option<Nuisances>,
}

/// A rendered pair with exact ground truth.
pub struct Sample {
    /// Frame 1 (intensities in [0, 1], row-major).
    pub frame1: Vec<f32>,
    /// Frame 2.
    pub frame2: Vec<f32>,
    /// Forward flow: u plane then v plane.
    pub forward: Vec<f32>,
    /// Backward flow.
    pub backward: Vec<f32>,
    /// Occlusion of frame-1 pixels in frame 2.
    pub occluded: Vec<bool>,
    /// Occlusion of frame-2 pixels in frame 1.
    pub occluded_backward: Vec<bool>,
    /// Object id per frame-1 pixel.
    pub labels: Vec<u8>,
    /// Surface index per frame-1 pixel (u16::MAX = none).
    pub surfaces: Vec<u16>,
    /// Surface index per frame-2 pixel.
    pub surfaces_backward: Vec<u16>,
    /// Geometry.
    pub meta: Meta,
}

/// Generation settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Config {
    /// Scene ranges.
    pub scene: SceneParams,
    /// Apply photometric nuisances ("final" pass).
    pub nuisances: bool,
    /// Supersampling factor per axis at surface edges.
    pub supersampling: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config { scene: SceneParams::default(), nuisances: false, supersampling: 2 }
    }
}

/// Generates the `index`-th pair of the stream `seed`.
pub fn generate(cfg: &Config, seed: u64, index: u64) -> Sample {
    generate_with_photos(cfg, seed, index, &[])
}

/// Generates the `index`-th pair of the stream `seed`, texturing about half of the surfaces with
/// `photos` (deterministic for the same photos in the same order).
pub fn generate_with_photos(cfg: &Config, seed: u64, index: u64, photos: &[std::sync::Arc<photo::Photo>]) -> Sample {
    let mut rng = Rng::for_item(seed, index);
    let p = &cfg.scene;
    let scene = Scene::random_with_photos(p, &mut rng, photos);
    let (w, h) = (p.width, p.height);
    let (v1, v2) = (render::View::new(&scene, 0), render::View::new(&scene, 1));
    // The two frames are independent until the truth pass: run them side by side.
    let frame = |v: &render::View| {
        let hits = render::hit_map(v, w, h);
        let img = render::render(&scene, v, &hits, w, h, cfg.supersampling);
        (hits, img)
    };
    let ((h1, mut frame1), (h2, mut frame2)) = rayon::join(|| frame(&v1), || frame(&v2));
    let (fwd, bwd) = rayon::join(|| render::truth(&scene, &v1, &h1, &v2, true, w, h), || render::truth(&scene, &v2, &h2, &v1, false, w, h));
    let nuisances = cfg.nuisances.then(|| Nuisances::random(&mut rng));
    if let Some(n) = &nuisances {
        n.apply(&mut frame1, w, h, false, &mut rng);
        n.apply(&mut frame2, w, h, true, &mut rng);
    }
    let meta = meta(&scene, &fwd.labels, seed, index, w, h, nuisances);
    Sample { frame1, frame2, forward: fwd.flow, backward: bwd.flow, occluded: fwd.occluded, occluded_backward: bwd.occluded, labels: fwd.labels, surfaces: fwd.surfaces, surfaces_backward: bwd.surfaces, meta }
}

fn meta(scene: &Scene, labels: &[u8], seed: u64, index: u64, w: usize, h: usize, nuisances: Option<Nuisances>) -> Meta {
    let objects = (0..scene.motions.len())
        .map(|id| {
            let relative = scene.relative(id);
            let coverage = labels.iter().filter(|&&l| l as usize == id).count() as f64 / labels.len() as f64;
            ObjectMeta { id, relative, f: fundamental(&scene.k, &relative), coverage }
        })
        .collect();
    Meta { seed, index, width: w, height: h, k: scene.k, camera: scene.camera, objects, nuisances }
}
