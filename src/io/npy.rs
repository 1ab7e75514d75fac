//! NumPy `.npy` (format 1.0), float32 little endian, C order, shape (H, W, 2) — what
//! `np.load` gives as `flow[y, x] = (u, v)`.

use super::{atomic, interleaved};
use crate::error::{Error, Result};
use crate::flow::Flow;
use std::path::Path;

const MAGIC: &[u8] = b"\x93NUMPY";

/// Encodes a field as `.npy` bytes.
pub fn encode(flow: &Flow) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}, 2), }}",
        flow.height, flow.width
    );
    // Pad so that magic + version + length + header + '\n' is a multiple of 64 bytes.
    let unpadded = MAGIC.len() + 2 + 2 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let n = flow.pixels();
    let mut out = Vec::with_capacity(10 + header.len() + 8 * n);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    interleaved::push(&mut out, flow);
    out
}

/// Writes `.npy` atomically.
pub fn write(path: &Path, flow: &Flow) -> Result<()> {
    atomic::write_bytes(path, &encode(flow))
}

/// Reads a float32 (H, W, 2) `.npy` flow.
pub fn read(path: &Path) -> Result<Flow> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode(&bytes).map_err(|r| Error::format(path, r))
}

/// Decodes `.npy` bytes holding a float32 (H, W, 2) array in C order.
pub fn decode(bytes: &[u8]) -> std::result::Result<Flow, String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("not a .npy file".into());
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes.get(start..start + hlen).ok_or("truncated .npy header")?;
    let header = std::str::from_utf8(header).map_err(|_| "non-UTF-8 .npy header")?;
    let squash: String = header.chars().filter(|c| !c.is_whitespace()).collect();
    if !squash.contains("'descr':'<f4'") {
        return Err(format!("expected float32 little endian ('<f4'), header {header}"));
    }
    if !squash.contains("'fortran_order':False") {
        return Err("Fortran-ordered .npy not supported".into());
    }
    let shape = squash.split("'shape':(").nth(1).and_then(|s| s.split(')').next()).ok_or("no shape in .npy header")?;
    let dims: Vec<usize> = shape.split(',').filter(|s| !s.is_empty()).map(|s| s.parse::<usize>()).collect::<std::result::Result<_, _>>().map_err(|_| format!("bad shape ({shape})"))?;
    if dims.len() != 3 || dims[2] != 2 || dims[0] == 0 || dims[1] == 0 {
        return Err(format!("expected shape (H, W, 2), got ({shape})"));
    }
    let (h, w) = (dims[0], dims[1]);
    let body = &bytes[start + hlen..];
    if body.len() != 8 * w.checked_mul(h).ok_or("shape overflow")? {
        return Err(format!("data of {} bytes does not match shape ({h}, {w}, 2)", body.len()));
    }
    Ok(interleaved::decode(w, h, body))
}
