//! Time of one application of the red-black Gauss–Seidel preconditioner (16 iterations) and of
//! one energy evaluation at 584×388 on random frames, and of each data term, exact and
//! linearised, medians of 15 runs (`REPS=N` for the
//! energy, e.g. under `perf record`): `cargo run --release --example precondition_bench`.
use epiflow::warp::Kernel;
use epiflow::energy::gradient::GradientConstancy;
use epiflow::energy::intensity::Intensity;
use epiflow::energy::epipolar::sampson::Sampson;
use epiflow::energy::smoothness::Smoothness;
use epiflow::energy::{Curvature, Energy, EnergyParams, Frame, Level, Term};
use epiflow::flow::Flow;
use epiflow::plane::Plane;
use epiflow::solver::precondition::Preconditioner;
use std::time::Instant;

fn median(t: Vec<f64>) -> f64 {
    epiflow::eval::metrics::median(&t).expect("timed at least once")
}

fn main() {
    // On a rayon worker, as `refine` runs: from the main thread every parallel loop would be
    // injected into the pool with a futex round trip, and the red-black sweeps time those.
    rayon::scope(|_| bench());
}

fn bench() {
    let (w, h) = (584, 388);
    let mut rng = data_synth::rng::Rng::new(1);
    let img = |rng: &mut data_synth::rng::Rng| Plane::new(w, h, (0..w * h).map(|_| rng.uniform() as f32).collect()).unwrap();
    let (a, b) = (Frame::new(img(&mut rng)), Frame::new(img(&mut rng)));
    let level = Level::new(&a, &b);
    let energy = Energy::from_params(&EnergyParams::default(), &level);
    let flow = Flow::new(w, h, (0..2 * w * h).map(|_| rng.uniform() as f32 - 0.5).collect()).unwrap();
    let mut grad = Flow::zeros(w, h);
    let mut c = Curvature::zeros(w, h);
    energy.curvature(&level, &flow, &mut c);
    let mut p = Preconditioner::red_black(&c, 16);
    let mut v = flow.data.clone();
    let time = |f: &mut dyn FnMut()| {
        let t = Instant::now();
        f();
        t.elapsed().as_secs_f64()
    };
    // Each application from the same v: applied again and again, v would drift into
    // denormals or overflow and time those instead.
    let t_apply = median((0..15).map(|_| { v.copy_from_slice(&flow.data); time(&mut || p.apply(&mut v)) }).collect());
    let reps = std::env::var("REPS").ok().and_then(|r| r.parse().ok()).unwrap_or(15);
    let t_energy = median((0..reps).map(|_| time(&mut || { energy.eval(&level, &flow, &mut grad); })).collect());
    println!("584x388: red-black (16 iterations) {:.2} ms, energy + gradient {:.2} ms", t_apply * 1e3, t_energy * 1e3);
    for k in [1, 2] {
        let mut m = Preconditioner::multigrid(&c, k);
        let t_mg = median((0..15).map(|_| { v.copy_from_slice(&flow.data); time(&mut || m.apply(&mut v)) }).collect());
        let t_mg_build = median((0..15).map(|_| time(&mut || drop(Preconditioner::multigrid(&c, k)))).collect());
        let mut s = Preconditioner::red_black(&c, k);
        let t_s = median((0..15).map(|_| { v.copy_from_slice(&flow.data); time(&mut || s.apply(&mut v)) }).collect());
        println!("  multigrid ({k} smoothing) {:.2} ms, set-up {:.2} ms; red-black ({k}) alone {:.2} ms", t_mg * 1e3, t_mg_build * 1e3, t_s * 1e3);
    }
    // What each solve pays once: the Hessian model and the preconditioner's set-up.
    let t_build = median((0..15).map(|_| time(&mut || drop(Preconditioner::red_black(&c, 16)))).collect());
    let t_curv = median((0..15).map(|_| time(&mut || { let mut c2 = Curvature::zeros(w, h); energy.curvature(&level, &flow, &mut c2); })).collect());
    println!("  Hessian model {:.2} ms, red-black set-up {:.2} ms", t_curv * 1e3, t_build * 1e3);
    // The solve's first evaluation and the model at the same flow, apart and in one pass.
    let mut parts = Vec::new();
    let t_apart = median((0..15).map(|_| time(&mut || { energy.eval_parts(&level, &flow, &mut grad, &mut parts); energy.curvature(&level, &flow, &mut c); })).collect());
    let t_fused = median((0..15).map(|_| time(&mut || { energy.eval_parts_with_curvature(&level, &flow, &mut grad, &mut parts, &mut c); })).collect());
    println!("  first evaluation + Hessian model: {:.2} ms apart, {:.2} ms in one pass", t_apart * 1e3, t_fused * 1e3);
    // Each term alone, to see where an evaluation goes.
    let params = EnergyParams::default();
    let mut terms: Vec<Box<dyn Term>> = vec![
        Box::new(Intensity::normalised(params.intensity, params.data_penalty, params.zeta, params.intensity_kernel)),
        Box::new(GradientConstancy::normalised(params.gradient, params.data_penalty, params.zeta, params.gradient_kernel)),
        Box::new(Smoothness::new(&level, &params)),
        Box::new(GradientConstancy::normalised(params.gradient, params.data_penalty, params.zeta, Kernel::Bilinear)),
        Box::new(Intensity::normalised(params.intensity, params.data_penalty, params.zeta, params.intensity_kernel).linearised(true)),
        Box::new(GradientConstancy::normalised(params.gradient, params.data_penalty, params.zeta, params.gradient_kernel).linearised(true)),
        // `auto`'s term on a rigid scene: a forward translation's F, the log penalty's cut-off.
        Box::new(Sampson::given(1.0, 0.5, nalgebra::Matrix3::new(0.0, -1.0, 0.5 * h as f64, 1.0, 0.0, -0.5 * w as f64, -0.5 * h as f64, 0.5 * w as f64, 0.0)).with_cut(0.25)),
    ];
    // The linearised terms at the flow they were linearised at (`--linearize true`).
    for t in &mut terms {
        t.restage(&level, &flow);
    }
    let labels = ["", "", "", " (bilinear)", " (linearised)", " (linearised)", ""];
    for (t, label) in terms.iter().zip(labels) {
        let ms = median((0..reps).map(|_| time(&mut || { grad.clear(); t.eval(&level, &flow, &mut grad); })).collect());
        let cms = median((0..reps).map(|_| time(&mut || { c.clear(); t.curvature(&level, &flow, &mut c); })).collect());
        println!("  {:<12} {:.2} ms{label}, its Hessian model {:.2} ms", t.name(), ms * 1e3, cms * 1e3);
    }
}
