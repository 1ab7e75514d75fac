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
use wide::f64x4;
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

/// A ray's nearest surface: its index in the view, the ray parameter, the hit's coordinates
/// along the surface's axes, n·d, and the ray's world direction d.
struct Near {
    k: usize,
    lambda: f64,
    sa: f64,
    sb: f64,
    denom: f64,
    d: Vector3<f64>,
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
        let near = [self.nearest(x, y, self.direction(self.k.ray(x, y))), None, None, None];
        let [footprint, ..] = self.footprints(&near);
        near[0].as_ref().map(|n| self.hit(n, footprint))
    }

    /// [`View::cast`] of the four pixels (x₀ + l, y), l < 4, to the bit, the rays' and the
    /// footprints' divisions and square roots taken across the four as vectors.
    fn cast4(&self, x0: f64, y: f64) -> [Option<Hit>; 4] {
        let xs = f64x4::new([x0, x0 + 1.0, x0 + 2.0, x0 + 3.0]);
        // `Intrinsics::ray`'s arithmetic, lane by lane.
        let rx = ((xs - f64x4::splat(self.k.cx)) / f64x4::splat(self.k.f)).to_array();
        let ry = (y - self.k.cy) / self.k.f;
        let near: [Option<Near>; 4] = std::array::from_fn(|l| self.nearest(x0 + l as f64, y, self.direction(Vector3::new(rx[l], ry, 1.0))));
        let footprint = self.footprints(&near);
        std::array::from_fn(|l| near[l].as_ref().map(|n| self.hit(n, footprint[l])))
    }

    /// The texels that one pixel covers at each hit, the larger of its two views' (lanes
    /// without a hit give a stand-in): density · depth / (f · cos θ), θ between the ray and the
    /// surface's normal, cos θ ≥ [`MIN_COS`]; in the other view only where the point is in
    /// front of its camera.
    fn footprints(&self, near: &[Option<Near>; 4]) -> [f64; 4] {
        let lane = |f: &dyn Fn(&Near, &Placed) -> f64| f64x4::new(std::array::from_fn(|l| near[l].as_ref().map_or(1.0, |n| f(n, &self.surfaces[n.k]))));
        // The hit in the other camera's frame.
        let po: [Vector3<f64>; 4] = std::array::from_fn(|l| {
            near[l].as_ref().map_or(Vector3::new(0.0, 0.0, 1.0), |n| self.surfaces[n.k].to_other.apply(&(self.centre + n.d * n.lambda)))
        });
        let other = |f: &dyn Fn(&Vector3<f64>) -> f64| f64x4::new(std::array::from_fn(|l| f(&po[l])));
        let density = lane(&|_, s| s.density);
        let (f, min_cos) = (f64x4::splat(self.k.f), f64x4::splat(MIN_COS));
        let cos_here = (lane(&|n, _| n.denom.abs()) / lane(&|n, _| n.d.norm_squared()).sqrt()).max(min_cos);
        let here = density * lane(&|n, _| n.lambda) / (f * cos_here);
        let facing = f64x4::new(std::array::from_fn(|l| near[l].as_ref().map_or(1.0, |n| self.surfaces[n.k].n_other.dot(&po[l]).abs())));
        let cos_there = (facing / other(&|p| p.norm_squared()).sqrt()).max(min_cos);
        let there = density * other(&|p| p.z) / (f * cos_there);
        let (here, both) = (here.to_array(), here.max(there).to_array());
        std::array::from_fn(|l| if po[l].z > 1e-9 { both[l] } else { here[l] })
    }

    /// The ray through a pixel whose camera-frame direction is `ray`, in the world: its unit z
    /// in the camera frame makes λ the camera depth.
    #[inline]
    fn direction(&self, ray: Vector3<f64>) -> Vector3<f64> {
        self.to_world.r * ray
    }

    /// The nearest surface that the ray through (x, y) of world direction `d` hits.
    #[inline]
    fn nearest(&self, x: f64, y: f64, d: Vector3<f64>) -> Option<Near> {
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
        best.map(|(k, lambda, sa, sb, denom)| Near { k, lambda, sa, sb, denom, d })
    }

    #[inline]
    fn hit(&self, n: &Near, footprint: f64) -> Hit {
        let s = &self.surfaces[n.k];
        Hit { surface: s.index, depth: n.lambda, st: (n.sa * s.density, n.sb * s.density), footprint }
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
        let mut quads = row.chunks_exact_mut(4);
        for (q, quad) in (&mut quads).enumerate() {
            quad.copy_from_slice(&view.cast4((4 * q) as f64, y as f64));
        }
        let x0 = width / 4 * 4;
        for (x, o) in quads.into_remainder().iter_mut().enumerate() {
            *o = view.cast((x0 + x) as f64, y as f64);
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
    // The surface seen at each pixel, compact: the edge test reads nine of them per pixel.
    let ids: Vec<u32> = hits.par_iter().map(|h| h.map_or(u32::MAX, |h| u32::try_from(h.surface).unwrap_or(u32::MAX - 1))).collect();
    let mut out = vec![0.0f32; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let rows = &ids[y.saturating_sub(1) * width..((y + 2).min(height)) * width];
        let here = &ids[y * width..(y + 1) * width];
        for (x, o) in row.iter_mut().enumerate() {
            let (x0, x1) = (x.saturating_sub(1), (x + 1).min(width - 1));
            let c = here[x];
            let edge = rows.chunks_exact(width).any(|r| r[x0..=x1].iter().any(|&id| id != c));
            *o = if !edge || ss <= 1 {
                shade(scene, hits[y * width + x])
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::scene::SceneParams;

    fn same(a: Option<Hit>, b: Option<Hit>) -> bool {
        match (a, b) {
            (None, None) => true,
            (Some(a), Some(b)) => {
                a.surface == b.surface
                    && a.depth.to_bits() == b.depth.to_bits()
                    && a.st.0.to_bits() == b.st.0.to_bits()
                    && a.st.1.to_bits() == b.st.1.to_bits()
                    && a.footprint.to_bits() == b.footprint.to_bits()
            }
            _ => false,
        }
    }

    #[test]
    fn four_rays_at_once_are_four_casts_to_the_bit() {
        let p = SceneParams { width: 96, height: 64, ..SceneParams::default() };
        let mut hits = 0;
        for seed in 0..6 {
            let scene = Scene::random(&p, &mut Rng::new(seed));
            for frame in 0..2 {
                let view = View::new(&scene, frame);
                // Sub-pixel starts as well as the pixel centres that the hit map casts.
                for (y, x0) in [(0.0, 0.0), (17.0, 40.0), (31.5, 7.25), (63.0, 92.0), (-5.0, -3.0)] {
                    let four = view.cast4(x0, y);
                    for (l, h) in four.into_iter().enumerate() {
                        let one = view.cast(x0 + l as f64, y);
                        assert!(same(h, one), "seed {seed} frame {frame} ({}, {y}): {h:?} against {one:?}", x0 + l as f64);
                        hits += one.is_some() as usize;
                    }
                }
            }
        }
        assert!(hits > 100, "{hits} hits");
    }
}
