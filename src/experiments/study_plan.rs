//! The sizes of `focusflow study`'s plans: host, steps, seeds, which tables. What each cell
//! trains is in `study_cells.rs`, which tables hold which cells in `study_tables.rs`.

use super::tiny::{TINY_SCRATCH_LR, TINY_SIZE};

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
    /// With the small host: FocusRAFT-small is the narrow variant, which fine-tunes from
    /// RAFT-small's weights (`true`), or the official one (full-width encoders in the CCE).
    pub narrow_focus: bool,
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
            narrow_focus: true,
        }
    }

    /// The paper's protocol at tiny scale: full RAFT pre-trained from scratch, every cell
    /// fine-tuned from it for 2.5 times the pre-training steps (the paper's 250k iterations from
    /// RAFT's 100k FlyingChairs checkpoint), the main comparison in the official main config,
    /// the split table (ours: the gap between the zero-started FocusRAFT and RAFT split into
    /// the loss's part and the CCE's, in the main table's settings) and the loss table in its
    /// own settings (concat fusion, context masks, mu = 31 and sigma = 5 scaled to our 96 px
    /// crops: 9 and 1.3).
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
            tables: &["main", "split", "loss"],
            neighbourhood_scale: TINY_SIZE[0] as f64 / PAPER_CROP_HEIGHT,
            checkpoint_freq: 250,
            own_table_settings: true,
            narrow_focus: false,
        }
    }

    /// From random weights only (issue 34, item 4): RAFT-small and the official FocusRAFT-small
    /// (the network `scripts/official_scratch.py` trains in the official code) for the tiny
    /// recipe's 600 steps with L_p, and FocusRAFT-small under other recipes (fusion started at
    /// zero, the official peak rate, a longer warm-up), chosen before any run, not tuned.
    pub fn scratch() -> Self {
        StudyPlan {
            name: "scratch",
            pretrain_steps: 600,
            finetune_steps: 0,
            tables: &["scratch"],
            checkpoint_freq: 200,
            narrow_focus: false,
            ..Self::tiny()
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

    /// [`Self::scratch`] with a few steps of each run (CI).
    pub fn scratch_quick() -> Self {
        StudyPlan {
            name: "scratch-quick",
            seeds: 2,
            pairs: 40,
            pretrain_steps: 4,
            iters: 2,
            eval_iters: 2,
            ..Self::scratch()
        }
    }

    /// The plan names [`Self::by_name`] knows.
    pub const NAMES: &'static [&'static str] = &[
        "tiny",
        "quick",
        "paper",
        "paper-quick",
        "scratch",
        "scratch-quick",
    ];

    /// One of [`Self::NAMES`].
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "tiny" => Some(Self::tiny()),
            "quick" => Some(Self::quick()),
            "paper" => Some(Self::paper()),
            "paper-quick" => Some(Self::paper_quick()),
            "scratch" => Some(Self::scratch()),
            "scratch-quick" => Some(Self::scratch_quick()),
            _ => None,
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

/// The seeds of a plan: 1, 2, ...
pub fn seeds(plan: &StudyPlan) -> Vec<u64> {
    (1..=plan.seeds as u64).collect()
}
