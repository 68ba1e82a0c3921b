//! `focusflow study`: the paper's tables at tiny scale, every cell over several seeds
//! ([`super::study_plan`]), reported beside the published numbers ([`super::study_report`]).
//!
//! Every run is a normal run folder under `OUT/runs/`; a study run again with the same `OUT`
//! reads finished runs back and resumes the interrupted one from its checkpoint, so a killed
//! study continues where it stopped.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;

use super::runs::{execute, finished, run_root, RunResult, RunSpec};
use super::study_cells::{pretrain_run, CellRun, Setting};
use super::study_plan::{seeds, StudyPlan};
use super::study_schedule::{makespan, phases, run_parallel, Event, Schedule};
use super::study_tables::{settings, tables};
use super::tiny::{ensure_data, tiny_synth, TINY_SIZE};
use crate::data::keypoints::detect::Detector;
use crate::data::synthetic::write_chairs_detector_masks;
use crate::train::progress::print_line;
use crate::train::step_probe::{concurrent_train_seconds, median_train_seconds};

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

/// Runs the study into `out` on `schedule`; returns the report's path.
pub fn run_study(out: &Path, plan: &StudyPlan, schedule: Schedule) -> Result<PathBuf> {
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
    let specs: Vec<RunSpec> = runs.iter().map(|(_, s)| s.clone()).collect();
    let mut progress = StudyProgress::new(&specs, schedule.jobs);
    let mut results: Vec<Option<RunResult>> = vec![None; runs.len()];
    let (first, rest) = phases(&specs);
    // the pre-training alone, on every thread of this pool
    for &k in &first {
        progress.started(k, schedule.threads);
        let started = Instant::now();
        let result = execute(&specs[k], &root, true)?;
        progress.finished(k, &result, started.elapsed().as_secs_f64());
        results[k] = Some(result);
    }
    let per_job = schedule.threads_per_job();
    run_parallel(&specs, &rest, &root, schedule.jobs, per_job, |event| {
        match event {
            Event::Started(k) => progress.started(k, per_job),
            Event::Finished(k, result, took) => {
                let result = (*result)?;
                progress.finished(k, &result, took);
                results[k] = Some(result);
            }
        }
        Ok(())
    })?;
    let cells: Vec<CellRun> = runs
        .iter()
        .zip(results)
        .filter_map(|((cell, _), result)| {
            let (setting, seed) = (*cell)?;
            Some(CellRun {
                setting,
                seed,
                report: result.expect("every run finished").report,
            })
        })
        .collect();
    super::study_report::write(out, plan, &cells)
}

/// Writes the report (`study.md`, `study.json`, the charts) of the runs of `plan` under `out`
/// that have finished so far, each table row with its count of finished seeds, and returns its
/// path with the counts of finished and planned cell runs (`focusflow study --report`). Trains
/// nothing and takes no lock: a study may be training in `out` meanwhile (it writes the report
/// again when it ends).
pub fn report_finished(out: &Path, plan: &StudyPlan) -> Result<(PathBuf, usize, usize)> {
    anyhow::ensure!(
        out.join("runs").is_dir(),
        "{}: no study here (no runs/ folder)",
        out.display()
    );
    let out = &run_root(out)?;
    let runs = all_runs(plan, &out.join("data"));
    let mut cells = Vec::new();
    let planned = runs.iter().filter(|(cell, _)| cell.is_some()).count();
    for (cell, spec) in &runs {
        let Some((setting, seed)) = *cell else {
            continue;
        };
        if let Some(result) = finished(spec, &out.join("runs"))? {
            cells.push(CellRun {
                setting,
                seed,
                report: result.report,
            });
        }
    }
    let path = super::study_report::write(out, plan, &cells)?;
    Ok((path, cells.len(), planned))
}

/// The study's lines as runs start and finish: the run, its thread count, the share of the
/// plan's steps done and the ETA (from the runs trained so far, `jobs` at a time).
struct StudyProgress<'a> {
    specs: &'a [RunSpec],
    jobs: usize,
    total: f64,
    /// Cost finished (trained or read back), and the cost trained in this call with its time.
    done: f64,
    trained: f64,
    spent: f64,
}

impl<'a> StudyProgress<'a> {
    fn new(specs: &'a [RunSpec], jobs: usize) -> Self {
        let total = specs.iter().map(cost).sum();
        StudyProgress {
            specs,
            jobs,
            total,
            done: 0.0,
            trained: 0.0,
            spent: 0.0,
        }
    }

    fn started(&self, k: usize, threads: usize) {
        let eta = if self.trained > 0.0 {
            let minutes = (self.total - self.done) * self.spent / self.trained / 60.0;
            format!("{:.0} min", minutes / self.jobs as f64)
        } else {
            "unknown until a run has trained".into()
        };
        print_line(&format!(
            "[run {}/{}] {} on {threads} thread{} ({:.0}% of the steps done, ETA {eta})",
            k + 1,
            self.specs.len(),
            self.specs[k].name,
            if threads == 1 { "" } else { "s" },
            100.0 * self.done / self.total
        ));
    }

    fn finished(&mut self, k: usize, result: &RunResult, seconds: f64) {
        let c = cost(&self.specs[k]);
        self.done += c;
        if result.trained_now {
            self.trained += c;
            self.spent += seconds;
        }
        print_line(&format!(
            "      {}: {}",
            self.specs[k].name,
            result.report.one_line()
        ));
    }
}

/// What `focusflow study --dry-run` prints: every run of `plan` with its steps, the measured
/// seconds of one of its steps (the median of `probe_runs` after a warm-up, on a random batch
/// of its size: forward, loss and backward) on all the pool's threads, and, on a pool of two or
/// more threads, also with one copy per thread training at the same time on one thread each
/// (`--jobs` = threads); then the hours of both schedules and which finishes sooner. Trains
/// nothing and writes nothing.
pub fn dry_run(plan: &StudyPlan, probe_runs: usize) -> Result<String> {
    let data = Path::new("data");
    let runs = all_runs(plan, data);
    let specs: Vec<RunSpec> = runs.iter().map(|(_, s)| s.clone()).collect();
    let threads = rayon::current_num_threads();
    let (first, rest) = phases(&specs);
    let width = runs.iter().map(|(_, s)| s.name.len()).max().unwrap_or(3);
    let mut text = format!(
        "study `{}`: {} seeds, {} cells, {} runs (pre-training {} steps, fine-tuning {} steps)\n\
         seconds per step on {threads} threads (`all`) and with {threads} runs at a time on one \
         thread each (`1 of {threads}`)\n\
         {:<width$} {:>7} {:>8} {:>8} {:>7}\n",
        plan.name,
        plan.seeds,
        settings(plan).len(),
        runs.len(),
        plan.pretrain_steps,
        plan.finetune_steps,
        "run",
        "steps",
        "all",
        format!("1 of {threads}"),
        "hours"
    );
    // one probe per distinct config but for the seed: (config, seconds on all threads,
    // seconds on one thread beside threads - 1 other runs)
    let mut probed: Vec<(crate::train::config::Config, f64, Option<f64>)> = Vec::new();
    let (mut sequential, mut shared) = (Vec::new(), Vec::new());
    for (k, spec) in specs.iter().enumerate() {
        let mut key = spec.config.clone();
        key.global.seed = 0;
        let parallel = threads > 1 && rest.contains(&k);
        let (all, one) = match probed.iter().find(|(c, _, _)| *c == key) {
            Some((_, a, o)) => (*a, *o),
            None => {
                let a = median_train_seconds(&spec.config, probe_runs)?;
                let o = if parallel {
                    Some(concurrent_train_seconds(
                        &spec.config,
                        probe_runs,
                        threads,
                        1,
                    )?)
                } else {
                    None
                };
                probed.push((key, a, o));
                (a, o)
            }
        };
        let steps = spec.config.train.num_steps as f64;
        sequential.push(steps * all);
        shared.push(steps * one.unwrap_or(all));
        let one = one.map_or("-".into(), |o| format!("{o:.3}"));
        text += &format!(
            "{:<width$} {steps:>7} {all:>8.3} {one:>8} {:>7.2}\n",
            spec.name,
            steps * all / 3600.0
        );
    }
    let alone: f64 = first.iter().map(|&k| sequential[k]).sum();
    let one_at_a_time = sequential.iter().sum::<f64>() / 3600.0;
    text += &format!(
        "total: {one_at_a_time:.1} hours one run at a time on {threads} threads (forward, loss and \
         backward of each step; the optimizer update and data loading add a few percent)\n"
    );
    if threads > 1 {
        let rest_seconds: Vec<f64> = rest.iter().map(|&k| shared[k]).collect();
        let jobs_hours = (alone + makespan(&rest_seconds, threads)) / 3600.0;
        let verdict = if jobs_hours < one_at_a_time {
            format!("`--jobs {threads}` finishes sooner")
        } else {
            "`--jobs 1` (the default) finishes sooner".into()
        };
        text += &format!(
            "total: {jobs_hours:.1} hours with --jobs {threads} (the pre-training alone on \
             {threads} threads, then {threads} runs at a time on one thread each): {verdict}\n"
        );
    }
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
        // the main table over every seed, then the split table's own cells, then the loss
        // table's
        let runs = all_runs(&StudyPlan::paper(), Path::new("d"));
        let order: Vec<&str> = runs[1..17].iter().map(|(_, s)| s.name.as_str()).collect();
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
                "seed1/raft-mix",
                "seed1/focusraft-lp",
                "seed2/raft-mix",
                "seed2/focusraft-lp",
                "seed3/raft-mix",
                "seed3/focusraft-lp",
                "seed1/raft-cpcl-mu31",
            ]
        );
    }
}
