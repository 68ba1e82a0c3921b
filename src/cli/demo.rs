//! `focusflow demo`: the paper's core experiment end to end on synthetic FlyingChairs.

use clap::Args;

/// Arguments of `focusflow demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Folder for the run's data, checkpoints, pictures and report.
    #[arg(long, default_value = "runs/demo")]
    pub out: std::path::PathBuf,
    /// A three-minute version (used by the CI smoke test).
    #[arg(long)]
    pub quick: bool,
}

/// Runs the demo.
pub fn run(_args: &DemoArgs) -> anyhow::Result<()> {
    println!("The demo (synthetic FlyingChairs -> RAFT vs FocusRAFT) is not built yet.");
    println!("Available now: `focusflow --help` lists the subcommands.");
    Ok(())
}
