//! Synthetic pairs with exact ground truth (the `data_synth` crate), as a user asks for them: the
//! settings of `epiflow synth` and of Python's `epiflow.synth`, checked, and turned into the
//! generator's [`Config`] and its photo textures.

use crate::error::{Error, Result};
use crate::io;
use data_synth::photo::Photo;
use data_synth::Config;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The largest pair index: folder names have six digits or more, and indices stay far from
/// overflow in the generator's seeding.
pub const MAX_INDEX: u64 = (1 << 48) - 1;

/// What a stream of synthetic pairs looks like.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthSettings {
    /// Frame width, 16 to 8192.
    pub width: usize,
    /// Frame height, 16 to 8192.
    pub height: usize,
    /// Moving objects per scene, drawn from MIN..=MAX (at most 20).
    pub objects: (usize, usize),
    /// Scale of camera and object motion (1 = the default ranges).
    pub motion: f64,
    /// Photometric nuisances (gain, bias, vignetting, blur, noise).
    pub nuisances: bool,
    /// Distance range of the background wall in world units, 3 ≤ MIN ≤ MAX ≤ 1000 (the camera
    /// moves up to 0.4 units, so nearer walls mean larger flow).
    pub depth: (f64, f64),
    /// Rectified stereo pairs: the flow is (−disparity, 0).
    pub stereo: bool,
    /// Folder of photographs (PNG, JPEG, PPM) to texture about half of the surfaces with.
    pub textures: Option<PathBuf>,
    /// Dead-leaves tiles added to the photo textures (`data_synth::leaves`).
    pub leaves: usize,
}

impl Default for SynthSettings {
    fn default() -> Self {
        SynthSettings { width: 512, height: 384, objects: (0, 3), motion: 1.0, nuisances: false, depth: (8.0, 14.0), stereo: false, textures: None, leaves: 0 }
    }
}

impl SynthSettings {
    /// The generator's configuration and textures for the stream `seed`, or a clear error.
    pub fn config(&self, seed: u64) -> Result<(Config, Vec<Arc<Photo>>)> {
        let bad = |m: String| Err(Error::Invalid(m));
        if !(16..=8192).contains(&self.width) || !(16..=8192).contains(&self.height) {
            return bad(format!("width and height must be within 16..=8192, got {}x{}", self.width, self.height));
        }
        if !(self.motion.is_finite() && self.motion >= 0.0) {
            return bad(format!("motion must be a non-negative number, got {}", self.motion));
        }
        let (lo, hi) = self.objects;
        if lo > hi || hi > 20 {
            return bad(format!("objects: the range {lo}-{hi} must satisfy MIN <= MAX <= 20"));
        }
        let (near, far) = self.depth;
        if !((3.0..=1000.0).contains(&near) && (near..=1000.0).contains(&far)) {
            return bad(format!("depth: {near}-{far} is not MIN-MAX with 3 <= MIN <= MAX <= 1000"));
        }
        let mut cfg = Config { nuisances: self.nuisances, ..Default::default() };
        cfg.scene.width = self.width;
        cfg.scene.height = self.height;
        cfg.scene.objects = self.objects;
        cfg.scene.depth = self.depth;
        cfg.scene.stereo = self.stereo;
        cfg.scene.scale_motion(self.motion);
        let mut photos = match &self.textures {
            Some(d) => load_photos(d)?,
            None => Vec::new(),
        };
        photos.extend(leaves_bank("leaves", self.leaves, seed)?);
        Ok((cfg, photos))
    }
}

/// Every image in `dir` (sorted by name, so the stream is deterministic) as a photo texture.
pub fn load_photos(dir: &Path) -> Result<Vec<Arc<Photo>>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(), Some("png" | "jpg" | "jpeg" | "ppm" | "pgm")))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::Invalid(format!("textures {}: no PNG, JPEG or PPM/PGM images in the folder", dir.display())));
    }
    files
        .iter()
        .map(|f| {
            let p = io::image::load_gray(f)?;
            Photo::new(p.width, p.height, p.data).map(Arc::new).ok_or_else(|| Error::format(f, "too small or non-finite to be a texture"))
        })
        .collect()
}

/// `count` dead-leaves tiles of the stream `seed`, for the setting `name`: a clear error above
/// `leaves::MAX_TILES` rather than gigabytes of tiles.
pub fn leaves_bank(name: &str, count: usize, seed: u64) -> Result<Vec<Arc<Photo>>> {
    use data_synth::leaves::{bank, MAX_TILES};
    if count > MAX_TILES {
        return Err(Error::Invalid(format!("{name}: at most {MAX_TILES} tiles (each takes 5.6 MB)")));
    }
    Ok(bank(count, seed, &Default::default()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_the_generators_and_bad_ranges_are_refused() {
        let (cfg, photos) = SynthSettings::default().config(0).unwrap();
        assert_eq!(serde_json::to_value(&cfg.scene).unwrap(), serde_json::to_value(&Config::default().scene).unwrap());
        assert!(photos.is_empty());
        for bad in [
            SynthSettings { width: 8, ..Default::default() },
            SynthSettings { objects: (3, 1), ..Default::default() },
            SynthSettings { objects: (0, 21), ..Default::default() },
            SynthSettings { depth: (2.0, 10.0), ..Default::default() },
            SynthSettings { motion: f64::NAN, ..Default::default() },
            SynthSettings { leaves: usize::MAX, ..Default::default() },
        ] {
            assert!(bad.config(0).is_err(), "{bad:?}");
        }
    }
}
