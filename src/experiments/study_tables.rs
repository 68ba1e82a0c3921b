//! The tables of `focusflow study`: which cells each of the paper's tables holds, for the host
//! and settings of a [`StudyPlan`]. Cells that coincide between tables (the reference FocusRAFT
//! appears in five of them) are one run.

use super::study_cells::{Setting, Start};
use super::study_plan::StudyPlan;

/// One table of the study: its key (as in [`super::study_paper`]), title and rows.
pub struct Table {
    pub key: &'static str,
    pub title: &'static str,
    /// What changes between the rows.
    pub varies: &'static str,
    /// `(row name as in the paper's table, setting)`.
    pub rows: Vec<(&'static str, Setting)>,
}

/// The tables of `plan` ([`StudyPlan::tables`]).
pub fn tables(plan: &StudyPlan) -> Vec<Table> {
    let mut all = all_tables(plan);
    all.retain(|t| plan.tables.contains(&t.key));
    all
}

/// RAFT with `loss` (and CPCL's neighbourhood `mu`) in the settings of `r`. RAFT has no input
/// masks: only its loss sets its cell apart, so RAFT L_p of the main and the loss table is one
/// run.
fn raft_cell(r: Setting, loss: &'static str, mu: usize) -> Setting {
    Setting {
        focus: false,
        loss,
        mu,
        ..r
    }
}

/// Every table the study knows, for the host and settings of `plan`.
fn all_tables(plan: &StudyPlan) -> Vec<Table> {
    let r = plan.reference();
    let raft = |loss, mu| raft_cell(r, loss, mu);
    // the paper's loss table: "fine-tuned for 250k iterations, with input masks of the 31x31
    // neighbor context, and fusion methods of concatenation"; lambda, mu, sigma = 1, 31, 5
    let (loss_mu, loss_cell) = if plan.own_table_settings {
        (
            31,
            Setting {
                fusion: "concat",
                modal: "context",
                mu: 31,
                ..r
            },
        )
    } else {
        (1, r)
    };
    let focus = |loss| Setting {
        loss,
        mu: if loss == "EPELoss" { 1 } else { loss_mu },
        ..loss_cell
    };
    let mut main_rows = vec![("RAFT", raft("EPELoss", 1)), ("FocusRAFT", r)];
    if r.fusion_init != "zero" {
        // ours, beside the official init: in the tiny study a Kaiming-started fusion left
        // FocusRAFT far behind after 300 steps (ORB EPE 2.588 against 1.968 started at zero)
        main_rows.push((
            "FocusRAFT, fusion started at zero (ours)",
            Setting {
                fusion_init: "zero",
                ..r
            },
        ));
    }
    vec![
        Table {
            key: "main",
            title: "Main comparison (FlyingChairs)",
            varies: "the model, each with its paper loss",
            rows: main_rows,
        },
        split_table(r),
        Table {
            key: "loss",
            title: "Loss",
            varies: "the training loss of RAFT and FocusRAFT",
            rows: vec![
                ("RAFT L_p", raft("EPELoss", 1)),
                ("RAFT L_cpcl", raft("CPCL", loss_mu)),
                ("RAFT L_mix", raft("MixLoss", loss_mu)),
                ("FocusRAFT L_p", focus("EPELoss")),
                ("FocusRAFT L_cpcl", focus("CPCL")),
                ("FocusRAFT L_mix", focus("MixLoss")),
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
            varies: "how RAFT and FocusRAFT start",
            rows: vec![
                (
                    "RAFT scratch",
                    Setting {
                        start: Start::Scratch,
                        ..raft(r.loss, r.mu)
                    },
                ),
                ("RAFT fine-tune", raft(r.loss, r.mu)),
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
        scratch_table(r),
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

/// Ours (issue 34): the gap between FocusRAFT with L_mix (the fusion started at zero, the main
/// table's third row) and RAFT with L_p split into the loss's part and the CCE's, each cell in
/// the main table's settings (mu = 1). The Kaiming start's own cost is the main table's second
/// row minus its third.
fn split_table(r: Setting) -> Table {
    let raft = |loss, mu| raft_cell(r, loss, mu);
    let focus = |loss, mu| Setting {
        loss,
        mu,
        fusion_init: "zero",
        ..r
    };
    Table {
        key: "split",
        title: "Main table split: loss and CCE (ours)",
        varies: "the network (RAFT, or FocusRAFT with the fusion started at zero) and the loss",
        rows: vec![
            ("RAFT L_p", raft("EPELoss", 1)),
            ("RAFT L_mix", raft(r.loss, r.mu)),
            ("FocusRAFT L_p", focus("EPELoss", 1)),
            ("FocusRAFT L_mix", focus(r.loss, r.mu)),
        ],
    }
}

/// Ours (issue 34, item 4): RAFT and FocusRAFT from random weights with L_p for equal steps,
/// FocusRAFT under the official recipe and under three others chosen before any run.
fn scratch_table(r: Setting) -> Table {
    let scratch = |focus, fusion_init, start| Setting {
        focus,
        loss: "EPELoss",
        fusion_init,
        start,
        ..r
    };
    Table {
        key: "scratch",
        title: "From random weights (ours)",
        varies: "the network and its recipe, each trained with L_p from random weights",
        rows: vec![
            ("RAFT", scratch(false, r.fusion_init, Start::Scratch)),
            (
                "FocusRAFT, official (Kaiming fusion)",
                scratch(true, "kaiming", Start::Scratch),
            ),
            (
                "FocusRAFT, fusion started at zero",
                scratch(true, "zero", Start::Scratch),
            ),
            (
                "FocusRAFT, zero fusion, peak rate 4e-4",
                scratch(true, "zero", Start::ScratchLowerPeak),
            ),
            (
                "FocusRAFT, zero fusion, warm-up 30%",
                scratch(true, "zero", Start::ScratchLongerWarmup),
            ),
        ],
    }
}

/// Every distinct setting of `plan`'s [`tables`], in first-use order.
pub fn settings(plan: &StudyPlan) -> Vec<Setting> {
    let mut all: Vec<Setting> = Vec::new();
    for t in tables(plan) {
        for (_, s) in t.rows {
            if !all.contains(&s) {
                all.push(s);
            }
        }
    }
    all
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::experiments::study_cells::{pretrain_run, PRETRAIN, REFERENCE};

    #[test]
    fn shared_cells_are_one_run_and_keys_are_unique() {
        let s = settings(&StudyPlan::tiny());
        let keys: std::collections::BTreeSet<String> = s.iter().map(|s| s.key()).collect();
        assert_eq!(keys.len(), s.len(), "{keys:?}");
        // 2 + 6 + 5 + 5 + 6 + 3 + 2 + 2 rows, minus the cells they share (RAFT fine-tune is
        // the loss table's RAFT L_mix)
        assert_eq!(s.len(), 22, "{keys:?}");
        assert!(keys.contains("raft-mix-scratch"), "{keys:?}");
        assert_eq!(REFERENCE.key(), "focusraft-mix");
        let sift = Setting {
            detector: "sift",
            ..REFERENCE
        };
        assert_eq!(sift.key(), "focusraft-mix-sift");
    }

    #[test]
    fn paper_plan_runs_the_main_and_loss_tables_in_their_own_settings() {
        let plan = StudyPlan::paper();
        let data = Path::new("d");
        let keys: Vec<String> = settings(&plan).iter().map(|s| s.key()).collect();
        // RAFT L_p is one run shared by both tables
        assert_eq!(
            keys,
            [
                "raft-lp",
                "focusraft-mix-kaiming",
                "focusraft-mix",
                "raft-mix",
                "focusraft-lp",
                "raft-cpcl-mu31",
                "raft-mix-mu31",
                "focusraft-lp-concat-context-kaiming",
                "focusraft-cpcl-mu31-concat-context-kaiming",
                "focusraft-mix-mu31-concat-context-kaiming",
            ]
        );
        for s in settings(&plan) {
            let c = s.run(&plan, data, 1).config;
            let want = if s.focus { "focusraft" } else { "raft" };
            assert_eq!((c.model.name.as_str(), c.model.small), (want, false));
        }
        let pre = pretrain_run(&plan, data).config;
        assert!(!pre.model.small && pre.model.name == "raft");
        assert_eq!((pre.optimizer.lr, pre.train.num_steps), (4e-4, 3000));
        // fine-tunes of 2.5 times the pre-training, from it, at the official rate
        for s in settings(&plan) {
            let run = s.run(&plan, data, 1);
            assert_eq!(run.parent.as_deref(), Some(PRETRAIN));
            assert_eq!(run.config.train.num_steps * 2, 5 * pre.train.num_steps);
            assert!(!run.config.model.small);
            assert_eq!(run.config.optimizer.lr, 4e-4);
        }
        // the loss table's neighbourhoods scaled from 368 px crops to 96 px: 31 -> 9, 5 -> 1.3
        let loss = tables(&plan).into_iter().find(|t| t.key == "loss").unwrap();
        let mix = loss.rows[5].1.run(&plan, data, 1).config;
        assert_eq!(
            (mix.train.loss_type.as_str(), mix.model.fusion_type.as_str()),
            ("MixLoss", "concat")
        );
        assert_eq!(
            (
                mix.train.loss_kernel_size,
                mix.train.kernel_size,
                mix.train.mask_dilate
            ),
            (9, 9, 9)
        );
        assert!((mix.train.loss_sigma - 5.0 * 96.0 / 368.0).abs() < 1e-12);
        assert!((mix.train.kernel_sigma - 5.0 * 96.0 / 368.0).abs() < 1e-12);
        // the main table keeps the official point supervision
        let main = plan.reference().run(&plan, data, 1).config;
        assert_eq!(
            (main.train.loss_kernel_size, main.train.loss_sigma),
            (1, 0.01)
        );
        assert_eq!(main.model.fusion_init, "kaiming");
    }

    #[test]
    fn scratch_plan_trains_every_cell_from_random_weights_with_lp() {
        let plan = StudyPlan::scratch();
        let data = Path::new("d");
        let keys: Vec<String> = settings(&plan).iter().map(|s| s.key()).collect();
        assert_eq!(
            keys,
            [
                "raft-lp-scratch",
                "focusraft-lp-kaiming-scratch",
                "focusraft-lp-scratch",
                "focusraft-lp-scratch-lr4e-4",
                "focusraft-lp-scratch-warmup30",
            ]
        );
        let runs: Vec<_> = settings(&plan)
            .iter()
            .map(|s| s.run(&plan, data, 1))
            .collect();
        for run in &runs {
            let c = &run.config;
            assert!(run.parent.is_none() && c.model.small);
            assert_eq!(
                (c.train.num_steps, c.train.loss_type.as_str()),
                (600, "EPELoss")
            );
        }
        // RAFT-small and the official FocusRAFT-small (not the narrow variant)
        assert_eq!(runs[0].config.model.name, "raft");
        assert_eq!(runs[1].config.model.name, "focusraft");
        assert_eq!(runs[1].config.model.fusion_init, "kaiming");
        // each recipe changes one thing of the zero-started cell
        let zero = &runs[2].config;
        let mut lower = runs[3].config.clone();
        assert_eq!((lower.optimizer.lr, lower.scheduler.lr), (4e-4, 4e-4));
        (lower.optimizer.lr, lower.scheduler.lr) = (zero.optimizer.lr, zero.scheduler.lr);
        assert_eq!(&lower, zero);
        let mut warm = runs[4].config.clone();
        assert_eq!(warm.scheduler.pct_start, 0.3);
        warm.scheduler.pct_start = zero.scheduler.pct_start;
        assert_eq!(&warm, zero);
    }
}
