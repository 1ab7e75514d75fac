//! Fits F to a ground-truth flow (every valid pixel) and prints it as the JSON `--calib` reads:
//! an oracle for how much `--epipolar gtf` can give on a rigid pair.
//! `cargo run --release --example fit_f -- GT.png > F.json`
use epiflow::energy::epipolar::{eight_point, gram::Correspondences};

fn main() -> anyhow::Result<()> {
    let path = std::env::args().nth(1).ok_or_else(|| anyhow::anyhow!("usage: fit_f GT_FLOW"))?;
    let (mut flow, valid) = epiflow::io::read_flow(std::path::Path::new(&path))?;
    let w: Vec<f32> = valid.iter().map(|&v| if v { 1.0 } else { 0.0 }).collect();
    for (i, &v) in valid.iter().enumerate() {
        if !v {
            let n = flow.pixels();
            flow.data[i] = 0.0;
            flow.data[n + i] = 0.0;
        }
    }
    let corr = Correspondences::new(&flow, &w);
    let f = eight_point::fit(&flow, &corr).ok_or_else(|| anyhow::anyhow!("no valid pixel"))?;
    let rows: Vec<Vec<f64>> = (0..3).map(|r| (0..3).map(|c| f[(r, c)]).collect()).collect();
    println!("{}", serde_json::json!({ "F": rows }));
    Ok(())
}
