//! epiflow: dense optical flow on the CPU.
pub mod energy;
pub mod error;
pub mod flow;
pub mod io;
pub mod plane;
pub mod segment;
pub mod pyramid;
pub mod warp;
pub mod solver;
pub mod matching;
pub mod eval;
pub mod viz;
pub mod net;
pub mod train;
