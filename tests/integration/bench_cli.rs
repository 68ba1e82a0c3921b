//! `focusflow bench model --config RUN/config.toml` times the run's own model, loss, batch,
//! crop and iterations (a study cell's step), not `--model`'s defaults.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_focusflow");

#[test]
fn bench_model_reads_sizes_from_a_config() {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/tiny/raft.toml");
    let out = Command::new(BIN)
        .args([
            "bench", "model", "--config", config, "--mode", "train", "--runs", "1",
        ])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("focusflow runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let row: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON line");
    // configs/tiny/raft.toml: RAFT-small, BATCH_SIZE 2, IMAGE_SIZE [96, 128], ITERS 6
    assert_eq!(row["batch"], 2);
    assert_eq!(
        (row["height"].clone(), row["width"].clone()),
        (96.into(), 128.into())
    );
    assert_eq!(row["iters"], 6);
    assert!(row["median_s"].as_f64().unwrap() > 0.0);
}
