//! `focusflow study --jobs 2` on 2 threads: the pre-training trains on both threads, then two
//! fine-tunes at a time on one thread each; `RUN/threads.log` says so, and each fine-tune's
//! numbers are those of the same config trained alone by `focusflow train` on one thread
//! (training beside another run changes no number). `--jobs` beyond the threads is refused.
//! `--report` on the same folder reports the finished runs only, each row with its count.

use std::path::Path;
use std::process::{Command, Output, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_focusflow");

fn focusflow(args: &[&str], threads: usize) -> Output {
    Command::new(BIN)
        .args(args)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .expect("focusflow runs")
}

fn ok(args: &[&str], threads: usize) {
    let out = focusflow(args, threads);
    assert!(
        out.status.success(),
        "focusflow {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn parallel_fine_tunes_train_the_numbers_of_a_lone_one_thread_run() {
    let root = tempfile::tempdir().expect("temp dir");
    let out = root.path().join("study");
    let out_arg = out.display().to_string();
    ok(
        &[
            "study", "--quick", "--seeds", "1", "--jobs", "2", "--out", &out_arg,
        ],
        2,
    );
    let runs = out.join("runs");
    assert_eq!(
        read(&runs.join("pretrain/threads.log")),
        "from step 0: 2 threads\n"
    );
    let cells: Vec<_> = std::fs::read_dir(runs.join("seed1"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(cells.len() > 2, "the quick plan has several cells");
    for cell in &cells {
        assert_eq!(
            read(&cell.join("threads.log")),
            "from step 0: 1 thread\n",
            "{cell:?}"
        );
    }
    for name in ["raft-lp", "focusraft-mix"] {
        let cell = runs.join("seed1").join(name);
        let alone = root.path().join(format!("alone-{name}"));
        let config = cell.join("config.toml").display().to_string();
        ok(
            &[
                "train",
                "--config",
                &config,
                "--out",
                &alone.display().to_string(),
            ],
            1,
        );
        let (a, b) = (
            read(&cell.join("metrics.jsonl")),
            read(&alone.join("metrics.jsonl")),
        );
        assert!(a.lines().count() > 1, "{name} trained steps");
        assert_eq!(a, b, "{name}: the study's run and the lone one differ");
    }
    // a run not finished (no validation.json) is left out of `--report`'s tables
    std::fs::remove_file(runs.join("seed1/raft-lp/validation.json")).unwrap();
    let res = Command::new(BIN)
        .args([
            "study", "--quick", "--seeds", "1", "--report", "--out", &out_arg,
        ])
        .output()
        .expect("focusflow runs");
    let said = String::from_utf8_lossy(&res.stdout);
    let planned = cells.len();
    assert!(
        said.contains(&format!("report of {} of {planned} cell runs", planned - 1)),
        "{said}"
    );
    let md = read(&out.join("study.md"));
    assert!(md.contains("| 0/1 |") && md.contains("| 1/1 |"), "{md}");
}

#[test]
fn more_jobs_than_threads_are_refused_in_one_line() {
    let root = tempfile::tempdir().expect("temp dir");
    let out = root.path().join("study").display().to_string();
    let res = focusflow(&["study", "--quick", "--jobs", "3", "--out", &out], 2);
    assert!(!res.status.success());
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("--jobs 3") && err.contains("2 threads"),
        "{err}"
    );
}
