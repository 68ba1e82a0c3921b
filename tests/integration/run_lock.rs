//! One process per run folder, with the built binary: a second `focusflow train --out same`
//! is refused at once (one line naming the folder and the holder's pid) while the first goes
//! on; after the first is killed with SIGKILL, its lock is stale and `--resume` takes it over
//! and finishes the run; `study` and `demo` refuse a folder another process holds.

use std::ffi::OsStr;
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use focusflow::train::run_lock::{RunLock, LOCK_FILE};

const BIN: &str = env!("CARGO_BIN_EXE_focusflow");
const STEPS: usize = 100;

fn focusflow<S: AsRef<OsStr>>(args: &[S]) -> Command {
    let mut cmd = Command::new(BIN);
    cmd.args(args)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    cmd
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `train` on the tiny RAFT config, cheap: 32x48 crops, 2 iterations, no validation.
fn train_args(data: &Path, run: &Path) -> Vec<String> {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/tiny/raft.toml");
    let mut args: Vec<String> = ["train", "--config", config, "--out"]
        .map(String::from)
        .into();
    args.push(run.display().to_string());
    for set in [
        format!("TRAIN.DATA_ROOT={}", data.display()),
        format!("TRAIN.NUM_STEPS={STEPS}"),
        "TRAIN.CHECKPOINT_FREQ=2".into(),
        "TRAIN.IMAGE_SIZE=[32, 48]".into(),
        "TRAIN.VAL_FREQ=0".into(),
        "MODEL.ITERS=2".into(),
    ] {
        args.push("--set".into());
        args.push(set);
    }
    args
}

fn logged_steps(run: &Path) -> Vec<u64> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|row| row["step"].as_u64().expect("step"))
        .collect()
}

/// The one line of a refusal: it names `folder` and `pid`.
fn assert_refused(out: &Output, folder: &Path, pid: u32) {
    assert!(!out.status.success(), "the second process was not refused");
    let text = stderr(out);
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line expected:\n{text}");
    assert!(
        lines[0].contains(&folder.display().to_string())
            && lines[0].contains(&format!("process {pid}")),
        "{text}"
    );
}

#[test]
fn a_second_train_is_refused_and_a_killed_run_resumes_past_its_stale_lock() {
    let root = tempfile::tempdir().expect("temp dir");
    let data = root.path().join("data");
    let mut synth: Vec<String> = [
        "synth", "chairs", "--pairs", "24", "--height", "64", "--width", "96", "--masks", "orb",
        "--out",
    ]
    .map(String::from)
    .into();
    synth.push(data.display().to_string());
    let out = focusflow(&synth).output().expect("synth runs");
    assert!(out.status.success(), "synth: {}", stderr(&out));

    let run = root.path().join("run");
    let mut first = focusflow(&train_args(&data, &run))
        .stderr(Stdio::null())
        .spawn()
        .expect("focusflow train starts");
    let start = Instant::now();
    // past the first checkpoint (step 2), so the resumed run continues from one
    while logged_steps(&run).len() < 3 {
        assert!(start.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(5));
    }
    let config_before = std::fs::read(run.join("config.toml")).expect("config.toml");
    let second = focusflow(&train_args(&data, &run))
        .output()
        .expect("second train runs");
    assert!(
        first.try_wait().expect("status").is_none(),
        "the first run ended before the second was refused; the test needs more steps"
    );
    assert_refused(&second, &run, first.id());
    assert_eq!(
        std::fs::read(run.join("config.toml")).unwrap(),
        config_before,
        "the refused process wrote into the folder"
    );

    first.kill().expect("SIGKILL");
    assert_eq!(first.wait().expect("reaped").signal(), Some(9));
    let left = std::fs::read_to_string(run.join(LOCK_FILE)).expect("the lock file stays");
    assert_eq!(left.trim(), first.id().to_string());

    let mut resume = train_args(&data, &run);
    resume.push("--resume".into());
    let out = focusflow(&resume).output().expect("resume runs");
    let text = stderr(&out);
    assert!(out.status.success(), "resume: {text}");
    assert!(
        text.contains(&format!("stale lock of process {}", first.id())),
        "{text}"
    );
    let steps = logged_steps(&run);
    assert_eq!(
        steps,
        (1..=STEPS as u64).collect::<Vec<_>>(),
        "one row per step"
    );
    assert!(
        !run.join(LOCK_FILE).exists(),
        "a finished run leaves no lock"
    );
}

#[test]
fn study_and_demo_refuse_a_held_folder() {
    let root = tempfile::tempdir().expect("temp dir");
    // study and demo name the folder made absolute
    let out = root.path().canonicalize().unwrap().join("held");
    std::fs::create_dir_all(&out).unwrap();
    let lock = RunLock::acquire(&out).expect("the test takes the folder");
    let me = std::process::id();
    let dir = out.display().to_string();
    for args in [
        vec!["study", "--quick", "--out", dir.as_str()],
        vec!["demo", "--quick", "--out", dir.as_str()],
    ] {
        let res = focusflow(&args).output().expect("focusflow runs");
        assert_refused(&res, &out, me);
    }
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        1,
        "nothing but the lock file was written"
    );
    drop(lock);
}
