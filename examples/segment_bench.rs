//! Segmentation from *estimated* flow (issue #4's target: ≥ 90 % agreement with the object masks
//! on scenes with 2 and 3 motions): data_synth scenes at 256×192 (the test's settings, seeds 61
//! and 62), refined from zero and from the built-in network, then segmented as `epiflow segment`
//! does, with the number of motions from the eigengap and given; the exact flow is segmented too,
//! which separates what the flow's errors cost from what the method cannot do. `cargo run
//! --release --example segment_bench` (`SEEDS=71,72` for other scenes).

use epiflow::flow::Flow;
use epiflow::net::default_model::default_model;
use epiflow::plane::Plane;
use epiflow::segment::{agreement, segment, SegmentParams};
use epiflow::solver::{refine, RefineConfig};

fn main() {
    let model = default_model().expect("built-in model");
    // As `epiflow segment` does: no epipolar term (it looks for several motions).
    let mut cfg = RefineConfig { backward: true, ..Default::default() };
    cfg.energy.epipolar = epiflow::energy::epipolar::EpipolarParams::default();
    let (w, h) = (256, 192);
    // SEEDS=a,b: the seeds of the 2- and 3-motion scenes (default 61,62).
    let seeds: Vec<u64> = std::env::var("SEEDS").unwrap_or_else(|_| "61,62".into()).split(',').map(|x| x.trim().parse().expect("SEEDS=a,b")).collect();
    assert_eq!(seeds.len(), 2, "SEEDS=a,b");
    let mut tally = [0usize; 2];
    for (objects, seed) in [(1usize, seeds[0]), (2, seeds[1])] {
        let mut sc = data_synth::Config::default();
        sc.scene.width = w;
        sc.scene.height = h;
        sc.scene.objects = (objects, objects);
        sc.scene.depth = (6.0, 9.0);
        for index in 0..4 {
            let s = data_synth::generate(&sc, seed, index);
            let (a, b) = (Plane::from_vec(w, h, s.frame1.clone()), Plane::from_vec(w, h, s.frame2.clone()));
            let mask: Vec<bool> = s.occluded.iter().map(|&o| !o).collect();
            let gt = Flow::from_vec(w, h, s.forward.clone());
            let mut line = format!("{} motions, scene {index}:", objects + 1);
            {
                let vis: Vec<f32> = mask.iter().map(|&m| if m { 1.0 } else { 0.0 }).collect();
                let seg = segment(&gt, &vis, &SegmentParams::default()).expect("segment");
                let known = SegmentParams { motions: Some(objects + 1), ..SegmentParams::default() };
                let segk = segment(&gt, &vis, &known).expect("segment");
                line += &format!("  exact flow: {} motions, agreement {:.3} (K given: {:.3});", seg.fundamentals.len(), agreement(&seg.labels, &s.labels, &mask), agreement(&segk.labels, &s.labels, &mask));
            }
            for (name, init) in [("zero", None), ("net", Some(model.net.infer(&model.params, &a, &b).expect("network")))] {
                let r = refine(&a, &b, &cfg, init.as_ref()).expect("refine");
                let seg = segment(&r.forward, &r.visible, &SegmentParams::default()).expect("segment");
                let agree = agreement(&seg.labels, &s.labels, &mask);
                let epe = r.forward.data[..w * h].iter().zip(&r.forward.data[w * h..]).enumerate().map(|(i, (u, v))| (((u - gt.u()[i]) as f64).powi(2) + ((v - gt.v()[i]) as f64).powi(2)).sqrt()).sum::<f64>() / (w * h) as f64;
                line += &format!("  {name}: EPE {epe:.3}, {} motions found, agreement {agree:.3}", seg.fundamentals.len());
                tally[(name == "net") as usize] += (agree >= 0.9) as usize;
                // The same flow with the number of motions given (`--motions K`).
                let known = SegmentParams { motions: Some(objects + 1), ..SegmentParams::default() };
                let seg = segment(&r.forward, &r.visible, &known).expect("segment");
                line += &format!(" (with K given: {:.3})", agreement(&seg.labels, &s.labels, &mask));
            }
            println!("{line}");
        }
    }
    println!("scenes with agreement ≥ 0.9 (number of motions from the data): from zero {} of 8, from the network {} of 8", tally[0], tally[1]);
}
