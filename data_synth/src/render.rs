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
//! inside a surface. Rays go four at a time (a quad of the hit map, a pixel's sub-pixel rays, four
//! visibility tests), across the surfaces side by side as `f64x4` lanes; lane by lane the tests
//! and their numbers are those of one ray, to the bit.

use crate::camera::{Intrinsics, Rigid};
use crate::scene::Scene;
use nalgebra::{Matrix3, Vector3};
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

/// Four rays through one camera centre: their pixels and world directions, a lane a ray.
#[derive(Clone, Copy)]
struct Rays4 {
    x: f64x4,
    y: f64x4,
    d: [f64x4; 3],
}

/// Three coordinates of four points, a lane a point.
type Lanes3 = [f64x4; 3];

/// `r * p` for four points, with nalgebra's products and sums in its order, so each lane is the
/// single product to the bit.
#[inline]
fn rotate4(r: &Matrix3<f64>, p: &Lanes3) -> Lanes3 {
    let s = f64x4::splat;
    std::array::from_fn(|i| s(r[(i, 0)]) * p[0] + s(r[(i, 1)]) * p[1] + s(r[(i, 2)]) * p[2])
}

/// [`Rigid::apply`] of four points, to the bit.
#[inline]
fn apply4(m: &Rigid, p: &Lanes3) -> Lanes3 {
    let q = rotate4(&m.r, p);
    std::array::from_fn(|i| q[i] + f64x4::splat(m.t[i]))
}

/// Lane `l` of four points.
#[inline]
fn lane(p: &Lanes3, l: usize) -> Vector3<f64> {
    Vector3::new(p[0].as_array()[l], p[1].as_array()[l], p[2].as_array()[l])
}

impl Placed {
    /// Which of the four rays can hit the surface at all, as lane bits: those whose pixel lies
    /// in its pixel box (every ray when it has none).
    #[inline]
    fn inside(&self, rays: &Rays4) -> u32 {
        let Some(b) = self.bbox else { return 0b1111 };
        (rays.x.simd_ge(f64x4::splat(b.0)) & rays.y.simd_ge(f64x4::splat(b.1)) & rays.x.simd_le(f64x4::splat(b.2)) & rays.y.simd_le(f64x4::splat(b.3))).to_bitmask()
    }

    /// Where four rays from `centre` meet the rectangle nearer than `limit` (> 0) along each: the
    /// lanes that hit it (a mask), the ray parameter λ, the coordinates along a and b, and n·d.
    ///
    /// Lane by lane these are the tests of a single ray with the same operations in the same
    /// order (so the same numbers to the bit): n·d not within 1e-12 of 0, λ = num / n·d neither
    /// ≤ 1e-6 nor ≥ `limit`, the point within the half extents.
    #[inline]
    fn meet(&self, centre: &Vector3<f64>, rays: &Rays4, limit: f64x4) -> (f64x4, f64x4, f64x4, f64x4, f64x4) {
        let splat = f64x4::splat;
        let [dx, dy, dz] = rays.d;
        let denom = splat(self.n.x) * dx + splat(self.n.y) * dy + splat(self.n.z) * dz;
        let lambda = splat(self.num) / denom;
        let ahead = lambda.simd_gt(splat(1e-6)) & lambda.simd_lt(limit);
        let p = [(splat(centre.x) + dx * lambda) - splat(self.origin.x), (splat(centre.y) + dy * lambda) - splat(self.origin.y), (splat(centre.z) + dz * lambda) - splat(self.origin.z)];
        let along = |v: &Vector3<f64>| splat(v.x) * p[0] + splat(v.y) * p[1] + splat(v.z) * p[2];
        let (sa, sb) = (along(&self.a), along(&self.b));
        let within = sa.abs().simd_le(splat(self.half_a)) & sb.abs().simd_le(splat(self.half_b));
        (denom.abs().simd_ge(splat(1e-12)) & ahead & within, lambda, sa, sb, denom)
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

/// Four rays' nearest surfaces, a lane a ray: the index in the view (`usize::MAX` for none),
/// the ray parameter, the hit's coordinates along the surface's axes, and n·d.
struct Nearest {
    k: [usize; 4],
    lambda: f64x4,
    sa: f64x4,
    sb: f64x4,
    denom: f64x4,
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
        self.cast_points([(x, y); 4])[0]
    }

    /// [`View::cast`] of four sub-pixel positions, to the bit: the rays go across the surfaces
    /// side by side, four lanes of vectors.
    pub fn cast_points(&self, points: [(f64, f64); 4]) -> [Option<Hit>; 4] {
        let rays = self.rays(points);
        let near = self.nearest(&rays);
        let footprint = self.footprints(&rays, &near).to_array();
        let (lambda, sa, sb) = (near.lambda.to_array(), near.sa.to_array(), near.sb.to_array());
        std::array::from_fn(|l| {
            let s = self.surfaces.get(near.k[l])?;
            Some(Hit { surface: s.index, depth: lambda[l], st: (sa[l] * s.density, sb[l] * s.density), footprint: footprint[l] })
        })
    }

    /// The four rays through `points`, with `Intrinsics::ray`'s arithmetic lane by lane, in the
    /// world: their unit z in the camera frame makes λ the camera depth.
    #[inline]
    fn rays(&self, points: [(f64, f64); 4]) -> Rays4 {
        let (x, y) = (f64x4::new(points.map(|p| p.0)), f64x4::new(points.map(|p| p.1)));
        let f = f64x4::splat(self.k.f);
        let ray = [(x - f64x4::splat(self.k.cx)) / f, (y - f64x4::splat(self.k.cy)) / f, f64x4::ONE];
        Rays4 { x, y, d: rotate4(&self.to_world.r, &ray) }
    }

    /// The texels that one pixel covers at each hit, the larger of its two views' (lanes
    /// without a hit give a stand-in): density · depth / (f · cos θ), θ between the ray and the
    /// surface's normal, cos θ ≥ [`MIN_COS`]; in the other view only where the point is in
    /// front of its camera. Each lane's numbers are nalgebra's for one ray, to the bit.
    fn footprints(&self, rays: &Rays4, near: &Nearest) -> f64x4 {
        let splat = f64x4::splat;
        // Each lane's surface; a lane without a hit borrows another's (its value is not used).
        let any = near.k.iter().copied().find(|&k| k != usize::MAX).unwrap_or(0);
        let Some(first) = self.surfaces.get(any) else { return f64x4::ONE };
        let surface = |l: usize| self.surfaces.get(near.k[l]).unwrap_or(first);
        // A value of each lane's surface: broadcast when the four rays hit one surface.
        let one = near.k.iter().all(|&k| k == any || k == usize::MAX);
        let of = |f: &dyn Fn(&Placed) -> f64| if one { splat(f(first)) } else { f64x4::new(std::array::from_fn(|l| f(surface(l)))) };
        let [dx, dy, dz] = rays.d;
        let density = of(&|s| s.density);
        let (f, min_cos) = (splat(self.k.f), splat(MIN_COS));
        let cos_here = (near.denom.abs() / (dx * dx + dy * dy + dz * dz).sqrt()).max(min_cos);
        let here = density * near.lambda / (f * cos_here);
        // The hit in the other camera's frame: `to_other.apply(centre + d λ)`.
        let c = &self.centre;
        let w = [splat(c.x) + dx * near.lambda, splat(c.y) + dy * near.lambda, splat(c.z) + dz * near.lambda];
        let po: Lanes3 = std::array::from_fn(|i| of(&|s| s.to_other.r[(i, 0)]) * w[0] + of(&|s| s.to_other.r[(i, 1)]) * w[1] + of(&|s| s.to_other.r[(i, 2)]) * w[2] + of(&|s| s.to_other.t[i]));
        let facing = (of(&|s| s.n_other.x) * po[0] + of(&|s| s.n_other.y) * po[1] + of(&|s| s.n_other.z) * po[2]).abs();
        let cos_there = (facing / (po[0] * po[0] + po[1] * po[1] + po[2] * po[2]).sqrt()).max(min_cos);
        let there = density * po[2] / (f * cos_there);
        po[2].simd_gt(splat(1e-9)).select(here.max(there), here)
    }

    /// The nearest surface that each of four rays hits: of the surfaces it meets, the one
    /// with the smallest λ, the first in the view's order on a tie.
    #[inline]
    fn nearest(&self, rays: &Rays4) -> Nearest {
        let mut best = [usize::MAX; 4];
        let (mut lambda, mut sa, mut sb, mut denom) = (f64x4::splat(f64::INFINITY), f64x4::ZERO, f64x4::ZERO, f64x4::ZERO);
        for (k, s) in self.surfaces.iter().enumerate() {
            let inside = s.inside(rays);
            if s.num == 0.0 || inside == 0 {
                continue;
            }
            let (hit, l, a, b, n) = s.meet(&self.centre, rays, lambda);
            let lanes = hit.to_bitmask() & inside;
            if lanes == 0 {
                continue;
            }
            let take = f64x4::new(std::array::from_fn(|i| if lanes >> i & 1 == 1 { f64::from_bits(u64::MAX) } else { 0.0 }));
            (lambda, sa, sb, denom) = (take.select(l, lambda), take.select(a, sa), take.select(b, sb), take.select(n, denom));
            for (i, best) in best.iter_mut().enumerate() {
                if lanes >> i & 1 == 1 {
                    *best = k;
                }
            }
        }
        Nearest { k: best, lambda, sa, sb, denom }
    }

    /// Whether a surface other than `own` crosses the ray through (x, y) in front of `depth`
    /// (with a 1e-4 relative margin): the point of `own` at that depth is then hidden.
    pub fn blocked(&self, x: f64, y: f64, depth: f64, own: usize) -> bool {
        self.blocked_points([(x, y, depth, own); 4], 0b0001) & 1 == 1
    }

    /// [`View::blocked`] of up to four points (x, y, depth, own surface), those of the lane
    /// bits `lanes`, as lane bits: the rays go across the surfaces side by side, and stop once
    /// every lane is told.
    pub fn blocked_points(&self, points: [(f64, f64, f64, usize); 4], lanes: u32) -> u32 {
        let rays = self.rays(points.map(|p| (p.0, p.1)));
        let limit = f64x4::new(points.map(|p| p.2 * (1.0 - 1e-4)));
        let mut blocked = 0u32;
        for s in &self.surfaces {
            let open = lanes & !blocked & points.iter().enumerate().fold(0, |m, (i, p)| m | ((p.3 != s.index) as u32) << i) & s.inside(&rays);
            if s.num == 0.0 || open == 0 {
                continue;
            }
            blocked |= s.meet(&self.centre, &rays, limit).0.to_bitmask() & open;
            if blocked == lanes {
                break;
            }
        }
        blocked
    }

    /// World points of four hits at pixels (x, y) and depths, lane by lane
    /// `to_world.apply(k.ray(x, y) * depth)` to the bit.
    fn world_points(&self, x: f64x4, y: f64x4, depth: f64x4) -> Lanes3 {
        let f = f64x4::splat(self.k.f);
        let ray = [(x - f64x4::splat(self.k.cx)) / f * depth, (y - f64x4::splat(self.k.cy)) / f * depth, f64x4::ONE * depth];
        apply4(&self.to_world, &ray)
    }
}

/// One ray per pixel centre.
pub fn hit_map(view: &View, width: usize, height: usize) -> Vec<Option<Hit>> {
    let mut out = vec![None; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for (q, quad) in row.chunks_mut(4).enumerate() {
            // A last short quad repeats its last pixel in the spare lanes.
            let x = |l: usize| (4 * q + l.min(quad.len() - 1)) as f64;
            let hits = view.cast_points(std::array::from_fn(|l| (x(l), y as f64)));
            quad.copy_from_slice(&hits[..quad.len()]);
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
                // The ss × ss sub-pixel rays, row by row, cast four at a time and added in order.
                let sub = |i: usize| (x as f64 + ((i % ss) as f64 + 0.5) / ss as f64 - 0.5, y as f64 + ((i / ss) as f64 + 0.5) / ss as f64 - 0.5);
                let mut acc = 0.0f32;
                for first in (0..ss * ss).step_by(4) {
                    let n = (ss * ss - first).min(4);
                    let hits = view.cast_points(std::array::from_fn(|l| sub(first + l.min(n - 1))));
                    for &h in &hits[..n] {
                        acc += shade(scene, h);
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
    let mut flow = vec![0.0f32; 2 * n];
    let mut occluded = vec![true; n];
    let mut labels = vec![255u8; n];
    let mut surfaces = vec![u16::MAX; n];
    let (us, vs) = flow.split_at_mut(n);
    let rows = us.par_chunks_mut(width).zip(vs.par_chunks_mut(width)).zip(occluded.par_chunks_mut(width)).zip(labels.par_chunks_mut(width)).zip(surfaces.par_chunks_mut(width));
    rows.enumerate().for_each(|(y, ((((u, v), occluded), labels), surfaces))| {
        let yf = y as f64;
        for x0 in (0..width).step_by(4) {
            // Four pixels' targets in the other frame, then the visibility tests of the ones that
            // land inside it. Pixels with no surface keep the fill: no flow, occluded, label 255.
            let n = (width - x0).min(4);
            let quad: [Option<Hit>; 4] = std::array::from_fn(|l| if l < n { hits[y * width + x0 + l] } else { None });
            if quad.iter().all(Option::is_none) {
                continue;
            }
            let xs = f64x4::new(std::array::from_fn(|l| (x0 + l) as f64));
            let xw = view.world_points(xs, f64x4::splat(yf), f64x4::new(quad.map(|h| h.map_or(1.0, |h| h.depth))));
            let objs = quad.map(|h| h.map(|h| scene.surfaces[h.surface].object));
            // The hits' objects move by their own motions: as vectors when the quad sees one.
            let first = objs.iter().flatten().next().copied().unwrap_or(0);
            let moved = if objs.iter().flatten().all(|&o| o == first) {
                apply4(&motions[first], &xw)
            } else {
                let m: [Vector3<f64>; 4] = std::array::from_fn(|l| motions[objs[l].unwrap_or(0)].apply(&lane(&xw, l)));
                std::array::from_fn(|c| f64x4::new(m.map(|v| v[c])))
            };
            let pc = apply4(&other.pose, &moved);
            // `Intrinsics::project`, lane by lane.
            let k = &scene.k;
            let (x2, y2) = ((f64x4::splat(k.f) * pc[0] / pc[2] + f64x4::splat(k.cx)).to_array(), (f64x4::splat(k.f) * pc[1] / pc[2] + f64x4::splat(k.cy)).to_array());
            let z = pc[2].to_array();
            let mut targets = [(0.0, 0.0, 0.0, 0usize); 4];
            let mut inside = 0u32;
            for (l, target) in targets.iter_mut().enumerate() {
                let (Some(h), Some(obj)) = (quad[l], objs[l]) else { continue };
                let x = x0 + l;
                labels[x] = obj.min(254) as u8;
                surfaces[x] = h.surface.min(u16::MAX as usize - 1) as u16;
                if z[l] <= 1e-9 {
                    continue;
                }
                (u[x], v[x]) = ((x2[l] - x as f64) as f32, (y2[l] - yf) as f32);
                if x2[l] >= 0.0 && y2[l] >= 0.0 && x2[l] <= (width - 1) as f64 && y2[l] <= (height - 1) as f64 {
                    *target = (x2[l], y2[l], z[l], h.surface);
                    inside |= 1 << l;
                }
            }
            // The moved point lies on its own surface by construction; it is visible unless
            // another surface is in front of it.
            let blocked = if inside == 0 { 0 } else { other.blocked_points(targets, inside) };
            for l in 0..n {
                if inside >> l & 1 == 1 {
                    occluded[x0 + l] = blocked >> l & 1 == 1;
                }
            }
        }
    });
    Truth { flow, occluded, labels, surfaces }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::scene::SceneParams;

    /// The nearest hit of one ray through (x, y) as the definition reads: every surface in
    /// turn, one ray, each λ by its division, the footprint in scalars.
    fn cast_by_definition(view: &View, x: f64, y: f64) -> Option<Hit> {
        let d = view.to_world.r * view.k.ray(x, y);
        let mut best: Option<(usize, f64, f64, f64, f64)> = None;
        for (k, s) in view.surfaces.iter().enumerate() {
            if s.bbox.is_some_and(|b| x < b.0 || y < b.1 || x > b.2 || y > b.3) {
                continue;
            }
            let denom = s.n.dot(&d);
            if denom.abs() < 1e-12 {
                continue;
            }
            let lambda = s.num / denom;
            if lambda <= 1e-6 || best.is_some_and(|b| lambda >= b.1) {
                continue;
            }
            let p = view.centre + d * lambda - s.origin;
            let (sa, sb) = (p.dot(&s.a), p.dot(&s.b));
            if sa.abs() <= s.half_a && sb.abs() <= s.half_b {
                best = Some((k, lambda, sa, sb, denom));
            }
        }
        let (k, lambda, sa, sb, denom) = best?;
        let s = &view.surfaces[k];
        let here = s.density * lambda / (view.k.f * (denom.abs() / d.norm_squared().sqrt()).max(MIN_COS));
        let po = s.to_other.apply(&(view.centre + d * lambda));
        let there = s.density * po.z / (view.k.f * (s.n_other.dot(&po).abs() / po.norm_squared().sqrt()).max(MIN_COS));
        let footprint = if po.z > 1e-9 { here.max(there) } else { here };
        Some(Hit { surface: s.index, depth: lambda, st: (sa * s.density, sb * s.density), footprint })
    }

    /// Whether another surface hides the point of `own` at `depth` on the ray through (x, y),
    /// as the definition reads.
    fn blocked_by_definition(view: &View, x: f64, y: f64, depth: f64, own: usize) -> bool {
        let d = view.to_world.r * view.k.ray(x, y);
        let limit = depth * (1.0 - 1e-4);
        view.surfaces.iter().any(|s| {
            if s.index == own || s.bbox.is_some_and(|b| x < b.0 || y < b.1 || x > b.2 || y > b.3) {
                return false;
            }
            let denom = s.n.dot(&d);
            if denom.abs() < 1e-12 {
                return false;
            }
            let lambda = s.num / denom;
            if lambda <= 1e-6 || lambda >= limit {
                return false;
            }
            let p = view.centre + d * lambda - s.origin;
            p.dot(&s.a).abs() <= s.half_a && p.dot(&s.b).abs() <= s.half_b
        })
    }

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

    /// Scenes of every kind of surface, both frames, and four points at a time: mostly
    /// neighbours (the hit map's quads, the supersampling's sub-pixels), some scattered, some
    /// outside the frame.
    fn views_and_quads(mut each: impl FnMut(&View, [(f64, f64); 4], &mut Rng)) {
        let p = SceneParams { width: 96, height: 64, objects: (0, 3), ..SceneParams::default() };
        let mut rng = Rng::new(11);
        for seed in 0..8 {
            let mut scene = Scene::random(&p, &mut Rng::new(seed));
            // Without the endless wall and floor, some rays see nothing.
            if seed % 2 == 1 {
                scene.surfaces.retain(|s| s.half_a.is_finite());
            }
            for frame in 0..2 {
                let view = View::new(&scene, frame);
                for _ in 0..1500 {
                    let (x, y) = (rng.uniform_in(-8.0, 104.0), rng.uniform_in(-8.0, 72.0));
                    let quad: [(f64, f64); 4] = match rng.below(3) {
                        0 => std::array::from_fn(|l| (x.floor() + l as f64, y.floor())),
                        1 => std::array::from_fn(|l| (x + 0.5 * (l % 2) as f64, y + 0.5 * (l / 2) as f64)),
                        _ => std::array::from_fn(|_| (rng.uniform_in(-8.0, 104.0), rng.uniform_in(-8.0, 72.0))),
                    };
                    each(&view, quad, &mut rng);
                }
            }
        }
    }

    #[test]
    fn four_rays_at_once_are_the_definitions_casts_to_the_bit() {
        let (mut hits, mut misses, mut surfaces) = (0, 0, std::collections::HashSet::new());
        views_and_quads(|view, quad, _| {
            for (l, h) in view.cast_points(quad).into_iter().enumerate() {
                let (x, y) = quad[l];
                let one = cast_by_definition(view, x, y);
                assert!(same(h, one), "({x}, {y}): {h:?} against {one:?}");
                assert!(same(view.cast(x, y), one));
                match one {
                    Some(h) => {
                        hits += 1;
                        surfaces.insert(h.surface);
                    }
                    None => misses += 1,
                }
            }
        });
        // Rays hit walls, floors, cards and box faces, and some see nothing.
        assert!(hits > 10_000 && misses > 10_000 && surfaces.len() > 10, "{hits} hits, {misses} misses, {} surfaces", surfaces.len());
    }

    #[test]
    fn four_visibility_tests_at_once_are_the_definitions_to_the_bit() {
        let (mut hidden, mut seen) = (0, 0);
        views_and_quads(|view, quad, rng| {
            // Depths about those of the nearest hits, so that the answer goes both ways; the own
            // surface that of the hit, or another.
            let points: [(f64, f64, f64, usize); 4] = std::array::from_fn(|l| {
                let (x, y) = quad[l];
                let (depth, own) = cast_by_definition(view, x, y).map_or((rng.uniform_in(1.0, 20.0), 0), |h| (h.depth, h.surface));
                let own = if rng.below(4) == 0 { rng.below(20) as usize } else { own };
                (x, y, depth * rng.uniform_in(0.9, 1.5), own)
            });
            let lanes = rng.below(16) as u32;
            let blocked = view.blocked_points(points, lanes);
            assert_eq!(blocked & !lanes, 0, "a lane not asked for was told");
            for (l, &(x, y, depth, own)) in points.iter().enumerate() {
                let reference = blocked_by_definition(view, x, y, depth, own);
                assert_eq!(view.blocked(x, y, depth, own), reference, "({x}, {y}) at {depth}, own {own}");
                if lanes >> l & 1 == 1 {
                    assert_eq!(blocked >> l & 1 == 1, reference, "lane {l}: ({x}, {y}) at {depth}, own {own}");
                    if reference { hidden += 1 } else { seen += 1 }
                }
            }
        });
        assert!(hidden > 5_000 && seen > 5_000, "{hidden} hidden, {seen} seen");
    }

    #[test]
    fn the_truth_in_quads_is_the_definitions_pixel_by_pixel_to_the_bit() {
        let p = SceneParams { width: 83, height: 41, objects: (2, 3), ..SceneParams::default() };
        let mut occluded = 0;
        for seed in 0..6 {
            let scene = Scene::random(&p, &mut Rng::new(seed));
            let (v1, v2) = (View::new(&scene, 0), View::new(&scene, 1));
            for (view, other, forward) in [(&v1, &v2, true), (&v2, &v1, false)] {
                let (w, h) = (p.width, p.height);
                let hits = hit_map(view, w, h);
                let t = truth(&scene, view, &hits, other, forward, w, h);
                for (i, hit) in hits.iter().enumerate() {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    // Flow, occlusion, label and surface of one pixel, as the module's doc reads.
                    let want = hit.map_or((0.0, 0.0, true, 255, u16::MAX), |hit| {
                        let obj = scene.surfaces[hit.surface].object;
                        let motion = if forward { scene.motions[obj] } else { scene.motions[obj].inverse() };
                        let pc = other.pose.apply(&motion.apply(&view.to_world.apply(&(view.k.ray(x, y) * hit.depth))));
                        let (label, sid) = (obj.min(254) as u8, hit.surface as u16);
                        let Some((x2, y2)) = scene.k.project(&pc) else { return (0.0, 0.0, true, label, sid) };
                        let inside = x2 >= 0.0 && y2 >= 0.0 && x2 <= (w - 1) as f64 && y2 <= (h - 1) as f64;
                        ((x2 - x) as f32, (y2 - y) as f32, !inside || blocked_by_definition(other, x2, y2, pc.z, hit.surface), label, sid)
                    });
                    let got = (t.flow[i], t.flow[w * h + i], t.occluded[i], t.labels[i], t.surfaces[i]);
                    assert!(got.0.to_bits() == want.0.to_bits() && got.1.to_bits() == want.1.to_bits() && (got.2, got.3, got.4) == (want.2, want.3, want.4), "seed {seed} pixel {i}: {got:?} against {want:?}");
                    occluded += got.2 as usize;
                }
            }
        }
        assert!(occluded > 1000, "{occluded} occluded pixels");
    }
}
