//! Median filtering of the flow between warping stages (Sun, Roth & Black, "Secrets of optical
//! flow", 2010): it removes isolated outliers that the energy's local minima leave behind.

use crate::flow::Flow;
use rayon::prelude::*;

/// Replaces each component of `flow` by its median over a (2r+1)² window (clipped at borders).
pub fn median_filter(flow: &mut Flow, radius: usize) {
    if radius == 0 {
        return;
    }
    let (w, h) = (flow.width, flow.height);
    let n = w * h;
    let src = flow.data.clone();
    let r = radius as isize;
    for plane in 0..2 {
        let s = &src[plane * n..(plane + 1) * n];
        flow.data[plane * n..(plane + 1) * n].par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let mut window = Vec::with_capacity((2 * radius + 1).pow(2));
            for (x, o) in row.iter_mut().enumerate() {
                window.clear();
                for dy in -r..=r {
                    let yy = y as isize + dy;
                    if yy < 0 || yy >= h as isize {
                        continue;
                    }
                    for dx in -r..=r {
                        let xx = x as isize + dx;
                        if xx >= 0 && xx < w as isize {
                            window.push(s[yy as usize * w + xx as usize]);
                        }
                    }
                }
                let mid = window.len() / 2;
                let (_, m, _) = window.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
                *o = *m;
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn removes_an_outlier_and_keeps_a_constant() {
        let mut f = Flow::constant(7, 6, 1.5, -0.5);
        f.data[3 * 7 + 3] = 40.0;
        median_filter(&mut f, 1);
        assert!(f.u().iter().all(|&x| x == 1.5));
        assert!(f.v().iter().all(|&x| x == -0.5));
    }
}
