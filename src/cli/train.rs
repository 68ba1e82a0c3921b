//! `focusflow train --config C [--out RUN] [--resume] [--set KEY=VALUE]...`

use std::path::PathBuf;

use clap::Args;

use crate::eval::evaluate::markdown_table;
use crate::train::config::Config;
use crate::train::trainer::{train, TrainOptions};

/// Arguments of `focusflow train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Experiment config (TOML with the official YAML's keys; see `configs/`).
    #[arg(long)]
    pub config: PathBuf,
    /// Run folder (default: runs/<GLOBAL.NAME>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Override a config value, e.g. `--set TRAIN.NUM_STEPS=200` (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// Runs `focusflow train`.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let config = Config::load(&args.config, &args.overrides)?;
    let run = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&config.global.name));
    let summary = train(
        &config,
        &TrainOptions {
            run: &run,
            resume: args.resume,
            progress: true,
            max_steps_now: None,
        },
    )?;
    if let Some(last) = summary.records.last() {
        println!(
            "step {}: loss {:.4}, EPE {:.3}",
            last.step, last.loss, last.epe
        );
    }
    if let Some(v) = &summary.validation {
        print!("{}", markdown_table(std::slice::from_ref(v)));
    }
    println!("run folder: {}", run.display());
    Ok(())
}
