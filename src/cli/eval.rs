//! `focusflow eval --config C --weights W [--dataset chairs|sintel|kitti] [--split val|train]
//! [--pass clean|final] [--iters N] [--keypoint-mean pair|official] [--out DIR] [--save-viz N]
//! [--set KEY=VALUE]...`: the paper's tables
//! (Overall EPE, KITTI's Fl-all, per-detector key-point EPE, `L_c`) on the paper's validation
//! splits, as a markdown table on stdout and, with `--out`, `DIR/eval.md`, `DIR/eval.json` and
//! pictures of the first pairs in `DIR/viz/<dataset>/`.

use std::path::PathBuf;

use anyhow::{ensure, Context};
use clap::{Args, ValueEnum};

use crate::data::datasets::{Pass, Split};
use crate::eval::evaluate::{evaluate_with, markdown_table, Predictor};
use crate::eval::sets::{EvalDataset, KeypointMean};
use crate::eval::viz::write_pair_viz;
use crate::train::config::Config;
use crate::train::data::evaluation_set;
use crate::train::model::FlowModel;
use crate::train::predict::{eval_iters, predict_padded, PadMode};

/// Which part of the dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SplitArg {
    /// The paper's validation split.
    Val,
    /// The paper's training split.
    Train,
}

impl From<SplitArg> for Split {
    fn from(s: SplitArg) -> Split {
        match s {
            SplitArg::Val => Split::Val,
            SplitArg::Train => Split::Train,
        }
    }
}

/// Sintel's rendering pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PassArg {
    Clean,
    Final,
}

/// The passes `--pass` asks for on `dataset`: both of Sintel's when it is omitted (one row
/// each, as the official `validate_sintel`), else the one given (Clean for the others).
pub fn passes(dataset: EvalDataset, pass: Option<PassArg>) -> Vec<Pass> {
    match (dataset, pass) {
        (EvalDataset::Sintel, None) => vec![Pass::Clean, Pass::Final],
        (_, Some(PassArg::Final)) => vec![Pass::Final],
        _ => vec![Pass::Clean],
    }
}

/// Arguments of `focusflow eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Experiment config naming the model, TRAIN.DATA_ROOT and CRITERION.VAL_MASKS.
    #[arg(long)]
    pub config: PathBuf,
    /// Weights (.safetensors from focusflow, or official / torchvision .pth / .safetensors).
    #[arg(long)]
    pub weights: PathBuf,
    /// Dataset under TRAIN.DATA_ROOT, in its official layout.
    #[arg(long, value_enum, default_value = "chairs")]
    pub dataset: EvalDataset,
    /// Split (the paper's split files for Sintel and KITTI).
    #[arg(long, value_enum, default_value = "val")]
    pub split: SplitArg,
    /// Sintel pass; both when not given (as the official `validate_sintel`).
    #[arg(long, value_enum)]
    pub pass: Option<PassArg>,
    /// Write eval.md, eval.json (and viz/) into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write flow colours and key-point matches of the first N pairs to OUT/viz/.
    #[arg(long, value_name = "N", default_value_t = 0, requires = "out")]
    pub save_viz: usize,
    /// Refinement iterations; default CRITERION.VAL_ITERS, or when that is 0 the official
    /// `evaluate.py`'s: 12 on Chairs, 32 on Sintel and KITTI.
    #[arg(long)]
    pub iters: Option<usize>,
    /// How key-point EPE is averaged over pairs: `pair` (mean of per-pair means) or
    /// `official` (as `evaluate.py`: Sintel's key points pooled per batch of 4 pairs, then
    /// the mean over batches; Chairs and KITTI use batches of 1, the same as `pair`).
    #[arg(long, value_enum, default_value = "pair")]
    pub keypoint_mean: KeypointMean,
    /// Override a config value (repeatable), e.g. `--set CRITERION.VAL_MASKS=["orb","sift"]`.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// Runs `focusflow eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let config = Config::load(&args.config, &args.overrides)?;
    let model = FlowModel::from_config(&config)?;
    ensure!(
        !model.uses_mask() || !config.criterion.val_masks.is_empty(),
        "{}: `{}` needs key-point masks but CRITERION.VAL_MASKS is empty; fix: \
         --set CRITERION.VAL_MASKS=[\"orb\"]",
        args.config.display(),
        model.name
    );
    model.load_strict(&args.weights)?;
    let split = Split::from(args.split);
    let passes = passes(args.dataset, args.pass);
    let net = Predictor {
        name: &model.name,
        uses_mask: model.uses_mask(),
    };
    let iters = eval_iters(&config, args.dataset, args.iters);
    ensure!(
        iters > 0,
        "--iters / CRITERION.VAL_ITERS must be at least 1"
    );
    eprintln!("{}: {iters} iterations", model.name);
    let mut reports = Vec::new();
    for pass in passes {
        let mut set = evaluation_set(&config, args.dataset, split, pass)?;
        set.keypoint_batch = args.keypoint_mean.batch(args.dataset);
        let pad = if set.sparse {
            PadMode::Kitti
        } else {
            PadMode::Centered
        };
        let viz_dir = args.out.as_ref().map(|o| o.join("viz").join(&set.name));
        let report = evaluate_with(
            &set,
            net,
            true,
            |s| predict_padded(&model, s, iters, pad),
            |i, det, sample, out| {
                if let (Some(dir), true) = (&viz_dir, i < args.save_viz) {
                    write_pair_viz(dir, i, det, sample, out)?;
                }
                Ok(())
            },
        )?;
        eprintln!("{}: {}", set.name, report.one_line());
        reports.push(report);
    }
    let table = markdown_table(&reports);
    print!("{table}");
    let json = serde_json::to_string_pretty(&reports)?;
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        for (file, text) in [("eval.md", &table), ("eval.json", &json)] {
            let p = out.join(file);
            std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        }
    }
    if let Some(p) = &args.json {
        std::fs::write(p, &json).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
#[path = "eval_tests.rs"]
mod tests;
