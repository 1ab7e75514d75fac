//! Shared helpers of the integration tests: exact renders of procedural textures under known motions.
#![allow(dead_code)]

use data_synth::rng::Rng;
use data_synth::texture::{Kind, Texture};
use epiflow::flow::Flow;
use epiflow::plane::Plane;

/// data_synth's default settings at w×h with between objects.0 and objects.1 moving objects.
pub fn synth_config(w: usize, h: usize, objects: (usize, usize)) -> data_synth::Config {
    let mut c = data_synth::Config::default();
    (c.scene.width, c.scene.height, c.scene.objects) = (w, h, objects);
    c
}

/// A sample's two frames as planes.
pub fn synth_frames(s: &data_synth::Sample, w: usize, h: usize) -> (Plane, Plane) {
    (Plane::new(w, h, s.frame1.clone()).unwrap(), Plane::new(w, h, s.frame2.clone()).unwrap())
}

/// Renders `tex` at the coordinates `map(x, y)` for every pixel (exact, no resampling error;
/// band-limited for one texel per pixel).
pub fn render(tex: &Texture, w: usize, h: usize, map: impl Fn(f64, f64) -> (f64, f64)) -> Plane {
    let data = (0..w * h)
        .map(|i| {
            let (s, t) = map((i % w) as f64, (i / w) as f64);
            tex.sample(s, t, 1.0)
        })
        .collect();
    Plane::new(w, h, data).unwrap()
}

/// A noise texture.
pub fn texture(seed: u64) -> Texture {
    Texture::new(Kind::Noise, &mut Rng::new(seed))
}

/// Every file under `dir` with its bytes, by path relative to `dir`, sorted.
pub fn files_under(dir: &std::path::Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let bytes = std::fs::read(&p).unwrap();
                out.push((p.strip_prefix(dir).unwrap().to_path_buf(), bytes));
            }
        }
    }
    out.sort();
    out
}

/// Whether two f32 fields are the same bit for bit (same length, every sample's bits equal).
pub fn bit_identical(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Mean end-point error over the pixels where `mask` is true (all if None), skipping a border.
pub fn epe(a: &Flow, b: &Flow, border: usize) -> f64 {
    let (w, h) = (a.width, a.height);
    let mut s = 0.0;
    let mut n = 0usize;
    for y in border..h - border {
        for x in border..w - border {
            let i = y * w + x;
            s += (((a.u()[i] - b.u()[i]) as f64).powi(2) + ((a.v()[i] - b.v()[i]) as f64).powi(2)).sqrt();
            n += 1;
        }
    }
    s / n as f64
}

/// A fresh scratch directory `$TMPDIR/epiflow-<name>-<pid>`, removed with everything in it when
/// dropped (also when the test fails, after the failure has been reported).
pub struct Scratch(std::path::PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("epiflow-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Scratch(d)
    }
}

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
