//! The integration tests, as one test binary: each module is one former `tests/*.rs` file.
//! One crate compiles the library's generic code for the tests once, not once per file
//! (as fifteen test crates, each compiled and linked it again).

mod bench_cli;
mod config_twins;
mod configs;
mod conv_parity;
#[cfg(unix)]
mod determinism;
mod errors_once;
mod eval_flows;
mod fixture;
mod flowformer_fixture;
mod flowformer_parity;
mod flowformer_twins_parity;
mod focusraft_small_parity;
mod fusion_init;
mod gen;
mod keypoints_cli;
mod keypoints_parity;
mod mechanism;
mod model_load;
mod official_checkpoints;
mod ops_parity;
mod pwc_checkpoints;
mod pwc_parity;
mod pwc_train;
mod pwc_warp;
mod raft_grad_parity;
mod raft_inference;
mod raft_layouts;
mod raft_parity;
#[cfg(unix)]
mod run_lock;
mod sift_parity;
mod study_jobs;
mod train_pipeline;
