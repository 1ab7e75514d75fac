//! Time of the image-guided weighted median (the default window) on a flow and its first frame:
//! `cargo run --release --example median_bench -- FLOW.flo FRAME.png`, medians of 15 runs on a
//! rayon worker, as `refine` runs it. The flow decides how many pixels are filtered (those near
//! a motion boundary): a solved flow gives the real mix.
use epiflow::solver::median::{guided_median_filter, GuidedMedian};
use std::path::Path;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [flow, frame] = &args[..] else {
        eprintln!("usage: median_bench FLOW.flo FRAME.png");
        std::process::exit(2);
    };
    let flow = epiflow::io::flo::read(Path::new(flow)).expect("a .flo file");
    let guide = epiflow::io::image::load_gray(Path::new(frame)).expect("an image");
    assert_eq!((flow.width, flow.height), (guide.width, guide.height), "the flow and the frame differ in size");
    let visible = vec![1.0f32; flow.width * flow.height];
    let p = GuidedMedian::default();
    rayon::scope(|_| {
        let times: Vec<f64> = (0..15)
            .map(|_| {
                let mut f = flow.clone();
                let t = Instant::now();
                guided_median_filter(&mut f, &guide, &visible, &p);
                t.elapsed().as_secs_f64()
            })
            .collect();
        let mut once = flow.clone();
        guided_median_filter(&mut once, &guide, &visible, &p);
        let hash = once.data.iter().fold(0xcbf29ce484222325u64, |h, v| (h ^ v.to_bits() as u64).wrapping_mul(0x100000001b3));
        println!("{}x{}: guided median {:.2} ms (median of 15), output hash {hash:016x}", flow.width, flow.height, 1e3 * epiflow::eval::metrics::median(&times).expect("timed"));
    });
}
