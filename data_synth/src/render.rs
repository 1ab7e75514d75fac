//! Rendering by ray casting, and exact ground truth by construction.
//!
//! For pixel x of frame 1 the nearest surface hit gives the world point X (object o). Its position
//! in frame 2 is x' = π(K · P₂ · M_o X) and the flow is x' − x. It is *occluded* when x' leaves the
//! frame or when the ray through x' in frame 2 hits another surface point first (visibility test
//! at 1e-4 relative depth). The backward flow is the same construction from frame 2. Frames are
//! rendered with 3×3 supersampling (anti-aliased edges).

use crate::camera::Rigid;
use crate::scene::{Scene, Surface};
use nalgebra::Vector3;
use rayon::prelude::*;

/// A ray hit: surface index, depth along the camera's z axis, and the world point at that time.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Surface index.
    pub surface: usize,
    /// Camera-frame depth.
    pub depth: f64,
    /// Texture coordinates (texels).
    pub st: (f64, f64),
}

/// Which frame: 0 = first (surfaces as given), 1 = second (objects moved, second camera).
fn pose(scene: &Scene, frame: usize) -> Rigid {
    if frame == 0 { Rigid::identity() } else { scene.camera }
}

/// The nearest hit of the ray through pixel (x, y) of `frame`.
pub fn cast(scene: &Scene, frame: usize, x: f64, y: f64) -> Option<Hit> {
    let cam = pose(scene, frame);
    let inv = cam.inverse();
    let centre = inv.t;
    let dir = inv.r * scene.k.ray(x, y);
    let mut best: Option<Hit> = None;
    for (i, s) in scene.surfaces.iter().enumerate() {
        let m = if frame == 0 { Rigid::identity() } else { scene.motions[s.object] };
        if let Some((lambda, st)) = intersect(s, &m, &centre, &dir) {
            // dir has unit z in the camera frame, so λ is the camera depth.
            if best.is_none_or(|b| lambda < b.depth) {
                best = Some(Hit { surface: i, depth: lambda, st });
            }
        }
    }
    best
}

fn intersect(s: &Surface, m: &Rigid, c: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, (f64, f64))> {
    let o = m.apply(&s.origin);
    let (a, b) = (m.r * s.a, m.r * s.b);
    let n = a.cross(&b);
    let denom = n.dot(d);
    if denom.abs() < 1e-12 {
        return None;
    }
    let lambda = n.dot(&(o - c)) / denom;
    if lambda <= 1e-6 {
        return None;
    }
    let p = c + d * lambda - o;
    let (sa, sb) = (p.dot(&a), p.dot(&b));
    (sa.abs() <= s.half_a && sb.abs() <= s.half_b).then_some((lambda, (sa * s.texel_density, sb * s.texel_density)))
}

/// World point of a hit in `frame` at pixel (x, y).
fn world_point(scene: &Scene, frame: usize, x: f64, y: f64, depth: f64) -> Vector3<f64> {
    pose(scene, frame).inverse().apply(&(scene.k.ray(x, y) * depth))
}

/// Renders `frame` (intensities in [0, 1]) with `ss × ss` supersampling.
pub fn render(scene: &Scene, frame: usize, width: usize, height: usize, ss: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0f32;
            for j in 0..ss {
                for i in 0..ss {
                    let (px, py) = (x as f64 + (i as f64 + 0.5) / ss as f64 - 0.5, y as f64 + (j as f64 + 0.5) / ss as f64 - 0.5);
                    acc += match cast(scene, frame, px, py) {
                        Some(h) => scene.textures[scene.surfaces[h.surface].texture].sample(h.st.0, h.st.1),
                        None => 0.0,
                    };
                }
            }
            *o = acc / (ss * ss) as f32;
        }
    });
    out
}

/// Exact flow from `frame` to the other one, its occlusion mask and the motion labels.
pub struct Truth {
    /// u plane then v plane.
    pub flow: Vec<f32>,
    /// True where the pixel is not visible in the other frame (or leaves it).
    pub occluded: Vec<bool>,
    /// Object id per pixel (0 = static, 255 = no surface).
    pub labels: Vec<u8>,
}

/// Ground truth for `frame` (0: forward flow, 1: backward flow).
pub fn truth(scene: &Scene, frame: usize, width: usize, height: usize) -> Truth {
    let n = width * height;
    let other = 1 - frame;
    let rows: Vec<Vec<(f32, f32, bool, u8)>> = (0..height)
        .into_par_iter()
        .map(|y| {
            (0..width)
                .map(|x| {
                    let (xf, yf) = (x as f64, y as f64);
                    let Some(h) = cast(scene, frame, xf, yf) else { return (0.0, 0.0, true, 255) };
                    let obj = scene.surfaces[h.surface].object;
                    let xw = world_point(scene, frame, xf, yf, h.depth);
                    let m = scene.motions[obj];
                    let moved = if frame == 0 { m.apply(&xw) } else { m.inverse().apply(&xw) };
                    let pc = pose(scene, other).apply(&moved);
                    let Some((x2, y2)) = scene.k.project(&pc) else { return (0.0, 0.0, true, obj as u8) };
                    let inside = x2 >= 0.0 && y2 >= 0.0 && x2 <= (width - 1) as f64 && y2 <= (height - 1) as f64;
                    let visible = inside
                        && cast(scene, other, x2, y2).is_some_and(|g| g.surface == h.surface && (g.depth - pc.z).abs() <= 1e-4 * pc.z);
                    ((x2 - xf) as f32, (y2 - yf) as f32, !visible, obj.min(254) as u8)
                })
                .collect()
        })
        .collect();
    let mut flow = vec![0.0f32; 2 * n];
    let mut occluded = vec![false; n];
    let mut labels = vec![0u8; n];
    for (y, row) in rows.iter().enumerate() {
        for (x, &(u, v, o, l)) in row.iter().enumerate() {
            let i = y * width + x;
            flow[i] = u;
            flow[n + i] = v;
            occluded[i] = o;
            labels[i] = l;
        }
    }
    Truth { flow, occluded, labels }
}
