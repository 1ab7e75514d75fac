//! The solver flags shared by `refine`, `eval` and the other commands: the library's named
//! settings ([`epiflow::solver::settings`]), so that the command line, the library and the Python
//! keywords take the same names, values and checks.

pub use epiflow::solver::settings::{EpipolarArg, Settings as SolverArgs};
