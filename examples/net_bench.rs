//! Forward-pass time of the network at 1024×436 (its budget: ≤ 0.15 s on 2 cores).
//! `cargo run --release --example net_bench [-- MODEL.safetensors]`: median of 7 runs after one warm-up.

use epiflow::net::weights;
use epiflow::net::{Pwc, PwcConfig};
use epiflow::plane::Plane;
use std::time::Instant;

fn main() {
    let (net, params) = match std::env::args().nth(1) {
        Some(p) => {
            let m = weights::load(std::path::Path::new(&p)).expect("model");
            (m.net, m.params)
        }
        None => {
            let net = Pwc::new(PwcConfig::default()).unwrap();
            let p = net.init(1);
            (net, p)
        }
    };
    let (w, h) = (1024, 436);
    let img = |phase: f32| Plane::new(w, h, (0..w * h).map(|i| (((i % w) as f32 * 0.05 + phase).sin() * ((i / w) as f32 * 0.07).cos() + 1.0) * 0.5).collect()).unwrap();
    let (a, b) = (img(0.0), img(0.3));
    net.infer(&params, &a, &b).unwrap();
    let mut times: Vec<f64> = (0..7)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(net.infer(&params, &a, &b).unwrap());
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    println!("{} parameters ({:.2} MB f32), {w}x{h} forward: median {:.4} s (min {:.4}, max {:.4}) on {} threads", net.len, net.len as f64 * 4e-6, times[3], times[0], times[6], rayon::current_num_threads());
}
