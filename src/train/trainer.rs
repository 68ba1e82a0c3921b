//! `focusflow train`: RAFT/FocusFlow's training loop (`ff-raft/train.py`) on the CPU.
//!
//! Each step: a batch (seeded by step, so a resumed run draws the same batches), optional image
//! noise (`ADD_NOISE`), the forward pass, the loss of `TRAIN.LOSS_TYPE`, backward, a
//! non-finite check, `clip_grad_norm_(CLIP)`, AdamW, OneCycleLR. Metrics go to
//! `RUN/metrics.jsonl` (one JSON object per step), checkpoints to `RUN/ckpt-*` (see
//! [`checkpoint`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use ndarray::{Array4, ArrayD, Axis};
use serde::{Deserialize, Serialize};

use super::checkpoint::{self, TrainState};
use super::config::Config;
use super::data::{training_set, validation_set};
use super::model::{FlowModel, Prediction};
use super::noise::add_noise;
use super::predict::{eval_iters, evaluate};
use super::progress::{record_threads, Progress};
use super::pwc_loss::pwc_training_loss;
use super::run_lock::RunLock;
use crate::autograd::optim::{clip_grad_norm, AdamW, AdamWConfig, Anneal, OneCycleLr, Optimizer};
use crate::autograd::{Tape, Var};
use crate::data::loader::{Batch, Loader, LoaderConfig};
use crate::eval::evaluate::EvalReport;
use crate::eval::sets::EvalDataset;
use crate::losses::{Cpcl, CpclMode, FlowTarget, MixLoss, SequenceLoss};
use crate::nets::raft::layout::RaftLayout;

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepRecord {
    /// Step number (1-based: the number of updates done after it).
    pub step: usize,
    /// Training loss.
    #[serde(deserialize_with = "nan_if_null")]
    pub loss: f64,
    /// End-point error of the last prediction on the batch.
    #[serde(deserialize_with = "nan_if_null")]
    pub epe: f64,
    /// Learning rate used for this step.
    pub lr: f64,
    /// Gradient norm before clipping (NaN for a skipped step; JSON `null`).
    #[serde(deserialize_with = "nan_if_null")]
    pub grad_norm: f64,
    /// Whether the step was skipped (non-finite loss or gradient).
    pub skipped: bool,
}

/// JSON has no NaN: `serde_json` writes it as `null`, read back here as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// How a run ended.
pub struct TrainSummary {
    /// The run folder.
    pub run: PathBuf,
    /// Every step's record (of this invocation).
    pub records: Vec<StepRecord>,
    /// The final validation, if a validation set was configured.
    pub validation: Option<EvalReport>,
}

/// Options of one invocation.
pub struct TrainOptions<'a> {
    /// Run folder (created).
    pub run: &'a Path,
    /// Continue from the run's last checkpoint.
    pub resume: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// Stop after this many steps of this invocation (tests of resuming use it).
    pub max_steps_now: Option<usize>,
}

/// Trains the model of `config` and returns its records.
pub fn train(config: &Config, opts: &TrainOptions) -> Result<TrainSummary> {
    let t = &config.train;
    std::fs::create_dir_all(opts.run)
        .with_context(|| format!("creating run folder {}", opts.run.display()))?;
    // one process per run folder (held until this function returns; see `run_lock`)
    let _lock = RunLock::acquire_verbose(opts.run)?;
    std::fs::write(opts.run.join("config.toml"), toml::to_string(config)?)?;
    let model = FlowModel::from_config(config)?;
    let data = training_set(config, model.uses_mask() || t.loss_type != "EPELoss")?;
    let loader = Loader::new(
        &data,
        LoaderConfig {
            batch_size: t.batch_size,
            seed: config.global.seed,
            shuffle: true,
            drop_last: true,
        },
    );
    anyhow::ensure!(
        loader.num_batches() > 0,
        "the training set has {} pairs, fewer than TRAIN.BATCH_SIZE = {}",
        data.len(),
        t.batch_size
    );
    let mut optimizer = AdamW::<f32>::new(AdamWConfig {
        lr: config.optimizer.lr,
        weight_decay: config.optimizer.weight_decay,
        eps: config.optimizer.epsilon,
        ..AdamWConfig::default()
    });
    let mut first_step = 0;
    // A run killed before its first checkpoint resumes from the start.
    let resume_from = if opts.resume {
        checkpoint::latest(opts.run)?
    } else {
        None
    };
    if let Some(dir) = resume_from {
        first_step = checkpoint::restore(&dir, &model, &mut optimizer)?.step;
    } else {
        if opts.resume {
            eprintln!(
                "--resume: {} has no checkpoint yet; starting at step 0",
                opts.run.display()
            );
        }
        init_weights(config, &model)?;
    }
    if config.model.freeze_module {
        // after restoring too: a checkpoint does not record which tensors are frozen
        let n = model.freeze_for_prompt_tuning()?;
        println!(
            "      FREEZE_MODULE: {n} tensors frozen, {} parameters train",
            model.store.num_trainable()
        );
    }
    checkpoint::trim_metrics(opts.run, first_step)?;
    record_threads(opts.run, first_step)?;
    let mut schedule = one_cycle(config)?;
    schedule.step = first_step;

    let last = opts
        .max_steps_now
        .map_or(t.num_steps, |n| (first_step + n).min(t.num_steps));
    let bar = Progress::new(opts.progress, opts.run, first_step, t.num_steps);
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(opts.run.join("metrics.jsonl"))?;
    let mut records = Vec::new();
    for step in first_step..last {
        let epoch = (step / loader.num_batches()) as u64;
        let batch = loader.batch(epoch, step % loader.num_batches())?;
        let lr = schedule.lr();
        let record = train_step(config, &model, &mut optimizer, lr, batch, step)?;
        schedule.step().map_err(|e| anyhow::anyhow!("{e}"))?;
        writeln!(metrics, "{}", serde_json::to_string(&record)?)?;
        bar.step(format!(
            "loss {:.3}  epe {:.3}  lr {:.2e}",
            record.loss, record.epe, record.lr
        ));
        records.push(record);
        let done = step + 1;
        if (t.checkpoint_freq > 0 && done % t.checkpoint_freq == 0) || done == t.num_steps {
            let state = TrainState {
                step: done,
                model: model.name.clone(),
            };
            checkpoint::save(opts.run, &model, &optimizer, &state)?;
            bar.checkpoint(done);
        }
        if t.val_freq > 0 && done % t.val_freq == 0 && done != t.num_steps {
            if let Some(report) = validate(config, &model)? {
                bar.println(&format!("step {done}: {}", report.one_line()));
            }
        }
    }
    bar.finish();
    draw_loss_curve(opts.run)?;
    let validation = if last == t.num_steps {
        validate(config, &model)?
    } else {
        None
    };
    if let Some(v) = &validation {
        std::fs::write(
            opts.run.join("validation.json"),
            serde_json::to_string_pretty(v)?,
        )?;
    }
    Ok(TrainSummary {
        run: opts.run.to_path_buf(),
        records,
        validation,
    })
}

/// `LOAD_MODULE` (a weights file, or a previous stage's run folder) in the paper's modes: fine-tune (load what matches), branch init
/// (`LOAD_MODULE_TO_BRANCH`: also copy FFE into CFE). Prompt tuning (`FREEZE_MODULE`) is
/// [`FlowModel::freeze_for_prompt_tuning`], applied by [`train`] whether or not weights load.
fn init_weights(config: &Config, model: &FlowModel) -> Result<()> {
    let m = &config.model;
    if m.load_module.is_empty() {
        return Ok(());
    }
    let mut path = resolve(config, &m.load_module);
    if path.is_dir() {
        // a previous stage's run folder: its last checkpoint (multi-stage training)
        path = checkpoint::latest(&path)?
            .with_context(|| format!("MODEL.LOAD_MODULE: {} has no checkpoint", path.display()))?
            .join("weights.safetensors");
    }
    let loaded = model.load(&path, false)?;
    anyhow::ensure!(
        !loaded.is_empty(),
        "{}: no tensor matches {}",
        path.display(),
        model.name
    );
    println!(
        "      loaded {} of {} tensors of {} from {}",
        loaded.len(),
        model.store.names().len(),
        model.name,
        path.display()
    );
    if model.save_layout() != RaftLayout::FocusFlow {
        println!(
            "      checkpoints under {}'s names (TRAIN.SAVE_LAYOUT)",
            model.save_layout()
        );
    }
    if m.load_module_to_branch {
        let copied = model.copy_ffe_to_cfe()?;
        println!(
            "      LOAD_MODULE_TO_BRANCH: {} tensors copied",
            copied.len()
        );
    }
    Ok(())
}

/// Paths in a config are relative to the config's data root's parent folder unless absolute.
fn resolve(config: &Config, p: &str) -> PathBuf {
    let p = PathBuf::from(p);
    if p.is_absolute() || p.exists() {
        p
    } else {
        config
            .train
            .data_root
            .parent()
            .unwrap_or(Path::new("."))
            .join(p)
    }
}

fn one_cycle(config: &Config) -> Result<OneCycleLr> {
    // the official total is NUM_STEPS + 100 (`OneCycleLR(..., NUM_STEPS + 100, ...)` in
    // `ff-raft/train.py`); SCHEDULER.EXTRA_STEPS = 0 ends the cycle at the last step
    let mut s = OneCycleLr::raft(config.scheduler.lr, config.train.num_steps);
    s.total_steps = config.train.num_steps + config.scheduler.extra_steps;
    s.pct_start = config.scheduler.pct_start;
    s.anneal = if config.scheduler.anneal_strategy == "cos" {
        Anneal::Cos
    } else {
        Anneal::Linear
    };
    Ok(s)
}

/// The loss of `TRAIN.LOSS_TYPE` over all predictions.
pub fn training_loss(
    config: &Config,
    preds: &[Var<f32>],
    target: &FlowTarget<f32>,
    mask1: Option<&Array4<f32>>,
) -> Result<Var<f32>> {
    let t = &config.train;
    let sequence = SequenceLoss {
        gamma: t.loss_gamma,
        max_flow: t.max_flow,
    };
    let cpcl = Cpcl {
        kernel_size: t.loss_kernel_size,
        sigma: t.loss_sigma,
        mode: if t.cpcl_mode == "paper" {
            CpclMode::Paper
        } else {
            CpclMode::Official
        },
    };
    let mask = || {
        mask1
            .map(|m| m.clone().into_dyn())
            .context("TRAIN.LOSS_TYPE needs key-point masks (TRAIN.MASK_TYPE)")
    };
    Ok(match t.loss_type.as_str() {
        "EPELoss" => sequence.loss(preds, target),
        "CPCL" => cpcl.loss(preds, target, &mask()?, &sequence),
        "MixLoss" => MixLoss {
            sequence,
            cpcl,
            lambda: t.loss_lamda,
        }
        .loss(preds, target, &mask()?),
        other => bail!("TRAIN.LOSS_TYPE: unknown loss `{other}`"),
    })
}

/// The training loss of a prediction: PWC-Net's multi-scale loss
/// ([`pwc_training_loss`], in its input convention) for PWC-Net, else [`training_loss`].
pub fn prediction_loss(
    config: &Config,
    pred: &Prediction,
    target: &FlowTarget<f32>,
    mask1: Option<&Array4<f32>>,
) -> Result<Var<f32>> {
    match pred.convention {
        Some(convention) => pwc_training_loss(config, convention, &pred.multiscale, target, mask1),
        None => training_loss(config, &pred.flows, target, mask1),
    }
}

fn train_step(
    config: &Config,
    model: &FlowModel,
    optimizer: &mut AdamW<f32>,
    lr: f64,
    batch: Batch,
    step: usize,
) -> Result<StepRecord> {
    let (img1, img2) = if config.train.add_noise {
        add_noise(batch.img1, batch.img2, config.global.seed, step)
    } else {
        (batch.img1, batch.img2)
    };
    let target = FlowTarget::new(
        batch.flow.into_dyn(),
        batch.valid.index_axis(Axis(1), 0).to_owned().into_dyn(),
    )
    .map_err(anyhow::Error::msg)?;
    let tape = Tape::new();
    let ctx = model.store.ctx(&tape, true);
    let pred = model.predict(&ctx, &img1, &img2, batch.mask1.as_ref(), config.model.iters)?;
    let loss = prediction_loss(config, &pred, &target, batch.mask1.as_ref())?;
    let loss_value = loss.value().sum() as f64;
    let epe = batch_epe(
        pred.flows.last().expect("at least one prediction").value(),
        &target,
    );
    drop(pred);
    let skip = |why: String| -> Result<StepRecord> {
        if config.train.on_nonfinite == "stop" {
            bail!(
                "step {}: {why}; stopping (TRAIN.ON_NONFINITE = stop), the last checkpoint is kept",
                step + 1
            );
        }
        eprintln!("step {}: {why}; step skipped", step + 1);
        Ok(StepRecord {
            step: step + 1,
            loss: loss_value,
            epe,
            lr,
            grad_norm: f64::NAN,
            skipped: true,
        })
    };
    if !loss_value.is_finite() {
        return skip(format!("the loss is {loss_value}"));
    }
    let mut grads = ctx.into_gradients(loss.backward());
    if let Some((name, _)) = grads.iter().find(|(_, g)| g.iter().any(|v| !v.is_finite())) {
        return skip(format!("the gradient of {name} is not finite"));
    }
    let grad_norm = clip_grad_norm(&mut grads, config.train.clip);
    optimizer.set_lr(lr);
    optimizer.step(&model.store, &grads);
    Ok(StepRecord {
        step: step + 1,
        loss: loss_value,
        epe,
        lr,
        grad_norm,
        skipped: false,
    })
}

/// Mean EPE of a prediction over the supervised pixels (RAFT's training metric).
fn batch_epe(pred: &ArrayD<f32>, target: &FlowTarget<f32>) -> f64 {
    let epe = crate::losses::sequence::epe_map(pred, &target.flow);
    let mask = target.supervised(400.0).index_axis(Axis(1), 0).to_owned();
    let n = mask.sum();
    if n == 0.0 {
        return f64::NAN;
    }
    ((&epe * &mask).sum() / n) as f64
}

fn validate(config: &Config, model: &FlowModel) -> Result<Option<EvalReport>> {
    match validation_set(config)? {
        Some(set) => {
            let iters = eval_iters(config, EvalDataset::Chairs, None);
            Ok(Some(evaluate(model, &set, iters, false)?))
        }
        None => Ok(None),
    }
}

/// `RUN/loss_curve.png`: the training loss of every step in `RUN/metrics.jsonl` (all
/// invocations of a resumed run).
fn draw_loss_curve(run: &Path) -> Result<()> {
    let path = run.join("metrics.jsonl");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let points: Vec<(f64, f64)> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| Some((v["step"].as_f64()?, v["loss"].as_f64()?)))
        .collect();
    use crate::viz::plot::{line_plot, Plot, Series};
    let window = crate::viz::smooth::default_window(points.len());
    let series = [Series::new(&points, [40, 90, 200], "loss").smoothed(window)];
    let plot = Plot {
        title: "training loss",
        x_label: "step",
        y_label: "loss",
        log_y: false,
    };
    line_plot(&run.join("loss_curve.png"), &plot, &series)
        .with_context(|| format!("drawing {}", run.join("loss_curve.png").display()))
}
