//! Segmentation from *estimated* flow (the target: ≥ 90 % agreement with the object masks
//! on scenes with 2 and 3 motions): data_synth scenes at 256×192 (the test's settings, seeds 61
//! and 62), refined from zero and from the built-in network, then segmented as `epiflow segment`
//! does, with the number of motions from the eigengap and given; the exact flow is segmented too,
//! which separates what the flow's errors cost from what the method cannot do. Every visible
//! pixel is scored (the labels cover the frame).
//!
//! `cargo run --release --example segment_bench`, with
//! - `SEEDS=71,72` for other scenes;
//! - `SEG_CACHE=DIR` to keep the refined flows there and reuse them, so that only the
//!   segmentation is rerun;
//! - `SEG_DUMP=DIR` to write labels, truth, first frame and flow error side by side per scene;
//! - `ONLY=SEED_INDEX` to run one scene;
//! - `SEG_SUBSPACE=W` to refine with the union-of-subspaces term at weight W (with a cache of
//!   its own);
//! - `SEG_PARAMS=name=value,...` to override the segmentation's settings;
//! - `SEG_RESTARTS=N` to segment N times from different samples and keep the medoid run;
//! - `SEG_JOINT=LEVELS,WEIGHT,CUT` to refine each flow again on its finest LEVELS levels under
//!   the motions found (mode `motions`, Sampson weight and cut-off) and segment that; with
//!   `SEG_ORACLE=1` the truth's labels and F's are given to the term instead.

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
    // SEG_SUBSPACE=WEIGHT refines with the union-of-subspaces term instead (for a comparison).
    if let Ok(w) = std::env::var("SEG_SUBSPACE") {
        cfg.energy.epipolar.mode = epiflow::energy::epipolar::EpipolarMode::Subspace;
        cfg.energy.epipolar.weight = w.parse().expect("SEG_SUBSPACE=weight");
    }
    let (w, h) = (256, 192);
    // SEEDS=a,b: the seeds of the 2- and 3-motion scenes (default 61,62).
    let seeds: Vec<u64> = std::env::var("SEEDS").unwrap_or_else(|_| "61,62".into()).split(',').map(|x| x.trim().parse().expect("SEEDS=a,b")).collect();
    assert_eq!(seeds.len(), 2, "SEEDS=a,b");
    let mut tally = [0usize; 2];
    let mut mean = [0.0f64; 2];
    let mut scenes = 0usize;
    let mut seconds: Vec<f64> = Vec::new();
    for (objects, seed) in [(1usize, seeds[0]), (2, seeds[1])] {
        let mut sc = data_synth::Config::default();
        sc.scene.width = w;
        sc.scene.height = h;
        sc.scene.objects = (objects, objects);
        sc.scene.depth = (6.0, 9.0);
        for index in 0..4 {
            // ONLY=SEED_INDEX runs that one scene.
            if std::env::var("ONLY").is_ok_and(|o| o != format!("{seed}_{index}")) {
                continue;
            }
            let s = data_synth::generate(&sc, seed, index);
            let (a, b) = (Plane::new(w, h, s.frame1.clone()).unwrap(), Plane::new(w, h, s.frame2.clone()).unwrap());
            let mask: Vec<bool> = s.occluded.iter().map(|&o| !o).collect();
            let gt = Flow::new(w, h, s.forward.clone()).unwrap();
            let mut line = format!("{} motions, scene {index}:", objects + 1);
            {
                let vis: Vec<f32> = mask.iter().map(|&m| if m { 1.0 } else { 0.0 }).collect();
                let seg = segment(&gt, &vis, &a, &params()).expect("segment");
                let known = SegmentParams { motions: Some(objects + 1), ..params() };
                let segk = segment(&gt, &vis, &a, &known).expect("segment");
                line += &format!("  exact flow: {} motions, agreement {:.3} (K given: {:.3});", seg.fundamentals.len(), agreement(&seg.labels, &s.labels, &mask), agreement(&segk.labels, &s.labels, &mask));
            }
            for name in ["zero", "net"] {
                let (forward, visible) = refined(&a, &b, &cfg, name, &model, &format!("{seed}_{index}_{name}"));
                let clock = std::time::Instant::now();
                let seg = restarts(&forward, &visible, &a, &s.labels, &mask, &mut line);
                seconds.push(clock.elapsed().as_secs_f64());
                // SEG_JOINT=LEVELS,WEIGHT,CUT: refine again from this flow on the finest LEVELS
                // levels with each pixel held to its motion's F (mode `motions`), then segment
                // again; SEG_ORACLE=1 gives that term the truth's labels and F's instead.
                let (forward, visible, seg) = match std::env::var("SEG_JOINT") {
                    Ok(spec) => {
                        let v: Vec<f64> = spec.split(',').map(|x| x.parse().expect("SEG_JOINT=levels,weight,cut")).collect();
                        let oracle = std::env::var("SEG_ORACLE").is_ok();
                        let (labels, fs) = if oracle { (s.labels.clone(), s.meta.objects.iter().map(|o| o.f).collect()) } else { (seg.labels.clone(), seg.fundamentals.clone()) };
                        let m = epiflow::energy::epipolar::motions::Motions::new(w, h, labels, fs).expect("motions");
                        let mut c = cfg.clone();
                        c.init_levels = v[0] as usize;
                        c.init_fallback = false;
                        c.energy.epipolar = epiflow::energy::epipolar::EpipolarParams { weight: v[1] as f32, sampson_cut: v[2], motions: Some(std::sync::Arc::new(m)), ..epiflow::energy::epipolar::EpipolarParams::motions() };
                        let r = refine(&a, &b, &c, Some(&forward)).expect("refine");
                        let seg2 = segment(&r.forward, &r.visible, &a, &params()).expect("segment");
                        line += &format!(" [before: {:.3}]", agreement(&seg.labels, &s.labels, &mask));
                        (r.forward, r.visible, seg2)
                    }
                    Err(_) => (forward, visible, seg),
                };
                let agree = agreement(&seg.labels, &s.labels, &mask);
                // Where the flow is within 1 px of the truth: the share of the visible pixels,
                // and the agreement there (what the method loses where the flow is good).
                let good: Vec<bool> = (0..w * h).map(|i| mask[i] && ((forward.u()[i] - gt.u()[i]).powi(2) + (forward.v()[i] - gt.v()[i]).powi(2)) < 1.0).collect();
                let good_share = good.iter().filter(|&&g| g).count() as f64 / mask.iter().filter(|&&m| m).count() as f64;
                if let Ok(dir) = std::env::var("SEG_DUMP") {
                    // Labels, truth, first frame and the flow's error (black 0, white ≥ 5 px)
                    // side by side, for looking at failures.
                    let mut img = image::GrayImage::new(4 * w as u32, h as u32);
                    for i in 0..w * h {
                        let (x, y) = ((i % w) as u32, (i / w) as u32);
                        img.put_pixel(x, y, image::Luma([seg.labels[i].saturating_mul(80)]));
                        img.put_pixel(x + w as u32, y, image::Luma([s.labels[i].saturating_mul(80)]));
                        img.put_pixel(x + 2 * w as u32, y, image::Luma([(s.frame1[i] * 255.0) as u8]));
                        let err = ((forward.u()[i] - gt.u()[i]).powi(2) + (forward.v()[i] - gt.v()[i]).powi(2)).sqrt();
                        img.put_pixel(x + 3 * w as u32, y, image::Luma([(err * 51.0).min(255.0) as u8]));
                    }
                    img.save(format!("{dir}/{seed}_{index}_{name}.png")).expect("dump");
                }
                let epe = forward.data[..w * h].iter().zip(&forward.data[w * h..]).enumerate().map(|(i, (u, v))| (((u - gt.u()[i]) as f64).powi(2) + ((v - gt.v()[i]) as f64).powi(2)).sqrt()).sum::<f64>() / (w * h) as f64;
                line += &format!("  {name}: EPE {epe:.3}, {} motions found, agreement {agree:.3} [flow within 1 px on {good_share:.3}, agreement there {:.3}]", seg.fundamentals.len(), agreement(&seg.labels, &s.labels, &good));
                tally[(name == "net") as usize] += (agree >= 0.9) as usize;
                mean[(name == "net") as usize] += agree;
                scenes += (name == "net") as usize;
                // The same flow with the number of motions given (`--motions K`).
                let known = SegmentParams { motions: Some(objects + 1), ..params() };
                let seg = segment(&forward, &visible, &a, &known).expect("segment");
                line += &format!(" (with K given: {:.3})", agreement(&seg.labels, &s.labels, &mask));
            }
            println!("{line}");
        }
    }
    println!("scenes with agreement ≥ 0.9 (number of motions from the data): from zero {} of {scenes}, from the network {} of {scenes}; mean agreement {:.3} and {:.3}; segmentation median {:.2} s", tally[0], tally[1], mean[0] / scenes.max(1) as f64, mean[1] / scenes.max(1) as f64, epiflow::eval::metrics::median(&seconds).unwrap_or(f64::NAN));
}

/// The refined forward flow and visibility of a scene, from zero or from the network; with
/// `SEG_CACHE=DIR`, read from DIR/KEY.flo and DIR/KEY.vis when there, written there when not.
fn refined(a: &Plane, b: &Plane, cfg: &RefineConfig, init: &str, model: &epiflow::net::weights::Model, key: &str) -> (Flow, Vec<f32>) {
    let cache = std::env::var("SEG_CACHE").ok().map(std::path::PathBuf::from);
    if let Some(dir) = &cache {
        let (f, v) = (dir.join(format!("{key}.flo")), dir.join(format!("{key}.vis")));
        if let (Ok(flow), Ok(bytes)) = (epiflow::io::flo::read(&f), std::fs::read(&v)) {
            return (flow, bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect());
        }
    }
    let start = if init == "net" { Some(model.net.infer(&model.params, a, b).expect("network")) } else { None };
    let r = refine(a, b, cfg, start.as_ref()).expect("refine");
    if let Some(dir) = &cache {
        std::fs::create_dir_all(dir).expect("cache folder");
        epiflow::io::flo::write(&dir.join(format!("{key}.flo")), &r.forward).expect("cache flow");
        let bytes: Vec<u8> = r.visible.iter().flat_map(|x| x.to_le_bytes()).collect();
        epiflow::io::atomic::write_bytes(&dir.join(format!("{key}.vis")), &bytes).expect("cache visibility");
    }
    (r.forward, r.visible)
}

/// `SEG_RESTARTS=N` (N > 1): N segmentations from different samples, and the one that agrees
/// most with the others (the medoid by pairwise agreement) is chosen; the line also gets the
/// first run's and the best run's agreement with the truth. Otherwise the one segmentation.
fn restarts(flow: &Flow, visible: &[f32], a: &Plane, truth: &[u8], mask: &[bool], line: &mut String) -> epiflow::segment::Segmentation {
    let n: u64 = std::env::var("SEG_RESTARTS").ok().map(|v| v.parse().expect("SEG_RESTARTS=N")).unwrap_or(1);
    let base = params();
    if n <= 1 {
        return segment(flow, visible, a, &base).expect("segment");
    }
    let runs: Vec<_> = (0..n).map(|r| segment(flow, visible, a, &SegmentParams { sample_seed: base.sample_seed + r, ..base.clone() }).expect("segment")).collect();
    let seen: Vec<bool> = visible.iter().map(|&v| v > 0.0).collect();
    // Each run's summed agreement with the others, once; the first of equals wins.
    let score: Vec<f64> = (0..runs.len()).map(|r| (0..runs.len()).filter(|&q| q != r).map(|q| agreement(&runs[r].labels, &runs[q].labels, &seen)).sum()).collect();
    let medoid = (0..runs.len()).max_by(|&x, &y| score[x].total_cmp(&score[y]).then(y.cmp(&x))).unwrap();
    let truth_agree: Vec<f64> = runs.iter().map(|r| agreement(&r.labels, truth, mask)).collect();
    *line += &format!(" [runs {:?}, medoid {medoid}]", truth_agree.iter().map(|x| (x * 1000.0).round() / 1000.0).collect::<Vec<_>>());
    runs.into_iter().nth(medoid).unwrap()
}

/// The segmentation's settings: the defaults, or as overridden by `SEG_PARAMS`, e.g.
/// `SEG_PARAMS=motion_cost=0.1,boundary=2,cap_px=3` (for sweeps over the settings).
fn params() -> SegmentParams {
    let mut p = SegmentParams::default();
    for kv in std::env::var("SEG_PARAMS").unwrap_or_default().split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').expect("SEG_PARAMS: name=value,...");
        let v: f64 = v.parse().expect("SEG_PARAMS: a number");
        match k {
            "motion_cost" => p.motion_cost = v,
            "boundary" => p.boundary = v,
            "motion_gain" => p.motion_gain = v,
            "cap_px" => p.cap_px = v,
            "lambda" => p.lambda = v,
            "refinements" => p.refinements = v as usize,
            "max_motions" => p.max_motions = v as usize,
            "max_pixels" => p.max_pixels = v as usize,
            "interior_px" => p.interior_px = v,
            "samples" => p.samples = v as usize,
            "sample_seed" => p.sample_seed = v as u64,
            _ => panic!("SEG_PARAMS: unknown setting {k}"),
        }
    }
    p
}
