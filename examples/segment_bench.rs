//! Segmentation from *estimated* flow (issue #4's target: ≥ 90 % agreement with the object masks
//! on scenes with 2 and 3 motions): data_synth scenes at 256×192 (the test's settings, seeds 61
//! and 62), refined from zero and from the built-in network, then segmented as `epiflow segment`
//! does, with the number of motions from the eigengap and given. `cargo run --release --example
//! segment_bench`.

use epiflow::flow::Flow;
use epiflow::net::default_model::default_model;
use epiflow::plane::Plane;
use epiflow::segment::{agreement, segment, SegmentParams};
use epiflow::solver::{refine, RefineConfig};

fn main() {
    let model = default_model().expect("built-in model");
    let cfg = RefineConfig { backward: true, ..Default::default() };
    let (w, h) = (256, 192);
    for (objects, seed) in [(1usize, 61u64), (2, 62)] {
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
            for (name, init) in [("zero", None), ("net", Some(model.net.infer(&model.params, &a, &b).expect("network")))] {
                let r = refine(&a, &b, &cfg, init.as_ref()).expect("refine");
                let seg = segment(&r.forward, &r.visible, &SegmentParams::default()).expect("segment");
                let agree = agreement(&seg.labels, &s.labels, &mask);
                let epe = r.forward.data[..w * h].iter().zip(&r.forward.data[w * h..]).enumerate().map(|(i, (u, v))| (((u - gt.u()[i]) as f64).powi(2) + ((v - gt.v()[i]) as f64).powi(2)).sqrt()).sum::<f64>() / (w * h) as f64;
                line += &format!("  {name}: EPE {epe:.3}, {} motions found, agreement {agree:.3}", seg.fundamentals.len());
                // The same flow with the number of motions given (`--motions K`).
                let known = SegmentParams { motions: Some(objects + 1), ..SegmentParams::default() };
                let seg = segment(&r.forward, &r.visible, &known).expect("segment");
                line += &format!(" (with K given: {:.3})", agreement(&seg.labels, &s.labels, &mask));
            }
            println!("{line}");
        }
    }
}
