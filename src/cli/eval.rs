//! `focusflow eval --config C --weights W [--set KEY=VALUE]...`: the paper's table (Overall,
//! per-detector key-point EPE, `L_c`) on the validation split.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::train::config::Config;
use crate::train::data::validation_set;
use crate::train::eval::{evaluate, markdown_table};
use crate::train::model::FlowModel;

/// Arguments of `focusflow eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Experiment config naming the model and data root.
    #[arg(long)]
    pub config: PathBuf,
    /// Weights (.safetensors from focusflow, or official / torchvision .pth / .safetensors).
    #[arg(long)]
    pub weights: PathBuf,
    /// Write the report as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Override a config value (repeatable), e.g. `--set CRITERION.VAL_MASKS=["orb","sift"]`.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// Runs `focusflow eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let config = Config::load(&args.config, &args.overrides)?;
    let model = FlowModel::from_config(&config)?;
    model.load(&args.weights, true)?;
    let set = validation_set(&config)?.context("CRITERION.VAL_DATASET must list `chairs`")?;
    let report = evaluate(&model, &set, config.model.iters, true)?;
    print!("{}", markdown_table(std::slice::from_ref(&report)));
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
