//! The `focusflow` command line: one file per subcommand, each with its clap arguments and a
//! `run` function returning `anyhow::Result` (the binary prints the error chain and exits 1).

pub mod bench;
pub mod convert;
pub mod demo;
pub mod infer;
pub mod info;
pub mod viz;
