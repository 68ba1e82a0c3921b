//! The cells of `focusflow study`: each a [`Setting`] trained once per seed, and the runs
//! that train them. Cells that coincide between tables (the reference FocusRAFT appears in
//! five of them) are one run.
//!
//! The reference cell is FocusRAFT fine-tuned with `L_mix` (mu = 1, sigma = 0.01, lambda = 1),
//! 1x1-conv fusion, point masks of ORB, official mask augmentation. Every FocusRAFT cell
//! changes one thing of it. One RAFT pre-training (seed 2023) is shared by every seed: the
//! spread is that of fine-tuning (seeded initialization of the new tensors, batch order,
//! augmentation), not of pre-training.

use std::path::Path;

use super::runs::RunSpec;
use super::study_plan::StudyPlan;
use super::tiny::{from_scratch, tiny_config};
use crate::eval::evaluate::EvalReport;
use crate::train::config::Config;

/// How a cell's network starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// From the shared pre-trained RAFT.
    FineTune,
    /// Also copying the FFE into the CFE (`LOAD_MODULE_TO_BRANCH`).
    BranchInit,
    /// Frozen host network, official `freeze_self` (`FREEZE_MODULE`).
    PromptTune,
    /// From random weights, for pre-training + fine-tuning steps, at the plan's rates.
    Scratch,
    /// [`Start::Scratch`] at the official peak rate 4e-4 (the tiny recipe's is 1e-3).
    ScratchLowerPeak,
    /// [`Start::Scratch`] warming up over 30% of the steps (officially 5%).
    ScratchLongerWarmup,
}

impl Start {
    /// From random weights, under any recipe.
    pub fn is_scratch(self) -> bool {
        matches!(
            self,
            Start::Scratch | Start::ScratchLowerPeak | Start::ScratchLongerWarmup
        )
    }

    /// The part of a run-folder name that says how the cell starts.
    fn key(self) -> &'static str {
        match self {
            Start::FineTune => "",
            Start::BranchInit => "branch",
            Start::PromptTune => "prompt",
            Start::Scratch => "scratch",
            Start::ScratchLowerPeak => "scratch-lr4e-4",
            Start::ScratchLongerWarmup => "scratch-warmup30",
        }
    }
}

/// [`Start::ScratchLowerPeak`]'s peak rate: the official one (RAFT's FlyingChairs recipe).
const SCRATCH_LOWER_PEAK: f64 = 4e-4;

/// [`Start::ScratchLongerWarmup`]'s OneCycle `pct_start` (officially 0.05).
const SCRATCH_LONGER_WARMUP: f64 = 0.3;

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
        }
        // RAFT starts from the pre-training or from random weights (FineTune adds nothing, so
        // the keys of fine-tuned cells are those of earlier binaries)
        parts.push(self.start.key().into());
        parts.retain(|p| !p.is_empty());
        parts.join("-")
    }

    /// The run of this cell with `seed`.
    pub fn run(&self, plan: &StudyPlan, data: &Path, seed: u64) -> RunSpec {
        let scratch = self.start.is_scratch();
        let steps = if scratch {
            plan.pretrain_steps + plan.finetune_steps
        } else {
            plan.finetune_steps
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
        if scratch {
            c = from_scratch(c);
        }
        match self.start {
            Start::ScratchLowerPeak => {
                c.optimizer.lr = SCRATCH_LOWER_PEAK;
                c.scheduler.lr = SCRATCH_LOWER_PEAK;
            }
            Start::ScratchLongerWarmup => c.scheduler.pct_start = SCRATCH_LONGER_WARMUP,
            _ => {}
        }
        RunSpec {
            name: format!("seed{seed}/{}", self.key()),
            config: c,
            parent: (!scratch).then(|| PRETRAIN.to_string()),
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
    } else if model == "focusraft" && !plan.narrow_focus {
        // `focusraft` with MODEL.SMALL = true: the official FocusRAFT-small
        c.model.name = model.into();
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

impl StudyPlan {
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
}

/// Mean and sample standard deviation (0 for one value); `None` for none.
pub fn mean_spread(v: &[f64]) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    Some((mean, var.sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::experiments::tiny::TINY_SCRATCH_LR;

    #[test]
    fn spread_is_the_sample_standard_deviation() {
        let (m, s) = mean_spread(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!((m, s), (2.0, 1.0));
        assert_eq!(mean_spread(&[4.0]), Some((4.0, 0.0)));
        assert_eq!(mean_spread(&[]), None);
    }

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
