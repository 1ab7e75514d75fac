//! Median filtering of the flow between warping stages (Sun, Roth & Black, "Secrets of optical
//! flow", 2010): it removes isolated outliers that the energy's local minima leave behind.

use crate::flow::Flow;
use super::median_window::{samples_per_side, Sampling, Window};
use crate::plane::{box_sum, Plane};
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
        flow.data[plane * n..(plane + 1) * n].par_chunks_mut(w).enumerate().for_each_init(
            || Vec::with_capacity((2 * radius + 1).pow(2)),
            |window: &mut Vec<f32>, (y, row)| {
                // The median of the window clipped to the frame, by selection.
                let mut clipped = |x: usize| -> f32 {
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
                    *window.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
                };
                if radius == 1 && y >= 1 && y + 1 < h && w >= 3 {
                    // Full 3×3 windows everywhere but the two end columns.
                    median3x3_interior(s, w, y, &mut row[1..w - 1]);
                    row[0] = clipped(0);
                    row[w - 1] = clipped(w - 1);
                } else {
                    for (x, o) in row.iter_mut().enumerate() {
                        *o = clipped(x);
                    }
                }
            },
        );
    }
}

/// The 3×3 medians of row y's columns 1 … w−2 (`out`), by the compare-exchange network on groups
/// of LANES windows; a short last group repeats its last window in the spare lanes. Needs
/// 1 ≤ y ≤ h−2.
fn median3x3_interior(s: &[f32], w: usize, y: usize, out: &mut [f32]) {
    for (g, group) in out.chunks_mut(LANES).enumerate() {
        let (x0, count) = (1 + g * LANES, group.len());
        let mut samples = [[0i32; LANES]; 9];
        for (k, lanes) in samples.iter_mut().enumerate() {
            // Sample k of the window centred at (x0 + l, y) is (x0 + l + k%3 − 1, y + k/3 − 1).
            let start = (y + k / 3 - 1) * w + x0 + k % 3 - 1;
            for (l, v) in lanes.iter_mut().enumerate() {
                *v = ordered(s[start + l.min(count - 1)]);
            }
        }
        for (o, m) in group.iter_mut().zip(median9(samples)) {
            *o = from_ordered(m);
        }
    }
}

/// Flips the magnitude bits of negative values: applied to an f32's bits it gives integers in
/// `f32::total_cmp`'s order (the transform `total_cmp` itself applies), so that integer min/max
/// sort floats without branches. It keeps the sign bit, so it is its own inverse.
#[inline]
fn toggle(b: i32) -> i32 {
    b ^ (((b >> 31) as u32) >> 1) as i32
}

/// An f32 as an integer in `f32::total_cmp`'s order (see [`toggle`]).
#[inline]
pub(super) fn ordered(x: f32) -> i32 {
    toggle(x.to_bits() as i32)
}

/// The f32 of an [`ordered`] integer.
#[inline]
pub(super) fn from_ordered(k: i32) -> f32 {
    f32::from_bits(toggle(k) as u32)
}

/// Median of nine by a fixed network of 19 compare-exchanges (Paeth's, as in Devillard's
/// "Fast median search"): branch-free, where the general quickselect of the 3×3 filter's
/// interior windows spent most of its time in unpredictable branches. It runs on L windows at
/// once (`p[k][l]` is sample k of window l), so that each compare-exchange is one vector min and
/// max over the lanes.
#[inline]
fn median9<const L: usize>(mut p: [[i32; L]; 9]) -> [i32; L] {
    for (a, b) in [(1, 2), (4, 5), (7, 8), (0, 1), (3, 4), (6, 7), (1, 2), (4, 5), (7, 8), (0, 3), (5, 8), (4, 7), (3, 6), (1, 4), (2, 5), (4, 7), (4, 2), (6, 4), (4, 2)] {
        let (x, y) = (p[a], p[b]);
        for l in 0..L {
            (p[a][l], p[b][l]) = (x[l].min(y[l]), x[l].max(y[l]));
        }
    }
    p[4]
}

/// Windows per call of `median9` in the 3×3 filter (two SSE registers of i32).
const LANES: usize = 8;

/// Neighbours of the guided median weighing less than this (against 1 for the centre) hardly
/// move a median of dozens; leaving them out shortens the selection.
const NEGLIGIBLE: f32 = 1e-4;

/// The guided median's range weight exp(−d²/2σ_i²) is tabulated in this many steps over
/// |d| ∈ [0, 1] (intensities lie in [0, 1]).
const BINS: usize = 4096;

/// Settings of the image-guided weighted median (Sun, Roth & Black 2010, "Classic+NL").
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GuidedMedian {
    /// Window radius (0 = off).
    pub radius: usize,
    /// Spacing of the window's samples: a sparse window reaches as far as a dense one for a
    /// fraction of the cost (measured on Middlebury with the filter on every level and a 0.25 px
    /// edge: radius 6 every 2nd pixel, 49 samples, EPE 0.277; radius 5 dense, 121 samples, 0.280). The radius should be a multiple of it, so
    /// that the centre is sampled.
    pub stride: usize,
    /// σ of the spatial weight (px).
    pub sigma_space: f32,
    /// σ of the intensity weight (intensities in [0, 1]).
    pub sigma_intensity: f32,
    /// Only pixels within `radius` of a flow discontinuity (a neighbour differing by more than
    /// this many px in u or v) are filtered; elsewhere the flow is smooth and the median would
    /// only cost time.
    pub edge: f32,
    /// Only on pyramid levels of at least this fraction of full resolution. The window has
    /// the same size in pixels on every level, so on a coarse level it spans much of the scene
    /// and the median erases any object smaller than half of it, motion included (measured on
    /// 16 held-out data_synth scenes: 2.567 without the filter, 3.494 with it on every level,
    /// 2.722 / 2.659 / 2.679 / 2.682 from 0.15 / 0.25 / 0.35 / 0.5 on; Middlebury 0.282 / 0.282 /
    /// 0.285 / 0.286 / 0.288, Chairs 2.602 / 2.562 / 2.578 / 2.621 / 2.652). A window shrinking
    /// with the level instead (radius 6·scale) kept the objects (2.604) but lost most of the
    /// gain elsewhere (Middlebury 0.290, Chairs 2.646).
    pub min_scale: f32,
}

impl Default for GuidedMedian {
    fn default() -> Self {
        GuidedMedian { radius: 6, stride: 2, sigma_space: 7.0, sigma_intensity: 0.015, edge: 0.5, min_scale: 0.25 }
    }
}

/// Replaces each component of `flow` near a motion boundary by its weighted median over a
/// (2r+1)² window, the weight of neighbour y of x being
///   w(x, y) = exp(−|x − y|²/2σ_s² − (I(x) − I(y))²/2σ_i²) · o(y),
/// o = 1 on visible pixels and 0.01 on occluded ones: the weighted median minimises
/// Σ_y w(x, y)|V(x) − V(y)|, the non-local term of Classic+NL, so a pixel takes the motion of
/// the visible neighbours that look like it, and boundaries follow the image's edges.
pub fn guided_median_filter(flow: &mut Flow, guide: &Plane, visible: &[f32], p: &GuidedMedian) {
    if p.radius == 0 {
        return;
    }
    let (w, h) = (flow.width, flow.height);
    let n = w * h;
    let src = flow.data.clone();
    let (su, sv) = src.split_at(n);
    // Discontinuities, widened by the window: the pixels whose window crosses one.
    let edges: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let jump = |j: usize| (su[i] - su[j]).abs().max((sv[i] - sv[j]).abs()) > p.edge;
            ((x + 1 < w && jump(i + 1)) || (y + 1 < h && jump(i + w))) as u8 as f64
        })
        .collect();
    let near = box_sum(&edges, w, h, p.radius);
    let (r, s) = (p.radius as isize, p.stride);
    let k = samples_per_side(p.radius, s);
    // Sample (row q, column c) lies at offset (s·c − r, s·q − r) from the centre.
    let spatial: Vec<f32> = (0..k)
        .flat_map(|q| (0..k).map(move |c| ((s * c) as isize - r, (s * q) as isize - r)))
        .map(|(dx, dy)| (-((dx * dx + dy * dy) as f32) / (2.0 * p.sigma_space * p.sigma_space)).exp())
        .collect();
    let k_int = 1.0 / (2.0 * p.sigma_intensity * p.sigma_intensity);
    let range: Vec<f32> = (0..=BINS).map(|b| {
        let d = b as f32 / BINS as f32;
        (-d * d * k_int).exp()
    }).collect();
    let sampling = Sampling { size: (w, h), radius: p.radius, stride: s, u: su, v: sv, spatial: &spatial, range: &range, bins: BINS, guide: &guide.data, visible, negligible: NEGLIGIBLE };
    let (du, dv) = flow.data.split_at_mut(n);
    du.par_chunks_mut(w).zip(dv.par_chunks_mut(w)).enumerate().for_each_init(
        || Window::new(k),
        |win: &mut Window, (y, (ru, rv))| {
            win.begin_row(&sampling, y);
            // The centres x, x + s, x + 2s, … of a row share all but one column of their
            // windows: along each such run of filtered pixels the window slides.
            for class in 0..s.min(w) {
                let mut last = None;
                for x in (class..w).step_by(s) {
                    if near[y * w + x] == 0.0 {
                        continue;
                    }
                    match last {
                        Some(l) if l + s == x => win.slide(&sampling, x),
                        _ => win.fill(&sampling, x),
                    }
                    last = Some(x);
                    let half = win.weigh(&sampling, x, guide.data[y * w + x]);
                    if let Some(m) = win.medians(half) {
                        (ru[x], rv[x]) = m;
                    }
                }
            }
        },
    );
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

    /// The 3×3 filter (vectorised interior, clipped borders) equals the median of each window by
    /// definition, on widths that leave full and partial groups of lanes.
    #[test]
    fn three_by_three_filter_matches_the_definition() {
        let mut rng = data_synth::rng::Rng::new(9);
        for (w, h) in [(3, 3), (10, 4), (21, 9), (17, 5)] {
            let mut f = Flow::constant(w, h, 0.0, 0.0);
            // Ties and large values as well as noise.
            f.data.iter_mut().for_each(|x| *x = if rng.uniform() < 0.3 { rng.below(3) as f32 } else { (rng.normal() * 5.0) as f32 });
            let src = f.data.clone();
            median_filter(&mut f, 1);
            for c in 0..2 {
                for y in 0..h {
                    for x in 0..w {
                        let mut window = Vec::new();
                        for yy in y.saturating_sub(1)..(y + 2).min(h) {
                            for xx in x.saturating_sub(1)..(x + 2).min(w) {
                                window.push(src[c * w * h + yy * w + xx]);
                            }
                        }
                        window.sort_by(|a, b| a.total_cmp(b));
                        let want = window[window.len() / 2];
                        assert_eq!(f.data[c * w * h + y * w + x].to_bits(), want.to_bits(), "{w}x{h}, channel {c}, ({x}, {y})");
                    }
                }
            }
        }
    }

    /// The compare-exchange network returns the median of every ordering of nine distinct
    /// values (all 9! of them) and of random values with ties, signed zeros and infinities,
    /// as the quickselect on `total_cmp` does.
    #[test]
    fn median_of_nine_network_matches_the_definition() {
        let mut p: Vec<usize> = (0..9).collect();
        let mut count = 0;
        crate::segment::permute(&mut p, 0, &mut |q| {
            assert_eq!(median9::<1>(std::array::from_fn(|i| [q[i] as i32])), [4], "{q:?}");
            count += 1;
        });
        assert_eq!(count, 362_880);
        let mut rng = data_synth::rng::Rng::new(4);
        let pool = [0.0f32, -0.0, 1.0, -1.0, f32::INFINITY, f32::NEG_INFINITY, 0.5, 1e-30, -1e-30];
        for _ in 0..20_000 {
            let v: [f32; 9] = std::array::from_fn(|_| if rng.uniform() < 0.5 { pool[rng.below(9) as usize] } else { (rng.normal() * 3.0) as f32 });
            let mut sorted = v;
            sorted.sort_by(|a, b| a.total_cmp(b));
            let got = from_ordered(median9::<1>(v.map(|x| [ordered(x)]))[0]);
            assert_eq!(got.to_bits(), sorted[4].to_bits(), "{v:?}");
        }
    }

    /// The weighted median of (value, weight) pairs by its definition: sort by value, accumulate
    /// the weights, take the first value where the sum reaches half the total.
    /// None for no pairs.
    fn median_by_definition(pairs: &[(f32, f32)]) -> Option<f32> {
        let mut sorted = pairs.to_vec();
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let half = 0.5 * sorted.iter().map(|p| p.1 as f64).sum::<f64>();
        let mut acc = 0.0;
        sorted.iter().find(|p| {
            acc += p.1 as f64;
            acc >= half
        }).map(|p| p.0)
    }

    /// The filter by its definition, pixel by pixel: the pixels within the radius of a jump over
    /// the edge threshold (in the window clipped to the frame) take, per component, the weighted
    /// median of their window's samples (clipped, the negligible weights left out), by sorting
    /// (value, weight) pairs; interior windows and clipped ones alike, to the bit. The default
    /// window, and radii and strides (a radius not a multiple of the stride among them) whose
    /// windows slide along runs of filtered pixels broken by unfiltered ones.
    #[test]
    fn guided_median_is_its_definition_to_the_bit() {
        let mut rng = data_synth::rng::Rng::new(21);
        let default = GuidedMedian::default();
        let settings = [
            (23usize, 17usize, default),
            (60, 45, default),
            (9, 40, default),
            (37, 29, GuidedMedian { radius: 4, stride: 1, ..default }),
            (41, 26, GuidedMedian { radius: 7, stride: 3, ..default }),
        ];
        for (w, h, p) in settings {
            let n = w * h;
            // Blocks of motion with noise, so that some windows cross jumps and others do not.
            let block = |i: usize| ((i % w) / 20 + 3 * ((i / w) / 16)) as f32;
            let mut flow = Flow::zeros(w, h);
            for i in 0..n {
                flow.data[i] = block(i) * 1.5 + 0.05 * rng.normal() as f32;
                flow.data[n + i] = -block(i) + 0.05 * rng.normal() as f32;
            }
            let guide = Plane::from_vec(w, h, (0..n).map(|i| 0.1 * block(i) % 1.0 + 0.01 * rng.uniform() as f32).collect());
            let visible: Vec<f32> = (0..n).map(|_| if rng.uniform() < 0.8 { 1.0 } else { 0.0 }).collect();
            let src = flow.clone();
            guided_median_filter(&mut flow, &guide, &visible, &p);
            let r = p.radius as isize;
            let k_int = 1.0 / (2.0 * p.sigma_intensity * p.sigma_intensity);
            let (mut filtered, mut kept) = (0, 0);
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let i = y as usize * w + x as usize;
                    let inside = |xx: isize, yy: isize| xx >= 0 && yy >= 0 && xx < w as isize && yy < h as isize;
                    let jump = |a: usize, b: usize| (src.u()[a] - src.u()[b]).abs().max((src.v()[a] - src.v()[b]).abs()) > p.edge;
                    let near = (-r..=r).any(|dy| (-r..=r).any(|dx| {
                        let (xx, yy) = (x + dx, y + dy);
                        inside(xx, yy) && {
                            let j = yy as usize * w + xx as usize;
                            (xx + 1 < w as isize && jump(j, j + 1)) || (yy + 1 < h as isize && jump(j, j + w))
                        }
                    }));
                    for c in 0..2 {
                        let got = flow.data[c * n + i];
                        if !near {
                            assert_eq!(got.to_bits(), src.data[c * n + i].to_bits());
                            kept += 1;
                            continue;
                        }
                        let mut pairs = Vec::new();
                        for dy in (-r..=r).step_by(p.stride) {
                            for dx in (-r..=r).step_by(p.stride) {
                                let (xx, yy) = (x + dx, y + dy);
                                if !inside(xx, yy) {
                                    continue;
                                }
                                let j = yy as usize * w + xx as usize;
                                let space = (-((dx * dx + dy * dy) as f32) / (2.0 * p.sigma_space * p.sigma_space)).exp();
                                let bin = ((guide.data[j] - guide.data[i]).abs() * BINS as f32).min(BINS as f32) as usize;
                                let d = bin as f32 / BINS as f32;
                                let wt = space * (-d * d * k_int).exp() * if visible[j] > 0.0 { 1.0 } else { 0.01 };
                                if wt >= NEGLIGIBLE {
                                    pairs.push((src.data[c * n + j], wt));
                                }
                            }
                        }
                        // A window with no sample that counts leaves the pixel as it was.
                        let want = median_by_definition(&pairs).unwrap_or(src.data[c * n + i]);
                        assert_eq!(got.to_bits(), want.to_bits(), "{w}x{h}, component {c}, pixel ({x}, {y})");
                        filtered += 1;
                    }
                }
            }
            println!("{w}x{h}: {filtered} filtered and {kept} kept components match the definition");
            assert!(filtered > 0 && kept > 0, "{filtered} filtered, {kept} kept: the scene must have both");
        }
    }

    /// A motion boundary 2 px off the image's edge moves onto it; away from it nothing changes.
    #[test]
    fn guided_median_moves_a_boundary_onto_the_image_edge() {
        let (w, h) = (24, 16);
        let guide = Plane::from_vec(w, h, (0..w * h).map(|i| if i % w < 10 { 0.2 } else { 0.8 }).collect());
        let mut f = Flow::zeros(w, h);
        for i in 0..w * h {
            f.data[i] = if i % w < 12 { 1.0 } else { 3.0 };
            f.data[w * h + i] = -0.5;
        }
        let p = GuidedMedian { radius: 4, stride: 1, ..Default::default() };
        guided_median_filter(&mut f, &guide, &vec![1.0; w * h], &p);
        for i in 0..w * h {
            let expect = if i % w < 10 { 1.0 } else { 3.0 };
            assert_eq!(f.u()[i], expect, "pixel ({}, {})", i % w, i / w);
            assert_eq!(f.v()[i], -0.5);
        }
    }
}
