//! The learned half: training learns, resumes exactly, adapts; the energy's gradient reaches the
//! weights; the pseudo-label factory shards, resumes and is idempotent; bad model files are refused.

mod common;

use data_synth::rng::Rng;
use epiflow::energy::penalty::Charbonnier;
use epiflow::energy::EnergyParams;
use epiflow::error::Error;
use epiflow::flow::Flow;
use epiflow::net::weights::{self, Model};
use epiflow::net::{Pwc, PwcConfig};
use epiflow::plane::Plane;
use epiflow::train::adam::Adam;
use epiflow::train::augment::Augment;
use epiflow::train::{self, Objective, Pair, Source, Supervised, TrainConfig, Unsupervised};
use std::path::{Path, PathBuf};
use std::process::Command;

fn small_net(slope: f32) -> Pwc {
    Pwc::new(PwcConfig { channels: vec![8, 12, 16], extra_convs: 1, radius: 2, decoder: vec![16, 8], finest: 2, slope }).unwrap()
}

/// Exact renders of a noise texture translated by a random (u, v) of up to ±6 px.
struct Translations;

impl Source for Translations {
    fn get(&self, index: u64) -> epiflow::error::Result<Pair> {
        let mut rng = Rng::for_item(77, index);
        let (u, v) = (rng.uniform_in(-6.0, 6.0), rng.uniform_in(-6.0, 6.0));
        let tex = common::texture(index % 7);
        let (w, h) = (64, 48);
        let first = common::render(&tex, w, h, |x, y| (x, y));
        let second = common::render(&tex, w, h, |x, y| (x - u, y - v));
        Ok(Pair { first, second, target: Some(Flow::constant(w, h, u as f32, v as f32)), weight: None })
    }
    fn describe(&self) -> String {
        "translations".into()
    }
}

fn config(steps: u64) -> TrainConfig {
    TrainConfig {
        steps,
        batch: 4,
        lr: 3e-3,
        lr_final: 3e-4,
        clip: 10.0,
        seed: 5,
        augment: Augment { crop: (64, 48), hflip: true, vflip: true, photometric: true },
        checkpoint_every: 0,
        progress: false,
        log_every: 0,
    }
}

fn mean_epe(net: &Pwc, params: &[f32], src: &dyn Source, from: u64, n: u64) -> f64 {
    (from..from + n)
        .map(|i| {
            let p = src.get(i).unwrap();
            common::epe(&net.infer(params, &p.first, &p.second).unwrap(), p.target.as_ref().unwrap(), 8)
        })
        .sum::<f64>()
        / n as f64
}

#[test]
fn supervised_training_learns_translations_and_resumes_exactly() {
    let net = small_net(0.1);
    let init = net.init(2);
    // Held-out pairs: indices far beyond those the training draws.
    let before = mean_epe(&net, &init, &Translations, 1_000_000, 12);
    let mut params = init.clone();
    let mut adam = Adam::new(net.len);
    let cfg = config(150);
    train::run(&net, &mut params, &mut adam, &Translations, &Supervised::default(), &cfg, &mut |_, _| Ok(())).unwrap();
    let after = mean_epe(&net, &params, &Translations, 1_000_000, 12);
    let zero = (1_000_000..1_000_012).map(|i| Translations.get(i).unwrap().target.unwrap()).map(|t| common::epe(&Flow::zeros(64, 48), &t, 8)).sum::<f64>() / 12.0;
    println!("held-out translations: EPE {before:.3} px untrained, {after:.3} px after 150 steps, {zero:.3} px for zero flow");
    assert!(after < 0.5 * before && after < 0.65 * zero, "training did not learn: {before:.3} -> {after:.3} (zero flow {zero:.3})");

    // Interrupted after a checkpoint at step 6 and resumed: identical to a run straight to 12.
    let cfg = TrainConfig { checkpoint_every: 6, ..config(12) };
    let (mut p1, mut a1) = (init.clone(), Adam::new(net.len));
    train::run(&net, &mut p1, &mut a1, &Translations, &Supervised::default(), &cfg, &mut |_, _| Ok(())).unwrap();
    let (mut p2, mut a2) = (init.clone(), Adam::new(net.len));
    let mut saved: Option<(Vec<f32>, Adam)> = None;
    let r = train::run(&net, &mut p2, &mut a2, &Translations, &Supervised::default(), &cfg, &mut |p, a| {
        saved = Some((p.to_vec(), a.clone()));
        Err(Error::Invalid("killed".into()))
    });
    assert!(r.is_err());
    let (mut p3, mut a3) = saved.unwrap();
    assert_eq!(a3.t, 6);
    train::run(&net, &mut p3, &mut a3, &Translations, &Supervised::default(), &cfg, &mut |_, _| Ok(())).unwrap();
    assert_eq!(p1.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), p3.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), "resumed run differs");
}

#[test]
fn energy_gradient_reaches_the_weights() {
    // L(θ) = E(net_θ(I1, I2)): the analytic ∂E/∂V backpropagated must match central differences
    // of L along random directions of θ (linear activations, as in the whole-model check). The
    // penalties' ε are raised to 0.1: at the default ε = 0.001 the data term is nearly |r|, whose
    // kinks every step along a direction of all weights crosses somewhere (each term's own
    // gradient is checked at its default ε in the energy's tests).
    let net = small_net(1.0);
    let mut rng = Rng::new(9);
    let mut params = net.init(4);
    // A soft soft-argmax keeps the untrained flows within a few pixels: samples that the
    // feature warp moves across the frame border (where it switches to zero) are jumps.
    for b in net.betas.iter().flatten() {
        params[*b] = 1.0;
    }
    let pair = Translations.get(3).unwrap();
    let smooth = Charbonnier::new(0.1, 0.5);
    let obj = Unsupervised { energy: EnergyParams { data_penalty: smooth, smooth_penalty: smooth, ..Default::default() } };
    let mut g = vec![0.0f32; net.len];
    obj.loss(&net, &params, &pair, &mut g).unwrap();
    // Negative control: the gradient of an energy whose smoothness weight is 1.5× too large.
    let mut wrong = obj.clone();
    wrong.energy.smooth1 *= 1.5;
    let mut gw = vec![0.0f32; net.len];
    wrong.loss(&net, &params, &pair, &mut gw).unwrap();
    let mut control = 0.0f64;
    let loss = |p: &[f32]| obj.energy(&pair, &net.infer(p, &pair.first, &pair.second).unwrap()).0;
    // The feature warp and the data terms switch at the frame border, so a step may cross a
    // jump: a direction whose quotients at h and h/2 disagree by more than 5 % is drawn again.
    let (mut worst, mut clean, mut tries) = (0.0f64, 0, 0);
    while clean < 4 && tries < 16 {
        tries += 1;
        let d: Vec<f32> = (0..net.len).map(|_| rng.uniform_in(-0.1, 0.1) as f32).collect();
        let dd: f64 = d.iter().zip(&g).map(|(&a, &b)| a as f64 * b as f64).sum();
        let at = |h: f32| loss(&params.iter().zip(&d).map(|(&p, &x)| p + h * x).collect::<Vec<_>>());
        let h = 1e-3f32;
        let q = |h: f32| (at(h) - at(-h)) / (2.0 * h as f64);
        let (d1, d2) = (q(h), q(0.5 * h));
        if (d1 - d2).abs() > 0.05 * d2.abs() {
            continue;
        }
        let fd = (4.0 * d2 - d1) / 3.0;
        let rel = (dd - fd).abs() / fd.abs().max(1e-12);
        let dw: f64 = d.iter().zip(&gw).map(|(&a, &b)| a as f64 * b as f64).sum();
        control = control.max((dw - fd).abs() / fd.abs().max(1e-12));
        println!("directional derivative: analytic {dd:.6e}, finite differences {fd:.6e}, relative error {rel:.2e}");
        worst = worst.max(rel);
        clean += 1;
    }
    assert_eq!(clean, 4, "too many directions crossed a jump");
    // Network and energy compute in f32 and the warps have kinks: the measured floor is 1e-3 to
    // 2.5e-2 for h from 1e-4 to 1e-3; the mis-weighted control must stand out well above it.
    println!("worst relative error {worst:.2e}; control with a wrong smoothness weight {control:.2e}");
    assert!(worst < 5e-2, "{worst:.2e}");
    assert!(control > 4.0 * worst, "the check cannot tell a wrong gradient: {control:.2e} vs {worst:.2e}");
}

#[test]
fn adaptation_lowers_the_energy_of_the_pair() {
    let net = small_net(0.1);
    let model = Model { params: net.init(6), net, info: Default::default() };
    let pair = Translations.get(11).unwrap();
    let cfg = epiflow::train::adapt::AdaptConfig { steps: 30, lr: 1e-3, energy: Default::default() };
    let (adapted, energies) = epiflow::train::adapt::adapt(&model, &pair.first, &pair.second, &cfg).unwrap();
    let obj = Unsupervised { energy: Default::default() };
    let e0 = obj.energy(&pair, &model.net.infer(&model.params, &pair.first, &pair.second).unwrap()).0;
    let e1 = obj.energy(&pair, &adapted.net.infer(&adapted.params, &pair.first, &pair.second).unwrap()).0;
    println!("energy {e0:.5} -> {e1:.5} ({} steps, first {:.5})", energies.len(), energies[0]);
    assert!(e1 < 0.8 * e0, "{e0} -> {e1}");
    assert_ne!(adapted.params, model.params);
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epiflow"))
}

fn tmp(name: &str) -> common::Scratch {
    common::Scratch::new(&format!("net-{name}"))
}

fn ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    err
}

fn files(d: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    common::files_under(d)
}

fn manifest_ids(d: &Path) -> Vec<String> {
    epiflow::train::source::read_manifests(d).unwrap().into_iter().map(|e| e.id).collect()
}

#[test]
fn distill_data_shards_resume_and_idempotence() {
    let d = tmp("dd");
    ok(bin().args(["synth", "--out"]).arg(d.join("pairs")).args(["--count", "3", "--width", "64", "--height", "48", "--seed", "2"]));
    let label = |out: &Path, shard: &str, resume: bool| {
        let mut c = bin();
        c.args(["distill-data", "--pairs"]).arg(d.join("pairs")).arg("--out").arg(out).args(["--shard", shard, "--iterations", "5", "--finest-iterations", "5"]);
        if resume {
            c.arg("--resume");
        }
        ok(&mut c)
    };
    // Two shards together cover the three pairs exactly once.
    label(&d.join("a"), "0/2", false);
    label(&d.join("a"), "1/2", false);
    let ids = manifest_ids(&d.join("a"));
    assert_eq!(ids, ["000000/frame1__frame2", "000001/frame1__frame2", "000002/frame1__frame2"]);
    // One shard of one gives the same files, bit for bit (the manifests' names aside).
    label(&d.join("b"), "0/1", false);
    let strip = |v: Vec<(PathBuf, Vec<u8>)>| v.into_iter().filter(|(p, _)| p.extension().is_none_or(|e| e != "jsonl")).collect::<Vec<_>>();
    let (fa, fb) = (strip(files(&d.join("a"))), strip(files(&d.join("b"))));
    assert_eq!(fa.len(), 12);
    assert!(fa == fb, "sharded and unsharded outputs differ");
    // A kill mid-line: the torn entry is redone by --resume, the others are skipped.
    let m = d.join("b/manifest-0000-of-0001.jsonl");
    let text = std::fs::read_to_string(&m).unwrap();
    let cut = text.trim_end().rfind('\n').unwrap() + 20;
    std::fs::write(&m, &text[..cut]).unwrap();
    let err = label(&d.join("b"), "0/1", true);
    assert!(err.contains("1 pairs to label, 2 already done"), "{err}");
    assert_eq!(manifest_ids(&d.join("b")).len(), 3);
    assert!(strip(files(&d.join("b"))) == fb, "resumed outputs differ");
    assert_eq!(std::fs::read_to_string(&m).unwrap(), text, "the resumed manifest differs");
    let err = label(&d.join("b"), "0/1", true);
    assert!(err.contains("0 pairs to label, 3 already done"), "{err}");
    // The first pair's files lost: it is labelled again, and the manifest is put back in order.
    std::fs::remove_file(d.join("b/000000/frame1/confidence.png")).unwrap();
    let err = label(&d.join("b"), "0/1", true);
    assert!(err.contains("1 pairs to label, 2 already done"), "{err}");
    assert_eq!(std::fs::read_to_string(&m).unwrap(), text, "the manifest is not in the pairs' order");
    // Bad shard specs and folders are refused.
    for bad in ["2/2", "x/3", "1"] {
        let out = bin().args(["distill-data", "--pairs"]).arg(d.join("pairs")).arg("--out").arg(d.join("c")).args(["--shard", bad]).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "--shard {bad}");
    }
    let out = bin().args(["distill-data", "--pairs"]).arg(d.join("missing")).arg("--out").arg(d.join("c")).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a folder"));

    // The student trains on the teacher's flows and writes a loadable model; --resume picks the
    // checkpoint up.
    let model = d.join("student.safetensors");
    let distill = |steps: &str, resume: bool| {
        let mut c = bin();
        c.args(["distill", "--data"]).arg(d.join("b")).arg("--out").arg(&model).args(["--steps", steps, "--batch", "2", "--crop", "48x40", "--checkpoint-every", "1", "--log-every", "0"]);
        if resume {
            c.arg("--resume");
        }
        ok(&mut c)
    };
    distill("2", false);
    let m1 = weights::load(&model).unwrap();
    assert!(m1.info["command"].contains("distill"));
    assert!(m1.info["data"].contains("teacher flows of 3 pairs"));
    let err = distill("3", true);
    assert!(err.contains("resuming") && err.contains("at step 2"), "{err}");
}

#[test]
fn refine_initialisers_and_bad_model_files() {
    let d = tmp("init");
    ok(bin().args(["synth", "--out"]).arg(d.join("s")).args(["--count", "1", "--width", "96", "--height", "72", "--seed", "8"]));
    let (a, b) = (d.join("s/000000/frame1.png"), d.join("s/000000/frame2.png"));
    for init in ["net", "zero"] {
        ok(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join(format!("{init}.flo"))).args(["--init", init]));
    }
    ok(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("file.flo")).arg("--init").arg(d.join("zero.flo")));
    ok(bin().arg("adapt").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("adapt.flo")).args(["--steps", "2"]));
    // The shipped non-default model has the built-in one's architecture, says what it was
    // trained on, and serves `--model`.
    let leaves = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/pwc-leaves.safetensors");
    let (m, builtin) = (weights::load(&leaves).unwrap(), epiflow::net::default_model::default_model().unwrap());
    assert_eq!((m.net.len, m.params.len()), (builtin.net.len, builtin.params.len()));
    assert_ne!(m.params, builtin.params);
    assert!(m.info.get("data").is_some_and(|d| d.contains("dead-leaves")), "{:?}", m.info);
    ok(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("leaves.flo")).arg("--model").arg(&leaves));
    assert!(epiflow::io::flo::read(&d.join("leaves.flo")).unwrap().is_finite());
    // So does the student distilled from the solver (06f1b57's models/pwc-distilled.safetensors), which says it learned from
    // teacher flows.
    let distilled = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/pwc-distilled.safetensors");
    let m = weights::load(&distilled).unwrap();
    assert_eq!((m.net.len, m.params.len()), (builtin.net.len, builtin.params.len()));
    assert_ne!(m.params, builtin.params);
    assert!(m.info.get("data").is_some_and(|d| d.contains("teacher flows")), "{:?}", m.info);
    ok(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("distilled.flo")).arg("--model").arg(&distilled));
    assert!(epiflow::io::flo::read(&d.join("distilled.flo")).unwrap().is_finite());
    let bad = d.join("bad.safetensors");
    std::fs::write(&bad, b"\x08\x00\x00\x00\x00\x00\x00\x00{}garbage").unwrap();
    for args in [vec!["--init", "net", "--model"], vec!["--init"]] {
        let mut c = bin();
        c.arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("x.flo")).args(&args).arg(&bad);
        let out = c.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(!err.contains("panicked") && err.contains("bad.safetensors"), "{err}");
    }
    assert!(!d.join("x.flo").exists(), "no output on failure");
    // A model file round-trips through save and load.
    let m = weights::load(&d.join("none")).unwrap_err();
    assert!(m.to_string().contains("none"));
    let net = small_net(0.1);
    let model = Model { params: net.init(1), net, info: Default::default() };
    weights::save(&d.join("m.safetensors"), &model, &[]).unwrap();
    let back = weights::load(&d.join("m.safetensors")).unwrap();
    assert_eq!(back.params, model.params);
    let frame = Plane::new(64, 48, vec![0.5; 64 * 48]).unwrap();
    assert!(back.net.infer(&back.params, &frame, &frame).unwrap().is_finite());
}


