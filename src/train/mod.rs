//! Training, evaluation and metrics.

pub mod atomic;
pub mod config;
pub mod metrics;
