//! Benchmark of data_synth's generation speed (rendering + exact ground truth, no file output):
//! `cargo run --release --example synth_bench -- [COUNT] [WIDTH] [HEIGHT]`.
//! Prints pairs per second, median over 3 runs.

use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let count = *args.first().unwrap_or(&40) as u64;
    let mut cfg = data_synth::Config::default();
    cfg.scene.width = *args.get(1).unwrap_or(&512);
    cfg.scene.height = *args.get(2).unwrap_or(&384);
    let mut rates = Vec::new();
    for run in 0..3 {
        let t = Instant::now();
        let mut checksum = 0.0f64;
        for i in 0..count {
            let s = data_synth::generate(&cfg, 100 + run, i);
            checksum += s.forward[0] as f64;
        }
        let rate = count as f64 / t.elapsed().as_secs_f64();
        println!("run {run}: {rate:.1} pairs/s (checksum {checksum:.3})");
        rates.push(rate);
    }
    rates.sort_by(f64::total_cmp);
    println!(
        "data_synth {}x{}: median {:.1} pairs/s on {} threads",
        cfg.scene.width,
        cfg.scene.height,
        rates[1],
        rayon::current_num_threads()
    );
}
