//! Flow formats round-trip bit-exactly; corrupt files give clear errors.

use epiflow::flow::Flow;
use epiflow::io::{self, flo, kitti, npy};
use std::path::PathBuf;

mod common;

/// A scratch directory of its own (removed when dropped) and the path `name` in it.
fn tmp(name: &str) -> (common::Scratch, PathBuf) {
    let d = common::Scratch::new(&format!("formats-{name}"));
    let p = d.join(name);
    (d, p)
}

fn field() -> Flow {
    let (w, h) = (7, 5);
    let data = (0..2 * w * h).map(|i| ((i as f32) * 0.37).sin() * 40.0 + 1e-7 * i as f32).collect();
    Flow::new(w, h, data).unwrap()
}

#[test]
fn flo_and_npy_round_trip_bit_exactly() {
    let f = field();
    for ext in ["flo", "npy"] {
        let (_p_dir, p) = tmp(&format!("a.{ext}"));
        io::write_flow(&p, &f).unwrap();
        let (g, valid) = io::read_flow(&p).unwrap();
        assert_eq!((g.width, g.height), (f.width, f.height));
        assert!(common::bit_identical(&f.data, &g.data), "{ext}");
        assert!(valid.iter().all(|&v| v));
    }
    // .flo byte layout: magic, w, h, interleaved (u, v).
    let bytes = flo::encode(&f);
    assert_eq!(&bytes[..4], &202021.25f32.to_le_bytes());
    assert_eq!(f32::from_le_bytes(bytes[16..20].try_into().unwrap()), f.v()[0]);
    // npy header is 64-byte aligned.
    let n = npy::encode(&f);
    let hl = u16::from_le_bytes([n[8], n[9]]) as usize;
    assert_eq!((10 + hl) % 64, 0);
}

#[test]
fn kitti_png_round_trips_on_its_grid() {
    let mut f = field();
    f.data.iter_mut().for_each(|x| *x = (*x * 64.0).round() / 64.0);
    let mut valid = vec![true; f.pixels()];
    valid[3] = false;
    let (_p_dir, p) = tmp("k.png");
    kitti::write(&p, &f, Some(&valid)).unwrap();
    let (g, v) = kitti::read(&p).unwrap();
    assert_eq!(v, valid);
    for (i, _) in valid.iter().enumerate().filter(|(_, ok)| **ok) {
        {
            assert_eq!(f.u()[i].to_bits(), g.u()[i].to_bits());
            assert_eq!(f.v()[i].to_bits(), g.v()[i].to_bits());
        }
    }
}

#[test]
fn unknown_flo_values_are_invalid() {
    let mut f = field();
    f.data[2] = 1e10;
    let (_, valid) = {
        let (_p_dir, p) = tmp("u.flo");
        flo::write(&p, &f).unwrap();
        io::read_flow(&p).unwrap()
    };
    assert!(!valid[2] && valid[1]);
}

#[test]
fn corrupt_files_are_rejected_with_a_reason() {
    let f = field();
    let mut bytes = flo::encode(&f);
    bytes.truncate(bytes.len() - 3);
    let e = flo::decode(&bytes).unwrap_err();
    assert!(e.contains("truncated"), "{e}");
    let mut bad = flo::encode(&f);
    bad[0] ^= 0xff;
    assert!(flo::decode(&bad).unwrap_err().contains("magic"));
    let mut huge = flo::encode(&f);
    huge[4..8].copy_from_slice(&i32::MAX.to_le_bytes());
    assert!(flo::decode(&huge).is_err());
    assert!(npy::decode(b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f8'}").is_err());
    let (_p_dir, p) = tmp("missing.flo");
    let _ = std::fs::remove_file(&p);
    let msg = io::read_flow(&p).unwrap_err().to_string();
    assert!(msg.contains("missing.flo"), "{msg}");
    let (_q_dir, q) = tmp("x.txt");
    let msg = io::write_flow(&q, &f).unwrap_err().to_string();
    assert!(msg.contains("unknown extension '.txt' (use .flo, .png, .npy)"), "{msg}");
    assert!(!q.exists());
}
