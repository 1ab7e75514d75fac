//! Training loops of the network: supervised distillation from the solver (or from data_synth's
//! exact flow), unsupervised training through the energy's own gradient, and test-time adaptation.
//!
//! All of them are one loop ([`run`]) over a [`Source`] of pairs and an [`Objective`]; they differ
//! only in where the upstream gradient ∂L/∂flow comes from.

pub mod adam;
pub mod adapt;
pub mod augment;
pub mod loop_;
pub mod objective;
pub mod source;
pub mod teacher;

pub use loop_::{run, TrainConfig, TrainOutcome};
pub use objective::{Objective, Supervised, Unsupervised};
pub use source::{FolderSource, Pair, Source, SynthSource, TeacherSource};
