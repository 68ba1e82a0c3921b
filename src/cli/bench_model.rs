//! `focusflow bench model`: seconds per forward pass (infer) or per forward + loss + backward
//! (train) of a whole network, the process's peak resident memory, and the step's distance to
//! the machine's limit: `gemm_gflop`, the FLOPs of the convolutions and matrix products one
//! step runs (2 per multiply-add, forward and backward; counted as they run), `gflops` that
//! over the median step time, `sgemm_gflops` a 1024^3 sgemm's rate on the same threads
//! (measured before and after the step runs, averaged), and `peak_fraction` their ratio.

use crate::train::config::Config;
use crate::train::model::FlowModel;
use crate::train::step_probe::{infer_seconds, train_seconds, ProbeBatch};
use anyhow::Result;
use clap::{Args, ValueEnum};

/// What is timed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// One forward pass without a tape.
    Infer,
    /// Forward, the training loss (sequence, PWC multi-scale, or their mix), backward.
    Train,
}

/// Arguments of `focusflow bench model`.
#[derive(Args, Debug)]
pub struct ModelBenchArgs {
    /// Model name (raft, raft-small, focusraft, pwcnet, focuspwc, flowformer-lite, ...).
    #[arg(long, required_unless_present = "config", default_value = "")]
    pub model: String,
    /// A run's `config.toml` (a study cell's, say): its model, loss, iterations, batch size and
    /// crop, instead of `--model`, `--batch`, `--height`, `--width` and `--iters`.
    #[arg(long, conflicts_with_all = ["model", "batch", "height", "width", "iters"])]
    pub config: Option<std::path::PathBuf>,
    /// infer or train.
    #[arg(long, value_enum, default_value = "infer")]
    pub mode: Mode,
    /// Batch size.
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Image height (a multiple of 8; 64 for PWC-Net).
    #[arg(long, default_value_t = 368)]
    pub height: usize,
    /// Image width.
    #[arg(long, default_value_t = 496)]
    pub width: usize,
    /// Refinement iterations.
    #[arg(long, default_value_t = 12)]
    pub iters: usize,
    /// Timed runs after one warm-up (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// RAFT: the on-the-fly correlation (`MODEL.ALTERNATE_CORR`) instead of the all-pairs volume.
    #[arg(long)]
    pub alternate_corr: bool,
    /// FlowFormer / FocusFlowFormer encoders (`MODEL.ENCODER`): basic or twins.
    #[arg(long, default_value = "basic")]
    pub encoder: String,
}

/// Peak resident set size of this process in MB (Linux `VmHWM`), if known.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// The config of `--model` and the size options: the model's defaults.
fn named_config(a: &ModelBenchArgs) -> Config {
    let mut config = Config::default();
    let (name, small) = match a.model.as_str() {
        "raft-small" => ("raft", true),
        "focusraft-small" => ("focusraft", true),
        n => (n, false),
    };
    config.model.name = name.into();
    config.model.small = small;
    config.model.iters = a.iters;
    config.model.alternate_corr = a.alternate_corr;
    config.model.encoder = a.encoder.clone();
    config.train.batch_size = a.batch;
    config.train.image_size = [a.height, a.width];
    config
}

/// Runs the benchmark and prints one JSON line.
pub fn run(a: &ModelBenchArgs) -> Result<()> {
    anyhow::ensure!(
        a.runs >= 1 && a.batch >= 1,
        "--runs and --batch must be at least 1"
    );
    let (mut config, label) = match &a.config {
        Some(path) => (Config::load(path, &[])?, path.display().to_string()),
        None => (named_config(a), a.model.clone()),
    };
    let model = FlowModel::from_config(&config)?;
    if a.config.is_none() && model.uses_mask() {
        // a named model that reads key-point masks trains with the mix loss
        config.train.loss_type = "MixLoss".into();
    }
    let (n, [h, w]) = (config.train.batch_size, config.train.image_size);
    let iters = config.model.iters;
    let batch = ProbeBatch::random(n, h, w)?;
    let once = || -> Result<f64> {
        crate::autograd::profile::mark();
        match a.mode {
            Mode::Infer => infer_seconds(&model, &batch, iters),
            Mode::Train => train_seconds(&config, &model, &batch),
        }
    };
    // the sgemm peak before and after the step runs, so both see about the same load
    let mut peak = vec![super::bench_sgemm::sgemm_gflops(3)];
    crate::autograd::profile::take_flops();
    once()?;
    let flops = crate::autograd::profile::take_flops() as f64;
    let mut t: Vec<f64> = (0..a.runs).map(|_| once()).collect::<Result<_>>()?;
    t.sort_by(f64::total_cmp);
    peak.push(super::bench_sgemm::sgemm_gflops(3));
    let peak = peak.iter().sum::<f64>() / 2.0;
    let gflops = flops / t[t.len() / 2] / 1e9;
    let mode = if a.mode == Mode::Infer {
        "infer"
    } else {
        "train"
    };
    println!(
        "{{\"model\":\"{}\",\"encoder\":\"{}\",\"mode\":\"{mode}\",\"batch\":{n},\"height\":{h},\"width\":{w},\"iters\":{},\"median_s\":{:.4},\"min_s\":{:.4},\"max_s\":{:.4},\"peak_rss_mb\":{:.0},\"gemm_gflop\":{:.3},\"gflops\":{gflops:.1},\"sgemm_gflops\":{peak:.1},\"peak_fraction\":{:.3}}}",
        label,
        config.model.encoder,
        iters,
        t[t.len() / 2],
        t[0],
        t[t.len() - 1],
        peak_rss_mb().unwrap_or(f64::NAN),
        flops / 1e9,
        gflops / peak
    );
    if let Some(table) = crate::autograd::profile::report() {
        eprintln!("time by op over all runs (FOCUSFLOW_PROFILE):\n{table}");
    }
    if let Some(table) = crate::autograd::profile::conv_report() {
        eprintln!("conv2d by shape over all runs (FOCUSFLOW_PROFILE):\n{table}");
    }
    Ok(())
}
