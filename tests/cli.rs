//! The command line: outputs written, bad input refused with a clear message and exit code 1.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::Scratch;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epiflow"))
}


fn synth_pair(d: &Path) -> (PathBuf, PathBuf) {
    let out = bin().args(["synth", "--out"]).arg(d.join("syn")).args(["--count", "1", "--width", "96", "--height", "72", "--seed", "4", "--objects", "1"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let p = d.join("syn/000000");
    (p.join("frame1.png"), p.join("frame2.png"))
}

fn fails_with(args: &[&std::ffi::OsStr], needle: &str) {
    let out = bin().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {err}");
    assert!(err.contains(needle), "expected '{needle}' in: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn refine_writes_every_output_and_bad_input_is_refused() {
    let d = Scratch::new("cli-refine");
    let (a, b) = synth_pair(&d);
    let out = bin()
        .arg("refine")
        .arg("--pair")
        .arg(&a)
        .arg(&b)
        .arg("-o")
        .arg(d.join("f.flo"))
        .arg("--viz")
        .arg(d.join("f.png"))
        .arg("--occ")
        .arg(d.join("occ.png"))
        .arg("--backward")
        .arg(d.join("b.npy"))
        .arg("--report")
        .arg(d.join("r.json"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["f.flo", "f.png", "occ.png", "b.npy", "r.json"] {
        assert!(d.join(f).metadata().unwrap().len() > 0, "{f}");
    }
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("r.json")).unwrap()).unwrap();
    assert!(report["report"]["levels"].as_array().unwrap().len() >= 2);
    // The phases: each part's seconds within the whole, the energy and the preconditioner within
    // the runs, and the runs' counts.
    let ph = &report["phases"];
    let (fwd, energy, pre) = (ph["forward"].as_f64().unwrap(), ph["forward_energy"].as_f64().unwrap(), ph["forward_preconditioner"].as_f64().unwrap());
    assert!(fwd > 0.0 && energy > 0.0 && pre > 0.0 && energy + pre <= fwd, "{ph}");
    assert!(ph["evaluations"].as_u64().unwrap() >= ph["iterations"].as_u64().unwrap() && ph["preconditioner_applications"].as_u64().unwrap() > 0, "{ph}");
    assert!(report["io"]["read_seconds"].as_f64().unwrap() > 0.0);
    // The re-match runs by default and says what it did.
    assert!(report["report"]["rematch"]["moved"].as_f64().is_some(), "{}", report["report"]);

    // Mode `motions` segments the solved flow and says how many motions it held the flow to;
    // a frame without texture holds no motion at all: zero flow, and the report says why.
    let out = bin().arg("refine").arg("--pair").arg(&a).arg(&b).args(["--epipolar", "motions", "-o"]).arg(d.join("m.flo")).arg("--report").arg(d.join("m.json")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("m.json")).unwrap()).unwrap();
    assert!(report["report"]["motions"]["motions"].as_u64().unwrap() >= 1, "{}", report["report"]);
    let flat = d.join("flat.png");
    image::GrayImage::from_pixel(40, 30, image::Luma([128])).save(&flat).unwrap();
    let out = bin().arg("refine").arg("--pair").arg(&flat).arg(&flat).args(["--epipolar", "motions", "-o"]).arg(d.join("flat.flo")).arg("--report").arg(d.join("flat.json")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("flat.json")).unwrap()).unwrap();
    assert!(report["report"]["start"].as_str().unwrap().contains("featureless"), "{}", report["report"]);
    let (flat_flow, _) = epiflow::io::read_flow(&d.join("flat.flo")).unwrap();
    assert!(flat_flow.data.iter().all(|&x| x == 0.0));

    // Settings that cannot mean anything are refused, not ignored: a calibration outside mode
    // gtf, a weight or λ that is not a finite number.
    let calib = d.join("calib.json");
    std::fs::write(&calib, "{\"F\": [[0, 0, 0], [0, 0, -1], [0, 1, 0]]}").unwrap();
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--epipolar".as_ref(), "motions".as_ref(), "--calib".as_ref(), calib.as_os_str()], "--calib is used only with --epipolar gtf");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--epipolar".as_ref(), "f".as_ref(), "--epipolar-weight".as_ref(), "nan".as_ref()], "--epipolar-weight must be");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--epipolar".as_ref(), "subspace".as_ref(), "--subspace-lambda".as_ref(), "inf".as_ref()], "--subspace-lambda must be");

    // Bad inputs.
    let missing = d.join("nope.png");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), missing.as_os_str(), b.as_os_str()], "nope.png");
    let corrupt = d.join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\nthis is not a png").unwrap();
    fails_with(&["refine".as_ref(), "--pair".as_ref(), corrupt.as_os_str(), b.as_os_str()], "corrupt.png");
    let tiny = d.join("tiny.png");
    image::GrayImage::new(1, 1).save(&tiny).unwrap();
    fails_with(&["refine".as_ref(), "--pair".as_ref(), tiny.as_os_str(), tiny.as_os_str()], "too small");
    // Frames too small for the network but not for the solver (24×20, under the network's
    // 33 px): refined from zero, not a panic in the network's warp.
    let out = bin().args(["synth", "--out"]).arg(d.join("small")).args(["--count", "1", "--width", "24", "--height", "20", "--seed", "2"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let small = d.join("small/000000");
    let out = bin().arg("refine").arg("--pair").arg(small.join("frame1.png")).arg(small.join("frame2.png")).arg("-o").arg(d.join("small.flo")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let other = d.join("other.png");
    image::GrayImage::new(50, 40).save(&other).unwrap();
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), other.as_os_str()], "differ in size");
    // The same for test-time adaptation, which trains on the pair before any solve (it panicked
    // in the crop before the check was shared).
    fails_with(&["adapt".as_ref(), "--pair".as_ref(), a.as_os_str(), other.as_os_str(), "--steps".as_ref(), "2".as_ref()], "differ in size");
    let badflo = d.join("bad.flo");
    std::fs::write(&badflo, b"PIEH").unwrap();
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--init".as_ref(), badflo.as_os_str()], "bad.flo");
    // A start with NaN: unknown there, started from zero, and the result is finite.
    let mut nan = epiflow::flow::Flow::zeros(96, 72);
    nan.data[5] = f32::NAN;
    let nanflo = d.join("nan.flo");
    epiflow::io::flo::write(&nanflo, &nan).unwrap();
    let out = bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("--init").arg(&nanflo).arg("-o").arg(d.join("from-nan.flo")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(epiflow::io::read_flow(&d.join("from-nan.flo")).unwrap().0.is_finite());
    // A penalty exponent outside (0, 1].
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--smooth-q".as_ref(), "0".as_ref()], "0 < q <= 1");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--data-eps".as_ref(), "0".as_ref()], "eps > 0");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--epipolar".as_ref(), "auto".as_ref(), "--sampson-cut".as_ref(), "nan".as_ref()], "--sampson-cut");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--rematch-trigger".as_ref(), "1.5".as_ref()], "rematch_trigger");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--rematch-trigger".as_ref(), "nan".as_ref()], "rematch_trigger");
    for scale in ["0", "1.5", "nan"] {
        fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--rematch-iteration-scale".as_ref(), scale.as_ref()], "rematch_iteration_scale");
    }
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--linearize".as_ref(), "--linearizations".as_ref(), "0".as_ref()], "linearizations");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--linearize-min-scale".as_ref(), "nan".as_ref()], "linearize min scale");
    // Occlusion thresholds that would mask every pixel, and a colour scale that is no scale.
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--tau=-1".as_ref()], "occlusion thresholds");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--tau".as_ref(), "nan".as_ref()], "occlusion thresholds");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--max-flow=-5".as_ref()], "--max-flow");
    // A failed run leaves no output behind.
    let never = d.join("never.flo");
    fails_with(&["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), other.as_os_str(), "-o".as_ref(), never.as_os_str()], "differ");
    assert!(!never.exists());
}

#[test]
fn eval_scores_a_synth_folder() {
    let scratch = Scratch::new("cli-eval");
    let d = scratch.join("evalcase");
    std::fs::create_dir_all(&d).unwrap();
    let out = bin().args(["synth", "--out"]).arg(d.join("syn")).args(["--count", "2", "--width", "96", "--height", "72", "--seed", "9"]).output().unwrap();
    assert!(out.status.success());
    let out = bin().args(["eval", "--data"]).arg(d.join("syn")).arg("--json").arg(d.join("e.json")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("e.json")).unwrap()).unwrap();
    let pairs = doc["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 2);
    assert!(pairs.iter().all(|p| p["noc"]["epe"].as_f64().unwrap() < 2.0));
}

#[test]
fn eval_starts_from_other_flows_or_the_ground_truth() {
    let scratch = Scratch::new("cli-eval-init");
    let d = scratch.join("initcase");
    std::fs::create_dir_all(d.join("empty")).unwrap();
    let out = bin().args(["synth", "--out"]).arg(d.join("syn")).args(["--count", "2", "--width", "96", "--height", "72", "--seed", "12"]).output().unwrap();
    assert!(out.status.success());
    let eval = |extra: &[&std::ffi::OsStr], json: &str| -> Vec<serde_json::Value> {
        let out = bin().args(["eval", "--data"]).arg(d.join("syn")).arg("--json").arg(d.join(json)).args(extra).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join(json)).unwrap()).unwrap();
        doc["pairs"].as_array().unwrap().clone()
    };
    let o = |s: &str| std::ffi::OsString::from(s);
    // One run's outputs, read back as the next run's starts, score exactly as they did.
    let first = eval(&[&o("--init"), &o("zero"), &o("--out-dir"), d.join("out").as_os_str()], "a.json");
    let again = eval(&[&o("--init-dir"), d.join("out").as_os_str(), &o("--no-refine")], "b.json");
    for (a, b) in first.iter().zip(&again) {
        assert_eq!(a["all"]["epe"].as_f64().unwrap(), b["init"]["epe"].as_f64().unwrap());
    }
    // The ground truth as the start is the truth.
    for p in eval(&[&o("--init"), &o("gt"), &o("--no-refine")], "c.json") {
        assert_eq!(p["init"]["epe"].as_f64().unwrap(), 0.0);
    }
    // A start of another size is refused, not scored.
    let out = bin().args(["synth", "--out"]).arg(d.join("small")).args(["--count", "1", "--width", "64", "--height", "48", "--seed", "3"]).output().unwrap();
    assert!(out.status.success());
    std::fs::create_dir_all(d.join("wrong")).unwrap();
    std::fs::copy(d.join("small/000000/flow.flo"), d.join("wrong/000000.flo")).unwrap();
    fails_with(&[&o("eval"), &o("--data"), d.join("syn").as_os_str(), &o("--init-dir"), d.join("wrong").as_os_str(), &o("--no-refine")], "the start is 64x48, the frames are 96x72");
    let empty = d.join("empty");
    fails_with(&[&o("eval"), &o("--data"), d.join("syn").as_os_str(), &o("--init-dir"), empty.as_os_str()], "reading its start");
    fails_with(&[&o("eval"), &o("--data"), d.join("syn").as_os_str(), &o("--init-dir"), empty.as_os_str(), &o("--init"), &o("zero")], "drop --init zero");
}

#[test]
fn segment_writes_labels_overlay_and_fundamentals() {
    let scratch = Scratch::new("cli-segment");
    let d = scratch.join("segcase");
    std::fs::create_dir_all(&d).unwrap();
    let out = bin().args(["synth", "--out"]).arg(d.join("syn")).args(["--count", "1", "--width", "128", "--height", "96", "--seed", "3", "--objects", "1"]).output().unwrap();
    assert!(out.status.success());
    let p = d.join("syn/000000");
    let out = bin()
        .arg("segment")
        .arg("--pair")
        .arg(p.join("frame1.png"))
        .arg(p.join("frame2.png"))
        .arg("-o")
        .arg(d.join("labels.png"))
        .arg("--overlay")
        .arg(d.join("overlay.png"))
        .arg("--json")
        .arg(d.join("motions.json"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let labels = image::open(d.join("labels.png")).unwrap().to_luma8();
    assert_eq!(labels.dimensions(), (128, 96));
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("motions.json")).unwrap()).unwrap();
    let motions = doc["motions"].as_array().unwrap();
    assert!(!motions.is_empty());
    assert_eq!(motions[0]["F"].as_array().unwrap().len(), 3);
    let (f1, f2) = (p.join("frame1.png"), p.join("frame2.png"));
    fails_with(&["segment".as_ref(), "--pair".as_ref(), f1.as_os_str(), f2.as_os_str(), "--motions".as_ref(), "0".as_ref()], "--motions");
    fails_with(&["segment".as_ref(), "--pair".as_ref(), f1.as_os_str(), f2.as_os_str(), "--motion-cost=-1".as_ref()], "--motion-cost");
    fails_with(&["segment".as_ref(), "--pair".as_ref(), f1.as_os_str(), f2.as_os_str(), "--boundary".as_ref(), "nan".as_ref()], "--boundary");
    fails_with(&["segment".as_ref(), "--pair".as_ref(), f1.as_os_str(), f2.as_os_str(), "--max-pixels".as_ref(), "10".as_ref()], "--max-pixels");
    // --flow is segmented as it is: the scene's exact flow and backward flow give every motion.
    let labels2 = d.join("labels2.png");
    let out = bin()
        .args(["segment", "--pair"])
        .arg(&f1)
        .arg(&f2)
        .arg("--flow")
        .arg(p.join("flow.flo"))
        .arg("--flow-backward")
        .arg(p.join("extra/flow_backward.flo"))
        .arg("-o")
        .arg(&labels2)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(image::open(&labels2).unwrap().to_luma8().dimensions(), (128, 96));
    // A flow of another size is refused.
    let small = d.join("small.flo");
    epiflow::io::flo::write(&small, &epiflow::flow::Flow::zeros(64, 48)).unwrap();
    fails_with(&["segment".as_ref(), "--pair".as_ref(), f1.as_os_str(), f2.as_os_str(), "--flow".as_ref(), small.as_os_str()], "initial flow is 64x48");
    // So is one with a NaN vector.
    let mut nan = epiflow::flow::Flow::zeros(128, 96);
    nan.data[7] = f32::NAN;
    let nan_path = d.join("nan.flo");
    epiflow::io::flo::write(&nan_path, &nan).unwrap();
    fails_with(&["segment".as_ref(), "--pair".as_ref(), f1.as_os_str(), f2.as_os_str(), "--flow".as_ref(), nan_path.as_os_str()], "non-finite");
}

/// `segment`'s labels and F's (or a caller's own masks and F's) are the motions `refine
/// --motion-labels L --motions-json J` holds each pixel to; what does not fit is refused.
#[test]
fn refine_takes_given_motions_and_refuses_ones_that_do_not_fit() {
    let d = Scratch::new("cli-motions");
    let (a, b) = synth_pair(&d);
    let (labels, json) = (d.join("labels.png"), d.join("motions.json"));
    let out = bin().arg("segment").arg("--pair").arg(&a).arg(&b).arg("-o").arg(&labels).arg("--json").arg(&json).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("--motion-labels").arg(&labels).arg("--motions-json").arg(&json).arg("-o").arg(d.join("m.flo")).arg("--report").arg(d.join("m.json")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(epiflow::io::flo::read(&d.join("m.flo")).unwrap().is_finite());
    // Given motions act from the coarsest level: there is no segmentation of the solver's own.
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("m.json")).unwrap()).unwrap();
    assert!(report["report"]["motions"].is_null(), "{}", report["report"]);

    let refine = |labels: &Path, json: &Path, extra: &[&str], needle: &str| {
        let mut args: Vec<&std::ffi::OsStr> = vec!["refine".as_ref(), "--pair".as_ref(), a.as_os_str(), b.as_os_str(), "--motion-labels".as_ref(), labels.as_os_str(), "--motions-json".as_ref(), json.as_os_str()];
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        fails_with(&args, needle);
    };
    refine(&labels, &json, &["--epipolar", "f"], "go with --epipolar motions");
    // Labels of another size than the frames.
    let small = d.join("small.png");
    image::GrayImage::new(20, 10).save(&small).unwrap();
    refine(&small, &json, &[], "the labels are 20x10");
    // A label that no motion of the JSON has.
    let (w, h) = image::image_dimensions(&a).unwrap();
    let stray = d.join("stray.png");
    image::GrayImage::from_pixel(w, h, image::Luma([7])).save(&stray).unwrap();
    refine(&stray, &json, &[], "label 7 has no motion");
    // A colour image is not a label image.
    let colour = d.join("colour.png");
    image::RgbImage::new(w, h).save(&colour).unwrap();
    refine(&colour, &json, &[], "8-bit grayscale");
    // Motions with a gap, a zero F, or no list at all.
    let bad = d.join("bad.json");
    for (text, needle) in [
        (r#"{"motions": [{"label": 1, "F": [[0,0,0],[0,0,-1],[0,1,0]]}]}"#, "motion 0 is missing"),
        (r#"{"motions": [{"label": 0, "F": [[0,0,0],[0,0,0],[0,0,0]]}]}"#, "zero or not finite"),
        (r#"{"F": [[0,0,0],[0,0,-1],[0,1,0]]}"#, "no \"motions\" list"),
        ("not json", "not valid JSON"),
    ] {
        std::fs::write(&bad, text).unwrap();
        refine(&labels, &bad, &[], needle);
    }
    refine(&d.join("missing.png"), &json, &[], "missing.png");
}
