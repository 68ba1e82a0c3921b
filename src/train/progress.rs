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
    fn thread_records_append_a_line_per_invocation() {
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
        let text = std::fs::read_to_string(dir.join("threads.log")).unwrap();
        assert_eq!(text, "from step 0: 3 threads\nfrom step 250: 1 thread\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
