//! The body that `.flo` and `.npy` share: each pixel's (u, v) as two little-endian f32, row
//! by row. The values go through bit for bit, NaN payloads included.

use crate::flow::Flow;

/// Appends `flow`'s body to `out` (whose capacity the caller sized with its header).
pub(super) fn push(out: &mut Vec<u8>, flow: &Flow) {
    for (u, v) in flow.u().iter().zip(flow.v()) {
        out.extend_from_slice(&u.to_le_bytes());
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// The `w`×`h` field of a body of exactly `8 w h` bytes (the caller checks the length).
pub(super) fn decode(w: usize, h: usize, body: &[u8]) -> Flow {
    let n = w * h;
    debug_assert_eq!(body.len(), 8 * n);
    let mut data = vec![0.0f32; 2 * n];
    let (u, v) = data.split_at_mut(n);
    for ((px, a), b) in body.chunks_exact(8).zip(u.iter_mut()).zip(v.iter_mut()) {
        *a = f32::from_le_bytes([px[0], px[1], px[2], px[3]]);
        *b = f32::from_le_bytes([px[4], px[5], px[6], px[7]]);
    }
    Flow::from_vec(w, h, data)
}
