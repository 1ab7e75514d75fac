//! Known motions are recovered: sub-pixel and large translations, a rotation, and data_synth scenes.

mod common;
use common::{epe, render, synth_config, synth_frames, texture};
use epiflow::flow::Flow;
use epiflow::energy::epipolar::motions::Motions;
use epiflow::energy::epipolar::{EpipolarMode, EpipolarParams};
use epiflow::energy::EnergyParams;
use std::sync::Arc;
use epiflow::solver::{refine, RefineConfig};

/// The default solver, and the same with the data terms linearised at each warp (`--linearize
/// true --iterations 12`, see `EnergyParams::linearize`).
fn solvers() -> [(&'static str, RefineConfig); 2] {
    let mut linear = RefineConfig { iterations: 12, ..Default::default() };
    linear.energy.linearize = true;
    [("exact", RefineConfig::default()), ("linearised", linear)]
}

#[test]
fn translation_is_recovered() {
    let tex = texture(1);
    let (w, h) = (96, 80);
    for &(du, dv) in &[(0.4f64, -0.3f64), (2.6, 1.7), (-7.5, 5.0)] {
        // frame2(x + d) = frame1(x): frame 2 samples the texture at x − d.
        let f1 = render(&tex, w, h, |x, y| (x * 1.3, y * 1.3));
        let f2 = render(&tex, w, h, |x, y| ((x - du) * 1.3, (y - dv) * 1.3));
        for (name, cfg) in solvers() {
            let cfg = RefineConfig { backward: true, ..cfg };
            let r = refine(&f1, &f2, &cfg, None).unwrap();
            let gt = Flow::constant(w, h, du as f32, dv as f32);
            let e = epe(&r.forward, &gt, 10);
            let e0 = epe(&Flow::zeros(w, h), &gt, 10);
            println!("{name}: translation ({du}, {dv}): EPE {e:.4} (zero flow {e0:.3})");
            assert!(e < 0.05, "{name}: EPE {e} for ({du}, {dv})");
            let back = Flow::constant(w, h, -du as f32, -dv as f32);
            assert!(epe(&r.backward, &back, 10) < 0.05, "{name}");
        }
    }
}

#[test]
fn rotation_is_recovered() {
    let tex = texture(2);
    let (w, h) = (96, 96);
    let (cx, cy) = (47.5, 47.5);
    let a = 3.0f64.to_radians();
    let (c, s) = (a.cos(), a.sin());
    // Frame 2 is frame 1 rotated by a about the centre: x₂ = R(x₁ − c) + c.
    let f1 = render(&tex, w, h, |x, y| (x, y));
    let f2 = render(&tex, w, h, |x, y| {
        let (dx, dy) = (x - cx, y - cy);
        (c * dx + s * dy + cx, -s * dx + c * dy + cy)
    });
    let mut gt = Flow::zeros(w, h);
    let n = w * h;
    for i in 0..n {
        let (dx, dy) = ((i % w) as f64 - cx, (i / w) as f64 - cy);
        gt.data[i] = (c * dx - s * dy - dx) as f32;
        gt.data[n + i] = (s * dx + c * dy - dy) as f32;
    }
    for (name, cfg) in solvers() {
        let r = refine(&f1, &f2, &cfg, None).unwrap();
        let e = epe(&r.forward, &gt, 12);
        let e0 = epe(&Flow::zeros(w, h), &gt, 12);
        println!("{name}: rotation 3°: EPE {e:.4} (zero flow {e0:.3})");
        assert!(e < 0.1, "{name}: EPE {e}");
    }
}

/// EPE over non-occluded pixels of `refine` with `cfg` on a data_synth pair, and of zero flow.
fn synth_epe(s: &data_synth::Sample, w: usize, h: usize, cfg: &RefineConfig) -> (f64, f64) {
    let (f1, f2) = synth_frames(s, w, h);
    let r = refine(&f1, &f2, cfg, None).unwrap();
    let n = w * h;
    let (mut e, mut e0, mut k) = (0.0, 0.0, 0);
    for i in 0..n {
        if s.occluded[i] {
            continue;
        }
        let (gu, gv) = (s.forward[i] as f64, s.forward[n + i] as f64);
        e += ((r.forward.u()[i] as f64 - gu).powi(2) + (r.forward.v()[i] as f64 - gv).powi(2)).sqrt();
        e0 += (gu * gu + gv * gv).sqrt();
        k += 1;
    }
    (e / k as f64, e0 / k as f64)
}

/// Static data_synth scenes: with the scene's known F (the `gtf` epipolar term) the flow is
/// recovered to under 0.5 px everywhere visible, and the term helps on every scene. (Without it,
/// scene 2 — a striped wall, a textbook aperture problem — stays at about 0.9 px.)
#[test]
fn data_synth_static_scene_is_recovered() {
    let mut cfg = synth_config(192, 144, (0, 0));
    cfg.scene.camera_translation = 0.15;
    for index in 0..3 {
        let s = data_synth::generate(&cfg, 21, index);
        let (w, h) = (cfg.scene.width, cfg.scene.height);
        let (plain, e0) = synth_epe(&s, w, h, &RefineConfig::default());
        let mut with_f = RefineConfig::default();
        with_f.energy.epipolar = EpipolarParams { mode: EpipolarMode::GtF(s.meta.objects[0].f), weight: 0.1, ..Default::default() };
        let (e, _) = synth_epe(&s, w, h, &with_f);
        println!("data_synth static scene {index}: EPE-noc {e:.3} px with gtF, {plain:.3} px without, zero flow {e0:.3} px");
        assert!(e < 0.5, "EPE {e}");
        assert!(e < plain, "gtF did not help: {e} vs {plain}");
    }
}

/// Dynamic data_synth scenes (a moving camera and two moving objects): held each to its own
/// motion's F (mode `motions` given the truth's labels and F's, as a caller with motion masks
/// and poses would) the flow is closer to the truth than with no epipolar term (over the
/// scenes: one gains only 0.01 px, which last-bit differences between machines could flip), and
/// on every scene closer than with the camera's F on every pixel, which drags the objects onto
/// its lines.
#[test]
fn data_synth_dynamic_scene_gains_from_its_motions() {
    let cfg = synth_config(192, 144, (2, 2));
    let (mut sum_motions, mut sum_plain) = (0.0, 0.0);
    for index in 0..3 {
        let s = data_synth::generate(&cfg, 23, index);
        let (w, h) = (cfg.scene.width, cfg.scene.height);
        let none = RefineConfig { energy: EnergyParams { epipolar: EpipolarParams::default(), ..Default::default() }, ..Default::default() };
        let (plain, _) = synth_epe(&s, w, h, &none);
        let fs: Vec<_> = s.meta.objects.iter().map(|o| o.f).collect();
        let motions = Motions::new(w, h, s.labels.clone(), fs).unwrap();
        let mut given = none.clone();
        given.energy.epipolar = EpipolarParams { motions: Some(Arc::new(motions)), ..EpipolarParams::motions() };
        let (e, _) = synth_epe(&s, w, h, &given);
        let mut camera = none.clone();
        camera.energy.epipolar = EpipolarParams { mode: EpipolarMode::GtF(s.meta.objects[0].f), weight: 0.1, sampson_cut: 0.25, ..Default::default() };
        let (c, _) = synth_epe(&s, w, h, &camera);
        println!("data_synth dynamic scene {index}: EPE-noc {e:.3} px with its motions, {plain:.3} px without a term, {c:.3} px with the camera's F");
        assert!(e < c, "the motions did no better than the camera's F: {e} vs {c}");
        (sum_motions, sum_plain) = (sum_motions + e, sum_plain + plain);
    }
    assert!(sum_motions < sum_plain, "the motions did not help: mean EPE {} vs {}", sum_motions / 3.0, sum_plain / 3.0);
}

#[test]
fn initial_flow_is_used_when_right_and_rejected_when_wrong() {
    // A 24 px translation: beyond what coarse-to-fine finds from zero on 128×96 frames, found
    // from a rough initial flow (3 px off); a wildly wrong initial flow is rejected by the
    // fallback solve from zero.
    let tex = texture(2);
    let (w, h) = (128, 96);
    let (du, dv) = (24.0f64, -6.0f64);
    let f1 = render(&tex, w, h, |x, y| (x * 1.3, y * 1.3));
    let f2 = render(&tex, w, h, |x, y| ((x - du) * 1.3, (y - dv) * 1.3));
    let gt = Flow::constant(w, h, du as f32, dv as f32);
    let cfg = RefineConfig::default();
    let zero = refine(&f1, &f2, &cfg, None).unwrap();
    let rough = refine(&f1, &f2, &cfg, Some(&Flow::constant(w, h, 21.5, -4.0))).unwrap();
    let (ez, er) = (epe(&zero.forward, &gt, 30), epe(&rough.forward, &gt, 30));
    println!("24 px translation: EPE {ez:.3} from zero, {er:.4} from a rough initial flow ({})", rough.report.start);
    assert!(er < 0.05, "{er}");
    assert_eq!(rough.report.start, "init");
    let small = Flow::constant(w, h, 1.5, 0.5);
    let g2 = render(&tex, w, h, |x, y| ((x - 1.5) * 1.3, (y - 0.5) * 1.3));
    let wrong = refine(&f1, &g2, &cfg, Some(&Flow::constant(w, h, -40.0, 30.0))).unwrap();
    let ew = epe(&wrong.forward, &small, 10);
    println!("wrong initial flow: EPE {ew:.4} ({})", wrong.report.start);
    assert!(ew < 0.05, "{ew}");
    assert_eq!(wrong.report.start, "zero (init rejected)");
}

/// Each preset recovers the exact flow of data_synth scenes within its bound: the mean EPE over
/// four 192×144 scenes (seed 77, 0–3 moving objects) from the built-in network's start, which is
/// at 2.9 px alone. Measured: default 0.368, fast 0.578, accurate 0.366 (the bounds leave 12–22 %).
#[test]
fn each_preset_recovers_synthetic_flows_within_its_bound() {
    let (w, h) = (192, 144);
    let cfg = common::synth_config(w, h, (0, 3));
    for (preset, bound) in [(epiflow::Preset::Default, 0.45), (epiflow::Preset::Fast, 0.70), (epiflow::Preset::Accurate, 0.41)] {
        let est = epiflow::Estimator::with(epiflow::RefineConfig::preset(preset), epiflow::Start::network().unwrap()).unwrap();
        let mut sum = 0.0;
        for i in 0..4 {
            let s = data_synth::generate(&cfg, 77, i);
            let (a, b) = common::synth_frames(&s, w, h);
            let flow = est.solve(&a, &b).unwrap().forward;
            sum += common::epe(&flow, &Flow::new(w, h, s.forward.clone()).unwrap(), 0);
        }
        let mean = sum / 4.0;
        println!("{preset:?}: mean EPE {mean:.3} px on 4 scenes");
        assert!(mean < bound, "{preset:?}: mean EPE {mean:.3} px, over its bound {bound}");
    }
}
