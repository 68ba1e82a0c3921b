//! How a study spreads its runs over the cores (`focusflow study --jobs J`): the runs another
//! run starts from (the pre-training) one at a time on every thread, then the rest `J` at a
//! time, each on its own pool of `threads / J` threads.
//!
//! A run's thread count is a function of the plan and `J` only, never of timing, so a study
//! rerun with the same `--jobs` and `RAYON_NUM_THREADS` trains the same numbers (a run's
//! numbers depend on its thread count: docs/determinism.md). Two runs on one thread each keep
//! both cores busier than one run on two: many of a step's products are too small to split
//! well (docs/performance.md has the measurement).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc};

use anyhow::{bail, Context, Result};

use super::runs::{execute, RunResult, RunSpec};

/// `jobs` runs at a time on `threads` threads in all.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    pub jobs: usize,
    pub threads: usize,
}

impl Schedule {
    /// `jobs` at a time on the current pool's threads; an error unless 1 <= jobs <= threads.
    pub fn new(jobs: usize) -> Result<Self> {
        let threads = rayon::current_num_threads();
        if jobs == 0 || jobs > threads {
            bail!(
                "--jobs {jobs}: must be between 1 and the {threads} threads \
                 (RAYON_NUM_THREADS) the runs share"
            );
        }
        Ok(Schedule { jobs, threads })
    }

    /// The threads each run of the parallel phase trains on.
    pub fn threads_per_job(&self) -> usize {
        self.threads / self.jobs
    }
}

/// Indices of the runs that another run starts from (they run first, alone, on every thread)
/// and of the others, each in plan order.
pub fn phases(runs: &[RunSpec]) -> (Vec<usize>, Vec<usize>) {
    let is_parent = |r: &RunSpec| runs.iter().any(|o| o.parent.as_deref() == Some(&r.name));
    (0..runs.len()).partition(|&i| is_parent(&runs[i]))
}

/// The wall time of `seconds` (run times in plan order) on `jobs` workers, each taking the
/// next run when it is free: the parallel phase's length.
pub fn makespan(seconds: &[f64], jobs: usize) -> f64 {
    let mut free_at = vec![0.0f64; jobs.max(1)];
    for s in seconds {
        let first = free_at
            .iter_mut()
            .min_by(|a, b| a.total_cmp(b))
            .expect("at least one worker");
        *first += s;
    }
    free_at.into_iter().fold(0.0, f64::max)
}

/// A run's start (`Started`) or its end, with the seconds it took.
pub enum Event {
    Started(usize),
    Finished(usize, Box<Result<RunResult>>, f64),
}

/// Executes the runs `order` (indices into `runs`) `jobs` at a time, each on a pool of
/// `threads` threads, and calls `on_event` on this thread as runs start and finish. After the
/// first error no run starts, and it is returned at once: a run still training on another
/// worker goes on until the process ends (its last checkpoint lets a rerun resume it).
pub fn run_parallel(
    runs: &[RunSpec],
    order: &[usize],
    root: &Path,
    jobs: usize,
    threads: usize,
    mut on_event: impl FnMut(Event) -> Result<()>,
) -> Result<()> {
    let queue: Arc<Vec<(usize, RunSpec)>> =
        Arc::new(order.iter().map(|&i| (i, runs[i].clone())).collect());
    let next = Arc::new(AtomicUsize::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = mpsc::channel::<Event>();
    for _ in 0..jobs.min(order.len()) {
        let (queue, next, stop, tx) = (queue.clone(), next.clone(), stop.clone(), tx.clone());
        let root: PathBuf = root.to_path_buf();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .context("starting a run's thread pool")?;
        std::thread::spawn(move || {
            while !stop.load(Ordering::SeqCst) {
                let Some((i, spec)) = queue.get(next.fetch_add(1, Ordering::SeqCst)) else {
                    break;
                };
                if tx.send(Event::Started(*i)).is_err() {
                    break;
                }
                let started = std::time::Instant::now();
                let result = pool.install(|| execute(spec, &root, true));
                let took = started.elapsed().as_secs_f64();
                if tx
                    .send(Event::Finished(*i, Box::new(result), took))
                    .is_err()
                {
                    break;
                }
            }
        });
    }
    drop(tx);
    for event in rx {
        let failed = matches!(&event, Event::Finished(_, r, _) if r.is_err());
        let handled = on_event(event);
        if failed || handled.is_err() {
            stop.store(true, Ordering::SeqCst);
        }
        handled?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::config::Config;

    fn spec(name: &str, parent: Option<&str>) -> RunSpec {
        RunSpec {
            name: name.into(),
            config: Config::default(),
            parent: parent.map(Into::into),
        }
    }

    #[test]
    fn parents_run_first_and_the_rest_keep_their_order() {
        let runs = [
            spec("pretrain", None),
            spec("a", Some("pretrain")),
            spec("scratch", None),
            spec("b", Some("pretrain")),
        ];
        assert_eq!(phases(&runs), (vec![0], vec![1, 2, 3]));
    }

    #[test]
    fn makespan_is_greedy_list_scheduling() {
        assert_eq!(makespan(&[3.0, 1.0, 1.0, 1.0], 1), 6.0);
        // worker 1: 3; worker 2: 1 + 1 + 1
        assert_eq!(makespan(&[3.0, 1.0, 1.0, 1.0], 2), 3.0);
        // worker 1: 2 + 2; worker 2: 2
        assert_eq!(makespan(&[2.0, 2.0, 2.0], 2), 4.0);
        assert_eq!(makespan(&[], 2), 0.0);
    }

    #[test]
    fn more_jobs_than_threads_is_refused() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        pool.install(|| {
            assert_eq!(Schedule::new(2).unwrap().threads_per_job(), 1);
            assert_eq!(Schedule::new(1).unwrap().threads_per_job(), 2);
            for bad in [0, 3] {
                let err = Schedule::new(bad).unwrap_err().to_string();
                assert!(err.contains("--jobs") && err.contains("2 threads"), "{err}");
            }
        });
    }
}
