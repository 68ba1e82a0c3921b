//! `focusflow study`: the paper's tables at tiny scale with seeds (see
//! [`crate::experiments::study`]).

use anyhow::{bail, Result};
use clap::Args;

use crate::experiments::study::{dry_run, report_finished, run_study};
use crate::experiments::study_plan::StudyPlan;
use crate::experiments::study_schedule::Schedule;

/// Arguments of `focusflow study`.
#[derive(Args, Debug)]
pub struct StudyArgs {
    /// `tiny` (RAFT-small, short fine-tunes, every table: 3 seeds, about 2 hours on 2 cores),
    /// `paper` (the paper's protocol: full RAFT, fine-tunes of 2.5x the pre-training, the main
    /// and loss tables in their own settings: about 21 hours on 2 cores; see `--dry-run`), `quick` or
    /// `paper-quick` (a few steps per run).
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
    /// Runs at a time after the pre-training, each on RAYON_NUM_THREADS / jobs threads (the
    /// pre-training runs alone on all of them). A run's numbers depend on its thread count, so
    /// rerun a study with the same value; `--dry-run` says which value finishes sooner.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Write the report of the runs finished so far (each row with its count of finished
    /// seeds) and train nothing; works while the study trains in the same folder.
    #[arg(long, conflicts_with = "dry_run")]
    pub report: bool,
    /// Print the plan's runs, their steps and the estimated hours on this machine (from a few
    /// timed steps of each kind of run), and train nothing.
    #[arg(long)]
    pub dry_run: bool,
}

/// Runs the study.
pub fn run(args: &StudyArgs) -> Result<()> {
    let name = if args.quick {
        "quick"
    } else {
        args.plan.as_str()
    };
    let Some(mut plan) = StudyPlan::by_name(name) else {
        bail!(
            "--plan {name}: unknown plan ({})",
            StudyPlan::NAMES.join(", ")
        );
    };
    if let Some(n) = args.seeds {
        if n == 0 {
            bail!("--seeds must be at least 1");
        }
        plan.seeds = n;
    }
    if args.dry_run {
        print!("{}", dry_run(&plan, 3)?);
        return Ok(());
    }
    if args.report {
        let (path, done, planned) = report_finished(&args.out, &plan)?;
        println!(
            "report of {done} of {planned} cell runs: {}",
            path.display()
        );
        return Ok(());
    }
    let schedule = Schedule::new(args.jobs)?;
    let report = run_study(&args.out, &plan, schedule)?;
    println!("report: {}", report.display());
    Ok(())
}
