//! Minimising the energy: the argmin problem adapter, the in-place L-BFGS solver and the
//! coarse-to-fine driver.

pub mod coarse_to_fine;
pub mod fusion;
pub mod config;
pub mod lbfgs;
pub mod median;
mod median_window;
pub mod memory;
pub mod minimize;
pub mod multigrid;
pub mod precondition;
pub mod problem;
pub mod report;
pub mod settings;
pub mod start;
pub mod state;
pub mod vecops;

pub use coarse_to_fine::{check_inputs, refine, refine_owned, start_energy, Refined};
pub use config::{Optimizer, Preset, Progress, RefineConfig};
pub use report::{LevelReport, MotionsReport, RematchReport, Report, SolveReport};
