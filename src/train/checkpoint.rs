//! Checkpoints that survive a kill at any moment.
//!
//! A checkpoint is a folder `RUN/ckpt-<step>/` holding `weights.safetensors` (the model as
//! the official model's `state_dict()`, [`FlowModel::official_state_dict`]: PyTorch loads it
//! with `load_state_dict(strict=True)`), `optimizer.safetensors` (AdamW's moments and step counts) and
//! `state.json` (the step). It is written in full and synced, then `RUN/latest` is replaced
//! atomically to name it, then older checkpoint folders are removed. A kill before the swap
//! leaves the previous checkpoint named by `latest`; a kill after it leaves the new one.
//! Everything else a resumed run needs (which batch, which augmentation and noise draws, the
//! learning rate) is derived from the step number, so it needs no saving. `RUN/metrics.jsonl`
//! is cut back to the checkpoint's step on resume ([`trim_metrics`]): the steps a killed run
//! logged after its last checkpoint are run, and logged, again.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::atomic::write_atomic;
use super::model::FlowModel;
use crate::autograd::optim::Optimizer;
use crate::autograd::params::write_safetensors;

/// What `state.json` records.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    /// Optimizer steps completed.
    pub step: usize,
    /// Model name, checked on resume.
    pub model: String,
}

const LATEST: &str = "latest";

/// Writes a checkpoint of `model` and `optimizer` at `state.step` under `run`.
pub fn save(
    run: &Path,
    model: &FlowModel,
    optimizer: &dyn Optimizer<f32>,
    state: &TrainState,
) -> Result<PathBuf> {
    let name = format!("ckpt-{:08}", state.step);
    let dir = run.join(&name);
    if dir.exists() {
        fs::remove_dir_all(&dir).with_context(|| format!("removing stale {}", dir.display()))?;
    }
    fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let weights = dir.join("weights.safetensors");
    write_safetensors(&weights, &model.official_state_dict(), &Default::default())
        .with_context(|| format!("writing {}", weights.display()))?;
    let optim = dir.join("optimizer.safetensors");
    optimizer
        .save_state(&optim)
        .with_context(|| format!("writing {}", optim.display()))?;
    for f in [&weights, &optim] {
        fs::File::open(f)
            .and_then(|f| f.sync_all())
            .with_context(|| format!("syncing {}", f.display()))?;
    }
    write_atomic(
        &dir.join("state.json"),
        serde_json::to_string_pretty(state)?.as_bytes(),
    )?;
    write_atomic(&run.join(LATEST), name.as_bytes())
        .context("updating the latest-checkpoint pointer")?;
    for entry in fs::read_dir(run)?.flatten() {
        let n = entry.file_name().to_string_lossy().to_string();
        if n.starts_with("ckpt-") && n != name {
            let _ = fs::remove_dir_all(entry.path());
        }
    }
    Ok(dir)
}

/// Keeps the lines of `RUN/metrics.jsonl` of steps `1..=step` (all of them for a resumed run at
/// `step`, none for a fresh one) and drops the rest, including a line cut short by a kill; the
/// file is replaced atomically. Whether a run was interrupted then leaves no trace in it.
pub fn trim_metrics(run: &Path, step: usize) -> Result<()> {
    let path = run.join("metrics.jsonl");
    let text = match fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut kept = String::new();
    for line in text.split_inclusive('\n').filter(|l| l.ends_with('\n')) {
        let row: Option<serde_json::Value> = serde_json::from_str(line).ok();
        let at = row
            .as_ref()
            .and_then(|r| r.get("step"))
            .and_then(|s| s.as_u64());
        if at.is_some_and(|s| s >= 1 && s <= step as u64) {
            kept.push_str(line);
        }
    }
    write_atomic(&path, kept.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// The folder of the last complete checkpoint of `run`, if any.
pub fn latest(run: &Path) -> Result<Option<PathBuf>> {
    let pointer = run.join(LATEST);
    if !pointer.exists() {
        return Ok(None);
    }
    let name =
        fs::read_to_string(&pointer).with_context(|| format!("reading {}", pointer.display()))?;
    let dir = run.join(name.trim());
    anyhow::ensure!(
        dir.join("state.json").is_file(),
        "{}: names {}, which has no state.json (a damaged run folder)",
        pointer.display(),
        dir.display()
    );
    Ok(Some(dir))
}

/// Restores weights and optimizer from checkpoint folder `dir`; returns its state. Weights
/// under the official names and under the store's own (older checkpoints) both load.
pub fn restore(
    dir: &Path,
    model: &FlowModel,
    optimizer: &mut dyn Optimizer<f32>,
) -> Result<TrainState> {
    let store = &model.store;
    let name = &model.name;
    let state_path = dir.join("state.json");
    let text = fs::read_to_string(&state_path)
        .with_context(|| format!("reading {}", state_path.display()))?;
    let state: TrainState = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a focusflow checkpoint state", state_path.display()))?;
    anyhow::ensure!(
        state.model == *name,
        "{}: a checkpoint of `{}`, but the config builds `{name}`",
        dir.display(),
        state.model
    );
    let weights = dir.join("weights.safetensors");
    model.load_strict(&weights)?;
    let optim = dir.join("optimizer.safetensors");
    optimizer
        .load_state(&optim, store)
        .with_context(|| format!("loading {}", optim.display()))?;
    Ok(state)
}
