//! The paper's published numbers (FocusFlow, Yi et al.), transcribed from `paper/focusflow.tex`
//! for the study's report: each table's caption label, the cells and what they measure.
//!
//! All EPE figures are on the FlyingChairs validation set (the paper's ablations and its
//! key-point table are all on Chairs). Notes on the transcription:
//!
//! - `main` and `detector` both come from `table:experiment_keypoint_type` ("Results on
//!   various key points"). That table prints key-point EPE only (ORB, SIFT, GF, SiLK) and
//!   parameter counts; it has no overall (all-pixel) EPE, so `main` has no "Overall EPE"
//!   cell. The paper's "GF" (GoodFeaturesToTrack) column is stored as "GFTT EPE".
//! - `detector` holds the FocusRAFT row of that table, one row per detector; the RAFT row
//!   is kept as the baseline under "RAFT <DET> EPE" columns.
//! - `training` rows are FocusRAFT's; the table's two RAFT rows (train from scratch,
//!   fine-tune) are kept under "RAFT Overall EPE" / "RAFT ORB EPE" / "RAFT Params (M)".
//! - "Params (M)" / "Extra Params (M)" are parameter counts in millions, not EPE.
//! - Not transcribed: the Sintel/KITTI multi-stage table (`table:expriment_models`), the
//!   multi-stage training study (`table:ablation_multi_stage`) and the mu/lambda plot
//!   (`fig:mixloss`).

/// One published figure: the row (setting) and column (metric) it belongs to.
pub struct PaperCell {
    /// The table's key (`main`, `loss`, `fusion`, `input`, `training`, `detector`).
    pub table: &'static str,
    /// The setting, in the study's own words (e.g. "RAFT L_p", "FocusRAFT L_mix", "1x1conv", "point", "fine-tune", "orb").
    pub row: &'static str,
    /// The metric (e.g. "Overall EPE", "ORB EPE", or the paper's column name verbatim).
    pub column: &'static str,
    /// The printed number (EPE in pixels, or a parameter count in millions).
    pub value: f64,
}

/// Where each table is in the paper (its `\label` or caption start), by key.
pub const PAPER_TABLES: &[(&str, &str)] = &[
    ("main", "table:experiment_keypoint_type"),
    ("loss", "table:ablation_mixloss"),
    ("fusion", "table:ablation_fusion_methods"),
    ("input", "table:ablation_input_mask"),
    ("training", "table:training methods"),
    ("detector", "table:experiment_keypoint_type"),
];

pub const PAPER_CELLS: &[PaperCell] = &[
    // main: table:experiment_keypoint_type (FlyingChairs key-point EPE, params)
    PaperCell {
        table: "main",
        row: "PWC-Net",
        column: "ORB EPE",
        value: 5.42,
    },
    PaperCell {
        table: "main",
        row: "PWC-Net",
        column: "SIFT EPE",
        value: 2.78,
    },
    PaperCell {
        table: "main",
        row: "PWC-Net",
        column: "GFTT EPE",
        value: 3.72,
    },
    PaperCell {
        table: "main",
        row: "PWC-Net",
        column: "SiLK EPE",
        value: 3.92,
    },
    PaperCell {
        table: "main",
        row: "PWC-Net",
        column: "Params (M)",
        value: 9.37,
    },
    PaperCell {
        table: "main",
        row: "FocusPWC-Net",
        column: "ORB EPE",
        value: 5.05,
    },
    PaperCell {
        table: "main",
        row: "FocusPWC-Net",
        column: "SIFT EPE",
        value: 2.58,
    },
    PaperCell {
        table: "main",
        row: "FocusPWC-Net",
        column: "GFTT EPE",
        value: 3.59,
    },
    PaperCell {
        table: "main",
        row: "FocusPWC-Net",
        column: "SiLK EPE",
        value: 3.8,
    },
    PaperCell {
        table: "main",
        row: "FocusPWC-Net",
        column: "Params (M)",
        value: 11.14,
    },
    PaperCell {
        table: "main",
        row: "RAFT",
        column: "ORB EPE",
        value: 3.08,
    },
    PaperCell {
        table: "main",
        row: "RAFT",
        column: "SIFT EPE",
        value: 1.37,
    },
    PaperCell {
        table: "main",
        row: "RAFT",
        column: "GFTT EPE",
        value: 2.29,
    },
    PaperCell {
        table: "main",
        row: "RAFT",
        column: "SiLK EPE",
        value: 2.4,
    },
    PaperCell {
        table: "main",
        row: "RAFT",
        column: "Params (M)",
        value: 5.25,
    },
    PaperCell {
        table: "main",
        row: "FocusRAFT",
        column: "ORB EPE",
        value: 1.82,
    },
    PaperCell {
        table: "main",
        row: "FocusRAFT",
        column: "SIFT EPE",
        value: 1.02,
    },
    PaperCell {
        table: "main",
        row: "FocusRAFT",
        column: "GFTT EPE",
        value: 1.27,
    },
    PaperCell {
        table: "main",
        row: "FocusRAFT",
        column: "SiLK EPE",
        value: 1.47,
    },
    PaperCell {
        table: "main",
        row: "FocusRAFT",
        column: "Params (M)",
        value: 7.66,
    },
    PaperCell {
        table: "main",
        row: "FlowFormer",
        column: "ORB EPE",
        value: 2.43,
    },
    PaperCell {
        table: "main",
        row: "FlowFormer",
        column: "SIFT EPE",
        value: 1.08,
    },
    PaperCell {
        table: "main",
        row: "FlowFormer",
        column: "GFTT EPE",
        value: 1.92,
    },
    PaperCell {
        table: "main",
        row: "FlowFormer",
        column: "SiLK EPE",
        value: 2.01,
    },
    PaperCell {
        table: "main",
        row: "FlowFormer",
        column: "Params (M)",
        value: 16.16,
    },
    PaperCell {
        table: "main",
        row: "FocusFlowFormer",
        column: "ORB EPE",
        value: 1.76,
    },
    PaperCell {
        table: "main",
        row: "FocusFlowFormer",
        column: "SIFT EPE",
        value: 0.84,
    },
    PaperCell {
        table: "main",
        row: "FocusFlowFormer",
        column: "GFTT EPE",
        value: 1.25,
    },
    PaperCell {
        table: "main",
        row: "FocusFlowFormer",
        column: "SiLK EPE",
        value: 1.49,
    },
    PaperCell {
        table: "main",
        row: "FocusFlowFormer",
        column: "Params (M)",
        value: 24.8,
    },
    // loss: table:ablation_mixloss (RAFT / FocusRAFT fine-tuned with each loss)
    PaperCell {
        table: "loss",
        row: "RAFT L_p",
        column: "Overall EPE",
        value: 0.69,
    },
    PaperCell {
        table: "loss",
        row: "RAFT L_p",
        column: "ORB EPE",
        value: 2.509,
    },
    PaperCell {
        table: "loss",
        row: "RAFT L_cpcl",
        column: "Overall EPE",
        value: 0.68,
    },
    PaperCell {
        table: "loss",
        row: "RAFT L_cpcl",
        column: "ORB EPE",
        value: 2.199,
    },
    PaperCell {
        table: "loss",
        row: "RAFT L_mix",
        column: "Overall EPE",
        value: 0.655,
    },
    PaperCell {
        table: "loss",
        row: "RAFT L_mix",
        column: "ORB EPE",
        value: 2.183,
    },
    PaperCell {
        table: "loss",
        row: "FocusRAFT L_p",
        column: "Overall EPE",
        value: 0.664,
    },
    PaperCell {
        table: "loss",
        row: "FocusRAFT L_p",
        column: "ORB EPE",
        value: 2.415,
    },
    PaperCell {
        table: "loss",
        row: "FocusRAFT L_cpcl",
        column: "Overall EPE",
        value: 0.69,
    },
    PaperCell {
        table: "loss",
        row: "FocusRAFT L_cpcl",
        column: "ORB EPE",
        value: 2.074,
    },
    PaperCell {
        table: "loss",
        row: "FocusRAFT L_mix",
        column: "Overall EPE",
        value: 0.64,
    },
    PaperCell {
        table: "loss",
        row: "FocusRAFT L_mix",
        column: "ORB EPE",
        value: 2.087,
    },
    // fusion: table:ablation_fusion_methods (paper's `conv` is 1x1conv)
    PaperCell {
        table: "fusion",
        row: "1x1conv-unidirection",
        column: "Overall EPE",
        value: 0.691,
    },
    PaperCell {
        table: "fusion",
        row: "1x1conv-unidirection",
        column: "ORB EPE",
        value: 1.91,
    },
    PaperCell {
        table: "fusion",
        row: "1x1conv-unidirection",
        column: "Extra Params (M)",
        value: 2.34,
    },
    PaperCell {
        table: "fusion",
        row: "1x1conv",
        column: "Overall EPE",
        value: 0.676,
    },
    PaperCell {
        table: "fusion",
        row: "1x1conv",
        column: "ORB EPE",
        value: 1.822,
    },
    PaperCell {
        table: "fusion",
        row: "1x1conv",
        column: "Extra Params (M)",
        value: 2.41,
    },
    PaperCell {
        table: "fusion",
        row: "concat",
        column: "Overall EPE",
        value: 0.688,
    },
    PaperCell {
        table: "fusion",
        row: "concat",
        column: "ORB EPE",
        value: 1.83,
    },
    PaperCell {
        table: "fusion",
        row: "concat",
        column: "Extra Params (M)",
        value: 2.67,
    },
    PaperCell {
        table: "fusion",
        row: "SA",
        column: "Overall EPE",
        value: 0.696,
    },
    PaperCell {
        table: "fusion",
        row: "SA",
        column: "ORB EPE",
        value: 1.874,
    },
    PaperCell {
        table: "fusion",
        row: "SA",
        column: "Extra Params (M)",
        value: 9.33,
    },
    PaperCell {
        table: "fusion",
        row: "CA",
        column: "Overall EPE",
        value: 0.682,
    },
    PaperCell {
        table: "fusion",
        row: "CA",
        column: "ORB EPE",
        value: 1.809,
    },
    PaperCell {
        table: "fusion",
        row: "CA",
        column: "Extra Params (M)",
        value: 9.37,
    },
    // input: table:ablation_input_mask
    PaperCell {
        table: "input",
        row: "frame",
        column: "Overall EPE",
        value: 0.686,
    },
    PaperCell {
        table: "input",
        row: "frame",
        column: "ORB EPE",
        value: 1.966,
    },
    PaperCell {
        table: "input",
        row: "neighborE",
        column: "Overall EPE",
        value: 0.691,
    },
    PaperCell {
        table: "input",
        row: "neighborE",
        column: "ORB EPE",
        value: 1.949,
    },
    PaperCell {
        table: "input",
        row: "neighborG",
        column: "Overall EPE",
        value: 0.671,
    },
    PaperCell {
        table: "input",
        row: "neighborG",
        column: "ORB EPE",
        value: 1.927,
    },
    PaperCell {
        table: "input",
        row: "context",
        column: "Overall EPE",
        value: 0.704,
    },
    PaperCell {
        table: "input",
        row: "context",
        column: "ORB EPE",
        value: 1.897,
    },
    PaperCell {
        table: "input",
        row: "point",
        column: "Overall EPE",
        value: 0.688,
    },
    PaperCell {
        table: "input",
        row: "point",
        column: "ORB EPE",
        value: 1.83,
    },
    // training: table:training methods (FocusRAFT; RAFT rows under RAFT columns)
    PaperCell {
        table: "training",
        row: "scratch",
        column: "Overall EPE",
        value: 0.741,
    },
    PaperCell {
        table: "training",
        row: "scratch",
        column: "ORB EPE",
        value: 2.045,
    },
    PaperCell {
        table: "training",
        row: "scratch",
        column: "Params (M)",
        value: 7.92,
    },
    PaperCell {
        table: "training",
        row: "fine-tune",
        column: "Overall EPE",
        value: 0.704,
    },
    PaperCell {
        table: "training",
        row: "fine-tune",
        column: "ORB EPE",
        value: 1.897,
    },
    PaperCell {
        table: "training",
        row: "fine-tune",
        column: "Params (M)",
        value: 7.92,
    },
    PaperCell {
        table: "training",
        row: "fine-tune + branch init",
        column: "Overall EPE",
        value: 0.709,
    },
    PaperCell {
        table: "training",
        row: "fine-tune + branch init",
        column: "ORB EPE",
        value: 1.981,
    },
    PaperCell {
        table: "training",
        row: "fine-tune + branch init",
        column: "Params (M)",
        value: 7.92,
    },
    PaperCell {
        table: "training",
        row: "prompt tune",
        column: "Overall EPE",
        value: 0.82,
    },
    PaperCell {
        table: "training",
        row: "prompt tune",
        column: "ORB EPE",
        value: 2.379,
    },
    PaperCell {
        table: "training",
        row: "prompt tune",
        column: "Params (M)",
        value: 3.41,
    },
    PaperCell {
        table: "training",
        row: "scratch",
        column: "RAFT Overall EPE",
        value: 0.756,
    },
    PaperCell {
        table: "training",
        row: "scratch",
        column: "RAFT ORB EPE",
        value: 2.073,
    },
    PaperCell {
        table: "training",
        row: "scratch",
        column: "RAFT Params (M)",
        value: 5.25,
    },
    PaperCell {
        table: "training",
        row: "fine-tune",
        column: "RAFT Overall EPE",
        value: 0.701,
    },
    PaperCell {
        table: "training",
        row: "fine-tune",
        column: "RAFT ORB EPE",
        value: 2.027,
    },
    PaperCell {
        table: "training",
        row: "fine-tune",
        column: "RAFT Params (M)",
        value: 5.25,
    },
    // detector: FocusRAFT (and RAFT) rows of table:experiment_keypoint_type
    PaperCell {
        table: "detector",
        row: "orb",
        column: "ORB EPE",
        value: 1.82,
    },
    PaperCell {
        table: "detector",
        row: "orb",
        column: "RAFT ORB EPE",
        value: 3.08,
    },
    PaperCell {
        table: "detector",
        row: "sift",
        column: "SIFT EPE",
        value: 1.02,
    },
    PaperCell {
        table: "detector",
        row: "sift",
        column: "RAFT SIFT EPE",
        value: 1.37,
    },
    PaperCell {
        table: "detector",
        row: "goodfeature",
        column: "GFTT EPE",
        value: 1.27,
    },
    PaperCell {
        table: "detector",
        row: "goodfeature",
        column: "RAFT GFTT EPE",
        value: 2.29,
    },
    PaperCell {
        table: "detector",
        row: "silk",
        column: "SiLK EPE",
        value: 1.47,
    },
    PaperCell {
        table: "detector",
        row: "silk",
        column: "RAFT SiLK EPE",
        value: 2.4,
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    /// The row names each table may use.
    const ALLOWED: &[(&str, &[&str])] = &[
        (
            "main",
            &[
                "RAFT",
                "FocusRAFT",
                "PWC-Net",
                "FocusPWC-Net",
                "FlowFormer",
                "FocusFlowFormer",
            ],
        ),
        (
            "loss",
            &[
                "RAFT L_p",
                "RAFT L_cpcl",
                "RAFT L_mix",
                "FocusRAFT L_p",
                "FocusRAFT L_cpcl",
                "FocusRAFT L_mix",
            ],
        ),
        (
            "fusion",
            &["1x1conv", "1x1conv-unidirection", "concat", "SA", "CA"],
        ),
        (
            "input",
            &["point", "neighborE", "neighborG", "context", "frame"],
        ),
        (
            "training",
            &[
                "scratch",
                "fine-tune",
                "fine-tune + branch init",
                "prompt tune",
            ],
        ),
        ("detector", &["orb", "sift", "goodfeature", "silk"]),
    ];

    #[test]
    fn cells_use_allowed_names_and_positive_values() {
        for cell in PAPER_CELLS {
            let rows = ALLOWED
                .iter()
                .find(|(table, _)| *table == cell.table)
                .map(|(_, rows)| *rows)
                .unwrap_or_else(|| panic!("unknown table {:?}", cell.table));
            assert!(
                rows.contains(&cell.row),
                "row {:?} not allowed in table {:?}",
                cell.row,
                cell.table
            );
            assert!(
                PAPER_TABLES.iter().any(|(key, _)| *key == cell.table),
                "table {:?} has no PAPER_TABLES entry",
                cell.table
            );
            assert!(
                cell.value.is_finite() && cell.value > 0.0,
                "{}/{}/{}: {}",
                cell.table,
                cell.row,
                cell.column,
                cell.value
            );
        }
    }
}
