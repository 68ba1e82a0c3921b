//! `focusflow demo`: the paper's core experiment end to end on synthetic FlyingChairs (see
//! [`crate::train::demo`]).

use clap::Args;

use crate::train::demo::{run_demo, DemoPlan};

/// Arguments of `focusflow demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Folder for the run's data, checkpoints, pictures and report.
    #[arg(long, default_value = "runs/demo")]
    pub out: std::path::PathBuf,
    /// A smoke version of about 10 seconds (used by CI); its numbers mean nothing.
    #[arg(long)]
    pub quick: bool,
}

/// Runs the demo.
pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let plan = if args.quick {
        DemoPlan::quick()
    } else {
        DemoPlan::full()
    };
    run_demo(&args.out, &plan)?;
    Ok(())
}
