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
use super::study_cells::{pretrain_run, CellRun, Setting};
use super::study_plan::{seeds, StudyPlan};
use super::study_tables::{settings, tables};
use super::tiny::{ensure_data, tiny_synth, TINY_SIZE};
use crate::data::keypoints::detect::Detector;
use crate::data::synthetic::write_chairs_detector_masks;
use crate::train::step_probe::median_train_seconds;

/// Every run of the plan: the pre-training, then table by table every seed of its cells not
/// listed before (so the first tables are complete over seeds before the later ones start).
fn all_runs(plan: &StudyPlan, data: &Path) -> Vec<(Option<(Setting, u64)>, RunSpec)> {
    let mut runs = Vec::new();
    // a plan of scratch cells only (`scratch`) has nothing to fine-tune
    if settings(plan).iter().any(|s| !s.start.is_scratch()) {
        runs.push((None, pretrain_run(plan, data)));
    }
    let mut listed: Vec<Setting> = Vec::new();
    for table in tables(plan) {
        let mut new: Vec<Setting> = Vec::new();
        for (_, s) in &table.rows {
            if !listed.contains(s) && !new.contains(s) {
                new.push(*s);
            }
        }
        for seed in seeds(plan) {
            for s in &new {
                runs.push((Some((*s, seed)), s.run(plan, data, seed)));
            }
        }
        listed.extend(new);
    }
    runs
}

/// Optimizer steps a run trains, weighted by its cost (a FocusRAFT step runs two encoders per
/// frame: in the demo's runs a FocusRAFT-small step took about 0.27 s against 0.19 s for
/// RAFT-small, about 1.4 times as long; full FocusRAFT against RAFT 0.43 s against 0.30 s).
/// Only the ETA uses it.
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
    // one study or demo per folder; its training runs lock their own subfolders
    let _lock = crate::train::run_lock::RunLock::acquire_verbose(out)?;
    let data = out.join("data");
    let root = out.join("runs");
    let [h, w] = TINY_SIZE;
    println!(
        "study `{}`: {} seeds, {} cells; data: {} pairs of {h}x{w}",
        plan.name,
        plan.seeds,
        settings(plan).len(),
        plan.pairs
    );
    let synth = tiny_synth(plan.pairs, TINY_SIZE);
    ensure_data(&data, &synth)?;
    let cells = settings(plan);
    for det in [Detector::Sift, Detector::Gftt] {
        if !cells.iter().any(|s| s.detector == det.mask_type()) {
            continue;
        }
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

/// What `focusflow study --dry-run` prints: every run of `plan` with its steps, the measured
/// seconds of one of its steps (the median of `probe_runs` after a warm-up, on a random batch
/// of its size: forward, loss and backward), and the hours all of them take. Trains nothing
/// and writes nothing.
pub fn dry_run(plan: &StudyPlan, probe_runs: usize) -> Result<String> {
    let data = Path::new("data");
    let runs = all_runs(plan, data);
    let width = runs.iter().map(|(_, s)| s.name.len()).max().unwrap_or(3);
    let mut text = format!(
        "study `{}`: {} seeds, {} cells, {} runs (pre-training {} steps, fine-tuning {} steps)\n\
         {:<width$} {:>7} {:>8} {:>7}\n",
        plan.name,
        plan.seeds,
        settings(plan).len(),
        runs.len(),
        plan.pretrain_steps,
        plan.finetune_steps,
        "run",
        "steps",
        "s/step",
        "hours"
    );
    // one probe per distinct config but for the seed
    let mut probed: Vec<(crate::train::config::Config, f64)> = Vec::new();
    let mut total = 0.0;
    for (_, spec) in &runs {
        let mut key = spec.config.clone();
        key.global.seed = 0;
        let seconds = match probed.iter().find(|(c, _)| *c == key) {
            Some((_, s)) => *s,
            None => {
                let s = median_train_seconds(&spec.config, probe_runs)?;
                probed.push((key, s));
                s
            }
        };
        let steps = spec.config.train.num_steps;
        let hours = steps as f64 * seconds / 3600.0;
        total += hours;
        text += &format!(
            "{:<width$} {steps:>7} {seconds:>8.3} {hours:>7.2}\n",
            spec.name
        );
    }
    text += &format!(
        "total: {total:.1} hours on {} threads (forward, loss and backward of each step; the \
         optimizer update and data loading add a few percent)\n",
        rayon::current_num_threads()
    );
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_go_table_by_table_and_each_cell_seed_is_listed_once() {
        for plan in [StudyPlan::tiny(), StudyPlan::paper()] {
            let runs = all_runs(&plan, Path::new("d"));
            assert_eq!(runs[0].1.name, "pretrain");
            assert_eq!(runs.len(), 1 + plan.seeds * settings(&plan).len());
            let names: std::collections::BTreeSet<&str> =
                runs.iter().map(|(_, s)| s.name.as_str()).collect();
            assert_eq!(names.len(), runs.len());
        }
        // nothing fine-tunes in the scratch plan: no pre-training
        let scratch = StudyPlan::scratch();
        let runs = all_runs(&scratch, Path::new("d"));
        assert_eq!(runs.len(), scratch.seeds * settings(&scratch).len());
        assert!(runs.iter().all(|(cell, _)| cell.is_some()));
        // the main table over every seed before the loss table's own cells
        let runs = all_runs(&StudyPlan::paper(), Path::new("d"));
        let order: Vec<&str> = runs[1..11].iter().map(|(_, s)| s.name.as_str()).collect();
        assert_eq!(
            order,
            [
                "seed1/raft-lp",
                "seed1/focusraft-mix-kaiming",
                "seed1/focusraft-mix",
                "seed2/raft-lp",
                "seed2/focusraft-mix-kaiming",
                "seed2/focusraft-mix",
                "seed3/raft-lp",
                "seed3/focusraft-mix-kaiming",
                "seed3/focusraft-mix",
                "seed1/raft-cpcl-mu31",
            ]
        );
    }
}
