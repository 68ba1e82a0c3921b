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
use super::tiny::{from_scratch, tiny_config};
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
}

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
        }
    }

    /// `tiny` or `quick`.
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "tiny" => Some(Self::tiny()),
            "quick" => Some(Self::quick()),
            _ => None,
        }
    }
}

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
        let mut c = tiny_config(data, model, self.loss, steps, seed);
        c.model.iters = plan.iters;
        c.criterion.val_iters = plan.eval_iters;
        c.model.fusion_type = self.fusion.into();
        c.model.fusion_init = self.fusion_init.into();
        c.model.load_module_to_branch = self.start == Start::BranchInit;
        c.model.freeze_module = self.start == Start::PromptTune;
        c.train.mask_modal = self.modal.into();
        c.train.mask_type = self.detector.into();
        c.train.mask_aug = self.mask_aug.into();
        c.criterion.val_masks = vec![self.detector.into()];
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

/// The folder of the shared pre-training.
pub const PRETRAIN: &str = "pretrain";

/// The shared RAFT pre-training.
pub fn pretrain_run(plan: &StudyPlan, data: &Path) -> RunSpec {
    let mut c: Config = from_scratch(tiny_config(
        data,
        "raft",
        "EPELoss",
        plan.pretrain_steps,
        2023,
    ));
    c.model.iters = plan.iters;
    c.criterion.val_iters = plan.eval_iters;
    RunSpec {
        name: PRETRAIN.into(),
        config: c,
        parent: None,
    }
}

/// One table of the study: its key (as in [`super::study_paper`]), title and rows.
pub struct Table {
    pub key: &'static str,
    pub title: &'static str,
    /// What changes between the rows.
    pub varies: &'static str,
    /// `(row name as in the paper's table, setting)`.
    pub rows: Vec<(&'static str, Setting)>,
}

/// Every table of the study.
pub fn tables() -> Vec<Table> {
    let r = REFERENCE;
    let raft = |loss| Setting {
        focus: false,
        loss,
        ..r
    };
    let focus = |loss| Setting { loss, ..r };
    vec![
        Table {
            key: "main",
            title: "Main comparison (FlyingChairs)",
            varies: "the model, each with its paper loss",
            rows: vec![("RAFT", raft("EPELoss")), ("FocusRAFT", r)],
        },
        Table {
            key: "loss",
            title: "Loss",
            varies: "the training loss of RAFT and FocusRAFT",
            rows: vec![
                ("RAFT L_p", raft("EPELoss")),
                ("RAFT L_cpcl", raft("CPCL")),
                ("RAFT L_mix", raft("MixLoss")),
                ("FocusRAFT L_p", focus("EPELoss")),
                ("FocusRAFT L_cpcl", focus("CPCL")),
                ("FocusRAFT L_mix", r),
            ],
        },
        Table {
            key: "fusion",
            title: "Fusion type",
            varies: "MODEL.FUSION_TYPE",
            rows: ["1x1conv", "1x1conv-unidirection", "concat", "SA", "CA"]
                .map(|fusion| (fusion, Setting { fusion, ..r }))
                .to_vec(),
        },
        Table {
            key: "input",
            title: "Input pattern",
            varies: "TRAIN.MASK_MODAL",
            rows: ["point", "neighborE", "neighborG", "context", "frame"]
                .map(|modal| (modal, Setting { modal, ..r }))
                .to_vec(),
        },
        Table {
            key: "training",
            title: "Training method",
            varies: "how FocusRAFT starts",
            rows: vec![
                (
                    "scratch",
                    Setting {
                        start: Start::Scratch,
                        ..r
                    },
                ),
                ("fine-tune", r),
                (
                    "fine-tune + branch init",
                    Setting {
                        start: Start::BranchInit,
                        ..r
                    },
                ),
                (
                    "prompt tune",
                    Setting {
                        start: Start::PromptTune,
                        ..r
                    },
                ),
            ],
        },
        Table {
            key: "detector",
            title: "Key-point detector",
            varies: "TRAIN.MASK_TYPE (each evaluated on its own key points)",
            rows: ["orb", "sift", "goodfeature"]
                .map(|detector| (detector, Setting { detector, ..r }))
                .to_vec(),
        },
        Table {
            key: "fusion_init",
            title: "Fusion initialization (ours)",
            varies: "MODEL.FUSION_INIT",
            rows: vec![
                ("zero", r),
                (
                    "kaiming",
                    Setting {
                        fusion_init: "kaiming",
                        ..r
                    },
                ),
            ],
        },
        Table {
            key: "mask_aug",
            title: "Mask augmentation (ours)",
            varies: "TRAIN.MASK_AUG",
            rows: vec![
                ("official", r),
                (
                    "points",
                    Setting {
                        mask_aug: "points",
                        ..r
                    },
                ),
            ],
        },
    ]
}

/// Every distinct setting of [`tables`], in first-use order.
pub fn settings() -> Vec<Setting> {
    let mut all: Vec<Setting> = Vec::new();
    for t in tables() {
        for (_, s) in t.rows {
            if !all.contains(&s) {
                all.push(s);
            }
        }
    }
    all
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
    fn shared_cells_are_one_run_and_keys_are_unique() {
        let s = settings();
        let keys: std::collections::BTreeSet<String> = s.iter().map(|s| s.key()).collect();
        assert_eq!(keys.len(), s.len(), "{keys:?}");
        // 2 + 6 + 5 + 5 + 4 + 3 + 2 + 2 rows, minus the cells they share
        assert_eq!(s.len(), 21, "{keys:?}");
        assert_eq!(REFERENCE.key(), "focusraft-mix");
        let sift = Setting {
            detector: "sift",
            ..REFERENCE
        };
        assert_eq!(sift.key(), "focusraft-mix-sift");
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
}
