//! # epiflow
//!
//! Dense optical flow between two frames on an ordinary CPU, with no labelled data: a
//! coarse-to-fine variational solver (brightness, gradient and census constancy, edge-aware
//! smoothness, epipolar terms) minimised by L-BFGS on analytic gradients, started from a small
//! network that the solver itself trained.
//!
//! ## In ten lines
//! ```
//! # fn main() -> epiflow::Result<()> {
//! let first = image::open("examples/pair/000000/frame1.png").expect("frame");
//! let second = image::open("examples/pair/000000/frame2.png").expect("frame");
//! let flow = epiflow::Estimator::new()?.flow(&first, &second)?;
//! epiflow::io::write_flow(std::path::Path::new(&std::env::temp_dir().join("doc-flow.flo")), &flow)?;
//! let uv = flow.to_array(); // ndarray H×W×2: [y, x, 0] = u (right), [y, x, 1] = v (down)
//! # assert_eq!(uv.shape()[2], 2);
//! # Ok(()) }
//! ```
//! Pixel (x, y) of the first frame moves to (x + u, y + v) in the second. [`Estimator`] takes
//! `image` buffers of any depth and layout, as the command line takes files; [`Plane`] and
//! [`Flow`] convert to and from `ndarray` arrays.
//!
//! ## The parts, in the order data flows through them
//! - [`io`]: frames (PNG, JPEG, PPM) in; flows (`.flo`, KITTI PNG, `.npy`) in and out, every
//!   output whole or absent ([`io::outputs`]).
//! - [`pyramid`], [`warp`]: the image pyramid and the one bilinear/bicubic warp.
//! - [`energy`]: the terms, each with its analytic gradient (one `Term` trait, shared by the
//!   solver, the training and the gradient checks).
//! - [`solver`]: the coarse-to-fine driver, L-BFGS under argmin, its settings
//!   ([`RefineConfig`]), memory estimate and report.
//! - [`matching`]: the patch search that brings back large motions.
//! - [`net`], [`train`]: the network, its training by distillation from the solver, and
//!   test-time adaptation.
//! - [`synth`]: synthetic pairs with exact ground truth (the `data_synth` crate's scenes).
//! - [`segment`]: rigid-motion segmentation; [`eval`]: the benchmark layouts and metrics;
//!   [`viz`]: flow pictures, [`viz_key`]: their key.
//!
//! ## Threads and determinism
//! The work runs on rayon's global pool (`RAYON_NUM_THREADS`, or a pool of your own around the
//! call). The same inputs and settings give the same bytes whatever the number of threads, on one
//! CPU model.

// Per-pixel loops index several parallel planes (the flow's u and v, a mask, a weight) by one
// pixel index; an iterator over one of them would hide that the others are read at the same place.
#![allow(clippy::needless_range_loop)]

pub mod energy;
pub mod error;
pub mod estimator;
pub mod eval;
pub mod flow;
pub mod io;
pub mod matching;
pub mod net;
pub mod plane;
pub mod pyramid;
pub mod segment;
pub mod solver;
pub mod synth;
pub mod train;
pub mod viz;
pub mod viz_key;
pub mod warp;

pub use error::{Error, Result};
pub use estimator::{Estimator, Start};
pub use flow::Flow;
pub use plane::Plane;
pub use solver::{Preset, Refined, RefineConfig, Report};

/// The README's Rust example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
