//! What the solver makes of a caller's starting flow, and of frames that hold nothing to match.

use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::io::flo::UNKNOWN_THRESHOLD;
use crate::plane::Plane;

/// A start that maps more than this fraction of its known vectors outside the second frame is not
/// a flow of these frames (a forward-moving camera sends about a fifth of the pixels out). Below
/// it, a wrong start is the fallback's to reject (`RefineConfig::init_fallback`): a 40 px start on
/// 128×96 frames, 53 % of it outside, loses there to the path from zero.
pub const MAX_OUTSIDE: f64 = 0.75;

/// The start made usable, and how many of its vectors were dropped.
///
/// A vector that is unknown (non-finite, or above Middlebury's 10⁹ marker) or whose target lies
/// more than the frame's own size outside the frame means "no start there": it starts from zero.
/// A start whose known vectors mostly (above [`MAX_OUTSIDE`]) land outside the frame is refused:
/// the data term is empty there, so the solve would hand it back unchanged.
pub fn prepare(start: Flow, width: usize, height: usize) -> Result<(Flow, usize)> {
    if (start.width, start.height) != (width, height) {
        return Err(Error::Invalid(format!("initial flow is {}x{}, frames are {width}x{height}", start.width, start.height)));
    }
    let (w, h) = (width as f32, height as f32);
    let mut out = start;
    let (u, v) = out.planes_mut();
    let (mut dropped, mut known, mut outside) = (0usize, 0usize, 0usize);
    let mut longest = 0f32;
    for i in 0..u.len() {
        let (x, y) = ((i % width) as f32, (i / width) as f32);
        let (a, b) = (u[i], v[i]);
        let unknown = !(a.is_finite() && b.is_finite()) || a.abs() > UNKNOWN_THRESHOLD || b.abs() > UNKNOWN_THRESHOLD;
        if !unknown {
            known += 1;
            let (tx, ty) = (x + a, y + b);
            if !(0.0..=w - 1.0).contains(&tx) || !(0.0..=h - 1.0).contains(&ty) {
                outside += 1;
                longest = longest.max(a.abs()).max(b.abs());
            }
            if (-w..=2.0 * w).contains(&tx) && (-h..=2.0 * h).contains(&ty) {
                continue;
            }
        }
        (u[i], v[i]) = (0.0, 0.0);
        dropped += 1;
    }
    if known > 0 && outside as f64 > MAX_OUTSIDE * known as f64 {
        return Err(Error::Invalid(format!(
            "the initial flow maps {:.0} % of its pixels outside the second frame (vectors up to {longest:.0} px on {width}x{height} frames): not a flow of these frames",
            100.0 * outside as f64 / known as f64
        )));
    }
    Ok((out, dropped))
}

/// Whether a frame holds nothing to match: every pixel the same value, so that every flow
/// explains it equally and none is measured.
pub fn featureless(frame: &Plane) -> bool {
    let (lo, hi) = frame.data.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    // NaN-free by `check_inputs`: hi ≥ lo, equal when every pixel is the same.
    hi <= lo
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_and_far_vectors_start_from_zero_and_an_outside_start_is_refused() {
        let (w, h) = (16, 12);
        let mut f = Flow::constant(w, h, 1.0, -0.5);
        {
            let (u, v) = f.planes_mut();
            u[3] = 1.5e9; // Middlebury's unknown marker
            v[5] = f32::NAN;
            u[7] = 1e6; // far outside: no start there
        }
        let (p, dropped) = prepare(f.clone(), w, h).unwrap();
        assert_eq!(dropped, 3);
        assert_eq!((p.u()[3], p.v()[5], p.u()[7]), (0.0, 0.0, 0.0));
        assert_eq!((p.u()[0], p.v()[0]), (1.0, -0.5));
        // All of it 1000 px away: refused, with the share and the size.
        let m = prepare(Flow::constant(w, h, 1000.0, 0.0), w, h).unwrap_err().to_string();
        assert!(m.contains("100 %") && m.contains("outside the second frame"), "{m}");
        // A start of another size is refused.
        assert!(prepare(Flow::zeros(w + 1, h), w, h).is_err());
        // Unknown everywhere is no start at all: zero.
        let (p, dropped) = prepare(Flow::constant(w, h, f32::NAN, 0.0), w, h).unwrap();
        assert_eq!((dropped, p.u().iter().all(|&x| x == 0.0)), (w * h, true));
    }

    #[test]
    fn a_constant_frame_is_featureless() {
        assert!(featureless(&Plane::from_vec(4, 4, vec![0.0; 16])));
        let mut d = vec![0.3; 16];
        d[9] = 0.31;
        assert!(!featureless(&Plane::from_vec(4, 4, d)));
    }
}
