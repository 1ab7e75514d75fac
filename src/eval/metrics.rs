//! Flow accuracy measures, defined as the public benchmarks and `peers.py` define them:
//! EPE = mean ‖V − V_gt‖ over valid pixels; EPE-noc over valid ∩ non-occluded; Fl = % of pixels
//! with EPE > 3 px and EPE > 5 % of ‖V_gt‖ (KITTI); AE = mean angle between (u, v, 1) and
//! (u_gt, v_gt, 1) in degrees (Middlebury). Non-finite predictions count as zero flow.

use crate::flow::Flow;
use serde::Serialize;

/// Errors of one prediction over one pixel set.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct Scores {
    /// Mean end-point error (px).
    pub epe: f64,
    /// Percent outliers (EPE > 3 px and > 5 % of |gt|).
    pub fl: f64,
    /// Mean angular error (degrees).
    pub ae: f64,
    /// Pixels scored.
    pub count: usize,
}

/// A predicted vector as scored: non-finite (or absurdly large) predictions count as zero flow.
#[inline]
fn predicted(u: f32, v: f32) -> (f64, f64) {
    let ok = u.is_finite() && v.is_finite() && u.abs() <= 1e9 && v.abs() <= 1e9;
    if ok {
        (u as f64, v as f64)
    } else {
        (0.0, 0.0)
    }
}

/// Scores over `valid` (all) and over `valid ∩ noc` (if a non-occlusion mask is given).
pub fn score(pred: &Flow, gt: &Flow, valid: &[bool], noc: Option<&[bool]>) -> (Option<Scores>, Option<Scores>) {
    let n = gt.pixels();
    let (pu, pv, gu, gv) = (pred.u(), pred.v(), gt.u(), gt.v());
    let mut all = Acc::default();
    let mut nocc = Acc::default();
    for i in 0..n {
        if !valid[i] {
            continue;
        }
        let (a, b) = predicted(pu[i], pv[i]);
        let (c, d) = (gu[i] as f64, gv[i] as f64);
        let epe = ((a - c).powi(2) + (b - d).powi(2)).sqrt();
        let mag = (c * c + d * d).sqrt();
        let outlier = epe > 3.0 && epe > 0.05 * mag;
        let cos = (a * c + b * d + 1.0) / ((a * a + b * b + 1.0).sqrt() * (mag * mag + 1.0).sqrt());
        let ae = cos.clamp(-1.0, 1.0).acos().to_degrees();
        all.add(epe, outlier, ae);
        if noc.is_some_and(|m| m[i]) {
            nocc.add(epe, outlier, ae);
        }
    }
    (all.finish(), if noc.is_some() { nocc.finish() } else { None })
}

/// The valid pixels whose true target `(x + u_gt, y + v_gt)` lies outside the frame (no data
/// term can see them: their flow is extrapolation) and those whose target stays in it.
pub fn frame_split(gt: &Flow, valid: &[bool]) -> (Vec<bool>, Vec<bool>) {
    let (w, h) = (gt.width, gt.height);
    let (gu, gv) = (gt.u(), gt.v());
    let (xmax, ymax) = ((w - 1) as f64, (h - 1) as f64);
    let out: Vec<bool> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f64 + gu[i] as f64, (i / w) as f64 + gv[i] as f64);
            valid[i] && !(x >= 0.0 && x <= xmax && y >= 0.0 && y <= ymax)
        })
        .collect();
    let inside = valid.iter().zip(&out).map(|(&v, &o)| v && !o).collect();
    (out, inside)
}

/// How well a per-pixel confidence ranks the errors (the sparsification curves of Ilg et al.,
/// "Uncertainty estimates and multi-hypotheses networks for optical flow", ECCV 2018): the mean
/// EPE of the pixels left after removing the fraction f of them, least confident first, against
/// the oracle that removes the largest errors first, for f = 0, 0.05, …, 0.95.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct Sparsification {
    /// Area between the confidence's curve and the oracle's (mean over the 20 fractions, px):
    /// 0 for a confidence that orders the errors exactly.
    pub ause: f64,
    /// Mean EPE of the most confident half of the pixels.
    pub epe_half: f64,
    /// The oracle's: mean EPE of the half with the smallest errors.
    pub oracle_half: f64,
    /// Mean EPE of all the pixels scored (the curves' start).
    pub epe: f64,
}

/// Fractions of the sparsification curves.
const SPARSIFICATION_STEPS: usize = 20;

/// Sparsification of `pred` against `gt` over `valid`, ranked by `confidence` (higher = more
/// trusted; ties keep pixel order, so the result is deterministic). None without valid pixels.
pub fn sparsification(pred: &Flow, gt: &Flow, valid: &[bool], confidence: &[f32]) -> Option<Sparsification> {
    let (pu, pv, gu, gv) = (pred.u(), pred.v(), gt.u(), gt.v());
    let mut px: Vec<(f32, f64)> = (0..gt.pixels())
        .filter(|&i| valid[i])
        .map(|i| {
            let (a, b) = predicted(pu[i], pv[i]);
            let epe = ((a - gu[i] as f64).powi(2) + (b - gv[i] as f64).powi(2)).sqrt();
            (if confidence[i].is_nan() { f32::NEG_INFINITY } else { confidence[i] }, epe)
        })
        .collect();
    if px.is_empty() {
        return None;
    }
    let n = px.len();
    // Most trusted first: the curve at fraction f is the mean over the first n(1 − f).
    px.sort_by(|a, b| b.0.total_cmp(&a.0));
    let by_conf: Vec<f64> = px.iter().map(|p| p.1).collect();
    let mut oracle = by_conf.clone();
    oracle.sort_by(f64::total_cmp);
    let prefix = |v: &[f64]| -> Vec<f64> {
        let mut acc = vec![0.0; v.len() + 1];
        for (k, &e) in v.iter().enumerate() {
            acc[k + 1] = acc[k] + e;
        }
        acc
    };
    let (pc, po) = (prefix(&by_conf), prefix(&oracle));
    let kept = |f: f64| ((n as f64 * (1.0 - f)).round() as usize).clamp(1, n);
    let mean = |p: &[f64], k: usize| p[k] / k as f64;
    let ause = (0..SPARSIFICATION_STEPS)
        .map(|s| {
            let k = kept(s as f64 / SPARSIFICATION_STEPS as f64);
            mean(&pc, k) - mean(&po, k)
        })
        .sum::<f64>()
        / SPARSIFICATION_STEPS as f64;
    let half = kept(0.5);
    Some(Sparsification { ause, epe_half: mean(&pc, half), oracle_half: mean(&po, half), epe: mean(&pc, n) })
}

#[derive(Default)]
struct Acc {
    epe: f64,
    fl: usize,
    ae: f64,
    n: usize,
}

impl Acc {
    fn add(&mut self, epe: f64, outlier: bool, ae: f64) {
        self.epe += epe;
        self.fl += outlier as usize;
        self.ae += ae;
        self.n += 1;
    }
    fn finish(&self) -> Option<Scores> {
        (self.n > 0).then(|| Scores {
            epe: self.epe / self.n as f64,
            fl: 100.0 * self.fl as f64 / self.n as f64,
            ae: self.ae / self.n as f64,
            count: self.n,
        })
    }
}

/// The median of `values` (NaN-free): the middle one, or the mean of the middle two for an even
/// count, as Python's `statistics.median` takes it; None when empty.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if !n.is_multiple_of(2) => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 5×4 flow moving everything 1.5 px right: the two right columns' targets leave the frame
    /// (x + 1.5 > 4 from x = 3 on), one invalid pixel is in neither set.
    #[test]
    fn frame_split_finds_the_targets_that_leave() {
        let gt = Flow::constant(5, 4, 1.5, 0.0);
        let mut valid = vec![true; 20];
        valid[4] = false;
        let (out, inside) = frame_split(&gt, &valid);
        for i in 0..20 {
            assert_eq!(out[i], valid[i] && i % 5 >= 3, "pixel {i}");
            assert_eq!(inside[i], valid[i] && i % 5 < 3, "pixel {i}");
        }
        // Onto the last row exactly stays in (row 0 + 3); past it leaves (rows 1–3).
        let edge = Flow::constant(5, 4, 0.0, 3.0);
        let (out, _) = frame_split(&edge, &[true; 20]);
        assert!(out.iter().enumerate().all(|(i, &o)| o == (i / 5 >= 1)), "{out:?}");
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
    }

    #[test]
    fn known_errors() {
        let gt = Flow::constant(4, 1, 3.0, 4.0);
        let mut pred = gt.clone();
        pred.data[0] = 3.0 + 6.0; // EPE 6 > 3 and > 0.05·5: an outlier
        pred.data[4 + 1] = f32::NAN; // scored as zero flow: EPE 5
        let valid = [true, true, true, false];
        let (all, noc) = score(&pred, &gt, &valid, Some(&[true, false, true, true]));
        let all = all.unwrap();
        assert_eq!(all.count, 3);
        assert!((all.epe - 11.0 / 3.0).abs() < 1e-9);
        assert!((all.fl - 200.0 / 3.0).abs() < 1e-9);
        let noc = noc.unwrap();
        assert_eq!(noc.count, 2);
        assert!((noc.epe - 3.0).abs() < 1e-9);
    }

    /// A confidence that orders the errors exactly has AUSE 0 and its best half is the oracle's;
    /// the reversed order has a positive AUSE and keeps the worst half.
    #[test]
    fn sparsification_of_exact_and_reversed_rankings() {
        let n = 40;
        let gt = Flow::zeros(n, 1);
        let mut pred = Flow::zeros(n, 1);
        for i in 0..n {
            pred.data[i] = i as f32 * 0.25; // EPE 0.25·i
        }
        let valid = vec![true; n];
        let exact: Vec<f32> = (0..n).map(|i| -(i as f32)).collect();
        let s = sparsification(&pred, &gt, &valid, &exact).unwrap();
        assert!(s.ause.abs() < 1e-12 && (s.epe_half - s.oracle_half).abs() < 1e-12, "{s:?}");
        assert!((s.epe - 0.25 * 19.5).abs() < 1e-12);
        assert!((s.oracle_half - 0.25 * 9.5).abs() < 1e-12);
        let reversed: Vec<f32> = (0..n).map(|i| i as f32).collect();
        let r = sparsification(&pred, &gt, &valid, &reversed).unwrap();
        assert!(r.ause > 1.0 && (r.epe_half - 0.25 * 29.5).abs() < 1e-12, "{r:?}");
        assert!(sparsification(&pred, &gt, &vec![false; n], &exact).is_none());
    }
}
