//! Dead-leaves textures: occluding discs of random gray level with a scale-invariant size law,
//! the classic model of natural-image statistics (Matheron; Lee, Mumford & Huang 2001). The
//! value-noise textures of [`crate::texture`] are smooth within a surface; real surfaces are full
//! of sharp edges, and a flow network trained only on the former does poorly on photographs.
//! Each tile is rendered once into a [`Photo`] (so it is sampled with the photo's mip pyramid,
//! and aliases no more than a photograph would) and wraps around, so it tiles a plane seamlessly.
//!
//! Rendering is front to back: leaf k covers a pixel with coverage α_k ∈ [0, 1] (its disc,
//! anti-aliased over one texel), and the pixel's value is Σ_k T_k α_k g_k with the transmittance
//! T_k = Π_{j<k} (1 − α_j) — the topmost leaf wins, and partial coverage at an edge blends with
//! what lies under it. Radii follow p(r) ∝ r⁻³ on [r_min, r_max], the law that makes the model
//! scale invariant.

use crate::photo::Photo;
use crate::rng::Rng;
use std::sync::Arc;

/// Settings of one tile.
#[derive(Clone, Copy, Debug)]
pub struct LeavesParams {
    /// Tile side in texels (the tile wraps around).
    pub size: usize,
    /// Smallest radius, texels.
    pub r_min: f64,
    /// Largest radius, texels.
    pub r_max: f64,
    /// Amplitude of each leaf's linear shading across its radius (0: flat leaves).
    pub shading: f64,
    /// Tile texels per scene texel: at the scenes' usual density a scene texel spans about
    /// 2.5 pixels, so a tile rendered 3× finer keeps its edges about one pixel wide.
    pub scale: f64,
}

impl Default for LeavesParams {
    fn default() -> Self {
        LeavesParams { size: 1024, r_min: 4.0, r_max: 300.0, shading: 0.15, scale: 3.0 }
    }
}

/// Transmittance below which a pixel counts as covered.
const COVERED: f32 = 1e-3;

/// Renders one tile (values in [0, 1], row-major `size × size`), deterministic in `rng`.
pub fn render(p: &LeavesParams, rng: &mut Rng) -> Vec<f32> {
    let n = p.size;
    let mut value = vec![0.0f32; n * n];
    let mut trans = vec![1.0f32; n * n];
    let mut uncovered = n * n;
    // r = (r_min⁻² − u (r_min⁻² − r_max⁻²))^(−½) draws p(r) ∝ r⁻³ by inverting its CDF.
    let (a, b) = (p.r_min.powi(-2), p.r_min.powi(-2) - p.r_max.powi(-2));
    // A bound far above what a full cover needs (the mean leaf covers more than r_min² texels);
    // the loop stops once every pixel is covered.
    let max_leaves = 200 * n * n / (p.r_min * p.r_min).max(1.0) as usize;
    for _ in 0..max_leaves {
        if uncovered == 0 {
            break;
        }
        let r = (a - rng.uniform() * b).powf(-0.5);
        let (cx, cy) = (rng.uniform() * n as f64, rng.uniform() * n as f64);
        let g = rng.uniform_in(0.05, 0.95);
        let angle = rng.uniform_in(0.0, 2.0 * std::f64::consts::PI);
        let slope = rng.uniform_in(-p.shading, p.shading) / r;
        let (dx, dy) = (angle.cos() * slope, angle.sin() * slope);
        let reach = (r + 1.0).ceil() as i64;
        let (fx, fy) = (cx.floor(), cy.floor());
        for oy in -reach..=reach {
            let y = (fy as i64 + oy).rem_euclid(n as i64) as usize;
            let ddy = (fy + oy as f64 + 0.5) - cy;
            for ox in -reach..=reach {
                let ddx = (fx + ox as f64 + 0.5) - cx;
                // Coverage: 1 inside r − ½, 0 outside r + ½, linear across the edge texel.
                let alpha = (r + 0.5 - (ddx * ddx + ddy * ddy).sqrt()).clamp(0.0, 1.0) as f32;
                if alpha <= 0.0 {
                    continue;
                }
                let x = (fx as i64 + ox).rem_euclid(n as i64) as usize;
                let i = y * n + x;
                let t = trans[i];
                if t <= COVERED {
                    continue;
                }
                let shade = (g + dx * ddx + dy * ddy).clamp(0.0, 1.0) as f32;
                value[i] += t * alpha * shade;
                trans[i] = t * (1.0 - alpha);
                if trans[i] <= COVERED {
                    uncovered -= 1;
                }
            }
        }
    }
    // Whatever shows through the last leaves (a vanishing fraction) is mid-gray.
    value.iter_mut().zip(&trans).for_each(|(v, &t)| *v += t * 0.5);
    value
}

/// Most tiles a bank may hold: at the default size each takes 5.6 MB with its mip levels.
pub const MAX_TILES: usize = 256;

/// `count` dead-leaves tiles as photo textures, tile k depending only on (seed, k).
pub fn bank(count: usize, seed: u64, p: &LeavesParams) -> Vec<Arc<Photo>> {
    use rayon::prelude::*;
    (0..count)
        .into_par_iter()
        .map(|k| {
            let mut rng = Rng::for_item(seed ^ 0x1EAF_5EED, k as u64);
            Arc::new(Photo::new(p.size, p.size, render(p, &mut rng)).expect("a finite tile of side ≥ 2").scaled(p.scale))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_are_covered_edged_and_deterministic() {
        let p = LeavesParams { size: 128, ..Default::default() };
        let t = render(&p, &mut Rng::new(3));
        assert_eq!(t, render(&p, &mut Rng::new(3)));
        assert_ne!(t, render(&p, &mut Rng::new(4)));
        assert!(t.iter().all(|v| (0.0..=1.0).contains(v)));
        // Occlusion edges: many neighbouring texels differ by more than 0.1 (a smooth noise
        // texture has almost none), and the contrast spans most of the range.
        let n = p.size;
        let edges = (0..n * n).filter(|&i| (t[i] - t[(i / n) * n + (i % n + 1) % n]).abs() > 0.1).count();
        println!("edge texels: {:.1} %", 100.0 * edges as f64 / (n * n) as f64);
        assert!(edges > n * n / 50, "{edges}");
        let (lo, hi) = t.iter().fold((1.0f32, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(lo < 0.2 && hi > 0.8, "{lo} {hi}");
    }

    #[test]
    fn tiles_wrap_around_seamlessly() {
        // The jump across the tile's seam is like any other pair of neighbours: a seam would
        // show as a line of differences.
        let p = LeavesParams { size: 128, ..Default::default() };
        let t = render(&p, &mut Rng::new(5));
        let n = p.size;
        let across = |x0: usize, x1: usize| (0..n).map(|y| (t[y * n + x0] - t[y * n + x1]).abs() as f64).sum::<f64>() / n as f64;
        let seam = across(n - 1, 0);
        let inner: f64 = (0..n - 1).map(|x| across(x, x + 1)).sum::<f64>() / (n - 1) as f64;
        println!("mean jump across the seam {seam:.4}, inside {inner:.4}");
        assert!(seam < 3.0 * inner, "{seam} vs {inner}");
    }
}
