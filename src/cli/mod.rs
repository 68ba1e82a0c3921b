//! The `focusflow` command line: one file per subcommand, each with its clap arguments and a
//! `run` function returning `anyhow::Result` (the binary prints the error chain and exits 1).

pub mod bench;
pub mod bench_model;
pub mod convert;
pub mod demo;
pub mod eval;
pub mod eval_flows;
pub mod infer;
pub mod infer_frames;
pub mod info;
pub mod keypoints;
pub mod study;
pub mod synth;
pub mod train;
pub mod viz;
