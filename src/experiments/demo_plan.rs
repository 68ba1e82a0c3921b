//! The demo's plan: its sizes ([`DemoPlan`]), its three runs ([`demo_runs`]) and what the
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
    /// The default demo, in the paper's protocol: each fine-tune is [`FINETUNE_PER_PRETRAIN`]
    /// times the pre-training (the paper fine-tunes 250k iterations from RAFT's 100k-iteration
    /// FlyingChairs checkpoint, RAFT with L_p too). The pre-training's length is set by the
    /// time budget, not by validation numbers: on 2 uncontended cores the data took 74 s, a
    /// RAFT-small step 0.10 s and a FocusRAFT step about 0.13 s, so 1000 + 2 x 2500 steps came
    /// to about 14.5 minutes; 800 + 2 x 2000 leave a margin for slower machines.
    pub fn full() -> Self {
        let pretrain_steps = 800;
        DemoPlan {
            pairs: 800,
            pretrain_steps,
            finetune_steps: (pretrain_steps as f64 * FINETUNE_PER_PRETRAIN) as usize,
            iters: 6,
            eval_iters: 12,
        }
    }

    /// `--quick` (about 10 seconds; the CI smoke test).
    pub fn quick() -> Self {
        DemoPlan {
            pairs: 80,
            pretrain_steps: 8,
            finetune_steps: 20,
            iters: 3,
            eval_iters: 4,
        }
    }
}

/// The paper's ratio of fine-tuning to pre-training steps (250k / 100k iterations).
pub const FINETUNE_PER_PRETRAIN: f64 = 2.5;

/// The labels of the fine-tuned rows, in [`demo_runs`] order after the pre-training: the
/// paper's main comparison, each model with its paper loss.
pub const FINETUNED: [&str; 2] = [
    "RAFT fine-tuned with L_p",
    "FocusRAFT fine-tuned with L_mix",
];

/// The three runs of `plan` on the data under `data`.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fine_tunes_are_the_papers_main_comparison_at_its_ratio() {
        let plan = DemoPlan::full();
        assert_eq!(plan.finetune_steps * 2, plan.pretrain_steps * 5);
        let runs = demo_runs(&plan, Path::new("data"));
        let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["pretrain", "raft-lp", "focusraft-mix"]);
        let pre = &runs[0].config;
        assert_eq!(pre.train.num_steps, 800);
        assert_eq!(pre.optimizer.lr, super::super::tiny::TINY_SCRATCH_LR);
        assert_eq!(runs[0].parent, None);
        for (run, (model, loss)) in runs[1..]
            .iter()
            .zip([("raft", "EPELoss"), ("focusraft-small-narrow", "MixLoss")])
        {
            let c = &run.config;
            assert_eq!(run.parent.as_deref(), Some("pretrain"));
            assert_eq!(
                (c.model.name.as_str(), c.train.loss_type.as_str()),
                (model, loss)
            );
            assert!(c.model.small, "RAFT-small's host");
            assert_eq!(c.train.num_steps, 2000);
            assert_eq!(c.optimizer.lr, 4e-4, "fine-tunes keep the official rate");
            assert_eq!(c.global.seed, pre.global.seed);
        }
        assert_eq!(runs[2].config.model.fusion_init, "zero");
        assert_eq!(runs.len(), FINETUNED.len() + 1);
    }
}
