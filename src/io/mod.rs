//! Reading and writing images and flow files. Every writer goes through [`atomic`], so an output
//! file is either complete or absent.

pub mod atomic;
pub mod flo;
pub mod image;
mod interleaved;
pub mod kitti;
pub mod npy;
pub mod outputs;
pub mod sequence;

use crate::error::Result;
use crate::flow::Flow;
use std::path::Path;

/// Writes `flow` in the format its extension names: `.flo` (Middlebury), `.png` (KITTI 16-bit),
/// `.npy` (float32 H×W×2).
pub fn write_flow(path: &Path, flow: &Flow) -> Result<()> {
    atomic::write_bytes(path, &encode_flow(path, flow)?)
}

/// The bytes of `flow` in the format `path`'s extension names (see [`write_flow`]).
pub fn encode_flow(path: &Path, flow: &Flow) -> Result<Vec<u8>> {
    outputs::check_extension("flow", path, outputs::Kind::Flow)?;
    match extension(path).as_str() {
        "flo" => Ok(flo::encode(flow)),
        "png" => kitti::encode(flow, None),
        _ => Ok(npy::encode(flow)),
    }
}

/// How many of `flow`'s vectors the format of `path` cannot hold: KITTI PNG's [`kitti::out_of_range`]
/// (written as invalid), none for `.flo` and `.npy`.
pub fn unrepresentable(path: &Path, flow: &Flow) -> usize {
    if extension(path) == "png" {
        kitti::out_of_range(flow)
    } else {
        0
    }
}

/// Reads a flow file by extension (`.flo`, KITTI `.png`, `.npy`). Returns the field and the
/// per-pixel validity (unknown values in `.flo`, B = 0 in KITTI PNG, non-finite anywhere).
pub fn read_flow(path: &Path) -> Result<(Flow, Vec<bool>)> {
    outputs::check_extension("flow", path, outputs::Kind::Flow)?;
    match extension(path).as_str() {
        "flo" => {
            let f = flo::read(path)?;
            let valid = flo::valid_mask(&f);
            Ok((f, valid))
        }
        "png" => kitti::read(path),
        _ => {
            let f = npy::read(path)?;
            let valid = flo::valid_mask(&f);
            Ok((f, valid))
        }
    }
}

fn extension(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase()
}
