//! Solver properties: determinism, the in-place L-BFGS against argmin's stock L-BFGS, and the
//! data_synth ground truth warping frame 2 onto frame 1.

mod common;
use common::{bit_identical, render, synth_config, synth_frames, texture};
use epiflow::energy::{Energy, Frame, Level};
use epiflow::flow::Flow;
use epiflow::plane::Plane;
use epiflow::solver::{refine, refine_owned, Optimizer, RefineConfig};
use epiflow::warp;

#[test]
fn same_input_same_output() {
    let tex = texture(3);
    let f1 = render(&tex, 80, 64, |x, y| (x, y));
    let f2 = render(&tex, 80, 64, |x, y| (x - 1.5, y + 0.5));
    let a = refine(&f1, &f2, &RefineConfig::default(), None).unwrap();
    let b = refine(&f1, &f2, &RefineConfig::default(), None).unwrap();
    assert!(bit_identical(&a.forward.data, &b.forward.data));
}

#[test]
fn in_place_lbfgs_matches_argmin_stock_lbfgs() {
    let tex = texture(4);
    let (w, h) = (48, 40);
    let f1 = render(&tex, w, h, |x, y| (x, y));
    let f2 = render(&tex, w, h, |x, y| (x - 0.8, y - 0.6));
    let mut cfg = RefineConfig { levels: Some(1), stages: 1, iterations: 200, finest_iterations: 200, median_radius: 0, backward: false, tol_cost: 1e-10, ..Default::default() };
    let ours = refine(&f1, &f2, &cfg, None).unwrap();
    cfg.optimizer = Optimizer::Stock;
    let stock = refine(&f1, &f2, &cfg, None).unwrap();
    let (fr1, fr2) = (Frame::new(f1.clone()), Frame::new(f2.clone()));
    let level = Level::new(&fr1, &fr2);
    let energy = Energy::from_params(&cfg.energy, &level);
    let mut g = Flow::zeros(w, h);
    let e_ours = energy.eval(&level, &ours.forward, &mut g);
    let e_stock = energy.eval(&level, &stock.forward, &mut g);
    let e_zero = energy.eval(&level, &Flow::zeros(w, h), &mut g);
    println!("energy: zero {e_zero:.6}, in-place {e_ours:.6}, stock {e_stock:.6}");
    assert!(e_ours < 0.5 * e_zero);
    assert!((e_ours - e_stock).abs() <= 0.02 * e_stock, "in-place {e_ours} vs stock {e_stock}");
}

/// Mean |I₂(x + V) − I₁(x)| (I₂ warped bilinearly) over visible pixels away from surface
/// boundaries, with the exact V and with V off by half a pixel. The exactness of V itself, free of
/// interpolation error, is tested in data_synth/tests/geometry.rs.
fn gt_warp_error(s: &data_synth::Sample, w: usize, h: usize) -> (f64, f64, usize) {
    let f2 = Plane::new(w, h, s.frame2.clone()).unwrap();
    let gt = Flow::new(w, h, s.forward.clone()).unwrap();
    let wp = warp::Warped::new(&f2, &gt);
    // The same flow off by half a pixel: a GT error of that size must show.
    let mut off = gt.clone();
    off.planes_mut().0.iter_mut().for_each(|u| *u += 0.5);
    let wo = warp::Warped::new(&f2, &off);
    let (mut err, mut err_off, mut k) = (0.0f64, 0.0f64, 0);
    for i in 0..w * h {
        // Skip pixels within 2 px of a surface boundary in frame 1, or whose target in frame
        // 2 is within 2 px of one: anti-aliasing mixes surfaces there and no warp can match.
        let (x, y) = (i % w, i / w);
        if s.occluded[i] || x < 2 || y < 2 || x + 2 >= w || y + 2 >= h {
            continue;
        }
        let own = s.surfaces[i];
        let near_edge = |map: &[u16], cx: i64, cy: i64| {
            (-2i64..=3).any(|dy| {
                (-2i64..=3).any(|dx| {
                    let (xx, yy) = ((cx + dx).clamp(0, w as i64 - 1), (cy + dy).clamp(0, h as i64 - 1));
                    map[yy as usize * w + xx as usize] != own
                })
            })
        };
        let (tx, ty) = ((x as f32 + s.forward[i]).floor() as i64, (y as f32 + s.forward[w * h + i]).floor() as i64);
        if near_edge(&s.surfaces, x as i64, y as i64) || near_edge(&s.surfaces_backward, tx, ty) {
            continue;
        }
        err += (wp.value[i] - s.frame1[i]).abs() as f64;
        err_off += (wo.value[i] - s.frame1[i]).abs() as f64;
        k += 1;
    }
    (err / k as f64, err_off / k as f64, k)
}

#[test]
fn data_synth_ground_truth_warps_frame2_onto_frame1() {
    let cfg = synth_config(128, 96, (1, 2));
    // A noise "photograph" for the --textures path.
    let mut rng = data_synth::rng::Rng::new(77);
    let noise = Plane::new(96, 80, (0..96 * 80).map(|_| rng.uniform() as f32).collect()).unwrap();
    let photo = data_synth::photo::Photo::new(96, 80, epiflow::pyramid::gaussian_blur(&noise, 1.5).data).unwrap();
    let photos = [std::sync::Arc::new(photo)];
    for index in 0..4 {
        let with = if index == 3 { &photos[..] } else { &[] };
        let s = data_synth::generate_with_photos(&cfg, 8, index, with);
        let (err, err_off, k) = gt_warp_error(&s, 128, 96);
        println!("pair {index} (photos: {}): mean |I2(x+V) - I1| = {err:.4} (V off by 0.5 px: {err_off:.4}) over {k} px", !with.is_empty());
        assert!(err < 0.01, "photometric error {err}");
        assert!(err < err_off, "the exact flow warps worse than a flow off by 0.5 px");
    }
}

/// The Gauss–Seidel preconditioner and the multigrid cycle exist to converge faster than the
/// diagonal one: at the same iteration budget on one level each must reach a lower energy and
/// a smaller error.
#[test]
fn gauss_seidel_and_multigrid_preconditioners_beat_jacobi_at_equal_iterations() {
    let tex = texture(6);
    let (w, h) = (96, 72);
    let f1 = render(&tex, w, h, |x, y| (x, y));
    // A smooth, rotating flow: about 1 px at the border.
    let (cx, cy, a) = (w as f64 / 2.0, h as f64 / 2.0, 0.02f64);
    let map = |x: f64, y: f64| (cx + (x - cx) * a.cos() - (y - cy) * a.sin(), cy + (x - cx) * a.sin() + (y - cy) * a.cos());
    let f2 = render(&tex, w, h, map);
    // Exact flow: frame2(x + V) = frame1(x), and frame2(p) samples the texture at map(p), so
    // map(x + V) = x, x + V = map⁻¹(x): rotation by −a.
    let mut gt = Flow::zeros(w, h);
    for y in 0..h {
        for x in 0..w {
            let (px, py) = (x as f64 - cx, y as f64 - cy);
            let (qx, qy) = (px * a.cos() + py * a.sin(), -px * a.sin() + py * a.cos());
            gt.data[y * w + x] = (qx - px) as f32;
            gt.data[w * h + y * w + x] = (qy - py) as f32;
        }
    }
    let solve = |k: usize, multigrid: usize| {
        let cfg = RefineConfig {
            levels: Some(1),
            iterations: 12,
            finest_iterations: 12,
            median_radius: 0,
            precondition_iterations: k,
            multigrid_smoothing: multigrid,
            multigrid_below_width: usize::MAX,
            ..Default::default()
        };
        let r = refine(&f1, &f2, &cfg, None).unwrap();
        let (fr1, fr2) = (Frame::new(f1.clone()), Frame::new(f2.clone()));
        let level = Level::new(&fr1, &fr2);
        let mut g = Flow::zeros(w, h);
        let e = Energy::from_params(&cfg.energy, &level).eval(&level, &r.forward, &mut g);
        (e, common::epe(&r.forward, &gt, 4))
    };
    let ((e_j, epe_j), (e_gs, epe_gs), (e_mg, epe_mg)) = (solve(0, 0), solve(16, 0), solve(16, 1));
    println!("12 iterations: Jacobi energy {e_j:.6} EPE {epe_j:.3}; Gauss–Seidel energy {e_gs:.6} EPE {epe_gs:.3}; multigrid energy {e_mg:.6} EPE {epe_mg:.3}");
    assert!(e_gs < e_j, "energy: Gauss–Seidel {e_gs} against Jacobi {e_j}");
    assert!(epe_gs < epe_j, "EPE: Gauss–Seidel {epe_gs} against Jacobi {epe_j}");
    assert!(e_mg < e_j, "energy: multigrid {e_mg} against Jacobi {e_j}");
    assert!(epe_mg < epe_j, "EPE: multigrid {epe_mg} against Jacobi {epe_j}");
}

/// With occlusion masking, the backward flow is solved on every 2nd level (counting from the
/// finest) and carried up on the others; the finest level's last backward solve is made only
/// when the caller asks for the backward flow: the forward flow is bit-identical either way,
/// and only the finest level's solve list differs.
/// Asking for the backward flow solves it at the finest level too, and leaves the forward flow
/// unchanged to the bit — also where the occlusion mask and the guided median act, at a motion
/// boundary where the left part (moving by (4, −1)) and the right one (by (−4, 0)) converge.
/// Before the finest backward solve came after the forward flow's filtering, this failed.
#[test]
fn backward_solves_are_made_only_where_needed() {
    let tex = texture(5);
    let f1 = render(&tex, 96, 72, |x, y| (x, y));
    let f2 = render(&tex, 96, 72, |x, y| if x < 50.0 { (x - 4.0, y + 1.0) } else { (x + 4.0, y) });
    let lean = refine(&f1, &f2, &RefineConfig::default(), None).unwrap();
    let full = refine(&f1, &f2, &RefineConfig { backward: true, ..Default::default() }, None).unwrap();
    assert!(bit_identical(&lean.forward.data, &full.forward.data));
    let unguided = RefineConfig { guided_median: epiflow::solver::median::GuidedMedian { radius: 0, ..Default::default() }, ..Default::default() };
    let plain = refine(&f1, &f2, &unguided, None).unwrap();
    assert!(!bit_identical(&lean.forward.data, &plain.forward.data), "the guided median must act on this pair");
    let directions = |r: &epiflow::solver::Refined, i: usize| r.report.levels[i].solves.iter().map(|s| s.direction).collect::<Vec<_>>();
    let last = full.report.levels.len() - 1;
    assert_eq!(lean.report.levels.len(), full.report.levels.len());
    assert_eq!(directions(&full, last), ["forward", "backward"]);
    assert_eq!(directions(&lean, last), ["forward"]);
    for i in 0..last {
        let level = full.report.levels[i].level;
        let expect: &[&str] = if level.is_multiple_of(2) { &["forward", "backward"] } else { &["forward"] };
        assert_eq!(directions(&lean, i), expect, "level {level}");
        assert_eq!(directions(&full, i), expect, "level {level}");
    }
    // With backward_every 1, every level but the finest solves it.
    let every = refine(&f1, &f2, &RefineConfig { backward_every: 1, ..Default::default() }, None).unwrap();
    assert!(every.report.levels[..last].iter().all(|l| l.solves.len() == 2));
}

/// `skip_below_finest`: the level just below the finest is passed through unsolved, the one
/// below it is solved with `penultimate_iterations` forward and `iterations` backward; with 0
/// every level is solved.
#[test]
fn the_level_below_the_finest_is_passed_through() {
    let tex = texture(5);
    let f1 = render(&tex, 96, 72, |x, y| (x, y));
    let f2 = render(&tex, 96, 72, |x, y| if x < 50.0 { (x - 4.0, y + 1.0) } else { (x + 4.0, y) });
    // No cost tolerance and no re-match: every solve runs its whole budget, and only this
    // descent is reported.
    let cfg = RefineConfig { tol_cost: 0.0, rematch: false, ..Default::default() };
    let levels = |r: &epiflow::solver::Refined| r.report.levels.iter().map(|l| l.level).collect::<Vec<_>>();
    let skipped = refine(&f1, &f2, &cfg, None).unwrap();
    let all = refine(&f1, &f2, &RefineConfig { skip_below_finest: 0, ..cfg.clone() }, None).unwrap();
    let (ls, la) = (levels(&skipped), levels(&all));
    println!("levels solved: {ls:?} with the skip, {la:?} without");
    assert_eq!(la.last(), Some(&0));
    assert!(la.windows(2).all(|p| p[0] == p[1] + 1), "without the skip every level is solved: {la:?}");
    assert_eq!(ls, la.iter().copied().filter(|&l| l != 1).collect::<Vec<_>>());
    let penultimate = &skipped.report.levels[skipped.report.levels.len() - 2];
    assert_eq!(penultimate.level, 2);
    let its: Vec<(&str, u64)> = penultimate.solves.iter().map(|s| (s.direction, s.iterations)).collect();
    println!("level 2: {its:?}");
    assert_eq!(its, [("forward", cfg.penultimate_iterations), ("backward", cfg.iterations)]);
    assert!(!bit_identical(&skipped.forward.data, &all.forward.data));
}

/// The guided median acts only from its minimum scale on: above full resolution it never acts,
/// and the flow is bit-identical to the solve without it; on every level it changes the flow.
#[test]
fn guided_median_respects_its_minimum_scale() {
    let tex = texture(6);
    let f1 = render(&tex, 96, 72, |x, y| (x, y));
    let f2 = render(&tex, 96, 72, |x, y| if x < 48.0 { (x - 2.0, y + 1.0) } else { (x + 1.0, y) });
    let with = |radius: usize, min_scale: f32| {
        let mut cfg = RefineConfig::default();
        cfg.guided_median.radius = radius;
        cfg.guided_median.min_scale = min_scale;
        refine(&f1, &f2, &cfg, None).unwrap().forward.data
    };
    let off = with(0, 0.0);
    assert!(bit_identical(&with(6, 1.5), &off));
    assert!(with(6, 0.0).iter().zip(&off).any(|(a, b)| a != b));
}

/// `--epipolar auto` is F where the scene is rigid and no term where it is not: on a static
/// data_synth scene it finds the scene rigid and gives exactly mode `f` from the same level; on
/// a scene whose two moving objects cover a quarter of the view or more it gives exactly no term.
/// Scene 0 of `seed` at w×h with `objects` moving objects, refined by default but for `ep`.
fn synth_refined(w: usize, h: usize, objects: usize, seed: u64, ep: epiflow::energy::epipolar::EpipolarParams) -> (epiflow::solver::Refined, data_synth::Sample) {
    let s = data_synth::generate(&synth_config(w, h, (objects, objects)), seed, 0);
    let mut cfg = RefineConfig::default();
    cfg.energy.epipolar = ep;
    let (f1, f2) = synth_frames(&s, w, h);
    (refine(&f1, &f2, &cfg, None).unwrap(), s)
}

#[test]
fn auto_epipolar_is_f_on_rigid_scenes_and_none_on_dynamic_ones() {
    use epiflow::energy::epipolar::{EpipolarMode, EpipolarParams};
    let (w, h) = (128, 96);
    let run = |objects: usize, seed: u64, mode: EpipolarMode| {
        let (r, s) = synth_refined(w, h, objects, seed, EpipolarParams { mode, weight: 0.1, min_scale: 0.7, ..Default::default() });
        let moving = s.labels.iter().zip(&s.occluded).filter(|(&l, &o)| !o && l != 0 && l != 255).count() as f64 / s.occluded.iter().filter(|&&o| !o).count() as f64;
        (r, moving)
    };
    let (auto, _) = run(0, 6, EpipolarMode::Auto);
    let (f, _) = run(0, 6, EpipolarMode::F);
    assert_eq!(auto.report.rigid, Some(true));
    assert_eq!(auto.report.rectified, Some(false));
    assert!(bit_identical(&auto.forward.data, &f.forward.data));
    let seed = (1..60).find(|&s| run(2, s, EpipolarMode::None).1 >= 0.25).expect("a scene with large moving objects");
    let (auto, moving) = run(2, seed, EpipolarMode::Auto);
    let (none, _) = run(2, seed, EpipolarMode::None);
    println!("dynamic scene {seed}: moving objects on {:.0} % of the view", 100.0 * moving);
    assert_eq!(auto.report.rigid, Some(false));
    assert!(bit_identical(&auto.forward.data, &none.forward.data));
    assert_eq!(none.report.rigid, None);
}

/// `--epipolar motions` is `auto` where the segmentation finds one motion (a static scene: the
/// flow is `auto`'s to the bit, nothing solved again), and on a scene with moving objects it
/// finds several and solves the finest levels again under them.
#[test]
fn motions_mode_is_auto_on_one_motion_and_solves_again_on_several() {
    use epiflow::energy::epipolar::EpipolarParams;
    let (w, h) = (128, 96);
    let run = |objects: usize, seed: u64, ep: EpipolarParams| synth_refined(w, h, objects, seed, ep).0;
    let (auto, motions) = (run(0, 6, EpipolarParams::auto()), run(0, 6, EpipolarParams::motions()));
    let m = motions.report.motions.as_ref().expect("a motions report");
    assert_eq!((m.motions, m.solved_again), (1, false));
    assert!(bit_identical(&auto.forward.data, &motions.forward.data));
    let moving = run(2, 6, EpipolarParams::motions());
    let m = moving.report.motions.as_ref().expect("a motions report");
    println!("static scene: 1 motion; scene with two objects: {} motions", m.motions);
    assert!(m.motions > 1 && m.solved_again, "{m:?}");
    assert!(moving.forward.is_finite());
}

/// `--epipolar auto` on data_synth's rectified stereo pairs: it finds them rectified, and the
/// rectified F lowers the error against no epipolar term on each (the flow is (−d, 0): the term
/// removes the vertical error and makes the search for large disparities one-dimensional).
#[test]
fn auto_epipolar_finds_rectified_stereo_pairs_and_lowers_their_error() {
    use epiflow::energy::epipolar::{EpipolarMode, EpipolarParams};
    let (w, h) = (160, 120);
    for seed in [2, 3] {
        let mut sc = synth_config(w, h, (1, 2));
        sc.scene.stereo = true;
        let s = data_synth::generate(&sc, seed, 0);
        let truth = Flow::new(w, h, s.forward.clone()).unwrap();
        let run = |epipolar: EpipolarParams| {
            let cfg = RefineConfig { energy: epiflow::energy::EnergyParams { epipolar, ..Default::default() }, ..Default::default() };
            refine(&Plane::new(w, h, s.frame1.clone()).unwrap(), &Plane::new(w, h, s.frame2.clone()).unwrap(), &cfg, None).unwrap()
        };
        let auto = run(EpipolarParams::auto());
        let none = run(EpipolarParams { mode: EpipolarMode::None, ..Default::default() });
        let visible_epe = |r: &epiflow::solver::Refined| {
            let n = w * h;
            let vis: Vec<usize> = (0..n).filter(|&i| !s.occluded[i]).collect();
            vis.iter().map(|&i| ((r.forward.data[i] - truth.data[i]).powi(2) + (r.forward.data[n + i] - truth.data[n + i]).powi(2)).sqrt() as f64).sum::<f64>() / vis.len() as f64
        };
        let (e_auto, e_none) = (visible_epe(&auto), visible_epe(&none));
        println!("stereo scene {seed}: EPE (visible) auto {e_auto:.4} (rectified {:?}), none {e_none:.4}", auto.report.rectified);
        assert_eq!(auto.report.rectified, Some(true), "scene {seed}");
        assert_eq!(auto.report.rigid, Some(true), "scene {seed}");
        assert!(e_auto < e_none, "scene {seed}: {e_auto} against {e_none}");
    }
}

/// `rematch` returns the re-matched solve whole when its data terms are lower by more than the
/// 2 % tie margin, which the report shows, and otherwise the fusion of the two: at full size,
/// each pixel's vector the first solve's (bit for bit, on at least the share the report gives
/// it) or the second's. With a join level the margin is asked there first, and a second solve
/// that meets it there is taken without the finest level's judging; one that does not is fused
/// with the first there (`rematch_fuse_at_join`), with no judging at full size, or, without that
/// setting, both are solved on and judged at full size. Either way the run is deterministic, and
/// `rematch_trigger` skips the second solve exactly when the pass moved fewer pixels than it
/// asks: the first solve then comes back bit for bit, also when it stopped at the join and was
/// solved on from there. The scene moves fast (data_synth's motion ×3).
#[test]
fn rematch_takes_the_second_solve_whole_on_a_clear_win_and_fuses_it_in_otherwise() {
    let (w, h) = (160, 120);
    let mut sc = synth_config(w, h, (1, 2));
    sc.scene.scale_motion(3.0);
    for (seed, join, at_join) in [(4, 0, true), (5, 0, true), (4, 4, true), (5, 4, true), (4, 4, false), (5, 4, false)] {
        let s = data_synth::generate(&sc, seed, 0);
        let (a, b) = (Plane::new(w, h, s.frame1.clone()).unwrap(), Plane::new(w, h, s.frame2.clone()).unwrap());
        let plain = refine(&a, &b, &RefineConfig { rematch: false, ..Default::default() }, None).unwrap();
        let cfg = RefineConfig { rematch_trigger: 0.0, rematch_join: join, rematch_fuse_at_join: at_join, ..Default::default() };
        let r = refine(&a, &b, &cfg, None).unwrap();
        let again = refine(&a, &b, &cfg, None).unwrap();
        assert!(bit_identical(&r.forward.data, &again.forward.data), "scene {seed}: not deterministic");
        let m = r.report.rematch.clone().expect("a rematch report");
        assert!(m.solved_again, "scene {seed}: with the trigger at 0 the second solve always runs");
        assert_eq!(m.join_energy_first.is_some(), join > 0, "scene {seed}, join {join}: {m:?}");
        if let (Some(j1), Some(j2)) = (m.join_energy_first, m.join_energy_rematched) {
            assert_eq!(m.taken_at_join, j2 < 0.98 * j1, "scene {seed}: {m:?}");
            println!("scene {seed}, join {join}: data energy at the join {j1:.5} first, {j2:.5} re-matched");
        }
        // Judged at the join: taken there, or fused there with the setting.
        let judged_at_join = m.taken_at_join || (join > 0 && at_join);
        assert_eq!(m.fused_at_join, judged_at_join && !m.taken, "scene {seed}, join {join}: {m:?}");
        let (e1, e2) = if judged_at_join {
            assert!(m.energy_first.is_none(), "scene {seed}: no judging at full size after the join's: {m:?}");
            (m.join_energy_first.unwrap(), m.join_energy_rematched.unwrap())
        } else {
            (m.energy_first.unwrap(), m.energy_rematched.unwrap())
        };
        println!("scene {seed}, join {join}: pass moved {:.1} % of the pixels; rematch {} (data energy {e1:.5} first, {e2:.5} re-matched)", 100.0 * m.moved, if m.taken { "taken whole" } else { "fused" });
        if m.taken {
            assert!(e2 < 0.98 * e1);
            assert!(m.fusion.is_none(), "scene {seed}: a second solve taken whole is not fused");
        } else {
            assert!(e2 >= 0.98 * e1);
            let [first, second] = m.fusion.expect("a fusion when the second solve is not taken whole");
            assert!((first + second - 1.0).abs() < 1e-9, "scene {seed}: shares {first} {second}");
            if m.fused_at_join {
                // Solved on from the fused flows: no pixel need be either solve's at full size.
                let [bf, bs] = m.fusion_backward.expect("the backward flows are fused at the join too");
                assert!((bf + bs - 1.0).abs() < 1e-9, "scene {seed}: backward shares {bf} {bs}");
                println!("scene {seed}: fused at the join, {:.1} % of its pixels from the first solve", 100.0 * first);
            } else {
                let n = w * h;
                let same = (0..n).filter(|&p| r.forward.data[p].to_bits() == plain.forward.data[p].to_bits() && r.forward.data[n + p].to_bits() == plain.forward.data[n + p].to_bits()).count();
                assert!(same as f64 >= first * n as f64 - 0.5, "scene {seed}: {same} of {n} pixels are the first solve's, the report says {first}");
                println!("scene {seed}: fused, {:.1} % of the pixels from the first solve", 100.0 * first);
            }
        }
        // The trigger: just above the fraction the pass moved, the second solve does not run and
        // the first solve comes back bit for bit; at that fraction, it runs and gives the same
        // flow as without a trigger.
        assert!(m.moved > 1e-3 && m.moved < 1.0, "scene {seed}: moved {}", m.moved);
        let skip = refine(&a, &b, &RefineConfig { rematch_trigger: (m.moved + 1e-4) as f32, ..cfg.clone() }, None).unwrap();
        let s = skip.report.rematch.clone().unwrap();
        assert!(!s.solved_again && !s.taken && s.energy_first.is_none() && s.moved == m.moved, "scene {seed}: {s:?}");
        assert!(bit_identical(&skip.forward.data, &plain.forward.data), "scene {seed}: a skipped second solve changed the flow");
        let run = refine(&a, &b, &RefineConfig { rematch_trigger: (m.moved - 1e-4) as f32, ..cfg.clone() }, None).unwrap();
        assert!(run.report.rematch.unwrap().solved_again, "scene {seed}");
        assert!(bit_identical(&run.forward.data, &r.forward.data), "scene {seed}: the trigger changed the second solve");
    }
}

/// Without the occlusion test no backward flow is solved, and the fusion at the join takes the
/// forward flows alone: no backward shares are reported. The scenes are those of the test above;
/// the first whose second solve does not win at the join is checked.
#[test]
fn without_the_occlusion_test_the_join_fuses_the_forward_flows_alone() {
    let (w, h) = (160, 120);
    let mut sc = synth_config(w, h, (1, 2));
    sc.scene.scale_motion(3.0);
    let cfg = RefineConfig { rematch_trigger: 0.0, rematch_join: 4, occlusion: epiflow::energy::occlusion::OcclusionCheck::None, ..Default::default() };
    let fused = (1..=8).find_map(|seed| {
        let s = data_synth::generate(&sc, seed, 0);
        let (a, b) = (Plane::new(w, h, s.frame1.clone()).unwrap(), Plane::new(w, h, s.frame2.clone()).unwrap());
        let r = refine(&a, &b, &cfg, None).unwrap();
        let m = r.report.rematch.clone().expect("a rematch report");
        assert!(m.solved_again && m.fusion_backward.is_none(), "scene {seed}: {m:?}");
        m.fused_at_join.then_some((seed, m, r.forward))
    });
    let (seed, m, forward) = fused.expect("a scene whose second solve is fused at the join");
    println!("scene {seed}: fused at the join, shares {:?}", m.fusion);
    assert!(!m.taken && m.fusion.is_some() && forward.is_finite(), "scene {seed}: {m:?}");
}

/// The flow does not depend on the number of threads: every parallel sum adds fixed chunks in a
/// fixed order, and the network's GEMM splits its work over outputs, not over the sums. (Across
/// machines this is not promised: the GEMM picks its kernel and blocking from the CPU.)
#[test]
fn thread_count_does_not_change_the_flow() {
    let tex = texture(5);
    // Large enough that the network's biggest products cross `net::gemm`'s threshold for
    // running in parallel (2²¹ multiply-adds: the 1/4 level's 64×48 pixels × 16 × 108).
    let (w, h) = (256, 192);
    let f1 = render(&tex, w, h, |x, y| (x, y));
    let f2 = render(&tex, w, h, |x, y| (x - 2.0 + 0.02 * y, y + 0.7));
    let model = epiflow::net::default_model::default_model().unwrap();
    // The fast preset preconditions its levels under 250 px wide with the multigrid cycle.
    let fast = RefineConfig::preset(epiflow::solver::Preset::Fast);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let init = model.net.infer(&model.params, &f1, &f2).unwrap();
            let refined = refine(&f1, &f2, &RefineConfig::default(), Some(&init)).unwrap();
            let quick = refine(&f1, &f2, &fast, Some(&init)).unwrap();
            (init, refined.forward, quick.forward)
        })
    };
    let (init1, flow1, fast1) = run(1);
    for threads in [2, 3] {
        let (init, flow, quick) = run(threads);
        assert!(bit_identical(&init1.data, &init.data), "the network's flow differs with {threads} threads");
        assert!(bit_identical(&flow1.data, &flow.data), "the refined flow differs with {threads} threads");
        assert!(bit_identical(&fast1.data, &quick.data), "the fast preset's flow differs with {threads} threads");
    }
    // Handing the start over (the CLI's way, which frees it early) solves the same.
    let owned = refine_owned(&f1, &f2, &RefineConfig::default(), Some(init1)).unwrap();
    assert!(bit_identical(&flow1.data, &owned.forward.data), "refine_owned differs from refine");
}
