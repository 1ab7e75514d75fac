//! Rendering by ray casting, and exact ground truth by construction.
//!
//! For pixel x of frame 1 the nearest surface hit gives the world point X (object o). Its position
//! in frame 2 is x' = π(K · P₂ · M_o X) and the flow is x' − x. It is *occluded* when x' leaves the
//! frame or when the ray through x' in frame 2 crosses another surface in front of it (visibility
//! test with a 1e-4 relative depth margin). The backward flow is the same construction from frame 2.
//!
//! Cost: each frame's surfaces are moved into place once ([`View`]); one ray per pixel gives a hit
//! map that both the renderer and the ground truth reuse; only pixels next to a change of surface
//! are supersampled (ss × ss), since the textures are band-limited and need no anti-aliasing
//! inside a surface.

use crate::camera::{Intrinsics, Rigid};
use crate::scene::Scene;
use nalgebra::Vector3;
use rayon::prelude::*;

/// A ray hit: surface index, depth along the camera's z axis, and texture coordinates.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Surface index.
    pub surface: usize,
    /// Camera-frame depth.
    pub depth: f64,
    /// Texture coordinates (texels).
    pub st: (f64, f64),
    /// Texels covered by one pixel: density · depth / (f · cos θ), θ the angle between the ray
    /// and the surface normal (cos θ ≥ 0.05), the larger of the two views'.
    pub footprint: f64,
}

/// Floor of cos θ in the footprint, so grazing views do not blank a texture entirely.
const MIN_COS: f64 = 0.05;

/// A surface placed for one frame, in world coordinates.
#[derive(Clone, Copy, Debug)]
struct Placed {
    /// Index in the scene.
    index: usize,
    origin: Vector3<f64>,
    a: Vector3<f64>,
    b: Vector3<f64>,
    n: Vector3<f64>,
    /// n·(origin − camera centre): the ray parameter is λ = num / (n·d).
    num: f64,
    half_a: f64,
    half_b: f64,
    density: f64,
    /// This frame's world → the other frame's camera, for this surface's points.
    to_other: Rigid,
    /// The normal in the other camera's frame, `to_other.r · n`.
    n_other: Vector3<f64>,
    /// Pixel bounding box (x0, y0, x1, y1) of the projected rectangle, when all its corners are
    /// in front of the camera: a ray outside it cannot hit the surface.
    bbox: Option<(f64, f64, f64, f64)>,
}

impl Placed {
    #[inline]
    fn outside(&self, x: f64, y: f64) -> bool {
        self.bbox.is_some_and(|b| x < b.0 || y < b.1 || x > b.2 || y > b.3)
    }
}

/// Bounding box in pixels of a finite rectangle seen by a camera with pose `pose`.
fn bbox(k: &Intrinsics, pose: &Rigid, o: Vector3<f64>, a: Vector3<f64>, b: Vector3<f64>, ha: f64, hb: f64) -> Option<(f64, f64, f64, f64)> {
    if !(ha.is_finite() && hb.is_finite()) {
        return None;
    }
    let mut bb = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for (sa, sb) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        let (x, y) = k.project(&pose.apply(&(o + a * (sa * ha) + b * (sb * hb))))?;
        bb = (bb.0.min(x), bb.1.min(y), bb.2.max(x), bb.3.max(y));
    }
    Some((bb.0 - 1.0, bb.1 - 1.0, bb.2 + 1.0, bb.3 + 1.0))
}

/// Whether the ray parameter λ = num / denom is surely ≤ 0 or ≥ `limit` (> 0), told without
/// the division: most surfaces of a ray are behind it or beyond the nearest hit so far. Exact: a
/// λ it passes is one the division's tests would also have rejected (the 1e-12 margin covers the
/// product's rounding), so the hits are those of the plain tests bit for bit.
#[inline]
fn beyond(num: f64, denom: f64, limit: f64) -> bool {
    (num > 0.0) != (denom > 0.0) || num == 0.0 || num.abs() >= limit * denom.abs() * (1.0 + 1e-12)
}

/// One frame's camera and surfaces, precomputed for casting.
pub struct View {
    k: Intrinsics,
    /// World → this camera.
    pose: Rigid,
    /// Camera centre in the world.
    centre: Vector3<f64>,
    /// Camera → world.
    to_world: Rigid,
    surfaces: Vec<Placed>,
}

impl View {
    /// Frame 0 (surfaces as given, first camera) or 1 (objects moved, second camera).
    pub fn new(scene: &Scene, frame: usize) -> Self {
        let pose = if frame == 0 { Rigid::identity() } else { scene.camera };
        let other_pose = if frame == 0 { scene.camera } else { Rigid::identity() };
        let inv = pose.inverse();
        let centre = inv.t;
        let surfaces = scene
            .surfaces
            .iter()
            .enumerate()
            .filter_map(|(index, s)| {
                let m = if frame == 0 { Rigid::identity() } else { scene.motions[s.object] };
                let (a, b) = (m.r * s.a, m.r * s.b);
                let (origin, n) = (m.apply(&s.origin), a.cross(&b));
                let num = n.dot(&(origin - centre));
                // A box face whose outward normal points away from the camera is hidden behind
                // the box's front faces for every ray of this view.
                if s.one_sided && num >= 0.0 {
                    return None;
                }
                let motion = scene.motions[s.object];
                let rel = if frame == 0 { motion } else { motion.inverse() };
                let to_other = other_pose.after(&rel);
                let bbox = bbox(&scene.k, &pose, origin, a, b, s.half_a, s.half_b);
                let n_other = to_other.r * n;
                Some(Placed { index, origin, a, b, n, num, half_a: s.half_a, half_b: s.half_b, density: s.texel_density, to_other, n_other, bbox })
            })
            .collect();
        View { k: scene.k, pose, centre, to_world: inv, surfaces }
    }

    /// The nearest hit of the ray through pixel (x, y).
    ///
    /// Its footprint is the larger of the point's footprints in the two views, so a scene point
    /// gets the same band-limited texture in both frames and brightness constancy holds exactly.
    pub fn cast(&self, x: f64, y: f64) -> Option<Hit> {
        // The ray has unit z in the camera frame, so λ is the camera depth.
        let d = self.to_world.r * self.k.ray(x, y);
        let mut best: Option<(usize, f64, f64, f64, f64)> = None;
        for (k, s) in self.surfaces.iter().enumerate() {
            if s.outside(x, y) {
                continue;
            }
            let denom = s.n.dot(&d);
            if denom.abs() < 1e-12 || beyond(s.num, denom, best.map_or(f64::INFINITY, |b| b.1)) {
                continue;
            }
            let lambda = s.num / denom;
            if lambda <= 1e-6 || best.is_some_and(|b| lambda >= b.1) {
                continue;
            }
            let p = self.centre + d * lambda - s.origin;
            let (sa, sb) = (p.dot(&s.a), p.dot(&s.b));
            if sa.abs() <= s.half_a && sb.abs() <= s.half_b {
                best = Some((k, lambda, sa, sb, denom));
            }
        }
        let (k, lambda, sa, sb, denom) = best?;
        let s = &self.surfaces[k];
        let footprint_here = s.density * lambda / (self.k.f * (denom.abs() / d.norm()).max(MIN_COS));
        let po = s.to_other.apply(&(self.centre + d * lambda));
        let footprint = if po.z > 1e-9 {
            let cos = (s.n_other.dot(&po).abs() / po.norm()).max(MIN_COS);
            footprint_here.max(s.density * po.z / (self.k.f * cos))
        } else {
            footprint_here
        };
        Some(Hit { surface: s.index, depth: lambda, st: (sa * s.density, sb * s.density), footprint })
    }

    /// Whether a surface other than `own` crosses the ray through (x, y) in front of `depth`
    /// (with a 1e-4 relative margin): the point of `own` at that depth is then hidden. Stops at
    /// the first such surface.
    pub fn blocked(&self, x: f64, y: f64, depth: f64, own: usize) -> bool {
        let d = self.to_world.r * self.k.ray(x, y);
        let limit = depth * (1.0 - 1e-4);
        self.surfaces.iter().any(|s| {
            if s.index == own || s.outside(x, y) {
                return false;
            }
            let denom = s.n.dot(&d);
            if denom.abs() < 1e-12 || beyond(s.num, denom, limit) {
                return false;
            }
            let lambda = s.num / denom;
            if lambda <= 1e-6 || lambda >= limit {
                return false;
            }
            let p = self.centre + d * lambda - s.origin;
            p.dot(&s.a).abs() <= s.half_a && p.dot(&s.b).abs() <= s.half_b
        })
    }

    /// World point of a hit at pixel (x, y) and depth.
    fn world_point(&self, x: f64, y: f64, depth: f64) -> Vector3<f64> {
        self.to_world.apply(&(self.k.ray(x, y) * depth))
    }
}

/// One ray per pixel centre.
pub fn hit_map(view: &View, width: usize, height: usize) -> Vec<Option<Hit>> {
    let mut out = vec![None; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            *o = view.cast(x as f64, y as f64);
        }
    });
    out
}

fn shade(scene: &Scene, h: Option<Hit>) -> f32 {
    h.map_or(0.0, |h| scene.textures[scene.surfaces[h.surface].texture].sample(h.st.0, h.st.1, h.footprint))
}

/// The exact (un-supersampled) intensity the renderer gives at sub-pixel position (x, y).
pub fn shade_at(scene: &Scene, view: &View, x: f64, y: f64) -> f32 {
    shade(scene, view.cast(x, y))
}

/// Renders a frame (intensities in [0, 1]) from its hit map, supersampling `ss × ss` where a
/// 3×3 neighbourhood sees more than one surface.
pub fn render(scene: &Scene, view: &View, hits: &[Option<Hit>], width: usize, height: usize, ss: usize) -> Vec<f32> {
    let id = |i: usize| hits[i].map_or(usize::MAX, |h| h.surface);
    let mut out = vec![0.0f32; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let i = y * width + x;
            let c = id(i);
            let (x0, x1, y0, y1) = (x.saturating_sub(1), (x + 1).min(width - 1), y.saturating_sub(1), (y + 1).min(height - 1));
            let edge = (y0..=y1).any(|yy| (x0..=x1).any(|xx| id(yy * width + xx) != c));
            *o = if !edge || ss <= 1 {
                shade(scene, hits[i])
            } else {
                let mut acc = 0.0f32;
                for j in 0..ss {
                    for k in 0..ss {
                        let (px, py) = (x as f64 + (k as f64 + 0.5) / ss as f64 - 0.5, y as f64 + (j as f64 + 0.5) / ss as f64 - 0.5);
                        acc += shade_at(scene, view, px, py);
                    }
                }
                acc / (ss * ss) as f32
            };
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
    /// Surface index per pixel (u16::MAX = none): where it changes, the image has an edge even
    /// when the flow is continuous (a box standing on the floor, the floor meeting the wall).
    pub surfaces: Vec<u16>,
}

/// Ground truth for the frame seen by `view` (with hit map `hits`), towards `other`.
/// `forward` says whether objects move by their motion (frame 0 → 1) or its inverse.
pub fn truth(scene: &Scene, view: &View, hits: &[Option<Hit>], other: &View, forward: bool, width: usize, height: usize) -> Truth {
    let n = width * height;
    let motions: Vec<Rigid> = scene.motions.iter().map(|m| if forward { *m } else { m.inverse() }).collect();
    let px: Vec<(f32, f32, bool, u8, u16)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let (xf, yf) = ((i % width) as f64, (i / width) as f64);
            let Some(h) = hits[i] else { return (0.0, 0.0, true, 255, u16::MAX) };
            let obj = scene.surfaces[h.surface].object;
            let xw = view.world_point(xf, yf, h.depth);
            let moved = motions[obj].apply(&xw);
            let pc = other.pose.apply(&moved);
            let label = obj.min(254) as u8;
            let sid = h.surface.min(u16::MAX as usize - 1) as u16;
            let Some((x2, y2)) = scene.k.project(&pc) else { return (0.0, 0.0, true, label, sid) };
            let inside = x2 >= 0.0 && y2 >= 0.0 && x2 <= (width - 1) as f64 && y2 <= (height - 1) as f64;
            // The moved point lies on its own surface by construction; it is visible unless
            // another surface is in front of it.
            let visible = inside && !other.blocked(x2, y2, pc.z, h.surface);
            ((x2 - xf) as f32, (y2 - yf) as f32, !visible, label, sid)
        })
        .collect();
    let mut flow = vec![0.0f32; 2 * n];
    let mut occluded = vec![false; n];
    let mut labels = vec![0u8; n];
    let mut surfaces = vec![0u16; n];
    for (i, &(u, v, o, l, sid)) in px.iter().enumerate() {
        surfaces[i] = sid;
        flow[i] = u;
        flow[n + i] = v;
        occluded[i] = o;
        labels[i] = l;
    }
    Truth { flow, occluded, labels, surfaces }
}
