//! Training, evaluation and metrics.

pub mod atomic;
pub mod checkpoint;
pub mod config;
mod config_augment;
mod config_override;
pub mod data;
pub mod demo;
pub mod demo_pictures;
pub mod demo_report;
pub mod eval;
pub mod eval_checks;
#[cfg(test)]
pub mod eval_fixtures;
pub mod eval_flows;
pub mod eval_flows_masks;
pub mod eval_viz;
pub mod metrics;
pub mod model;
pub mod noise;
pub mod pwc_loss;
pub mod runs;
pub mod study;
pub mod study_paper;
pub mod study_plan;
pub mod study_report;
pub mod tiny;
pub mod trainer;
pub mod weights_check;
