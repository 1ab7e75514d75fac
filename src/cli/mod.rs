//! The command line: one module per subcommand; each only parses and calls the library.

/// A summary line on stderr, unless `-q`.
macro_rules! say {
    ($($t:tt)*) => {
        if $crate::cli::verbosity::normal() {
            eprintln!($($t)*)
        }
    };
}

pub mod eval;
pub mod refine;
pub mod segment;
pub mod solver_args;
pub mod synth;
pub mod distill;
pub mod train_args;
pub mod distill_data;
pub mod init_args;
pub mod adapt;
pub mod train;
pub mod pair_args;
pub mod sequence;
pub mod verbosity;
