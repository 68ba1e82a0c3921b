//! Named training runs that build on each other (pre-train, then fine-tune from it), each a
//! normal run folder under one root, executed so that an interrupted sequence continues where
//! it stopped: a finished run (its `validation.json` written) is read back, not trained again;
//! a run with a checkpoint resumes from it (`--resume`); any other run starts fresh. Used by
//! `focusflow demo` and `focusflow study`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::eval::evaluate::EvalReport;
use crate::train::config::Config;
use crate::train::trainer::{train, StepRecord, TrainOptions};

/// One run: its folder name under the root, its config, and the run it starts from.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Folder name (unique within a plan).
    pub name: String,
    /// The run's config (`MODEL.LOAD_MODULE` is set from `parent`).
    pub config: Config,
    /// The run whose last checkpoint this one loads (`MODEL.LOAD_MODULE`), if any.
    pub parent: Option<String>,
}

/// What a finished run left.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// The run folder.
    pub dir: PathBuf,
    /// The final validation.
    pub report: EvalReport,
    /// Every step's record (of all invocations), read from `metrics.jsonl`.
    pub records: Vec<StepRecord>,
    /// Whether this call trained (false: read back from an earlier call).
    pub trained_now: bool,
}

/// `dir` created and made absolute, so the paths stored in run configs do not depend on how
/// the folder was spelled on the command line (a rerun with `./runs/demo` for `runs/demo`
/// continues the same runs).
pub fn run_root(dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    dir.canonicalize()
        .with_context(|| format!("resolving {}", dir.display()))
}

/// The config a spec trains with: its own, with `LOAD_MODULE` pointing at the parent's folder.
pub fn resolved_config(spec: &RunSpec, root: &Path) -> Config {
    let mut c = spec.config.clone();
    if let Some(p) = &spec.parent {
        c.model.load_module = root.join(p).to_string_lossy().into_owned();
    }
    c
}

/// Trains `spec` under `root` unless it finished before; resumes it if it was interrupted.
/// A folder that holds another config is an error (its results would not be this run's);
/// the configs are compared as values, so a key added since with its default (a newer binary)
/// still matches.
pub fn execute(spec: &RunSpec, root: &Path, progress: bool) -> Result<RunResult> {
    if let Some(result) = finished(spec, root)? {
        return Ok(result);
    }
    let dir = root.join(&spec.name);
    let config = resolved_config(spec, root);
    // the trainer drops the records of steps after the checkpoint, which it trains again
    let resume = crate::train::checkpoint::latest(&dir)?.is_some();
    let summary = train(
        &config,
        &TrainOptions {
            run: &dir,
            resume,
            progress,
            max_steps_now: None,
        },
    )
    .with_context(|| format!("run `{}`", spec.name))?;
    let report = summary
        .validation
        .with_context(|| format!("run `{}` has no validation split", spec.name))?;
    Ok(RunResult {
        records: read_records(&dir)?,
        dir,
        report,
        trained_now: true,
    })
}

/// `spec`'s run under `root` read back if it finished (its `validation.json` written), `None`
/// if it did not; an error if its folder holds another config.
pub fn finished(spec: &RunSpec, root: &Path) -> Result<Option<RunResult>> {
    let dir = root.join(&spec.name);
    let done = dir.join("validation.json");
    ensure_same_config(&dir, &resolved_config(spec, root), &spec.name)?;
    if !done.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&done).with_context(|| format!("reading {}", done.display()))?;
    let report = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a validation report", done.display()))?;
    Ok(Some(RunResult {
        records: read_records(&dir)?,
        dir,
        report,
        trained_now: false,
    }))
}

/// An error unless `dir` holds no `config.toml` or one whose values are `config`'s.
fn ensure_same_config(dir: &Path, config: &Config, name: &str) -> Result<()> {
    let saved = dir.join("config.toml");
    if !saved.exists() {
        return Ok(());
    }
    let text =
        std::fs::read_to_string(&saved).with_context(|| format!("reading {}", saved.display()))?;
    if toml::from_str::<Config>(&text).ok().as_ref() != Some(config) {
        bail!(
            "{} holds a run with another config than `{name}` has now; remove the folder or \
             choose another --out",
            dir.display()
        );
    }
    Ok(())
}

/// The step records of `dir/metrics.jsonl` (empty when there is none).
pub fn read_records(dir: &Path) -> Result<Vec<StepRecord>> {
    let path = dir.join("metrics.jsonl");
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l)
                .with_context(|| format!("{} line {}: not a step record", path.display(), i + 1))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_saved_config_matches_by_value_and_another_is_refused() {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut config = Config::default();
        config.train.num_steps = 7;
        assert!(
            ensure_same_config(dir.path(), &config, "r").is_ok(),
            "no saved config"
        );
        let text = toml::to_string(&config).expect("toml");
        // a key written by a newer binary with its default, missing from an older run's file
        let line = text
            .lines()
            .find(|l| l.starts_with("EXTRA_STEPS"))
            .expect("a SCHEDULER.EXTRA_STEPS line");
        let older = text.replace(&format!("{line}\n"), "");
        assert_ne!(older, text);
        std::fs::write(dir.path().join("config.toml"), older).expect("write");
        assert!(ensure_same_config(dir.path(), &config, "r").is_ok());
        config.train.num_steps = 8;
        let e = ensure_same_config(dir.path(), &config, "r").unwrap_err();
        assert!(format!("{e}").contains("another config than `r`"), "{e}");
    }
}
