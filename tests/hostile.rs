//! Every reader against seeded mutations of valid files: bits flipped, bytes overwritten with
//! boundary values, cut short, grown, spliced, header fields set to extremes. Each case must give
//! `Ok` or an `Err` with a message: never a panic, and never an allocation beyond the reader's
//! stated bound (measured by this binary's allocator, per thread). The case counts are printed.
//!
//! A failure names the reader and the case's seed; `HOSTILE_SEED=S` replays one seed.

use data_synth::rng::Rng;
use epiflow::energy::epipolar::{calib, motions::Motions};
use epiflow::flow::Flow;
use epiflow::io::{flo, image as img, kitti, npy};
use epiflow::net::default_model::default_model;
use epiflow::net::weights;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::Write;
use std::path::Path;

/// The system allocator, counting this thread's live bytes and their peak.
struct Counting;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn add(n: isize) {
    let _ = LIVE.try_with(|l| {
        let v = l.get() + n;
        l.set(v);
        let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        add(layout.size() as isize);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        add(-(layout.size() as isize));
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        add(layout.size() as isize);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new: usize) -> *mut u8 {
        add(new as isize - layout.size() as isize);
        unsafe { System.realloc(ptr, layout, new) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Runs `read` and returns the bytes it allocated at its peak above what was live before.
fn peak_of<T>(read: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.with(|l| l.get());
    PEAK.with(|p| p.set(base));
    let out = read();
    (out, (PEAK.with(|p| p.get()) - base).max(0) as usize)
}

/// One mutation of `valid`, chosen and placed by `rng`. `header` is how many leading bytes
/// hold the format's structure: most mutations land there.
fn mutate(valid: &[u8], header: usize, rng: &mut Rng) -> Vec<u8> {
    let mut b = valid.to_vec();
    let at = |rng: &mut Rng, len: usize| if len == 0 { 0 } else if rng.below(4) > 0 { rng.below(header.min(len).max(1) as u64) as usize } else { rng.below(len as u64) as usize };
    let rounds = 1 + rng.below(4);
    for _ in 0..rounds {
        let len = b.len();
        match rng.below(8) {
            0 if len > 0 => {
                let i = at(rng, len);
                b[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = at(rng, len);
                b[i] = [0x00, 0xFF, 0x7F, 0x80, 0x01][rng.below(5) as usize];
            }
            2 => b.truncate(at(rng, len + 1)),
            3 => {
                let i = at(rng, len + 1);
                let extra: Vec<u8> = (0..1 + rng.below(64)).map(|_| rng.below(256) as u8).collect();
                b.splice(i..i, extra);
            }
            4 if len >= 4 => {
                // A 32-bit field set to an extreme, both byte orders.
                let i = at(rng, len - 3);
                let v: u32 = [0, 1, u32::MAX, i32::MAX as u32, 0x8000_0000, 65535, 65536, 1 << 20][rng.below(8) as usize];
                let bytes = if rng.below(2) == 0 { v.to_le_bytes() } else { v.to_be_bytes() };
                b[i..i + 4].copy_from_slice(&bytes);
            }
            5 if len > 8 => {
                // A slice repeated.
                let (i, n) = (at(rng, len), 1 + rng.below(32) as usize);
                let piece: Vec<u8> = b[i..(i + n).min(len)].to_vec();
                let j = at(rng, len);
                b.splice(j..j, piece);
            }
            6 if len > 0 => {
                let i = at(rng, len);
                let n = (1 + rng.below(16) as usize).min(len - i);
                b.drain(i..i + n);
            }
            _ if len > 0 => {
                let i = rng.below(len as u64) as usize;
                b[i] = rng.below(256) as u8;
            }
            _ => b.push(0),
        }
    }
    b
}

/// `cases` mutations of `valid` through `read`, each checked: no panic, and a peak allocation
/// within `bound(bytes)`. Returns the number of cases and how many were refused.
fn hammer(name: &str, valid: &[u8], header: usize, cases: u64, bound: impl Fn(&[u8]) -> usize, read: impl Fn(&[u8]) -> Result<(), String>) -> (u64, u64) {
    let only: Option<u64> = std::env::var("HOSTILE_SEED").ok().and_then(|s| s.parse().ok());
    // The valid file itself is read, and its reading is counted (the bound is not vacuous).
    let (result, peak) = peak_of(|| read(valid));
    assert_eq!(result, Ok(()), "{name}: the valid file is refused");
    assert!(peak > 0, "{name}: no allocation counted");
    let mut refused = 0;
    for seed in 0..cases {
        if only.is_some_and(|s| s != seed) {
            continue;
        }
        let bytes = mutate(valid, header, &mut Rng::for_item(0x5eed, seed));
        let (result, peak) = peak_of(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| read(&bytes))));
        match result {
            Err(_) => panic!("{name}: case {seed} ({} bytes) panicked; replay with HOSTILE_SEED={seed}", bytes.len()),
            Ok(Err(m)) => {
                assert!(!m.trim().is_empty(), "{name}: case {seed} refused with an empty message");
                assert!(!m.contains("panicked"), "{name}: case {seed}: {m}");
                refused += 1;
            }
            Ok(Ok(())) => {}
        }
        let limit = bound(&bytes);
        assert!(peak <= limit, "{name}: case {seed} allocated {peak} bytes, over its bound of {limit}; replay with HOSTILE_SEED={seed}");
    }
    (cases, refused)
}

fn report(name: &str, (cases, refused): (u64, u64)) {
    // Straight to the stream, past the test harness's capture, so that CI's log shows it.
    let _ = writeln!(std::io::stderr(), "hostile: {name}: {cases} cases, {refused} refused with a message, 0 panics");
}

/// An image reader's bound: 16 bytes a declared pixel (RGBA at 16 bits, and a converted copy)
/// plus 4 MB, and 4 MB plus 16 bytes an input byte where the header does not parse.
fn image_bound(bytes: &[u8]) -> usize {
    let fixed = 4 << 20;
    match img::dimensions_of(Path::new("case"), bytes) {
        Ok((w, h)) => fixed + 16 * w * h + 16 * bytes.len(),
        Err(_) => fixed + 16 * bytes.len(),
    }
}

/// A flow file's bound: its length twice (the field is the size of the data it was read from)
/// plus 1 MB.
fn flow_bound(bytes: &[u8]) -> usize {
    (1 << 20) + 2 * bytes.len()
}

fn textured(w: u32, h: u32) -> image::GrayImage {
    image::GrayImage::from_fn(w, h, |x, y| image::Luma([((x * 37 + y * 91) % 251) as u8]))
}

fn encoded(img: image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), format).unwrap();
    out
}

fn a_flow(w: usize, h: usize) -> Flow {
    let data = (0..2 * w * h).map(|i| ((i * 7919) % 2001) as f32 / 100.0 - 10.0).collect();
    Flow::new(w, h, data).unwrap()
}

#[test]
fn image_readers_refuse_mutated_files_without_panic_or_unbounded_allocation() {
    let gray = image::DynamicImage::ImageLuma8(textured(64, 48));
    let rgb = image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(40, 30, |x, y| image::Rgb([x as u8 * 6, y as u8 * 8, 77])));
    let read = |b: &[u8]| img::decode_bytes(Path::new("case"), b).map(|_| ()).map_err(|e| e.to_string());
    let cases = [
        ("PNG gray", encoded(gray.clone(), image::ImageFormat::Png), 64),
        ("PNG 16-bit RGB", encoded(image::DynamicImage::ImageRgb16(rgb.to_rgb16()), image::ImageFormat::Png), 64),
        ("JPEG", encoded(gray.clone(), image::ImageFormat::Jpeg), 400),
        ("PPM", encoded(rgb.clone(), image::ImageFormat::Pnm), 20),
    ];
    for (name, valid, header) in cases {
        report(name, hammer(name, &valid, header, 2500, image_bound, read));
    }
}

#[test]
fn flow_readers_refuse_mutated_files_without_panic_or_unbounded_allocation() {
    let f = a_flow(24, 16);
    let flo_read = |b: &[u8]| flo::decode(b).map(|_| ());
    report(".flo", hammer(".flo", &flo::encode(&f), 12, 4000, flow_bound, flo_read));
    let npy_read = |b: &[u8]| npy::decode(b).map(|_| ());
    report(".npy", hammer(".npy", &npy::encode(&f), 80, 4000, flow_bound, npy_read));
    let kitti_read = |b: &[u8]| kitti::decode(Path::new("case"), b).map(|_| ()).map_err(|e| e.to_string());
    report("KITTI PNG", hammer("KITTI PNG", &kitti::encode(&f, None).unwrap(), 64, 2500, image_bound, kitti_read));
}

#[test]
fn model_and_checkpoint_readers_refuse_mutated_files_without_panic_or_unbounded_allocation() {
    let model = default_model().unwrap();
    let valid = weights::encode(&model, &[]).unwrap();
    let header = 8 + u64::from_le_bytes(valid[..8].try_into().unwrap()) as usize;
    // A model reader holds at most the parameters and the optimiser's two moments, each the size
    // of the file's data, plus its parsed header.
    let bound = |b: &[u8]| (4 << 20) + 4 * b.len();
    let read = |b: &[u8]| weights::decode(b, &[]).map(|_| ());
    report("model", hammer("model", &valid, header, 1200, bound, read));
    let n = model.net.len;
    let (m, v) = (vec![0.01f32; n], vec![0.02f32; n]);
    let ckpt = weights::encode(&model, &[("adam.m", &m), ("adam.v", &v)]).unwrap();
    let header = 8 + u64::from_le_bytes(ckpt[..8].try_into().unwrap()) as usize;
    let read = |b: &[u8]| weights::decode(b, &["adam.m", "adam.v"]).map(|_| ());
    report("checkpoint", hammer("checkpoint", &ckpt, header, 600, bound, read));
}

#[test]
fn motions_and_calibration_readers_refuse_mutated_files_without_panic_or_unbounded_allocation() {
    let labels = encoded(image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(32, 24, |x, _| image::Luma([(x / 16) as u8]))), image::ImageFormat::Png);
    let json = br#"{"motions": [{"label": 0, "pixels": 384, "F": [[0, 0, 0], [0, 0, -1], [0, 1, 0]]}, {"label": 1, "pixels": 384, "F": [[0, 1e-4, -0.01], [0, 0, -1], [0, 1, 0]]}]}"#.to_vec();
    let (lp, jp) = (Path::new("labels.png"), Path::new("motions.json"));
    let text_bound = |b: &[u8]| (1 << 20) + 64 * b.len();
    let read_json = |b: &[u8]| Motions::decode(lp, &labels, jp, b).map(|_| ()).map_err(|e| e.to_string());
    report("motions JSON", hammer("motions JSON", &json, json.len(), 4000, text_bound, read_json));
    let read_labels = |b: &[u8]| Motions::decode(lp, b, jp, &json).map(|_| ()).map_err(|e| e.to_string());
    report("motion labels", hammer("motion labels", &labels, 64, 2500, image_bound, read_labels));
    let calib_json = br#"{"F": [[0, 0, 0], [0, 0, -1], [0, 1, 0]]}"#.to_vec();
    let kitti_calib = b"P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP2: 721.5377 0 609.5593 44.85728 0 721.5377 172.854 0.2163791 0 0 1 0.002745884\nP3: 721.5377 0 609.5593 -339.5242 0 721.5377 172.854 2.199936 0 0 1 0.002729905\n".to_vec();
    let read_calib = |b: &[u8]| calib::parse(Path::new("calib"), b).map(|_| ()).map_err(|e| e.to_string());
    report("calibration JSON", hammer("calibration JSON", &calib_json, calib_json.len(), 4000, text_bound, read_calib));
    report("KITTI calibration", hammer("KITTI calibration", &kitti_calib, kitti_calib.len(), 4000, text_bound, read_calib));
}
