//! Training, evaluation and metrics.

pub mod atomic;
pub mod checkpoint;
pub mod config;
pub mod data;
pub mod demo;
pub mod eval;
pub mod metrics;
pub mod model;
pub mod pwc_loss;
pub mod trainer;
