//! The small CPU network that gives the solver its initial flow: a PWC-style model (feature
//! pyramid, cost volume, warping, one flow decoder per level) built from hand-written layers on
//! ndarray, each with its forward and its backward pass.
//!
//! Parameters live in one flat `Vec<f32>`; every layer knows its slice of it. That keeps Adam,
//! gradient sums over a batch and the safetensors file each a single loop.

pub mod default_model;
pub mod gemm;
pub mod layers;

pub mod pwc;
pub mod weights;
pub mod tensor;


#[cfg(test)]
pub(crate) mod gradcheck;


pub use tensor::Tensor;
pub use pwc::{Pwc, PwcConfig};
