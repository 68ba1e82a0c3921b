//! Training, evaluation and metrics.

pub mod metrics;
pub mod config;
pub mod atomic;
