//! What the command promises a user whatever they give it: no input is ever modified, the
//! outputs of a command appear together or not at all, memory is checked before it is taken,
//! bad settings are refused instead of running without end, and no flag is ignored without a
//! word. Each case is a way the command once failed.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::Scratch;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epiflow"))
}

/// The command with its address space capped at `bytes`: an allocation beyond that fails, and the
/// process aborts instead of exiting with a message.
fn capped(bytes: u64) -> Command {
    let mut c = bin();
    // SAFETY: setrlimit is async-signal-safe and touches only the child.
    unsafe {
        c.pre_exec(move || {
            let lim = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c
}

/// The two frames of one synthetic 96×72 pair under `d`.
fn one_pair(d: &Path) -> (PathBuf, PathBuf) {
    let syn = synth(d, "syn", 1);
    (syn.join("000000/frame1.png"), syn.join("000000/frame2.png"))
}

fn synth(d: &Path, name: &str, count: u64) -> PathBuf {
    let out = bin().args(["synth", "--out"]).arg(d.join(name)).args(["--width", "96", "--height", "72", "--seed", "4", "--objects", "1", "--count", &count.to_string()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    d.join(name)
}

/// Exit code 1, a message holding `needle`, no panic.
fn refused(out: Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {err}");
    assert!(err.contains(needle), "expected '{needle}' in: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

fn ok(out: Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    err
}

use common::files_under as snapshot;

fn gray_png(path: &Path, w: u32, h: u32, value: u8) {
    image::GrayImage::from_pixel(w, h, image::Luma([value])).save(path).unwrap();
}

#[test]
fn an_output_that_is_an_input_or_another_output_is_refused_and_nothing_changes() {
    let d = Scratch::new("rel-inputs");
    let syn = synth(&d, "syn", 1);
    let (a, b) = (syn.join("000000/frame1.png"), syn.join("000000/frame2.png"));
    let before = snapshot(&d);
    let refine = |extra: &[&std::ffi::OsStr]| bin().arg("refine").arg("--pair").arg(&a).arg(&b).args(extra).output().unwrap();
    let o = d.join("o.flo");
    refused(refine(&["-o".as_ref(), a.as_os_str()]), "is an input");
    refused(refine(&["-o".as_ref(), o.as_os_str(), "--viz".as_ref(), b.as_os_str()]), "is an input");
    refused(refine(&["-o".as_ref(), o.as_os_str(), "--occ".as_ref(), a.as_os_str()]), "is an input");
    // Another spelling of the input, and a link to it.
    let spelled = syn.join("000000/../000000/frame1.png");
    refused(refine(&["-o".as_ref(), o.as_os_str(), "--viz".as_ref(), spelled.as_os_str()]), "is an input");
    let link = d.join("link.png");
    std::os::unix::fs::symlink(&a, &link).unwrap();
    refused(refine(&["-o".as_ref(), link.as_os_str()]), "is an input");
    std::fs::remove_file(&link).unwrap();
    refused(refine(&["-o".as_ref(), o.as_os_str(), "--backward".as_ref(), o.as_os_str()]), "the same file as -o");
    // segment's labels over a frame, and the network's weights as adapt's output.
    refused(bin().arg("segment").arg("--pair").arg(&a).arg(&b).arg("-o").arg(&b).output().unwrap(), "is an input");
    let model = d.join("m.safetensors");
    std::fs::write(&model, b"weights").unwrap();
    let before_model = snapshot(&d);
    refused(bin().arg("adapt").arg("--pair").arg(&a).arg(&b).arg("--model").arg(&model).arg("--save-model").arg(&model).output().unwrap(), "is an input");
    assert_eq!(snapshot(&d), before_model, "a refused run changed a file");
    std::fs::remove_file(&model).unwrap();
    assert_eq!(snapshot(&d), before, "a refused run changed a file");
}

#[test]
fn outputs_are_checked_before_the_work_and_written_all_together_or_not_at_all() {
    let d = Scratch::new("rel-outputs");
    let (a, b) = one_pair(&d);
    let x = d.join("x.flo");
    std::fs::write(&x, b"the old flow").unwrap();
    let missing = d.join("missing_dir");
    let before = snapshot(&d);
    let refine = |extra: &[&std::ffi::OsStr]| bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(&x).args(extra).output().unwrap();
    for (flag, name) in [("--viz", "v.png"), ("--report", "r.json"), ("--occ", "o.png"), ("--backward", "b.flo")] {
        refused(refine(&[flag.as_ref(), missing.join(name).as_os_str()]), "does not exist");
    }
    refused(refine(&["--backward".as_ref(), d.join("x.txt").as_os_str()]), "unknown extension '.txt'");
    refused(refine(&["--viz".as_ref(), d.join("v.jpg").as_os_str()]), "use .png");
    refused(refine(&["--report".as_ref(), d.join("r").as_os_str()]), "no extension");
    let seg = |extra: &[&std::ffi::OsStr]| bin().arg("segment").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("labels.png")).args(extra).output().unwrap();
    refused(seg(&["--json".as_ref(), missing.join("s.json").as_os_str()]), "does not exist");
    let adapt = |extra: &[&std::ffi::OsStr]| bin().arg("adapt").arg("--pair").arg(&a).arg(&b).arg("-o").arg(&x).args(["--steps", "1"]).args(extra).output().unwrap();
    refused(adapt(&["--save-model".as_ref(), missing.join("m.safetensors").as_os_str()]), "does not exist");
    refused(adapt(&["--save-model".as_ref(), d.join("m.bin").as_os_str()]), "use .safetensors");
    assert_eq!(snapshot(&d), before, "a refused run changed or left a file");
    // Checked before any work: with a frame that does not exist, the output's error comes first.
    let out = bin().arg("refine").arg("--pair").arg(d.join("none1.png")).arg(d.join("none2.png")).arg("-o").arg(d.join("out.txt")).output().unwrap();
    refused(out, "unknown extension '.txt'");
    // A run that fails after the solve (a bad start here fails before it; the labels file that
    // does not fit is found after the frames are read) replaces nothing either.
    let labels = d.join("labels.png");
    gray_png(&labels, 10, 10, 0);
    std::fs::write(d.join("m.json"), r#"{"motions": [{"label": 0, "F": [[0,0,0],[0,0,-1],[0,1,0]]}]}"#).unwrap();
    let before = snapshot(&d);
    refused(refine(&["--report".as_ref(), d.join("r.json").as_os_str(), "--motion-labels".as_ref(), labels.as_os_str(), "--motions-json".as_ref(), d.join("m.json").as_os_str()]), "the labels are 10x10");
    assert_eq!(snapshot(&d), before);
    // All of them, when it succeeds.
    ok(refine(&["--viz".as_ref(), d.join("v.png").as_os_str(), "--report".as_ref(), d.join("r.json").as_os_str()]));
    assert_ne!(std::fs::read(&x).unwrap(), b"the old flow");
    assert!(d.join("v.png").is_file() && d.join("r.json").is_file());
    let hidden: Vec<_> = snapshot(&d).into_iter().filter(|(p, _)| p.file_name().unwrap().to_string_lossy().starts_with('.')).collect();
    assert!(hidden.is_empty(), "temporaries left: {:?}", hidden.iter().map(|h| &h.0).collect::<Vec<_>>());
}

#[test]
fn memory_is_checked_from_the_header_before_anything_is_decoded() {
    let d = Scratch::new("rel-memory");
    // An all-black 8192×8192 pair: a few hundred KB on disk, about 17 GiB to solve.
    let big = d.join("big.png");
    gray_png(&big, 8192, 8192, 0);
    let cap = 300 << 20;
    let out = capped(cap).arg("refine").arg("--pair").arg(&big).arg(&big).arg("-o").arg(d.join("o.flo")).args(["--max-memory", "4G"]).output().unwrap();
    refused(out, "need about 16.9 GiB of memory to solve, more than the 4.0 GiB that --max-memory allows");
    // Larger than any frame the reader takes: refused from the header, under the same cap.
    let huge = d.join("huge.png");
    std::fs::write(&huge, png_header_only(16384, 16384)).unwrap();
    refused(capped(cap).arg("refine").arg("--pair").arg(&huge).arg(&huge).arg("-o").arg(d.join("o.flo")).output().unwrap(), "too large");
    // A JPEG whose header claims 12000×12000.
    let jpeg = d.join("claims.jpg");
    std::fs::write(&jpeg, jpeg_claiming(12000, 12000)).unwrap();
    refused(capped(cap).arg("refine").arg("--pair").arg(&jpeg).arg(&jpeg).arg("-o").arg(d.join("o.flo")).output().unwrap(), "too large");
    // Frames of different sizes are refused from their headers too.
    let small = d.join("small.png");
    gray_png(&small, 64, 48, 10);
    refused(capped(cap).arg("refine").arg("--pair").arg(&small).arg(&big).arg("-o").arg(d.join("o.flo")).output().unwrap(), "differ in size");
    assert!(!d.join("o.flo").exists());
}

/// A PNG of 8-bit RGB `w`×`h` whose chunks are well formed (correct CRCs) but whose image data
/// is a few bytes: the header alone declares the size.
pub fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    for (kind, data) in [(&b"IHDR"[..], &ihdr[..]), (b"IDAT", &[0x78, 0x9c, 0x03, 0x00][..]), (b"IEND", &[][..])] {
        let mut chunk = kind.to_vec();
        chunk.extend_from_slice(data);
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        out.extend_from_slice(&chunk);
        out.extend_from_slice(&crc32(&chunk).to_be_bytes());
    }
    out
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// A valid 16×16 JPEG with its frame header's size rewritten to `w`×`h`.
fn jpeg_claiming(w: u16, h: u16) -> Vec<u8> {
    let mut bytes = Vec::new();
    image::DynamicImage::ImageLuma8(image::GrayImage::from_pixel(16, 16, image::Luma([90]))).write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Jpeg).unwrap();
    let sof = bytes.windows(2).position(|x| x == [0xFF, 0xC0]).expect("a baseline frame header");
    bytes[sof + 5..sof + 7].copy_from_slice(&h.to_be_bytes());
    bytes[sof + 7..sof + 9].copy_from_slice(&w.to_be_bytes());
    bytes
}

#[test]
fn synth_writes_whole_pairs_resumes_them_and_eval_refuses_a_broken_one() {
    let d = Scratch::new("rel-synth");
    let out = d.join("syn");
    // Killed midway: every pair folder that is visible is whole.
    let mut child = bin().args(["synth", "--out"]).arg(&out).args(["--count", "200", "--width", "160", "--height", "120"]).stderr(std::process::Stdio::null()).spawn().unwrap();
    let t0 = std::time::Instant::now();
    while std::fs::read_dir(&out).map_or(0, |r| r.count()) < 3 && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let files = ["frame1.png", "frame2.png", "flow.flo", "occ.png", "scene.json", "pair.json", "extra/flow_backward.flo", "extra/occ_backward.png", "extra/labels.png"];
    let visible: Vec<PathBuf> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()).filter(|p| !p.file_name().unwrap().to_string_lossy().starts_with('.')).collect();
    assert!(visible.len() < 200, "{} pairs: the run ended before it was killed", visible.len());
    for p in &visible {
        for f in files {
            assert!(p.join(f).is_file(), "{} lacks {f}", p.display());
        }
    }
    // A pair folder as an older synth left it when stopped: frames and flow, no mask or JSON.
    let whole = d.join("whole");
    ok(bin().args(["synth", "--start", "199", "--count", "1", "--width", "160", "--height", "120", "--out"]).arg(&whole).output().unwrap());
    let whole = whole.join("000199");
    let broken = out.join("000199");
    let _ = std::fs::remove_dir_all(&broken);
    std::fs::create_dir_all(broken.join("extra")).unwrap();
    for f in ["frame1.png", "frame2.png", "flow.flo"] {
        std::fs::copy(whole.join(f), broken.join(f)).unwrap();
    }
    refused(bin().arg("eval").arg("--data").arg(&out).arg("--list").output().unwrap(), "000199: an incomplete data_synth pair (no occ.png, scene.json, pair.json)");
    // --resume keeps the whole pairs as they are, writes the rest, and removes the killed
    // run's temporaries.
    // A killed run's temporaries are found and removed by the next one.
    std::fs::create_dir_all(out.join(".000150.epiflow-tmp1073741824")).unwrap();
    let kept: Vec<_> = visible.iter().map(|p| snapshot(p)).collect();
    let err = ok(bin().args(["synth", "--resume", "--out"]).arg(&out).args(["--count", "200", "--width", "160", "--height", "120"]).output().unwrap());
    assert!(visible.is_empty() || err.contains("complete ones kept"), "{err}");
    assert_eq!(visible.iter().map(|p| snapshot(p)).collect::<Vec<_>>(), kept, "--resume rewrote a whole pair");
    let names: Vec<String> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names.len(), 200, "temporaries or missing pairs: {:?}", names.iter().filter(|n| n.starts_with('.')).collect::<Vec<_>>());
    // The broken pair is written again, byte for byte as an uninterrupted run writes it.
    for f in files {
        assert_eq!(std::fs::read(broken.join(f)).unwrap(), std::fs::read(whole.join(f)).unwrap(), "{f}");
    }
    ok(bin().arg("eval").arg("--data").arg(&out).arg("--list").output().unwrap());
    // A start past the last index is refused, not a silent empty run.
    refused(bin().args(["synth", "--start", "18446744073709551614", "--count", "2", "--out"]).arg(d.join("none")).output().unwrap(), "past the last pair index");
}

#[test]
fn start_flows_are_checked_for_what_they_are() {
    let d = Scratch::new("rel-start");
    let (a, b) = one_pair(&d);
    let write = |name: &str, f: &epiflow::flow::Flow| {
        let p = d.join(name);
        epiflow::io::write_flow(&p, f).unwrap();
        p
    };
    let run = |init: &Path| bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("o.flo")).arg("--init").arg(init).output().unwrap();
    refused(run(&write("far.flo", &epiflow::flow::Flow::constant(96, 72, 1000.0, 0.0))), "100 % of its pixels outside the second frame");
    refused(run(&write("huge.flo", &epiflow::flow::Flow::constant(96, 72, 1e6, 1e6))), "outside the second frame");
    // Middlebury's unknown marker on some pixels: no start there, the rest is used.
    let mut f = epiflow::flow::Flow::constant(96, 72, 0.5, 0.0);
    f.planes_mut().0[..500].fill(1.5e9);
    ok(run(&write("unknown.flo", &f)));
    let (flow, valid) = epiflow::io::read_flow(&d.join("o.flo")).unwrap();
    assert!(valid.iter().all(|&v| v) && flow.is_finite());
}

#[test]
fn featureless_frames_give_zero_flow_and_zero_confidence() {
    let d = Scratch::new("rel-flat");
    let black = d.join("black.png");
    gray_png(&black, 64, 48, 0);
    ok(bin().arg("refine").arg("--pair").arg(&black).arg(&black).arg("-o").arg(d.join("o.flo")).output().unwrap());
    let (flow, _) = epiflow::io::read_flow(&d.join("o.flo")).unwrap();
    assert!(flow.u().iter().chain(flow.v()).all(|&x| x == 0.0), "the network's bias came through");
    // The teacher's confidence there is zero.
    let pairs = d.join("pairs/p");
    std::fs::create_dir_all(&pairs).unwrap();
    for n in ["frame_0001.png", "frame_0002.png"] {
        std::fs::copy(&black, pairs.join(n)).unwrap();
    }
    ok(bin().arg("distill-data").arg("--pairs").arg(d.join("pairs")).arg("--out").arg(d.join("labels")).output().unwrap());
    let conf = walk_find(&d.join("labels"), "confidence.png").expect("a confidence map");
    let img = image::open(&conf).unwrap().to_luma8();
    assert!(img.pixels().all(|p| p[0] == 0), "confidence on featureless frames");
}

fn walk_find(dir: &Path, name: &str) -> Option<PathBuf> {
    snapshot(dir).into_iter().map(|(p, _)| dir.join(p)).find(|p| p.file_name().is_some_and(|n| n == name))
}

#[test]
fn settings_that_would_run_without_end_are_refused() {
    let d = Scratch::new("rel-bounds");
    let (a, b) = one_pair(&d);
    let refine = |flag: &str, value: &str| bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("o.flo")).arg(format!("{flag}={value}")).output().unwrap();
    refused(refine("--median", "1000"), "median radius 1000 is more than the 10");
    refused(refine("--stages", "100000"), "stages 100000 is more than the 10");
    refused(refine("--finest-stages", "100000"), "finest stages 100000 is more than the 10");
    refused(refine("--finest-stages", "0"), "finest stages");
    refused(refine("--precondition-iterations", "100000"), "precondition iterations 100000 is more than the 200");
    refused(refine("--iterations", "1000000"), "is more than the 1000");
    for bad in ["NaN", "-3", "7"] {
        refused(refine("--init-fallback-scale", bad), "init fallback scale");
    }
    refused(bin().args(["distill", "--synth", "--batch", "100000", "-o"]).arg(d.join("m.safetensors")).output().unwrap(), "--batch must be within 1..=64");
    refused(bin().arg("adapt").arg("--pair").arg(&a).arg(&b).args(["--lr", "NaN", "-o"]).arg(d.join("o.flo")).output().unwrap(), "--lr must be a finite number > 0");
}

#[test]
fn flags_that_would_be_ignored_are_refused() {
    let d = Scratch::new("rel-ignored");
    let syn = synth(&d, "syn", 1);
    let (a, b) = (syn.join("000000/frame1.png"), syn.join("000000/frame2.png"));
    let o = d.join("o.flo");
    refused(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(&o).args(["--init", "zero", "--model", "missing.safetensors"]).output().unwrap(), "--model missing.safetensors is used only with --init net");
    ok(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(&o).args(["--init", "zero"]).output().unwrap());
    refused(bin().arg("segment").arg("--pair").arg(&a).arg(&b).arg("--flow").arg(&o).args(["--init", "missing", "-o"]).arg(d.join("l.png")).output().unwrap(), "--flow segments a given flow");
    let listed = bin().arg("eval").arg("--data").arg(&syn).arg("--list").arg("--json").arg(d.join("x.json")).output().unwrap();
    assert_ne!(listed.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&listed.stderr).contains("cannot be used with"));
    refused(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(d.join("o")).output().unwrap(), "has no extension");
    let flo_init = d.join("noext");
    std::fs::copy(&o, &flo_init).unwrap();
    refused(bin().arg("refine").arg("--pair").arg(&a).arg(&b).arg("-o").arg(&o).arg("--init").arg(&flo_init).output().unwrap(), "has no extension");
    // A distill checkpoint is not resumed by train, and a checkpoint past --steps is refused.
    let model = d.join("m.safetensors");
    let train = |cmd: &str, steps: &str, resume: bool| {
        let mut c = bin();
        c.args([cmd, "--synth", "--synth-size", "64x64", "--crop", "64x64", "--batch", "1", "--steps", steps, "--checkpoint-every", "1", "--log-every", "0", "-o"]).arg(&model);
        if resume {
            c.arg("--resume");
        }
        c.output().unwrap()
    };
    ok(train("distill", "2", false));
    assert!(d.join("m.safetensors.ckpt").is_file());
    refused(train("train", "4", true), "the checkpoint was trained with");
    refused(train("distill", "1", true), "the checkpoint is at step 2, past --steps 1");
    ok(train("distill", "3", true));
}
