//! A training run: its config (the official YAML's keys), the model it builds, the data it
//! reads, the loop with its losses and checkpoints, and a model's predictions for validation.

pub mod atomic;
pub mod checkpoint;
pub mod config;
mod config_augment;
mod config_optim;
mod config_override;
pub mod data;
pub mod model;
pub mod noise;
pub mod predict;
pub mod progress;
pub mod pwc_loss;
pub mod run_lock;
pub mod save_layout;
pub mod step_probe;
pub mod trainer;
pub mod weights_check;
