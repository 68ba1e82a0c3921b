//! `focusflow study`: the paper's tables at tiny scale, every cell over several seeds
//! ([`super::study_plan`]), reported beside the published numbers ([`super::study_report`]).
//!
//! Every run is a normal run folder under `OUT/runs/`; a study run again with the same `OUT`
//! reads finished runs back and resumes the interrupted one from its checkpoint, so a killed
//! study continues where it stopped.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;

use super::runs::{execute, run_root, RunSpec};
use super::study_plan::{pretrain_run, seeds, settings, CellRun, Setting, StudyPlan};
use super::tiny::{ensure_data, tiny_synth, TINY_SIZE};
use crate::data::keypoints::detect::Detector;
use crate::data::synthetic::write_chairs_detector_masks;

/// Every run of the plan, the pre-training first, then seed by seed.
fn all_runs(plan: &StudyPlan, data: &Path) -> Vec<(Option<(Setting, u64)>, RunSpec)> {
    let mut runs = vec![(None, pretrain_run(plan, data))];
    for seed in seeds(plan) {
        for s in settings() {
            runs.push((Some((s, seed)), s.run(plan, data, seed)));
        }
    }
    runs
}

/// Optimizer steps a run trains, weighted by its cost (a FocusRAFT step runs two encoders per
/// frame: in the demo's runs a FocusRAFT-small step took about 0.27 s against 0.19 s for
/// RAFT-small, about 1.4 times as long). Only the ETA uses it.
fn cost(spec: &RunSpec) -> f64 {
    let w = if spec.config.model.name.starts_with("focusraft") {
        1.4
    } else {
        1.0
    };
    w * spec.config.train.num_steps as f64
}

/// Runs the study into `out`; returns the report's path.
pub fn run_study(out: &Path, plan: &StudyPlan) -> Result<PathBuf> {
    let out = &run_root(out)?;
    let data = out.join("data");
    let root = out.join("runs");
    let [h, w] = TINY_SIZE;
    println!(
        "study `{}`: {} seeds, {} cells; data: {} pairs of {h}x{w}",
        plan.name,
        plan.seeds,
        settings().len(),
        plan.pairs
    );
    let synth = tiny_synth(plan.pairs, TINY_SIZE);
    ensure_data(&data, &synth)?;
    for det in [Detector::Sift, Detector::Gftt] {
        let dir = data.join("mask/FlyingChairs_release").join(det.mask_type());
        if !dir.exists() {
            write_chairs_detector_masks(&data, det)?;
        }
    }
    let runs = all_runs(plan, &data);
    let total: f64 = runs.iter().map(|(_, s)| cost(s)).sum();
    // steps done (trained or read back), and the steps trained in this call with their time
    let (mut done, mut trained, mut spent) = (0.0, 0.0, 0.0);
    let mut cells = Vec::new();
    for (k, (cell, spec)) in runs.iter().enumerate() {
        let eta = if trained > 0.0 {
            format!("{:.0} min", (total - done) * spent / trained / 60.0)
        } else {
            "unknown until a run has trained".into()
        };
        println!(
            "[run {}/{}] {} ({:.0}% of the steps done, ETA {eta})",
            k + 1,
            runs.len(),
            spec.name,
            100.0 * done / total
        );
        let started = Instant::now();
        let result = execute(spec, &root, true)?;
        done += cost(spec);
        if result.trained_now {
            trained += cost(spec);
            spent += started.elapsed().as_secs_f64();
        }
        println!("      {}", result.report.one_line());
        if let Some((setting, seed)) = cell {
            cells.push(CellRun {
                setting: *setting,
                seed: *seed,
                report: result.report,
            });
        }
    }
    super::study_report::write(out, plan, &cells)
}
