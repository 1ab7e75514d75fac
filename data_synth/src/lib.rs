//! Synthetic optical-flow scenes with exact flow, occlusion and camera geometry.
pub mod rng;
