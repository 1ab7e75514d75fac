//! The ways a user reaches the solver give the same flow: the positional and the `--pair` form,
//! a sequence or a video and the single pairs it holds, the library and the command line. And the
//! help shows what a user needs, with the developer settings behind `--help-all`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::Scratch;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epiflow"))
}

fn ok(out: Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    String::from_utf8_lossy(&out.stdout).into_owned() + &err
}

/// `n` unrelated data_synth frames of 96×72 as `dir/img_<i>.png`, plus files a sequence must
/// skip.
fn frames(d: &Path, n: usize) -> PathBuf {
    ok(bin().args(["synth", "-q", "--out"]).arg(d.join("syn")).args(["--count", &n.to_string(), "--width", "96", "--height", "72", "--seed", "3"]).output().unwrap());
    let dir = d.join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    for i in 0..n {
        std::fs::copy(d.join(format!("syn/{i:06}/frame1.png")), dir.join(format!("img_{i}.png"))).unwrap();
    }
    std::fs::copy(d.join("syn/000000/occ.png"), dir.join("img_0_occ.png")).unwrap();
    std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
    dir
}

#[test]
fn positional_frames_and_the_library_give_the_cli_flow_bit_for_bit() {
    let d = Scratch::new("product-pair");
    let dir = frames(&d, 2);
    let (a, b) = (dir.join("img_0.png"), dir.join("img_1.png"));
    ok(bin().arg("refine").arg(&a).arg(&b).arg("-o").arg(d.join("positional.flo")).output().unwrap());
    ok(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("flag.flo")).output().unwrap());
    let cli = std::fs::read(d.join("positional.flo")).unwrap();
    assert_eq!(cli, std::fs::read(d.join("flag.flo")).unwrap());
    // The library's front door, from `image` buffers.
    let (ia, ib) = (image::open(&a).unwrap(), image::open(&b).unwrap());
    let flow = epiflow::Estimator::new().unwrap().flow(&ia, &ib).unwrap();
    assert_eq!(epiflow::io::flo::encode(&flow), cli, "the library's flow differs from the CLI's");
    // And back from its ndarray form.
    assert_eq!(epiflow::Flow::from_array(flow.to_array().view()).unwrap(), flow);
    // One frame, or three, is refused with the form to use.
    let out = bin().arg("refine").arg(&a).arg("-o").arg(d.join("x.flo")).output().unwrap();
    assert_ne!(out.status.code(), Some(0));
    let out = bin().arg("refine").arg(&a).arg(&b).arg("--pair").arg(&a).arg(&b).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with"));
}

#[test]
fn a_sequence_gives_each_pair_the_flow_of_a_single_refine() {
    let d = Scratch::new("product-seq");
    let dir = frames(&d, 4);
    let out = d.join("out");
    ok(bin().arg("refine").arg("--sequence").arg(&dir).arg("--out-dir").arg(&out).output().unwrap());
    let listing = |dir: &Path| {
        let mut names: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        names
    };
    assert_eq!(listing(&out), ["img_0.flo", "img_1.flo", "img_2.flo"]);
    let same = |a: &Path, b: &Path| std::fs::read(a).unwrap() == std::fs::read(b).unwrap();
    for i in 0..3 {
        let single = d.join(format!("single{i}.flo"));
        ok(bin().arg("refine").arg(dir.join(format!("img_{i}.png"))).arg(dir.join(format!("img_{}.png", i + 1))).arg("-o").arg(&single).output().unwrap());
        assert!(same(&single, &out.join(format!("img_{i}.flo"))), "pair {i}: the sequence's flow is not the single refine's");
    }
    // With pictures and masks: each pair's, named after its first frame, and the flow is the
    // single refine's with the same outputs.
    let pictures = d.join("pictures");
    ok(bin().arg("refine").arg("--sequence").arg(&dir).arg("--out-dir").arg(&pictures).args(["--viz", "--occ"]).output().unwrap());
    assert_eq!(listing(&pictures), ["img_0.flo", "img_0_occ.png", "img_0_viz.png", "img_1.flo", "img_1_occ.png", "img_1_viz.png", "img_2.flo", "img_2_occ.png", "img_2_viz.png"]);
    ok(bin().arg("refine").arg(dir.join("img_1.png")).arg(dir.join("img_2.png")).arg("-o").arg(d.join("s.flo")).arg("--viz").arg(d.join("s.png")).arg("--occ").arg(d.join("s_occ.png")).output().unwrap());
    assert!(same(&d.join("s.flo"), &pictures.join("img_1.flo")) && same(&d.join("s.png"), &pictures.join("img_1_viz.png")) && same(&d.join("s_occ.png"), &pictures.join("img_1_occ.png")));
    // A pattern names the same frames; --resume skips what is done.
    let glob = d.join("glob");
    ok(bin().arg("refine").arg("--sequence").arg(dir.join("img_*.png")).arg("--out-dir").arg(&glob).output().unwrap());
    for i in 0..3 {
        let n = format!("img_{i}.flo");
        assert!(same(&glob.join(&n), &out.join(&n)), "{n}");
    }
    std::fs::remove_file(glob.join("img_1.flo")).unwrap();
    let said = ok(bin().arg("refine").arg("--sequence").arg(dir.join("img_*.png")).arg("--out-dir").arg(&glob).arg("--resume").output().unwrap());
    assert!(said.contains("1 solved, 2 already done"), "{said}");
    assert!(same(&glob.join("img_1.flo"), &out.join("img_1.flo")));
}

#[test]
fn a_video_through_ffmpeg_gives_the_flows_of_its_frames() {
    let d = Scratch::new("product-video");
    let dir = frames(&d, 3);
    let video = d.join("v.mkv");
    let made = Command::new("ffmpeg").args(["-v", "error", "-framerate", "5", "-i"]).arg(dir.join("img_%d.png")).args(["-c:v", "ffv1", "-pix_fmt", "gray"]).arg(&video).output();
    let out = d.join("vout");
    match made {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            // Without FFmpeg the command says so and what to install.
            std::fs::write(&video, b"not decoded").unwrap();
            let r = bin().arg("refine").arg("--video").arg(&video).arg("--out-dir").arg(&out).output().unwrap();
            assert_eq!(r.status.code(), Some(1));
            assert!(String::from_utf8_lossy(&r.stderr).contains("was not found on PATH: video input needs FFmpeg"));
            assert!(std::env::var_os("CI").is_none(), "CI installs ffmpeg: the video path must be tested there");
        }
        made => {
            assert!(made.unwrap().status.success());
            ok(bin().arg("refine").arg("--video").arg(&video).arg("--out-dir").arg(&out).output().unwrap());
            ok(bin().arg("refine").arg("--sequence").arg(&dir).arg("--out-dir").arg(d.join("files")).output().unwrap());
            // Lossless gray video: the same frames, so the same flows.
            for i in 0..2 {
                assert!(std::fs::read(out.join(format!("frame_{i:06}.flo"))).unwrap() == std::fs::read(d.join(format!("files/img_{i}.flo"))).unwrap(), "pair {i}: the video's flow is not the frames'");
            }
            assert!(!out.join("frame_000002.flo").exists());
        }
    }
}

#[test]
fn distill_data_pairs_frames_not_their_colour_versions() {
    let d = Scratch::new("product-pairing");
    let dir = frames(&d, 2);
    let mb = d.join("pairs/scene");
    std::fs::create_dir_all(&mb).unwrap();
    for (from, to) in [("img_0.png", "frame10.png"), ("img_1.png", "frame11.png"), ("img_0.png", "frame10_color.png"), ("img_1.png", "frame11_color.png")] {
        std::fs::copy(dir.join(from), mb.join(to)).unwrap();
    }
    ok(bin().arg("distill-data").arg("--pairs").arg(d.join("pairs")).arg("--out").arg(d.join("labels")).args(["--init", "zero", "-q"]).output().unwrap());
    let manifest = std::fs::read_to_string(d.join("labels/manifest-0000-of-0001.jsonl")).unwrap();
    let ids: Vec<String> = manifest.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["id"].as_str().unwrap().to_string()).collect();
    assert_eq!(ids, ["scene/frame10__frame11"]);
}

#[test]
fn help_groups_the_options_and_hides_the_developer_settings() {
    let help = ok(bin().args(["refine", "--help"]).output().unwrap());
    for heading in ["Input/output:", "Start:", "Energy:", "Pyramid and solver:", "Sequences and video:"] {
        assert!(help.contains(heading), "no {heading} in --help");
    }
    assert!(help.contains("[default: 0.85]") && help.contains("[default: flow.flo]"));
    assert!(!help.contains("--penultimate-iterations") && !help.contains("--optimizer"));
    let all = ok(bin().args(["refine", "--help-all"]).output().unwrap());
    assert!(all.contains("--penultimate-iterations") && all.contains("--optimizer") && all.contains("Advanced:"));
    assert_eq!(all, ok(bin().args(["help", "refine", "--all"]).output().unwrap()));
    // eval needs its data root, from the flag or the environment.
    let out = bin().arg("eval").env_remove("EPIFLOW_DATA").output().unwrap();
    assert_ne!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--data <DIR>"));
    // --threads and -q are accepted by every command.
    let d = Scratch::new("product-help");
    let dir = frames(&d, 2);
    let said = ok(bin().args(["--threads", "1", "-q", "refine"]).arg(dir.join("img_0.png")).arg(dir.join("img_1.png")).arg("-o").arg(d.join("o.flo")).output().unwrap());
    assert!(said.trim().is_empty(), "-q printed: {said}");
}

#[test]
fn pictures_carry_their_key_and_eval_draws_the_error() {
    let d = Scratch::new("product-viz");
    let dir = frames(&d, 2);
    let (a, b) = (dir.join("img_0.png"), dir.join("img_1.png"));
    ok(bin().arg("refine").arg(&a).arg(&b).arg("-o").arg(d.join("o.flo")).arg("--viz").arg(d.join("plain.png")).output().unwrap());
    ok(bin().arg("refine").arg(&a).arg(&b).arg("-o").arg(d.join("o.flo")).arg("--viz").arg(d.join("keyed.png")).arg("--viz-key").output().unwrap());
    let (plain, keyed) = (image::open(d.join("plain.png")).unwrap().to_rgb8(), image::open(d.join("keyed.png")).unwrap().to_rgb8());
    assert_eq!(plain.width(), keyed.width());
    assert!(keyed.height() > plain.height(), "no key strip");
    assert!((0..plain.width()).all(|x| (0..plain.height()).all(|y| plain.get_pixel(x, y) == keyed.get_pixel(x, y))), "the key changed the picture");
    // eval --out-dir --viz: the flow's picture and its error beside each flow.
    ok(bin().arg("eval").arg("--data").arg(d.join("syn")).arg("--out-dir").arg(d.join("scored")).arg("--viz").args(["--init", "zero", "-q"]).output().unwrap());
    for f in ["000000.flo", "000000_viz.png", "000000_err.png", "000001_err.png"] {
        assert!(d.join("scored").join(f).is_file(), "no {f}");
    }
    let err = image::open(d.join("scored/000000_err.png")).unwrap().to_rgb8();
    assert_eq!(err.dimensions(), (96, 72));
}

#[test]
fn a_warm_started_sequence_starts_each_pair_from_the_lower_energy() {
    let d = Scratch::new("product-warm");
    // A sequence of one scene: the first frame, then the same frame shifted by 2 px twice, so
    // that the previous pair's flow is the next pair's too.
    ok(bin().args(["synth", "-q", "--out"]).arg(d.join("syn")).args(["--count", "1", "--width", "160", "--height", "120", "--seed", "5", "--objects", "0"]).output().unwrap());
    let base = image::open(d.join("syn/000000/frame1.png")).unwrap().to_luma8();
    let dir = d.join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    for k in 0..3u32 {
        let shifted = image::GrayImage::from_fn(160, 120, |x, y| *base.get_pixel((x + 200 - 2 * k) % 160, y));
        shifted.save(dir.join(format!("f_{k}.png"))).unwrap();
    }
    // From zero, the previous pair's 2 px has the lower energy on the second pair.
    let said = ok(bin().arg("refine").arg("--sequence").arg(&dir).arg("--out-dir").arg(d.join("warm")).args(["--warm-start", "--init", "zero"]).output().unwrap());
    assert!(said.contains("(1 from the previous pair's flow)"), "{said}");
    ok(bin().arg("refine").arg("--sequence").arg(&dir).arg("--out-dir").arg(d.join("cold")).args(["--init", "zero"]).output().unwrap());
    // The first pair has no previous flow: the same bytes either way.
    assert!(std::fs::read(d.join("warm/f_0.flo")).unwrap() == std::fs::read(d.join("cold/f_0.flo")).unwrap());
    // Off a sequence it is refused.
    let out = bin().arg("refine").arg(dir.join("f_0.png")).arg(dir.join("f_1.png")).arg("--warm-start").output().unwrap();
    assert_eq!(out.status.code(), Some(1));
}
