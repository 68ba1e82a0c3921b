//! The paper's core comparison, end to end, on a fresh machine with no downloads, in the
//! paper's protocol (its fine-tunes are 2.5 times the pre-training, RAFT's too):
//!
//! 1. a synthetic FlyingChairs in the real on-disk layout and its ORB masks
//!    (`mask/FlyingChairs_release/orb/`, OpenCV-exact ORB);
//! 2. pre-train RAFT-small with the sequence loss `L_p` (the paper's start: RAFT's FlyingChairs
//!    checkpoint);
//! 3. from that checkpoint, fine-tune for 2.5 times the pre-training's steps each: RAFT with
//!    `L_p`, and FocusRAFT (1x1-conv CCE, point masks) with the mix loss `L_mix` (`mu = 1,
//!    sigma = 0.01, lambda = 1`), its FFE, context FFE and updater loaded from the pre-trained
//!    RAFT and its fusion convs started at zero (`MODEL.FUSION_INIT = zero`);
//! 4. evaluate every model and the zero-flow predictor on the validation split; pictures and
//!    `report.md` in the run folder.
//!
//! All runs use the tiny-scale recipe ([`super::tiny`]). A killed demo continues where it
//! stopped when run again with the same `--out`: finished runs are read back, an interrupted one
//! resumes from its last checkpoint.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::demo_plan::{demo_runs, DemoPlan, DemoResults, FINETUNED};
use super::runs::{execute, run_root};
use super::tiny::{ensure_data, tiny_synth, DEMO_FRAME, TINY_SIZE};
use crate::eval::evaluate::zero_flow_report;
use crate::train::config::Config;
use crate::train::data::validation_set;

/// Runs the demo into `out` and returns the path of its report.
pub fn run_demo(out: &Path, plan: &DemoPlan) -> Result<PathBuf> {
    let out = &run_root(out)?;
    // one study or demo per folder; its training runs lock their own subfolders
    let _lock = crate::train::run_lock::RunLock::acquire_verbose(out)?;
    let data = out.join("data");
    let started = std::time::Instant::now();
    let ([h, w], [ch, cw]) = (DEMO_FRAME, TINY_SIZE);
    println!(
        "[1/4] synthetic FlyingChairs: {} pairs of {h}x{w} (training crops {ch}x{cw}) -> {}",
        plan.pairs,
        data.display()
    );
    let synth = tiny_synth(plan.pairs, DEMO_FRAME);
    ensure_data(&data, &synth)?;
    let specs = demo_runs(plan, &data);
    let mut runs = Vec::new();
    for (i, spec) in specs.into_iter().enumerate() {
        let what = match i {
            0 => format!("[2/4] pre-train RAFT-small, {} steps", plan.pretrain_steps),
            _ => format!(
                "[3/4] {} ({i}/{}), {} steps",
                FINETUNED[i - 1],
                FINETUNED.len(),
                plan.finetune_steps
            ),
        };
        println!("{what}");
        let result = execute(&spec, out, true)?;
        println!("      {}", result.report.one_line());
        runs.push((spec, result));
    }
    println!("[4/4] evaluate and draw");
    let config: &Config = &runs[0].0.config;
    let set = validation_set(config)?.context("the demo needs its validation split")?;
    let results = DemoResults {
        zero: zero_flow_report(&set)?,
        runs,
    };
    let pictures = super::demo_pictures::draw(out, &results, &set)?;
    let report = super::demo_report::write_report(
        out,
        plan,
        &results,
        &pictures,
        started.elapsed().as_secs_f64(),
    )?;
    print!("{}", super::demo_report::result_table(&results));
    println!("report: {}", report.display());
    Ok(report)
}
