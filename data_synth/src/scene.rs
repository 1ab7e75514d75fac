//! A scene: textured rectangles (a background wall, a floor, static cards and boxes, moving cards
//! and boxes) in the first camera's frame, the second camera's pose, and each object's rigid
//! motion between the two frames. Drawing one is `Scene::random`.

use crate::camera::{Intrinsics, Rigid};
use crate::photo::Photo;
use crate::rng::Rng;
use std::sync::Arc;
use crate::texture::Texture;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A textured rectangle o + s·a + t·b, |s| ≤ half_a, |t| ≤ half_b (∞ for unbounded planes).
#[derive(Clone, Debug)]
pub struct Surface {
    /// Centre.
    pub origin: Vector3<f64>,
    /// First in-plane unit axis.
    pub a: Vector3<f64>,
    /// Second in-plane unit axis.
    pub b: Vector3<f64>,
    /// Half extent along a.
    pub half_a: f64,
    /// Half extent along b.
    pub half_b: f64,
    /// Texture index.
    pub texture: usize,
    /// Texels per world unit.
    pub texel_density: f64,
    /// Object id (0 = static world).
    pub object: usize,
    /// A face of a closed box, with a × b the outward normal: seen only from the front.
    pub one_sided: bool,
}

/// Ranges the random scenes are drawn from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SceneParams {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Number of independently moving objects, drawn uniformly from this range.
    pub objects: (usize, usize),
    /// Largest camera translation, in world units (the wall is 8–14 units away).
    pub camera_translation: f64,
    /// Largest camera rotation, radians.
    pub camera_rotation: f64,
    /// Largest object translation, world units.
    pub object_translation: f64,
    /// Largest object rotation, radians.
    pub object_rotation: f64,
    /// Static cards and boxes besides the wall.
    pub static_items: (usize, usize),
    /// Distance range of the background wall (world units); static items sit in front of it,
    /// moving objects nearer still.
    pub depth: (f64, f64),
    /// A rectified stereo pair instead of two frames in time: the second camera is the first
    /// moved sideways along its own x axis by a baseline of 0.3–1 × `camera_translation`, with no
    /// rotation, and nothing moves (both views are taken at the same instant), so every flow
    /// vector is horizontal, (−f·B/Z, 0). The random draws are those of the scene without it.
    #[serde(default)]
    pub stereo: bool,
}

impl SceneParams {
    /// Multiplies every motion range (camera and objects, translation and rotation) by `k`.
    pub fn scale_motion(&mut self, k: f64) {
        for m in [&mut self.camera_translation, &mut self.camera_rotation, &mut self.object_translation, &mut self.object_rotation] {
            *m *= k;
        }
    }
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            width: 512,
            height: 384,
            objects: (0, 3),
            camera_translation: 0.4,
            camera_rotation: 0.03,
            object_translation: 0.5,
            object_rotation: 0.08,
            static_items: (1, 4),
            depth: (8.0, 14.0),
            stereo: false,
        }
    }
}

/// A two-frame scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Intrinsics of both views.
    pub k: Intrinsics,
    /// World (= first camera) → second camera.
    pub camera: Rigid,
    /// Surfaces at the time of the first frame.
    pub surfaces: Vec<Surface>,
    /// Motion of each object between the frames (index 0, the static world, is the identity).
    pub motions: Vec<Rigid>,
    /// Textures.
    pub textures: Vec<Texture>,
}

fn unit(v: Vector3<f64>) -> Vector3<f64> {
    v / v.norm()
}

fn random_axis(rng: &mut Rng) -> Vector3<f64> {
    unit(Vector3::new(rng.normal(), rng.normal(), rng.normal()))
}

/// A rectangle facing the camera roughly (normal within ~35° of −z), centred at `c`.
fn card(rng: &mut Rng, c: Vector3<f64>, half: (f64, f64), texture: usize, object: usize) -> Surface {
    let tilt = Vector3::new(rng.uniform_in(-0.6, 0.6), rng.uniform_in(-0.6, 0.6), 0.0);
    let rot = nalgebra::Rotation3::new(tilt);
    let spin = nalgebra::Rotation3::new(Vector3::new(0.0, 0.0, rng.uniform_in(-0.5, 0.5)));
    let (a, b) = (rot * spin * Vector3::x(), rot * spin * Vector3::y());
    Surface { origin: c, a, b, half_a: half.0, half_b: half.1, texture, texel_density: rng.uniform_in(25.0, 60.0), object, one_sided: false }
}

/// The six faces of a box with half sizes `h`, rotated randomly, centred at `c`.
fn cuboid(rng: &mut Rng, c: Vector3<f64>, h: Vector3<f64>, texture: usize, object: usize) -> Vec<Surface> {
    let r = nalgebra::Rotation3::new(Vector3::new(rng.uniform_in(-0.5, 0.5), rng.uniform_in(-0.8, 0.8), rng.uniform_in(-0.3, 0.3)));
    let (ex, ey, ez) = (r * Vector3::x(), r * Vector3::y(), r * Vector3::z());
    let density = rng.uniform_in(25.0, 60.0);
    let face = |n: Vector3<f64>, dn: f64, a: Vector3<f64>, ha: f64, b: Vector3<f64>, hb: f64| Surface {
        origin: c + n * dn,
        a,
        b,
        half_a: ha,
        half_b: hb,
        texture,
        texel_density: density,
        object,
        one_sided: true,
    };
    // Axes ordered so that a × b points out of the box.
    vec![
        face(ex, h.x, ey, h.y, ez, h.z),
        face(-ex, h.x, ez, h.z, ey, h.y),
        face(ey, h.y, ez, h.z, ex, h.x),
        face(-ey, h.y, ex, h.x, ez, h.z),
        face(ez, h.z, ex, h.x, ey, h.y),
        face(-ez, h.z, ey, h.y, ex, h.x),
    ]
}

impl Scene {
    /// Draws a random scene.
    pub fn random(p: &SceneParams, rng: &mut Rng) -> Scene {
        Self::random_with_photos(p, rng, &[])
    }

    /// Draws a random scene whose textures may be taken from `photos`.
    pub fn random_with_photos(p: &SceneParams, rng: &mut Rng, photos: &[Arc<Photo>]) -> Scene {
        let f = (p.width as f64) * rng.uniform_in(0.8, 1.2);
        let k = Intrinsics { f, cx: (p.width as f64 - 1.0) / 2.0, cy: (p.height as f64 - 1.0) / 2.0 };
        let mut textures = Vec::new();
        let mut tex = |rng: &mut Rng| {
            textures.push(Texture::random(rng, photos));
            textures.len() - 1
        };
        let mut surfaces = Vec::new();
        // Background wall, slightly tilted, 8–14 units away, and a floor below the camera.
        let wall_depth = rng.uniform_in(p.depth.0, p.depth.1.max(p.depth.0));
        let t0 = tex(rng);
        let mut wall = card(rng, Vector3::new(0.0, 0.0, wall_depth), (f64::INFINITY, f64::INFINITY), t0, 0);
        wall.texel_density = rng.uniform_in(15.0, 30.0);
        surfaces.push(wall);
        if rng.uniform() < 0.7 {
            let t1 = tex(rng);
            surfaces.push(Surface {
                origin: Vector3::new(0.0, rng.uniform_in(1.2, 2.5), 0.0),
                a: Vector3::x(),
                b: Vector3::z(),
                half_a: f64::INFINITY,
                half_b: f64::INFINITY,
                texture: t1,
                texel_density: rng.uniform_in(20.0, 40.0),
                object: 0,
                one_sided: false,
            });
        }
        let place = |rng: &mut Rng, zmin: f64, zmax: f64| {
            let z = rng.uniform_in(zmin, zmax);
            let half_w = z * (p.width as f64) / (2.0 * f);
            let half_h = z * (p.height as f64) / (2.0 * f);
            Vector3::new(rng.uniform_in(-0.7, 0.7) * half_w, rng.uniform_in(-0.7, 0.5) * half_h, z)
        };
        let n_static = p.static_items.0 + rng.below((p.static_items.1 - p.static_items.0 + 1) as u64) as usize;
        for _ in 0..n_static {
            let c = place(rng, (0.5 * wall_depth).min(4.0), wall_depth - 1.0);
            let t = tex(rng);
            if rng.uniform() < 0.5 {
                let half = (rng.uniform_in(0.4, 1.5), rng.uniform_in(0.4, 1.5));
                surfaces.push(card(rng, c, half, t, 0));
            } else {
                let h = Vector3::new(rng.uniform_in(0.3, 1.0), rng.uniform_in(0.3, 1.0), rng.uniform_in(0.3, 1.0));
                surfaces.extend(cuboid(rng, c, h, t, 0));
            }
        }
        let n_obj = p.objects.0 + rng.below((p.objects.1.saturating_sub(p.objects.0) + 1) as u64) as usize;
        let mut motions = vec![Rigid::identity()];
        for id in 1..=n_obj {
            let c = place(rng, (0.3 * wall_depth).min(2.5), (0.6 * wall_depth).max(3.0).min(wall_depth - 1.0));
            let t = tex(rng);
            if rng.uniform() < 0.5 {
                let half = (rng.uniform_in(0.3, 0.9), rng.uniform_in(0.3, 0.9));
                surfaces.push(card(rng, c, half, t, id));
            } else {
                let h = Vector3::new(rng.uniform_in(0.2, 0.6), rng.uniform_in(0.2, 0.6), rng.uniform_in(0.2, 0.6));
                surfaces.extend(cuboid(rng, c, h, t, id));
            }
            let omega = random_axis(rng) * rng.uniform_in(0.0, p.object_rotation);
            let tr = random_axis(rng) * rng.uniform_in(0.3, 1.0) * p.object_translation;
            motions.push(Rigid::about(omega, c, Vector3::new(tr.x, tr.y, 0.3 * tr.z)));
        }
        // Texel densities above are for f ≈ 512 px; keep about one texel per pixel or coarser at
        // any resolution so that the band-limited textures never alias.
        for s in &mut surfaces {
            s.texel_density *= f / 512.0;
        }
        // The second camera: a small rotation and a translation, mostly sideways and forwards.
        let omega = random_axis(rng) * rng.uniform_in(0.0, p.camera_rotation);
        let dir = unit(Vector3::new(rng.normal(), 0.4 * rng.normal(), rng.normal()));
        let ct = dir * rng.uniform_in(0.3, 1.0) * p.camera_translation;
        // Camera motion C ↦ R C + c: world → camera 2 is the inverse.
        let cam_motion = if p.stereo {
            // The baseline keeps the drawn length and the sign of its x component.
            motions.iter_mut().for_each(|m| *m = Rigid::identity());
            Rigid::about(Vector3::zeros(), Vector3::zeros(), Vector3::new(ct.norm().copysign(ct.x), 0.0, 0.0))
        } else {
            Rigid::about(omega, Vector3::zeros(), ct)
        };
        Scene { k, camera: cam_motion.inverse(), surfaces, motions, textures }
    }

    /// Relative motion, for object `id`'s points, from the first camera's frame to the second's.
    pub fn relative(&self, id: usize) -> Rigid {
        self.camera.after(&self.motions[id])
    }
}
