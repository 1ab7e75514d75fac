//! Middlebury `.flo`: f32 magic 202021.25, i32 width, i32 height, then height·width interleaved
//! (u, v) f32, row-major, little endian. |u| or |v| > 1e9 marks an unknown vector.

use super::{atomic, interleaved};
use crate::error::{Error, Result};
use crate::flow::Flow;
use std::path::Path;

const MAGIC: f32 = 202021.25;
/// Values above this magnitude mean "unknown" (Middlebury convention).
pub const UNKNOWN_THRESHOLD: f32 = 1e9;
/// Largest field accepted on reading (pixels), to reject corrupt headers before allocating.
const MAX_PIXELS: usize = 1 << 28;

/// Reads a `.flo` file.
pub fn read(path: &Path) -> Result<Flow> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode(&bytes).map_err(|reason| Error::format(path, reason))
}

/// Decodes `.flo` bytes.
pub fn decode(bytes: &[u8]) -> std::result::Result<Flow, String> {
    if bytes.len() < 12 {
        return Err(format!("not a .flo file: {} bytes, header needs 12", bytes.len()));
    }
    let word = |i: usize| [bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]];
    let magic = f32::from_le_bytes(word(0));
    if magic != MAGIC {
        return Err(format!("not a .flo file: magic {magic} (expected {MAGIC})"));
    }
    let w = i32::from_le_bytes(word(4));
    let h = i32::from_le_bytes(word(8));
    if w <= 0 || h <= 0 || (w as usize) * (h as usize) > MAX_PIXELS {
        return Err(format!("bad .flo size {w}x{h}"));
    }
    let (w, h) = (w as usize, h as usize);
    let need = 12 + 8 * w * h;
    if bytes.len() != need {
        return Err(format!("truncated or oversized .flo: {} bytes, {w}x{h} needs {need}", bytes.len()));
    }
    Ok(interleaved::decode(w, h, &bytes[12..]))
}

/// Encodes a field as `.flo` bytes (values written as they are, bit for bit).
pub fn encode(flow: &Flow) -> Vec<u8> {
    let n = flow.pixels();
    let mut out = Vec::with_capacity(12 + 8 * n);
    out.extend_from_slice(&MAGIC.to_le_bytes());
    out.extend_from_slice(&(flow.width as i32).to_le_bytes());
    out.extend_from_slice(&(flow.height as i32).to_le_bytes());
    interleaved::push(&mut out, flow);
    out
}

/// Writes a `.flo` file atomically.
pub fn write(path: &Path, flow: &Flow) -> Result<()> {
    atomic::write_bytes(path, &encode(flow))
}

/// Validity of each vector: finite and within the unknown threshold.
pub fn valid_mask(flow: &Flow) -> Vec<bool> {
    let (u, v) = (flow.u(), flow.v());
    u.iter()
        .zip(v)
        .map(|(a, b)| a.is_finite() && b.is_finite() && a.abs() <= UNKNOWN_THRESHOLD && b.abs() <= UNKNOWN_THRESHOLD)
        .collect()
}
