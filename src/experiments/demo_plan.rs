//! The demo's plan: its sizes ([`DemoPlan`]), its four runs ([`demo_runs`]) and what the
//! pictures and the report read back ([`DemoResults`]).

use std::path::Path;

use super::runs::{RunResult, RunSpec};
use super::tiny::{from_scratch, tiny_config};
use crate::eval::evaluate::EvalReport;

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

/// Everything the report needs.
pub struct DemoResults {
    /// The zero-flow predictor on the validation split.
    pub zero: EvalReport,
    /// The runs, in [`demo_runs`] order.
    pub runs: Vec<(RunSpec, RunResult)>,
}
