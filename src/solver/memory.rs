//! The solve's peak memory, estimated from the frame size and the settings before anything is
//! allocated, and the budget it is checked against.
//!
//! The coefficients are measured peaks (maximum resident set, `/usr/bin/time -f %M`) of
//! `epiflow refine` with the built-in network's start, rounded up: 640×480 86.7 MB (282 B/px with
//! the fixed part), 2048×1536 771 MB (245 B/px), and 819 MB (260 B/px) with `--backward` and
//! `--occ`, measured at faadc01.

use super::config::RefineConfig;
use crate::error::{Error, Result};

/// Bytes per pixel of a solve that returns only the forward flow.
pub const BYTES_PER_PIXEL: u64 = 270;
/// Further bytes per pixel when the finest level's backward flow is solved too.
pub const BACKWARD_BYTES_PER_PIXEL: u64 = 20;
/// Further bytes per pixel when the multigrid cycle preconditions the finest level (frames
/// narrower than `multigrid_below_width`): its grids and iterates. Measured at 1184×888 with
/// `--multigrid-below-width 100000`: +29 B/px over the default's peak, +53 B/px over `fast`'s.
pub const MULTIGRID_BYTES_PER_PIXEL: u64 = 60;
/// What a solve holds whatever the size: the program, the network's weights, thread stacks.
pub const FIXED_BYTES: u64 = 40 << 20;

/// The estimated peak of a solve of `width`×`height` frames with `cfg`.
pub fn estimate(width: usize, height: usize, cfg: &RefineConfig) -> u64 {
    let px = (width as u64).saturating_mul(height as u64);
    let per = BYTES_PER_PIXEL + if cfg.backward { BACKWARD_BYTES_PER_PIXEL } else { 0 } + if cfg.multigrid_at(width) { MULTIGRID_BYTES_PER_PIXEL } else { 0 };
    FIXED_BYTES.saturating_add(px.saturating_mul(per))
}

/// The memory available to a new allocation now (Linux's `MemAvailable`); `None` where it cannot
/// be read.
pub fn available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The budget a solve is held to: `cfg.max_memory`, or else the memory available now (no bound
/// where neither is known).
pub fn budget(cfg: &RefineConfig) -> Option<u64> {
    cfg.max_memory.or_else(available)
}

/// Refuses a solve whose estimated peak exceeds the budget, with the estimate and the way out.
pub fn check(width: usize, height: usize, cfg: &RefineConfig) -> Result<()> {
    let need = estimate(width, height, cfg);
    match budget(cfg) {
        Some(limit) if need > limit => Err(Error::Invalid(format!(
            "frames of {width}x{height} need about {} of memory to solve, more than the {} {}; \
             downscale the frames, or raise the bound with --max-memory",
            human(need),
            human(limit),
            if cfg.max_memory.is_some() { "that --max-memory allows" } else { "available" }
        ))),
        _ => Ok(()),
    }
}

/// Bytes in the units a person reads, powers of 1024 as [`parse_size`] takes them, so that a
/// bound given as `8G` reads back as "8.0 GiB": "1.5 GiB", "320 MiB", "4 KiB", "1000 bytes".
pub fn human(bytes: u64) -> String {
    let b = bytes as f64;
    let k = 1024.0;
    if b >= k * k * k {
        format!("{:.1} GiB", b / (k * k * k))
    } else if b >= k * k {
        format!("{:.0} MiB", b / (k * k))
    } else if b >= k {
        format!("{:.0} KiB", b / k)
    } else {
        format!("{bytes} bytes")
    }
}

/// Parses a size: a number of bytes with an optional unit K, M, G or T (powers of 1024; a
/// trailing `B` or `iB` is allowed), e.g. `8G`, `512M`, `1.5GiB`.
pub fn parse_size(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim();
    let lower = t.to_ascii_lowercase();
    let body = lower.trim_end_matches("ib").trim_end_matches('b');
    let (num, shift) = match body.chars().last() {
        Some('k') => (&body[..body.len() - 1], 10),
        Some('m') => (&body[..body.len() - 1], 20),
        Some('g') => (&body[..body.len() - 1], 30),
        Some('t') => (&body[..body.len() - 1], 40),
        _ => (body, 0),
    };
    let x: f64 = num.trim().parse().map_err(|_| format!("'{s}' is not a size such as 8G, 512M or 1000000"))?;
    let bytes = x * (1u64 << shift) as f64;
    if !(bytes.is_finite() && (1.0..1.8e19).contains(&bytes)) {
        return Err(format!("'{s}' is not a positive size"));
    }
    Ok(bytes as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_and_the_check_refuses_with_the_estimate() {
        assert_eq!(parse_size("8G"), Ok(8 << 30));
        assert_eq!(parse_size("512m"), Ok(512 << 20));
        assert_eq!(parse_size("1.5GiB"), Ok(3 << 29));
        assert_eq!(parse_size("1000"), Ok(1000));
        for bad in ["", "G", "-1G", "nan", "1e40", "8X"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
        // A size reads back in the units it was given in.
        for (given, shown) in [("8G", "8.0 GiB"), ("1.5GiB", "1.5 GiB"), ("512M", "512 MiB"), ("1K", "1 KiB"), ("1000", "1000 bytes")] {
            assert_eq!(human(parse_size(given).unwrap()), shown);
        }
        let cfg = RefineConfig { max_memory: Some(1 << 30), ..Default::default() };
        // 8192×8192 needs about 17 GiB: refused, naming the estimate, the bound and the flag.
        let m = check(8192, 8192, &cfg).unwrap_err().to_string();
        assert!(m.contains("need about 16.9 GiB") && m.contains("than the 1.0 GiB that --max-memory allows"), "{m}");
        assert!(check(640, 480, &cfg).is_ok());
        // The estimate grows with the pixels, and with the backward flow.
        let back = RefineConfig { backward: true, ..cfg.clone() };
        assert!(estimate(640, 480, &back) > estimate(640, 480, &cfg));
        assert!(estimate(1280, 960, &cfg) > 2 * estimate(640, 480, &cfg));
        // And with the multigrid cycle, where it reaches the finest level.
        let cycle = RefineConfig { multigrid_smoothing: 1, multigrid_below_width: 1000, ..cfg.clone() };
        assert_eq!(estimate(640, 480, &cycle), estimate(640, 480, &cfg) + 640 * 480 * MULTIGRID_BYTES_PER_PIXEL);
        assert_eq!(estimate(1280, 960, &cycle), estimate(1280, 960, &cfg));
    }
}
