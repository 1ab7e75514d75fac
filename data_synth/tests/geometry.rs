//! Ground truth by construction: epipolar constraint, analytic flow of a translating camera over
//! a fronto-parallel plane, determinism.

use data_synth::camera::{Intrinsics, Rigid};
use data_synth::rng::Rng;
use data_synth::scene::{Scene, SceneParams, Surface};
use data_synth::texture::{Kind, Texture};
use data_synth::{generate, generate_with_photos, render, Config};
use nalgebra::{Vector3, Matrix3};

fn small(objects: (usize, usize)) -> Config {
    let mut c = Config::default();
    c.scene.width = 160;
    c.scene.height = 120;
    c.scene.objects = objects;
    c
}

#[test]
fn static_pixels_satisfy_the_epipolar_constraint() {
    for index in 0..3 {
        let s = generate(&small((1, 2)), 11, index);
        let m = &s.meta;
        let ki = m.k.matrix().try_inverse().unwrap();
        let (w, h) = (m.width, m.height);
        let n = w * h;
        for obj in &m.objects {
            // Essential matrix in normalised coordinates: x̂₂ᵀ [t]ₓ R x̂₁ = 0, |t| = 1.
            let t = obj.relative.t / obj.relative.t.norm().max(1e-12);
            let e = data_synth::camera::skew(&t) * obj.relative.r;
            let mut worst = 0.0f64;
            let mut count = 0;
            for i in 0..n {
                if s.labels[i] as usize != obj.id || s.occluded[i] {
                    continue;
                }
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let x1 = ki * Vector3::new(x, y, 1.0);
                let x2 = ki * Vector3::new(x + s.forward[i] as f64, y + s.forward[n + i] as f64, 1.0);
                worst = worst.max((x2.transpose() * e * x1)[0].abs());
                count += 1;
            }
            if obj.coverage > 0.0 {
                assert!(count > 0);
                // f32 flow storage limits this to about 1e-7 in normalised coordinates.
                assert!(worst < 1e-6, "object {}: max |x2' E x1| = {worst:e} over {count} px", obj.id);
            }
            // F from the metadata agrees with E up to scale.
            let f = ki.transpose() * e * ki;
            let f = f / f.norm();
            let d = (f - obj.f).norm().min((f + obj.f).norm());
            assert!(d < 1e-9, "F mismatch {d}");
        }
    }
}

#[test]
fn translating_camera_over_a_fronto_parallel_plane_gives_the_analytic_flow() {
    let mut rng = Rng::new(5);
    let (w, h) = (64, 48);
    let k = Intrinsics { f: 70.0, cx: 31.5, cy: 23.5 };
    let depth = 7.0;
    let wall = Surface {
        origin: Vector3::new(0.0, 0.0, depth),
        a: Vector3::x(),
        b: Vector3::y(),
        half_a: f64::INFINITY,
        half_b: f64::INFINITY,
        texture: 0,
        texel_density: 50.0,
        object: 0,
        one_sided: false,
    };
    let c = Vector3::new(0.3, -0.2, 0.0); // camera centre moves by c
    let camera = Rigid { r: Matrix3::identity(), t: -c };
    let scene = Scene { k, camera, surfaces: vec![wall], motions: vec![Rigid::identity()], textures: vec![Texture::new(Kind::Noise, &mut rng)] };
    let (v1, v2) = (render::View::new(&scene, 0), render::View::new(&scene, 1));
    let (h1, h2) = (render::hit_map(&v1, w, h), render::hit_map(&v2, w, h));
    let t = render::truth(&scene, &v1, &h1, &v2, true, w, h);
    let (eu, ev) = (-k.f * c.x / depth, -k.f * c.y / depth);
    let n = w * h;
    for i in 0..n {
        assert!((t.flow[i] as f64 - eu).abs() < 1e-4 && (t.flow[n + i] as f64 - ev).abs() < 1e-4);
        let (x, y) = ((i % w) as f64 + eu, (i / w) as f64 + ev);
        let inside = x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64;
        assert_eq!(t.occluded[i], !inside, "pixel {i}");
    }
    let b = render::truth(&scene, &v2, &h2, &v1, false, w, h);
    assert!((b.flow[0] as f64 + eu).abs() < 1e-4);
}

#[test]
fn same_seed_same_pair_and_different_seed_different_pair() {
    let a = generate(&small((0, 2)), 3, 7);
    let b = generate(&small((0, 2)), 3, 7);
    assert_eq!(a.frame1, b.frame1);
    assert_eq!(a.forward, b.forward);
    assert_eq!(a.labels, b.labels);
    let c = generate(&small((0, 2)), 4, 7);
    assert_ne!(a.frame1, c.frame1);
}

#[test]
fn scene_ranges_are_respected() {
    let p = SceneParams { objects: (2, 2), ..Default::default() };
    let mut rng = Rng::new(1);
    let s = Scene::random(&p, &mut rng);
    assert_eq!(s.motions.len(), 3);
}

#[test]
fn frame2_rendered_at_x_plus_flow_reproduces_frame1_exactly() {
    // The renderer itself sampled at x + V(x) in frame 2 (no bilinear warp) must give frame 1's
    // intensity wherever x is visible and was not supersampled (away from surface edges): with
    // the procedural textures, and with dead-leaves tiles (sharp edges inside a surface).
    let cfg = small((1, 2));
    let leaves = data_synth::leaves::bank(3, 12, &data_synth::leaves::LeavesParams { size: 256, ..Default::default() });
    for (index, photos) in [(0, vec![]), (1, vec![]), (2, vec![]), (3, leaves.clone()), (4, leaves)] {
        let s = generate_with_photos(&cfg, 12, index, &photos);
        let mut rng = Rng::for_item(12, index);
        let scene = Scene::random_with_photos(&cfg.scene, &mut rng, &photos);
        let view2 = render::View::new(&scene, 1);
        let (w, h) = (cfg.scene.width, cfg.scene.height);
        let n = w * h;
        let (mut worst, mut shifted, mut k) = (0.0f32, 0.0f64, 0);
        for i in 0..n {
            let (x, y) = (i % w, i / w);
            if s.occluded[i] || x == 0 || y == 0 || x + 1 == w || y + 1 == h {
                continue;
            }
            let edge = (-1i64..=1).any(|dy| (-1i64..=1).any(|dx| s.surfaces[(y as i64 + dy) as usize * w + (x as i64 + dx) as usize] != s.surfaces[i]));
            if edge {
                continue;
            }
            let (x2, y2) = (x as f64 + s.forward[i] as f64, y as f64 + s.forward[n + i] as f64);
            worst = worst.max((render::shade_at(&scene, &view2, x2, y2) - s.frame1[i]).abs());
            shifted += (render::shade_at(&scene, &view2, x2 + 0.5, y2) - s.frame1[i]).abs() as f64;
            k += 1;
        }
        let shifted = shifted / k as f64;
        println!("pair {index}: max |I2(x+V) - I1| = {worst:.2e} over {k} px; with V off by 0.5 px the mean is {shifted:.2e}");
        assert!(k > n / 3);
        assert!(worst < 1e-4, "{worst}");
        assert!(shifted > 1e-3, "the check would not see a 0.5 px error");
    }
}

/// `stereo`: every visible pixel's flow is horizontal and of one sign (the camera moved along
/// its x axis only, nothing else moved), it is not all zero, and the scene is the one drawn
/// without `stereo` (the same camera intrinsics and objects: only the second view changed).
#[test]
fn stereo_pairs_have_horizontal_flow_of_one_sign() {
    for index in 0..4 {
        let mono = generate(&small((0, 2)), 21, index);
        let mut c = small((0, 2));
        c.scene.stereo = true;
        let s = generate(&c, 21, index);
        assert_eq!((s.meta.k.f, s.meta.objects.len()), (mono.meta.k.f, mono.meta.objects.len()), "pair {index}: the scene itself changed");
        let n = s.meta.width * s.meta.height;
        let visible: Vec<usize> = (0..n).filter(|&i| !s.occluded[i]).collect();
        let max_v = visible.iter().map(|&i| s.forward[n + i].abs()).fold(0.0f32, f32::max);
        let (neg, pos) = (visible.iter().filter(|&&i| s.forward[i] < 0.0).count(), visible.iter().filter(|&&i| s.forward[i] > 0.0).count());
        let mean_u = visible.iter().map(|&i| s.forward[i].abs() as f64).sum::<f64>() / visible.len() as f64;
        println!("stereo pair {index}: mean |u| {mean_u:.3} px, max |v| {max_v:.2e} px, {neg} negative / {pos} positive u");
        assert!(max_v < 1e-3, "pair {index}: vertical flow {max_v}");
        assert!(mean_u > 0.5, "pair {index}: mean |u| {mean_u}");
        assert!(neg == 0 || pos == 0, "pair {index}: disparities of both signs");
        assert!(s.meta.objects.iter().all(|o| o.relative.r == s.meta.camera.r && o.relative.t == s.meta.camera.t), "pair {index}: something moved");
    }
}
