//! The paper's core comparison, end to end, on a fresh machine with no downloads:
//!
//! 1. a synthetic FlyingChairs in the real on-disk layout and its ORB masks
//!    (`mask/FlyingChairs_release/orb/`, OpenCV-exact ORB);
//! 2. pre-train RAFT-small with the sequence loss `L_p` (the paper's baseline: RAFT as
//!    released, here as pre-trained);
//! 3. from that checkpoint, fine-tune for the same steps: RAFT with `L_p`, RAFT with the mix
//!    loss `L_mix`, and FocusRAFT (1x1-conv CCE, point masks) with `L_mix` (`mu = 1,
//!    sigma = 0.01, lambda = 1`), its FFE, context FFE and updater loaded from the pre-trained
//!    RAFT and its fusion convs started at zero (`MODEL.FUSION_INIT = zero`);
//! 4. evaluate every model and the zero-flow predictor on the validation split; pictures and
//!    `report.md` in the run folder.
//!
//! All runs use the tiny-scale recipe ([`super::tiny`]). A killed demo continues where it
//! stopped when run again with the same `--out`: finished runs are read back, an interrupted one
//! resumes from its last checkpoint.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::config::Config;
use super::data::validation_set;
use super::eval::{zero_flow_report, EvalReport};
use super::runs::{execute, run_root, RunResult, RunSpec};
use super::tiny::{from_scratch, tiny_config, tiny_synth, DEMO_FRAME, TINY_SIZE};
use crate::data::keypoints::detect::Detector;
use crate::data::synthetic::{write_chairs, write_chairs_detector_masks, SynthConfig};

/// The sizes of one demo run.
#[derive(Clone, Copy, Debug)]
pub struct DemoPlan {
    /// Synthetic pairs (5% validation).
    pub pairs: usize,
    /// Pre-training steps.
    pub pretrain_steps: usize,
    /// Fine-tuning steps of each model.
    pub finetune_steps: usize,
    /// Refinement iterations in training.
    pub iters: usize,
    /// Refinement iterations in evaluation.
    pub eval_iters: usize,
}

impl DemoPlan {
    /// The default demo (10.5-13 minutes on 2 cores). The steps were chosen on data of
    /// another seed (see [`super::tiny`]): 6000 pre-training steps reached 0.29 x zero flow
    /// there, 4000 steps 0.32 x.
    pub fn full() -> Self {
        DemoPlan {
            pairs: 800,
            pretrain_steps: 6000,
            finetune_steps: 200,
            iters: 6,
            eval_iters: 12,
        }
    }

    /// `--quick` (about 10 seconds; the CI smoke test).
    pub fn quick() -> Self {
        DemoPlan {
            pairs: 80,
            pretrain_steps: 30,
            finetune_steps: 10,
            iters: 3,
            eval_iters: 4,
        }
    }
}

/// The labels of the fine-tuned rows, in [`demo_runs`] order after the pre-training.
pub const FINETUNED: [&str; 3] = [
    "RAFT fine-tuned with L_p",
    "RAFT fine-tuned with L_mix",
    "FocusRAFT fine-tuned with L_mix",
];

/// The four runs of `plan` on the data under `data`.
pub fn demo_runs(plan: &DemoPlan, data: &Path) -> Vec<RunSpec> {
    let stage = |model: &str, loss: &str, steps: usize| {
        let mut c = tiny_config(data, model, loss, steps, 2023);
        c.model.iters = plan.iters;
        c.criterion.val_iters = plan.eval_iters;
        c
    };
    let mut focus = stage("focusraft", "MixLoss", plan.finetune_steps);
    focus.model.fusion_init = "zero".into();
    vec![
        RunSpec {
            name: "pretrain".into(),
            config: from_scratch(stage("raft", "EPELoss", plan.pretrain_steps)),
            parent: None,
        },
        RunSpec {
            name: "raft-lp".into(),
            config: stage("raft", "EPELoss", plan.finetune_steps),
            parent: Some("pretrain".into()),
        },
        RunSpec {
            name: "raft-mix".into(),
            config: stage("raft", "MixLoss", plan.finetune_steps),
            parent: Some("pretrain".into()),
        },
        RunSpec {
            name: "focusraft-mix".into(),
            config: focus,
            parent: Some("pretrain".into()),
        },
    ]
}

/// Writes the synthetic chairs and their ORB masks under `data` unless a previous call wrote
/// the same ones (its `synth.json` equal to this one).
pub fn ensure_data(data: &Path, synth: &SynthConfig) -> Result<()> {
    let stamp = data.join("synth.json");
    let want = format!("{synth:?}");
    if std::fs::read_to_string(&stamp).is_ok_and(|s| s == want) {
        println!("      reusing {}", data.display());
        return Ok(());
    }
    write_chairs(data, synth).with_context(|| format!("writing {}", data.display()))?;
    let masks = write_chairs_detector_masks(data, Detector::Orb)?;
    println!("      ORB masks for {masks} frames");
    std::fs::write(&stamp, want).with_context(|| format!("writing {}", stamp.display()))
}

/// Everything the report needs.
pub struct DemoResults {
    /// The zero-flow predictor on the validation split.
    pub zero: EvalReport,
    /// The runs, in [`demo_runs`] order.
    pub runs: Vec<(RunSpec, RunResult)>,
}

/// Runs the demo into `out` and returns the path of its report.
pub fn run_demo(out: &Path, plan: &DemoPlan) -> Result<PathBuf> {
    let out = &run_root(out)?;
    let data = out.join("data");
    let started = std::time::Instant::now();
    let ([h, w], [ch, cw]) = (DEMO_FRAME, TINY_SIZE);
    println!(
        "[1/4] synthetic FlyingChairs: {} pairs of {h}x{w} (training crops {ch}x{cw}) -> {}",
        plan.pairs,
        data.display()
    );
    let synth = tiny_synth(plan.pairs, DEMO_FRAME);
    ensure_data(&data, &synth)?;
    let specs = demo_runs(plan, &data);
    let mut runs = Vec::new();
    for (i, spec) in specs.into_iter().enumerate() {
        let what = match i {
            0 => format!("[2/4] pre-train RAFT-small, {} steps", plan.pretrain_steps),
            _ => format!(
                "[3/4] {} ({}/3), {} steps",
                FINETUNED[i - 1],
                i,
                plan.finetune_steps
            ),
        };
        println!("{what}");
        let result = execute(&spec, out, true)?;
        println!("      {}", result.report.one_line());
        runs.push((spec, result));
    }
    println!("[4/4] evaluate and draw");
    let config: &Config = &runs[0].0.config;
    let set = validation_set(config)?.context("the demo needs its validation split")?;
    let results = DemoResults {
        zero: zero_flow_report(&set)?,
        runs,
    };
    let pictures = super::demo_pictures::draw(out, &results, &set)?;
    let report = super::demo_report::write_report(
        out,
        plan,
        &results,
        &pictures,
        started.elapsed().as_secs_f64(),
    )?;
    print!("{}", super::demo_report::result_table(&results));
    println!("report: {}", report.display());
    Ok(report)
}
