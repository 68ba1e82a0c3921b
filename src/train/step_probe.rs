//! Timing one step of a model on a random batch: `focusflow bench model` and the study's
//! `--dry-run` cost estimate. A step here is the forward pass, the training loss and the
//! backward pass (what dominates a training step); the optimizer update and data loading are
//! not in it.

use std::time::Instant;

use anyhow::Result;
use ndarray::{Array4, ArrayD, IxDyn};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::Config;
use super::model::FlowModel;
use super::trainer::prediction_loss;
use crate::autograd::Tape;
use crate::losses::FlowTarget;

/// A seeded random batch: two frames with values in 0..255, a key-point mask (1% of pixels at
/// 255), a flow target in -5..5 px, everything valid.
pub struct ProbeBatch {
    pub img1: Array4<f32>,
    pub img2: Array4<f32>,
    pub mask: Array4<f32>,
    pub target: FlowTarget<f32>,
}

impl ProbeBatch {
    /// `n` pairs of `h` x `w`.
    pub fn random(n: usize, h: usize, w: usize) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut img =
            || Array4::from_shape_simple_fn((n, 3, h, w), || rng.gen_range(0.0..255.0f32));
        let (img1, img2) = (img(), img());
        let mask = Array4::from_shape_simple_fn((n, 1, h, w), || {
            if rng.gen_bool(0.01) {
                255.0f32
            } else {
                0.0
            }
        });
        let flow = Array4::from_shape_simple_fn((n, 2, h, w), || rng.gen_range(-5.0..5.0f32));
        let target = FlowTarget::new(flow.into_dyn(), ArrayD::ones(IxDyn(&[n, h, w])))
            .map_err(anyhow::Error::msg)?;
        Ok(ProbeBatch {
            img1,
            img2,
            mask,
            target,
        })
    }
}

/// Seconds of one forward pass without a tape, `iters` refinement iterations.
pub fn infer_seconds(model: &FlowModel, batch: &ProbeBatch, iters: usize) -> Result<f64> {
    let start = Instant::now();
    let tape = Tape::no_grad();
    let ctx = model.store.ctx(&tape, false);
    model.predict(&ctx, &batch.img1, &batch.img2, Some(&batch.mask), iters)?;
    Ok(start.elapsed().as_secs_f64())
}

/// Seconds of one forward pass, `config`'s training loss and the backward pass.
pub fn train_seconds(config: &Config, model: &FlowModel, batch: &ProbeBatch) -> Result<f64> {
    let start = Instant::now();
    let tape = Tape::new();
    let ctx = model.store.ctx(&tape, true);
    let pred = model.predict(
        &ctx,
        &batch.img1,
        &batch.img2,
        Some(&batch.mask),
        config.model.iters,
    )?;
    let loss = prediction_loss(config, &pred, &batch.target, Some(&batch.mask))?;
    drop(pred);
    std::hint::black_box(loss.backward());
    Ok(start.elapsed().as_secs_f64())
}

/// The median of `runs` training steps of `config`'s model at its batch and crop size, after
/// one warm-up step.
pub fn median_train_seconds(config: &Config, runs: usize) -> Result<f64> {
    let model = FlowModel::from_config(config)?;
    let [h, w] = config.train.image_size;
    let batch = ProbeBatch::random(config.train.batch_size, h, w)?;
    train_seconds(config, &model, &batch)?;
    let mut t: Vec<f64> = (0..runs.max(1))
        .map(|_| train_seconds(config, &model, &batch))
        .collect::<Result<_>>()?;
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}

/// The median seconds of a training step of `config` when `jobs` copies of it train at the
/// same time, each on a pool of its own with `threads` threads (what a study's `--jobs`
/// does): the mean over the copies of each one's median of `runs` steps after a warm-up.
pub fn concurrent_train_seconds(
    config: &Config,
    runs: usize,
    jobs: usize,
    threads: usize,
) -> Result<f64> {
    let medians: Vec<Result<f64>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..jobs)
            .map(|_| {
                scope.spawn(move || {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()?;
                    pool.install(|| median_train_seconds(config, runs))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| anyhow::bail!("a probe thread panicked"))
            })
            .collect()
    });
    let medians: Vec<f64> = medians.into_iter().collect::<Result<_>>()?;
    Ok(medians.iter().sum::<f64>() / medians.len().max(1) as f64)
}
