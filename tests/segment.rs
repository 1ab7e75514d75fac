//! Motion segmentation on data_synth scenes with 2 and 3 rigid motions, from the exact flow:
//! the labels must agree with the scene's object masks on ≥ 90 % of the visible pixels (best
//! permutation) and find the right number of motions.

use epiflow::flow::Flow;
use epiflow::segment::{agreement, segment, SegmentParams};

#[test]
fn exact_flow_of_multi_motion_scenes_is_segmented() {
    for (objects, seed) in [(1usize, 51u64), (2, 52)] {
        let mut cfg = data_synth::Config::default();
        cfg.scene.width = 256;
        cfg.scene.height = 192;
        cfg.scene.objects = (objects, objects);
        cfg.scene.depth = (6.0, 9.0);
        for index in 0..3 {
            let s = data_synth::generate(&cfg, seed, index);
            let flow = Flow::from_vec(256, 192, s.forward.clone());
            let visible: Vec<f32> = s.occluded.iter().map(|&o| if o { 0.0 } else { 1.0 }).collect();
            let image = epiflow::plane::Plane::from_vec(256, 192, s.frame1.clone());
            let seg = segment(&flow, &visible, &image, &SegmentParams::default()).unwrap();
            let mask: Vec<bool> = s.occluded.iter().map(|&o| !o).collect();
            let a = agreement(&seg.labels, &s.labels, &mask);
            // Motions that cover a visible share of the frame.
            let present = s.meta.objects.iter().filter(|o| o.coverage > 0.005).count();
            println!("{} motions ({present} visible): found {}, agreement {a:.3}", objects + 1, seg.fundamentals.len());
            assert!(a >= 0.9, "agreement {a}");
            assert_eq!(seg.fundamentals.len(), present);
        }
    }
}

/// `--motions K`: given the number of motions, the labels agree as well as when it is found, on
/// scenes where clustering straight into K clusters mixed the motions (seeds 61 and 92, before
/// the proposals were made as many as without K: 0.662 and 0.577), and on one where a static box
/// before a planar wall kept a proposal of its own until merges were tried (seed 62 scene 0:
/// 0.757 without them).
#[test]
fn exact_flow_with_the_number_of_motions_given_is_segmented() {
    for (objects, seed, index) in [(1usize, 61u64, 1u64), (1, 92, 3), (2, 52, 0), (2, 52, 1), (2, 62, 0)] {
        let mut cfg = data_synth::Config::default();
        cfg.scene.width = 256;
        cfg.scene.height = 192;
        cfg.scene.objects = (objects, objects);
        cfg.scene.depth = (6.0, 9.0);
        let s = data_synth::generate(&cfg, seed, index);
        let flow = Flow::from_vec(256, 192, s.forward.clone());
        let visible: Vec<f32> = s.occluded.iter().map(|&o| if o { 0.0 } else { 1.0 }).collect();
        let image = epiflow::plane::Plane::from_vec(256, 192, s.frame1.clone());
        let present = s.meta.objects.iter().filter(|o| o.coverage > 0.005).count();
        let known = SegmentParams { motions: Some(present), ..Default::default() };
        let seg = segment(&flow, &visible, &image, &known).unwrap();
        let mask: Vec<bool> = s.occluded.iter().map(|&o| !o).collect();
        let a = agreement(&seg.labels, &s.labels, &mask);
        println!("seed {seed} scene {index}: {present} motions given, agreement {a:.3}");
        assert_eq!(seg.fundamentals.len(), present);
        assert!(a >= 0.9, "seed {seed} scene {index}: agreement {a}");
    }
}

#[test]
fn too_few_pixels_is_an_error_not_a_panic() {
    let flow = Flow::zeros(8, 8);
    let r = segment(&flow, &[0.0; 64], &epiflow::plane::Plane::zeros(8, 8), &SegmentParams::default());
    assert!(r.unwrap_err().to_string().contains("too few"));
}
