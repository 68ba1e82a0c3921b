//! `focusflow study`: the paper's tables at tiny scale with seeds (see
//! [`crate::experiments::study`]).

use anyhow::{bail, Result};
use clap::Args;

use crate::experiments::study::run_study;
use crate::experiments::study_plan::StudyPlan;

/// Arguments of `focusflow study`.
#[derive(Args, Debug)]
pub struct StudyArgs {
    /// `tiny` (3 seeds, about 2 hours on 2 cores) or `quick` (2 seeds, a few steps per run).
    #[arg(long, default_value = "tiny")]
    pub plan: String,
    /// The same as `--plan quick`.
    #[arg(long)]
    pub quick: bool,
    /// Seeds per cell (default: the plan's).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Folder for the data, the run folders, `study.md`, `study.json` and the charts. Run the
    /// same command again to continue a killed study.
    #[arg(long, default_value = "runs/study")]
    pub out: std::path::PathBuf,
}

/// Runs the study.
pub fn run(args: &StudyArgs) -> Result<()> {
    let name = if args.quick {
        "quick"
    } else {
        args.plan.as_str()
    };
    let Some(mut plan) = StudyPlan::by_name(name) else {
        bail!("--plan {name}: unknown plan (tiny, quick)");
    };
    if let Some(n) = args.seeds {
        if n == 0 {
            bail!("--seeds must be at least 1");
        }
        plan.seeds = n;
    }
    let report = run_study(&args.out, &plan)?;
    println!("report: {}", report.display());
    Ok(())
}
