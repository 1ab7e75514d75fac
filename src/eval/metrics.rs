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
        let ok = pu[i].is_finite() && pv[i].is_finite() && pu[i].abs() <= 1e9 && pv[i].abs() <= 1e9;
        let (a, b) = if ok { (pu[i] as f64, pv[i] as f64) } else { (0.0, 0.0) };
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
