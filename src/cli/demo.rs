//! `focusflow demo`: the paper's core experiment end to end on synthetic FlyingChairs (see
//! [`crate::experiments::demo`]).

use clap::Args;

use crate::experiments::demo::run_demo;
use crate::experiments::demo_plan::DemoPlan;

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
