//! The network's layers. Each has a forward pass that can keep what its backward pass needs, and
//! a backward pass that maps the gradient of the output to the gradients of the inputs (and adds
//! the parameters' gradient into a caller's buffer).

pub mod activation;
pub mod conv;
pub mod correlation;
pub mod softargmax;
pub mod upsample;
pub mod warp;
