//! The command line: one module per subcommand; each only parses and calls the library.

pub mod eval;
pub mod refine;
pub mod segment;
pub mod solver_args;
pub mod synth;
