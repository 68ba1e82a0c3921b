//! What `focusflow study` trains: the paper's comparison and ablation tables at tiny scale,
//! each cell a [`Setting`] trained once per seed. Cells that coincide between tables (the
//! reference FocusRAFT appears in five of them) are one run.
//!
//! The reference cell is FocusRAFT-small fine-tuned with `L_mix` (mu = 1, sigma = 0.01,
//! lambda = 1), 1x1-conv fusion started at zero, point masks of ORB, official mask
//! augmentation. Every FocusRAFT cell changes one thing of it. One RAFT-small pre-training
//! (seed 2023) is shared by every seed: the spread is that of fine-tuning (seeded
//! initialization of the new tensors, batch order, augmentation), not of pre-training.

use std::path::Path;

use super::runs::RunSpec;
use super::tiny::{from_scratch, tiny_config, TINY_SCRATCH_LR, TINY_SIZE};
use crate::eval::evaluate::EvalReport;
use crate::train::config::Config;

/// The sizes of a study.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StudyPlan {
    /// `tiny` or `quick`.
    pub name: &'static str,
    /// Seeds per cell.
    pub seeds: usize,
    /// Synthetic pairs (5% validation).
    pub pairs: usize,
    /// Steps of the shared RAFT pre-training.
    pub pretrain_steps: usize,
    /// Steps of every fine-tuning (a scratch run trains pre-training + fine-tuning steps).
    pub finetune_steps: usize,
    /// Refinement iterations in training and in evaluation.
    pub iters: usize,
    pub eval_iters: usize,
    /// The host of every cell: RAFT-small and its narrow FocusRAFT (`true`), or full RAFT and
    /// FocusRAFT with learned convex upsampling (`false`, the paper's host).
    pub small: bool,
    /// The peak learning rate of the shared pre-training.
    pub pretrain_lr: f64,
    /// The tables this plan trains (keys of the tables in `study_tables.rs`).
    pub tables: &'static [&'static str],
    /// Our crop height over the paper's (368 px): the paper's neighbourhood sides and widths
    /// (CPCL's mu and sigma, the context masks' kernel and dilation) are multiplied by it, so
    /// a neighbourhood covers the same share of the crop. 1 keeps the official values.
    pub neighbourhood_scale: f64,
    /// Steps between checkpoints of every run.
    pub checkpoint_freq: usize,
    /// Each table in its own paper settings (the loss table: concat fusion, context masks,
    /// mu = 31); otherwise every table changes one thing of [`StudyPlan::reference`].
    pub own_table_settings: bool,
}

/// Every table of the tiny plans.
const ALL_TABLES: &[&str] = &[
    "main",
    "loss",
    "fusion",
    "input",
    "training",
    "detector",
    "fusion_init",
    "mask_aug",
];

impl StudyPlan {
    /// Three seeds; about 100 minutes on 2 cores (21 cells x 3 seeds: 60 fine-tunings of 300
    /// steps and 3 scratch runs of 1900, at about 0.19 s per RAFT-small step and 0.27 s per
    /// FocusRAFT-small step).
    pub fn tiny() -> Self {
        StudyPlan {
            name: "tiny",
            seeds: 3,
            pairs: 800,
            pretrain_steps: 1600,
            finetune_steps: 300,
            iters: 6,
            eval_iters: 12,
            small: true,
            pretrain_lr: TINY_SCRATCH_LR,
            tables: ALL_TABLES,
            neighbourhood_scale: 1.0,
            checkpoint_freq: 100,
            own_table_settings: false,
        }
    }

    /// The paper's protocol at tiny scale: full RAFT pre-trained from scratch, every cell
    /// fine-tuned from it for 2.5 times the pre-training steps (the paper's 250k iterations from
    /// RAFT's 100k FlyingChairs checkpoint), the main comparison in the official main config and
    /// the loss table in its own settings (concat fusion, context masks, mu = 31 and sigma = 5
    /// scaled to our 96 px crops: 9 and 1.3).
    ///
    /// Pre-training runs at the official 4e-4, not the tiny recipe's 1e-3: full RAFT collapses
    /// to zero flow at 1e-3 (issue 34, item 5); 4e-4 was not tuned on this data. The
    /// fusions start with the official Kaiming-normal init (`MODEL.FUSION_INIT = kaiming`).
    pub fn paper() -> Self {
        StudyPlan {
            name: "paper",
            seeds: 3,
            pairs: 800,
            pretrain_steps: 3000,
            finetune_steps: 7500,
            iters: 6,
            eval_iters: 12,
            small: false,
            pretrain_lr: PAPER_LR,
            tables: &["main", "loss"],
            neighbourhood_scale: TINY_SIZE[0] as f64 / PAPER_CROP_HEIGHT,
            checkpoint_freq: 250,
            own_table_settings: true,
        }
    }

    /// Two seeds, a few steps: every table in a few minutes (CI).
    pub fn quick() -> Self {
        StudyPlan {
            name: "quick",
            seeds: 2,
            pairs: 40,
            pretrain_steps: 6,
            finetune_steps: 3,
            iters: 2,
            eval_iters: 2,
            ..Self::tiny()
        }
    }

    /// [`Self::paper`] with a few steps of each run (CI).
    pub fn paper_quick() -> Self {
        StudyPlan {
            name: "paper-quick",
            seeds: 2,
            pairs: 40,
            pretrain_steps: 4,
            finetune_steps: 10,
            iters: 2,
            eval_iters: 2,
            ..Self::paper()
        }
    }

    /// The plan names [`Self::by_name`] knows.
    pub const NAMES: &'static [&'static str] = &["tiny", "quick", "paper", "paper-quick"];

    /// `tiny`, `quick`, `paper` or `paper-quick`.
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "tiny" => Some(Self::tiny()),
            "quick" => Some(Self::quick()),
            "paper" => Some(Self::paper()),
            "paper-quick" => Some(Self::paper_quick()),
            _ => None,
        }
    }

    /// The setting every FocusRAFT cell of this plan changes one thing of.
    pub fn reference(&self) -> Setting {
        if self.small {
            REFERENCE
        } else {
            Setting {
                fusion_init: "kaiming",
                ..REFERENCE
            }
        }
    }

    /// A neighbourhood side of the paper (odd) scaled to our crops, odd again (rounded up).
    pub fn scaled_side(&self, side: usize) -> usize {
        let s = (side as f64 * self.neighbourhood_scale).round().max(1.0) as usize;
        s | 1
    }
}

/// The official peak learning rate (FlyingChairs and the FocusFlow fine-tunes).
const PAPER_LR: f64 = 4e-4;

/// The crop height of the paper's FlyingChairs training (`TRAIN.IMAGE_SIZE = [368, 496]`).
const PAPER_CROP_HEIGHT: f64 = 368.0;

/// How a cell's network starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// From the shared pre-trained RAFT.
    FineTune,
    /// Also copying the FFE into the CFE (`LOAD_MODULE_TO_BRANCH`).
    BranchInit,
    /// Frozen host network, official `freeze_self` (`FREEZE_MODULE`).
    PromptTune,
    /// From random weights, for pre-training + fine-tuning steps.
    Scratch,
}

/// One cell's training setting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Setting {
    pub focus: bool,
    /// `EPELoss`, `CPCL` or `MixLoss`.
    pub loss: &'static str,
    pub fusion: &'static str,
    pub modal: &'static str,
    pub start: Start,
    /// `orb`, `sift` or `goodfeature`.
    pub detector: &'static str,
    /// `zero` or `kaiming`.
    pub fusion_init: &'static str,
    /// `official` or `points`.
    pub mask_aug: &'static str,
    /// The side of CPCL's neighbourhoods in the paper's pixels (Eq. 5's mu): 1 (point
    /// supervision, sigma 0.01: the paper's main setting) or 31 (sigma 5: its loss table).
    /// Scaled to our crops by [`StudyPlan::neighbourhood_scale`].
    pub mu: usize,
}

/// The reference FocusRAFT cell.
pub const REFERENCE: Setting = Setting {
    focus: true,
    loss: "MixLoss",
    fusion: "1x1conv",
    modal: "point",
    start: Start::FineTune,
    detector: "orb",
    fusion_init: "zero",
    mask_aug: "official",
    mu: 1,
};

impl Setting {
    /// The run-folder name: every field that differs from the reference, in a fixed order.
    pub fn key(&self) -> String {
        let mut parts = vec![if self.focus { "focusraft" } else { "raft" }.to_string()];
        let short = |l: &str| match l {
            "EPELoss" => "lp",
            "CPCL" => "cpcl",
            _ => "mix",
        };
        parts.push(short(self.loss).into());
        if self.mu != REFERENCE.mu && self.loss != "EPELoss" {
            parts.push(format!("mu{}", self.mu));
        }
        if self.focus {
            for (v, r) in [
                (self.fusion, REFERENCE.fusion),
                (self.modal, REFERENCE.modal),
                (self.detector, REFERENCE.detector),
                (self.fusion_init, REFERENCE.fusion_init),
                (self.mask_aug, REFERENCE.mask_aug),
            ] {
                if v != r {
                    parts.push(v.to_string());
                }
            }
            parts.push(
                match self.start {
                    Start::FineTune => "",
                    Start::BranchInit => "branch",
                    Start::PromptTune => "prompt",
                    Start::Scratch => "scratch",
                }
                .into(),
            );
        }
        parts.retain(|p| !p.is_empty());
        parts.join("-")
    }

    /// The run of this cell with `seed`.
    pub fn run(&self, plan: &StudyPlan, data: &Path, seed: u64) -> RunSpec {
        let steps = match self.start {
            Start::Scratch => plan.pretrain_steps + plan.finetune_steps,
            _ => plan.finetune_steps,
        };
        let model = if self.focus { "focusraft" } else { "raft" };
        let mut c = plan_config(plan, data, model, self.loss, steps, seed);
        c.model.fusion_type = self.fusion.into();
        c.model.fusion_init = self.fusion_init.into();
        c.model.load_module_to_branch = self.start == Start::BranchInit;
        c.model.freeze_module = self.start == Start::PromptTune;
        c.train.mask_modal = self.modal.into();
        c.train.mask_type = self.detector.into();
        c.train.mask_aug = self.mask_aug.into();
        c.criterion.val_masks = vec![self.detector.into()];
        if self.mu != 1 {
            // the paper's sigma of mu = 31 (the loss table, official `ffraft_cpcl`)
            c.train.loss_kernel_size = plan.scaled_side(self.mu);
            c.train.loss_sigma = 5.0 * plan.neighbourhood_scale;
        }
        if self.start == Start::Scratch {
            c = from_scratch(c);
        }
        RunSpec {
            name: format!("seed{seed}/{}", self.key()),
            config: c,
            parent: (self.start != Start::Scratch).then(|| PRETRAIN.to_string()),
        }
    }
}

/// A run of `plan`: the tiny recipe with the plan's host, iterations, checkpoint interval and,
/// unless the scale is 1, the context masks' official 31 px kernel (sigma 5) and dilation
/// scaled to the crop.
fn plan_config(
    plan: &StudyPlan,
    data: &Path,
    model: &str,
    loss: &str,
    steps: usize,
    seed: u64,
) -> Config {
    let mut c = tiny_config(data, model, loss, steps, seed);
    if !plan.small {
        // the full-size host: `focusraft` itself, not the tiny recipe's narrow FocusRAFT-small
        c.model.name = model.into();
        c.model.small = false;
    }
    c.model.iters = plan.iters;
    c.criterion.val_iters = plan.eval_iters;
    c.train.checkpoint_freq = plan.checkpoint_freq;
    if plan.neighbourhood_scale != 1.0 {
        let t = &mut c.train;
        t.kernel_size = plan.scaled_side(t.kernel_size);
        t.kernel_sigma *= plan.neighbourhood_scale;
        t.mask_dilate = plan.scaled_side(t.mask_dilate);
    }
    c
}

/// The folder of the shared pre-training.
pub const PRETRAIN: &str = "pretrain";

/// The shared RAFT pre-training, at the plan's peak rate.
pub fn pretrain_run(plan: &StudyPlan, data: &Path) -> RunSpec {
    let mut c = plan_config(plan, data, "raft", "EPELoss", plan.pretrain_steps, 2023);
    c.optimizer.lr = plan.pretrain_lr;
    c.scheduler.lr = plan.pretrain_lr;
    RunSpec {
        name: PRETRAIN.into(),
        config: c,
        parent: None,
    }
}

/// One finished cell run.
pub struct CellRun {
    pub setting: Setting,
    pub seed: u64,
    pub report: EvalReport,
}

/// The seeds of a plan: 1, 2, ...
pub fn seeds(plan: &StudyPlan) -> Vec<u64> {
    (1..=plan.seeds as u64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_change_one_thing_of_the_reference() {
        let plan = StudyPlan::quick();
        let data = Path::new("d");
        let reference = REFERENCE.run(&plan, data, 1).config;
        let scratch = Setting {
            start: Start::Scratch,
            ..REFERENCE
        }
        .run(&plan, data, 1);
        assert!(scratch.parent.is_none());
        assert_eq!(scratch.config.train.num_steps, 9);
        let prompt = Setting {
            start: Start::PromptTune,
            ..REFERENCE
        }
        .run(&plan, data, 1);
        assert!(prompt.config.model.freeze_module && !reference.model.freeze_module);
        assert_eq!(prompt.parent.as_deref(), Some(PRETRAIN));
        let mut same = prompt.config.clone();
        same.model.freeze_module = false;
        assert_eq!(same, reference);
    }

    #[test]
    fn tiny_plan_keeps_the_official_neighbourhoods() {
        let plan = StudyPlan::tiny();
        let c = REFERENCE.run(&plan, Path::new("d"), 1).config;
        assert_eq!(
            (
                c.train.kernel_size,
                c.train.mask_dilate,
                c.train.kernel_sigma
            ),
            (31, 31, 5.0)
        );
        assert!(c.model.small);
        assert_eq!(
            pretrain_run(&plan, Path::new("d")).config.optimizer.lr,
            TINY_SCRATCH_LR
        );
    }
}
