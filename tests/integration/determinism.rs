//! Training is reproducible with the built binary (see `docs/determinism.md`): on 2 threads,
//! three runs of one config write byte-identical `metrics.jsonl` files, and a run killed with
//! SIGKILL after its first checkpoint and continued with `--resume` writes that same file; the
//! final checkpoints (weights and AdamW state) are identical too.
//! Separate processes, because what made runs differ (sums whose grouping followed rayon's
//! work stealing, rows logged twice after a resume) never shows inside one test process.

use std::ffi::OsStr;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_focusflow");
const STEPS: usize = 8;
const CHECKPOINT_FREQ: usize = 3;
/// The killed run is stopped once it has logged this many steps: after the checkpoint of step
/// 3, so the resumed run must drop the rows of steps 4 and 5 and repeat them.
const KILL_AFTER: usize = 5;

fn focusflow<S: AsRef<OsStr>>(args: &[S]) -> Command {
    let mut cmd = Command::new(BIN);
    cmd.args(args)
        .env("RAYON_NUM_THREADS", "2")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    cmd
}

fn run_ok<S: AsRef<OsStr> + std::fmt::Debug>(args: &[S]) {
    let out = focusflow(args).output().expect("focusflow runs");
    assert!(
        out.status.success(),
        "focusflow {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The `train` arguments of every run: the repository's tiny RAFT config on 64x96 crops.
fn train_args(data: &Path, run: &Path) -> Vec<String> {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/tiny/raft.toml");
    let mut args: Vec<String> = ["train", "--config", config, "--out"]
        .map(String::from)
        .into();
    args.push(run.display().to_string());
    for set in [
        format!("TRAIN.DATA_ROOT={}", data.display()),
        format!("TRAIN.NUM_STEPS={STEPS}"),
        format!("TRAIN.CHECKPOINT_FREQ={CHECKPOINT_FREQ}"),
        "TRAIN.IMAGE_SIZE=[64, 96]".into(),
        "TRAIN.VAL_FREQ=0".into(),
    ] {
        args.push("--set".into());
        args.push(set);
    }
    args
}

/// Panics unless the last checkpoints (weights and optimizer state) of `a` and `b` are the same
/// bytes.
fn same_checkpoint(a: &Path, b: &Path, what: &str) {
    for file in ["weights.safetensors", "optimizer.safetensors", "state.json"] {
        let read = |run: &Path| {
            let path = run.join(format!("ckpt-{STEPS:08}")).join(file);
            std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        };
        let (x, y) = (read(a), read(b));
        let first = x.iter().zip(&y).position(|(p, q)| p != q);
        assert!(
            x == y,
            "{what}: {file} differs ({} and {} bytes, first difference at {first:?})",
            x.len(),
            y.len()
        );
    }
}

fn metrics(run: &Path) -> String {
    std::fs::read_to_string(run.join("metrics.jsonl")).expect("metrics.jsonl")
}

/// `(step, loss bits)` of every row: what must match, bit for bit.
fn losses(text: &str) -> Vec<(u64, u64)> {
    text.lines()
        .map(|l| {
            let row: serde_json::Value = serde_json::from_str(l).expect("a JSON row");
            let step = row["step"].as_u64().expect("step");
            (step, row["loss"].as_f64().expect("loss").to_bits())
        })
        .collect()
}

#[test]
fn runs_and_a_killed_resumed_run_write_identical_metrics() {
    let root = tempfile::tempdir().expect("temp dir");
    let data = root.path().join("data");
    let synth = [
        "synth", "chairs", "--pairs", "24", "--height", "64", "--width", "96",
    ];
    let mut args: Vec<String> = synth.map(String::from).into();
    args.extend(["--masks".into(), "orb".into(), "--out".into()]);
    args.push(data.display().to_string());
    run_ok(&args);

    let runs: Vec<PathBuf> = (0..3)
        .map(|i| root.path().join(format!("run{i}")))
        .collect();
    let mut texts = Vec::new();
    for run in &runs {
        run_ok(&train_args(&data, run));
        texts.push(metrics(run));
    }
    let first = &texts[0];
    let rows = losses(first);
    assert_eq!(rows.len(), STEPS);
    assert!(rows
        .iter()
        .zip(1..)
        .all(|(&(step, loss), i)| step == i && f64::from_bits(loss).is_finite()));
    for (i, text) in texts.iter().enumerate().skip(1) {
        assert_eq!(losses(text), rows, "run {i}: losses differ from run 0");
        assert_eq!(text, first, "run {i}: metrics.jsonl differs from run 0");
        same_checkpoint(&runs[i], &runs[0], &format!("run {i}"));
    }

    let killed = root.path().join("killed");
    let mut child = focusflow(&train_args(&data, &killed))
        .stderr(Stdio::null())
        .spawn()
        .expect("focusflow train starts");
    let start = Instant::now();
    while std::fs::read_to_string(killed.join("metrics.jsonl")).map_or(0, |t| t.lines().count())
        < KILL_AFTER
    {
        assert!(start.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().expect("SIGKILL");
    let status = child.wait().expect("reaped");
    assert_eq!(status.signal(), Some(9), "killed mid-run, not finished");
    let logged = losses(&metrics(&killed)).len();
    assert!(
        (KILL_AFTER..STEPS).contains(&logged),
        "killed after {logged} steps"
    );
    let latest = std::fs::read_to_string(killed.join("latest")).expect("a checkpoint");
    let saved: usize = latest.trim()["ckpt-".len()..].parse().expect("ckpt-<step>");
    assert!(
        (CHECKPOINT_FREQ..=logged).contains(&saved),
        "checkpoint {saved}"
    );

    let mut resume = train_args(&data, &killed);
    resume.push("--resume".into());
    run_ok(&resume);
    let resumed = metrics(&killed);
    assert_eq!(losses(&resumed), rows, "resumed run: losses differ");
    assert_eq!(&resumed, first, "resumed run: metrics.jsonl differs");
    same_checkpoint(&killed, &runs[0], "resumed run");
}
