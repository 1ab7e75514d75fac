//! The interior of each motion's region: the pixels at least a margin away from any pixel of
//! another label. The F of a motion is refitted to its interior only, because the refined flow's
//! gross errors sit in bands along motion boundaries (halos of ≥ 5 px where the smoothness drags
//! a background along with a moving object), and an F free to follow them fits the errors, not
//! the motion: with the true F's of 32 data_synth scenes held fixed, labels from refined flow
//! reach 90 % on 28 of 32 scenes (from zero), and refitted to every labelled pixel on 23; refitted
//! to the interiors (margin 4–8 px) on 29.

/// City-block distance from each pixel of a W×H labelling to the nearest pixel whose label
/// differs from a 4-neighbour's (0 on both sides of a boundary): two raster passes of the
/// chamfer transform (Rosenfeld & Pfaltz, 1966), exact for the L1 metric.
pub fn boundary_distance(labels: &[u8], w: usize, h: usize) -> Vec<u32> {
    let far = u32::MAX / 2;
    let mut d: Vec<u32> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let l = labels[i];
            let edge = (x + 1 < w && labels[i + 1] != l) || (x > 0 && labels[i - 1] != l) || (y + 1 < h && labels[i + w] != l) || (y > 0 && labels[i - w] != l);
            if edge { 0 } else { far }
        })
        .collect();
    for i in 0..w * h {
        if i % w > 0 {
            d[i] = d[i].min(d[i - 1] + 1);
        }
        if i >= w {
            d[i] = d[i].min(d[i - w] + 1);
        }
    }
    for i in (0..w * h).rev() {
        if i % w + 1 < w {
            d[i] = d[i].min(d[i + 1] + 1);
        }
        if i + w < w * h {
            d[i] = d[i].min(d[i + w] + 1);
        }
    }
    d
}

/// Whether each pixel lies at least `margin` pixels (L1) from a label boundary.
pub fn interior(labels: &[u8], w: usize, h: usize, margin: f64) -> Vec<bool> {
    boundary_distance(labels, w, h).into_iter().map(|d| d as f64 >= margin).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_are_the_l1_distance_to_the_nearest_boundary_pixel() {
        // A 7×5 labelling with a 2×2 block of label 1; compare with brute force.
        let (w, h) = (7, 5);
        let labels: Vec<u8> = (0..w * h).map(|i| ((2..4).contains(&(i % w)) && (1..3).contains(&(i / w))) as u8).collect();
        let d = boundary_distance(&labels, w, h);
        let edge = |i: usize| {
            let (x, y) = (i % w, i / w);
            [(x + 1 < w).then(|| i + 1), (x > 0).then(|| i - 1), (y + 1 < h).then(|| i + w), (y > 0).then(|| i - w)].into_iter().flatten().any(|j| labels[j] != labels[i])
        };
        for i in 0..w * h {
            let brute = (0..w * h).filter(|&j| edge(j)).map(|j| ((i % w) as i64 - (j % w) as i64).unsigned_abs() + ((i / w) as i64 - (j / w) as i64).unsigned_abs()).min().unwrap();
            assert_eq!(d[i] as u64, brute, "pixel {i}");
        }
        // One label: no boundary, every pixel is interior at any margin.
        assert!(interior(&[3u8; 12], 4, 3, 100.0).iter().all(|&x| x));
    }
}
