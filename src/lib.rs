//! focusflow: a pure-CPU Rust reference implementation of FocusFlow (key-point-focused
//! optical flow): the autograd it runs on, the host networks (PWC-Net, RAFT, FlowFormer-lite)
//! with their Condition Control Encoders, the CPCL and mix losses, the datasets, key-point
//! detectors, training and evaluation.
//!
//! Data flows one way: files -> [`data`] -> batches -> [`nets`] (through [`autograd`]) ->
//! [`losses`] -> [`train`] and [`eval`] -> [`experiments`] -> [`cli`]. `autograd` knows
//! nothing of nets; `nets` know nothing of files; `data` knows nothing of the tape; `eval`
//! knows nothing of training (it evaluates any predictor); `train` uses `eval` only to
//! validate; neither knows the experiments.
//!
//! Where a library user starts, each with an example that `cargo test` runs:
//! - build RAFT or FocusRAFT and load weights: [`nets::raft::weights::load_weights`];
//! - infer the flow of a pair: [`nets::raft::Raft::forward_final`];
//! - detect ORB key points and make the mask FocusFlow takes:
//!   [`data::keypoints::detect::detect_mask`];
//! - evaluate flows with key-point EPE: [`eval::metrics::keypoint_selection`];
//! - one training step on the tape, with a gradient check: [`autograd`].

// Every `unsafe` block says why it holds, and an `unsafe fn` spells out each unsafe operation
// in its own block with its own reason (checked by CI's `cargo clippy -- -D warnings`).
#![deny(clippy::undocumented_unsafe_blocks)]
#![deny(unsafe_op_in_unsafe_fn)]

pub mod autograd;
pub mod cli;
pub mod data;
pub mod eval;
pub mod experiments;
pub mod losses;
pub mod nets;
pub mod train;
pub mod viz;
