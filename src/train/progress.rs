//! A training run's progress: on a terminal a bar named after the run folder (the bars of
//! runs that train at the same time, as a study's `--jobs`, share one screen area and do not
//! overwrite each other), and on a log file a line at every checkpoint with the steps done,
//! the speed and the ETA. Also `RUN/threads.log`, the thread count each stretch of a run
//! trained on: a run's numbers depend on it ([docs/determinism.md](../../docs/determinism.md)).

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::sync::OnceLock;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// The screen area every run's bar is drawn in.
fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(MultiProgress::new)
}

/// Prints `line` to stdout above the bars of runs training now (on a terminal a plain
/// `println!` would be drawn over by them).
pub fn print_line(line: &str) {
    if std::io::stderr().is_terminal() && !bars().is_hidden() {
        bars().suspend(|| println!("{line}"));
    } else {
        println!("{line}");
    }
}

/// The progress of one invocation of a run, from step `first` of `total`.
pub struct Progress {
    bar: ProgressBar,
    name: String,
    /// Whether checkpoints print a line (progress on, stderr not a terminal).
    log_lines: bool,
    started: Instant,
    first: usize,
    total: usize,
}

impl Progress {
    /// Progress of `run` (shown only if `show`), `first` of `total` steps done.
    pub fn new(show: bool, run: &Path, first: usize, total: usize) -> Self {
        let name = run_name(run);
        let terminal = std::io::stderr().is_terminal();
        let bar = if show && terminal {
            let bar = bars().add(ProgressBar::new(total as u64));
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix} {bar:30} {pos}/{len} steps  {per_sec}  eta {eta}  {msg}",
                )
                .expect("valid template"),
            );
            bar.set_prefix(name.clone());
            bar.set_position(first as u64);
            bar
        } else {
            ProgressBar::hidden()
        };
        Progress {
            bar,
            name,
            log_lines: show && !terminal,
            started: Instant::now(),
            first,
            total,
        }
    }

    /// One step done; `message` is shown beside the bar.
    pub fn step(&self, message: String) {
        self.bar.set_message(message);
        self.bar.inc(1);
    }

    /// A line above the bar (on a log file: a line).
    pub fn println(&self, line: &str) {
        if self.log_lines {
            eprintln!("{}: {line}", self.name);
        } else {
            self.bar.println(format!("{}: {line}", self.name));
        }
    }

    /// A checkpoint was written after `done` steps: on a log file, a line with the speed of
    /// this invocation and the ETA of the run.
    pub fn checkpoint(&self, done: usize) {
        let trained = done.saturating_sub(self.first);
        if !self.log_lines || trained == 0 {
            return;
        }
        let per_step = self.started.elapsed().as_secs_f64() / trained as f64;
        let eta_min = per_step * self.total.saturating_sub(done) as f64 / 60.0;
        eprintln!(
            "{}: step {done}/{}  {per_step:.2} s/step  eta {eta_min:.0} min",
            self.name, self.total
        );
    }

    /// Removes the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// The run folder's name with its parent (`seed1/raft-lp`), as a study names its runs.
fn run_name(run: &Path) -> String {
    let mut parts: Vec<String> = run
        .components()
        .rev()
        .take(2)
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    parts.reverse();
    parts.join("/")
}

/// Appends `from step S: T threads` to `RUN/threads.log` (a line per invocation; a line
/// holds from its step on, until a later line's step).
pub fn record_threads(run: &Path, first_step: usize) -> Result<()> {
    let path = run.join("threads.log");
    let threads = rayon::current_num_threads();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    let plural = if threads == 1 { "" } else { "s" };
    writeln!(f, "from step {first_step}: {threads} thread{plural}")
        .with_context(|| format!("writing {}", path.display()))
}

/// The thread count of each stretch of steps `RUN/threads.log` records, as `(from_step,
/// threads)` in the order written (empty when there is no file).
pub fn recorded_threads(run: &Path) -> Result<Vec<(usize, usize)>> {
    let path = run.join("threads.log");
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let parsed = l
                .strip_prefix("from step ")
                .and_then(|r| r.strip_suffix(" threads").or(r.strip_suffix(" thread")))
                .and_then(|r| r.split_once(": "))
                .and_then(|(s, t)| Some((s.parse().ok()?, t.parse().ok()?)));
            parsed.with_context(|| {
                format!("{}: `{l}` is not `from step S: T threads`", path.display())
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_folder_with_its_parent() {
        assert_eq!(
            run_name(Path::new("/a/runs/seed1/raft-lp")),
            "seed1/raft-lp"
        );
        assert_eq!(run_name(Path::new("run")), "run");
    }

    #[test]
    fn thread_records_read_back_in_order_and_bad_lines_are_named() {
        let dir = std::env::temp_dir().join(format!("ff-threads-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        pool.install(|| record_threads(&dir, 0)).unwrap();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        one.install(|| record_threads(&dir, 250)).unwrap();
        assert_eq!(recorded_threads(&dir).unwrap(), [(0, 3), (250, 1)]);
        std::fs::write(dir.join("threads.log"), "from step x: 2 threads\n").unwrap();
        let err = recorded_threads(&dir).unwrap_err().to_string();
        assert!(
            err.contains("threads.log") && err.contains("from step x"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
