//! Evaluation on the public benchmarks' layouts: discovery and loading, and the metrics.

pub mod datasets;
pub mod metrics;
