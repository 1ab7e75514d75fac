//! Motion segmentation on data_synth scenes with 2 and 3 rigid motions, from the exact flow:
//! the labels must agree with the scene's object masks on ≥ 90 % of the visible pixels (best
//! permutation) and find the right number of motions.

use epiflow::flow::Flow;
use epiflow::segment::{agreement, segment, SegmentParams};

/// A data_synth scene at w×h with `objects` moving objects (depth 6–9), its exact flow, the
/// visibility as weights and as a mask, the first frame, and how many motions are visible
/// (the background counts; an object must cover 0.5 % of the frame).
struct Case {
    scene: data_synth::Sample,
    flow: Flow,
    visible: Vec<f32>,
    mask: Vec<bool>,
    image: epiflow::plane::Plane,
    present: usize,
}

fn case(objects: usize, seed: u64, index: u64, w: usize, h: usize) -> Case {
    let mut cfg = data_synth::Config::default();
    cfg.scene.width = w;
    cfg.scene.height = h;
    cfg.scene.objects = (objects, objects);
    cfg.scene.depth = (6.0, 9.0);
    let scene = data_synth::generate(&cfg, seed, index);
    let flow = Flow::new(w, h, scene.forward.clone()).unwrap();
    let visible = scene.occluded.iter().map(|&o| if o { 0.0 } else { 1.0 }).collect();
    let mask = scene.occluded.iter().map(|&o| !o).collect();
    let image = epiflow::plane::Plane::new(w, h, scene.frame1.clone()).unwrap();
    let present = scene.meta.objects.iter().filter(|o| o.coverage > 0.005).count();
    Case { scene, flow, visible, mask, image, present }
}

#[test]
fn exact_flow_of_multi_motion_scenes_is_segmented() {
    for (objects, seed) in [(1usize, 51u64), (2, 52)] {
        for index in 0..3 {
            let c = case(objects, seed, index, 256, 192);
            let seg = segment(&c.flow, &c.visible, &c.image, &SegmentParams::default()).unwrap();
            let a = agreement(&seg.labels, &c.scene.labels, &c.mask);
            println!("{} motions ({} visible): found {}, agreement {a:.3}", objects + 1, c.present, seg.fundamentals.len());
            assert!(a >= 0.9, "agreement {a}");
            assert_eq!(seg.fundamentals.len(), c.present);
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
        let c = case(objects, seed, index, 256, 192);
        let known = SegmentParams { motions: Some(c.present), ..Default::default() };
        let seg = segment(&c.flow, &c.visible, &c.image, &known).unwrap();
        let a = agreement(&seg.labels, &c.scene.labels, &c.mask);
        println!("seed {seed} scene {index}: {} motions given, agreement {a:.3}", c.present);
        assert_eq!(seg.fundamentals.len(), c.present);
        assert!(a >= 0.9, "seed {seed} scene {index}: agreement {a}");
    }
}

#[test]
fn too_few_pixels_is_an_error_not_a_panic() {
    let flow = Flow::zeros(8, 8);
    let r = segment(&flow, &[0.0; 64], &epiflow::plane::Plane::zeros(8, 8), &SegmentParams::default());
    assert!(r.unwrap_err().to_string().contains("too few"));
}

/// A frame above `max_pixels` is segmented on a grid (here 512×384 on every second pixel) and
/// labelled at full resolution: the same agreement and number of motions as at 256×192.
#[test]
fn large_frames_are_segmented_on_a_grid_and_labelled_in_full() {
    for (objects, seed, index) in [(1usize, 51u64, 0u64), (2, 52, 1)] {
        let c = case(objects, seed, index, 512, 384);
        let p = SegmentParams::default();
        assert_eq!(epiflow::segment::grid::stride(512 * 384, p.max_pixels), 2);
        let seg = segment(&c.flow, &c.visible, &c.image, &p).unwrap();
        assert_eq!(seg.labels.len(), 512 * 384);
        let a = agreement(&seg.labels, &c.scene.labels, &c.mask);
        println!("seed {seed} scene {index} at 512×384: found {} of {}, agreement {a:.3}", seg.fundamentals.len(), c.present);
        assert_eq!(seg.fundamentals.len(), c.present);
        assert!(a >= 0.9, "seed {seed} scene {index}: agreement {a}");
        // Each motion's F is in full-resolution pixels: its own pixels' median residual is small.
        for (j, f) in seg.fundamentals.iter().enumerate() {
            let mut r: Vec<f64> = (0..512 * 384)
                .filter(|&i| c.mask[i] && seg.labels[i] == j as u8)
                .map(|i| {
                    let (x, y) = ((i % 512) as f64, (i / 512) as f64);
                    epiflow::energy::epipolar::sampson::residual(f, x, y, x + c.flow.u()[i] as f64, y + c.flow.v()[i] as f64).0.abs()
                })
                .collect();
            r.sort_by(f64::total_cmp);
            assert!(r[r.len() / 2] < 0.1, "motion {j}: median residual {} px", r[r.len() / 2]);
        }
    }
}

/// `c`'s exact flow with a halo, as the smoothness of a refined flow leaves one: a background
/// pixel at L∞ distance d ≤ `band` from a moving object's pixel takes the blend
/// (1 − t)·v_background + t·v_object, t = 1 − d/(band + 1), with the nearest such pixel's flow
/// (first in raster order of the ring): a flow of neither motion.
fn with_halo(c: &Case, band: usize) -> Flow {
    let (w, h) = (c.flow.width, c.flow.height);
    let labels = &c.scene.labels;
    let moving = |j: usize| labels[j] != 0 && labels[j] != 255;
    let mut out = c.flow.clone();
    for i in (0..w * h).filter(|&i| labels[i] == 0) {
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        let nearest = (1..=band as i64).find_map(|d| {
            let ring = (-d..=d).flat_map(move |dy| (-d..=d).map(move |dx| (dx, dy))).filter(|&(dx, dy)| dx.abs().max(dy.abs()) == d);
            ring.map(|(dx, dy)| (x + dx, y + dy)).filter(|&(xx, yy)| xx >= 0 && yy >= 0 && xx < w as i64 && yy < h as i64).map(|(xx, yy)| (yy * w as i64 + xx) as usize).find(|&j| moving(j)).map(|j| (d, j))
        });
        if let Some((d, j)) = nearest {
            let t = 1.0 - d as f32 / (band + 1) as f32;
            out.data[i] += t * (c.flow.u()[j] - c.flow.u()[i]);
            out.data[w * h + i] += t * (c.flow.v()[j] - c.flow.v()[i]);
        }
    }
    out
}

/// The F's are refitted to the motions' interiors: with a 12 px halo blended around the moving
/// object, the labels still agree on ≥ 90 % and both motions are found (seed 61 scene 1:
/// 0.946; refitted to every labelled pixel, `interior_px` 0, 0.667).
#[test]
fn a_halo_along_the_motion_boundary_does_not_pull_the_fits_off() {
    let c = case(1, 61, 1, 256, 192);
    let f = with_halo(&c, 12);
    let seg = segment(&f, &c.visible, &c.image, &SegmentParams::default()).unwrap();
    let a = agreement(&seg.labels, &c.scene.labels, &c.mask);
    println!("halo of 12 px: found {} of {}, agreement {a:.3}", seg.fundamentals.len(), c.present);
    assert_eq!(seg.fundamentals.len(), c.present);
    assert!(a >= 0.9, "agreement {a}");
}
