//! Reading and writing images and flow files. Every writer goes through [`atomic`], so an output
//! file is either complete or absent.

pub mod atomic;
pub mod flo;
pub mod image;
pub mod kitti;
pub mod npy;

use crate::error::{Error, Result};
use crate::flow::Flow;
use std::path::Path;

/// Writes `flow` in the format its extension names: `.flo` (Middlebury), `.png` (KITTI 16-bit),
/// `.npy` (float32 H×W×2).
pub fn write_flow(path: &Path, flow: &Flow) -> Result<()> {
    match extension(path).as_str() {
        "flo" => flo::write(path, flow),
        "png" => kitti::write(path, flow, None),
        "npy" => npy::write(path, flow),
        other => Err(Error::Invalid(format!(
            "{}: unknown flow format '.{other}' (use .flo, .png or .npy)",
            path.display()
        ))),
    }
}

/// Reads a flow file by extension (`.flo`, KITTI `.png`, `.npy`). Returns the field and the
/// per-pixel validity (unknown values in `.flo`, B = 0 in KITTI PNG, non-finite anywhere).
pub fn read_flow(path: &Path) -> Result<(Flow, Vec<bool>)> {
    match extension(path).as_str() {
        "flo" => {
            let f = flo::read(path)?;
            let valid = flo::valid_mask(&f);
            Ok((f, valid))
        }
        "png" => kitti::read(path),
        "npy" => {
            let f = npy::read(path)?;
            let valid = flo::valid_mask(&f);
            Ok((f, valid))
        }
        other => Err(Error::Invalid(format!(
            "{}: unknown flow format '.{other}' (use .flo, .png or .npy)",
            path.display()
        ))),
    }
}

fn extension(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase()
}
