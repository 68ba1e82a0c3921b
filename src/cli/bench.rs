//! `focusflow bench`: speed figures printed as JSON lines.

use clap::{Args, Subcommand};

/// Arguments of `focusflow bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

/// What to benchmark.
#[derive(Subcommand, Debug)]
pub enum BenchWhat {
    /// GEMM, conv2d and the correlation volume, each as GFLOP/s and as a ratio to the GEMM.
    Ops,
}

/// Runs the benchmark.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchWhat::Ops => anyhow::bail!("bench ops is not built yet"),
    }
}
