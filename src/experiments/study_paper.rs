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
//!   is kept as the baseline under `"RAFT <DET> EPE"` columns.
//! - `training` rows are FocusRAFT's but for "RAFT scratch" and "RAFT fine-tune", the
//!   table's two RAFT rows.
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

/// One [`PaperCell`], written on one line.
const fn cell(
    table: &'static str,
    row: &'static str,
    column: &'static str,
    value: f64,
) -> PaperCell {
    PaperCell {
        table,
        row,
        column,
        value,
    }
}

#[rustfmt::skip]
pub const PAPER_CELLS: &[PaperCell] = &[
    // main: table:experiment_keypoint_type (FlyingChairs key-point EPE, params)
    cell("main", "PWC-Net", "ORB EPE", 5.42),
    cell("main", "PWC-Net", "SIFT EPE", 2.78),
    cell("main", "PWC-Net", "GFTT EPE", 3.72),
    cell("main", "PWC-Net", "SiLK EPE", 3.92),
    cell("main", "PWC-Net", "Params (M)", 9.37),
    cell("main", "FocusPWC-Net", "ORB EPE", 5.05),
    cell("main", "FocusPWC-Net", "SIFT EPE", 2.58),
    cell("main", "FocusPWC-Net", "GFTT EPE", 3.59),
    cell("main", "FocusPWC-Net", "SiLK EPE", 3.8),
    cell("main", "FocusPWC-Net", "Params (M)", 11.14),
    cell("main", "RAFT", "ORB EPE", 3.08),
    cell("main", "RAFT", "SIFT EPE", 1.37),
    cell("main", "RAFT", "GFTT EPE", 2.29),
    cell("main", "RAFT", "SiLK EPE", 2.4),
    cell("main", "RAFT", "Params (M)", 5.25),
    cell("main", "FocusRAFT", "ORB EPE", 1.82),
    cell("main", "FocusRAFT", "SIFT EPE", 1.02),
    cell("main", "FocusRAFT", "GFTT EPE", 1.27),
    cell("main", "FocusRAFT", "SiLK EPE", 1.47),
    cell("main", "FocusRAFT", "Params (M)", 7.66),
    cell("main", "FlowFormer", "ORB EPE", 2.43),
    cell("main", "FlowFormer", "SIFT EPE", 1.08),
    cell("main", "FlowFormer", "GFTT EPE", 1.92),
    cell("main", "FlowFormer", "SiLK EPE", 2.01),
    cell("main", "FlowFormer", "Params (M)", 16.16),
    cell("main", "FocusFlowFormer", "ORB EPE", 1.76),
    cell("main", "FocusFlowFormer", "SIFT EPE", 0.84),
    cell("main", "FocusFlowFormer", "GFTT EPE", 1.25),
    cell("main", "FocusFlowFormer", "SiLK EPE", 1.49),
    cell("main", "FocusFlowFormer", "Params (M)", 24.8),
    // loss: table:ablation_mixloss (RAFT / FocusRAFT fine-tuned with each loss)
    cell("loss", "RAFT L_p", "Overall EPE", 0.69),
    cell("loss", "RAFT L_p", "ORB EPE", 2.509),
    cell("loss", "RAFT L_cpcl", "Overall EPE", 0.68),
    cell("loss", "RAFT L_cpcl", "ORB EPE", 2.199),
    cell("loss", "RAFT L_mix", "Overall EPE", 0.655),
    cell("loss", "RAFT L_mix", "ORB EPE", 2.183),
    cell("loss", "FocusRAFT L_p", "Overall EPE", 0.664),
    cell("loss", "FocusRAFT L_p", "ORB EPE", 2.415),
    cell("loss", "FocusRAFT L_cpcl", "Overall EPE", 0.69),
    cell("loss", "FocusRAFT L_cpcl", "ORB EPE", 2.074),
    cell("loss", "FocusRAFT L_mix", "Overall EPE", 0.64),
    cell("loss", "FocusRAFT L_mix", "ORB EPE", 2.087),
    // fusion: table:ablation_fusion_methods (paper's `conv` is 1x1conv)
    cell("fusion", "1x1conv-unidirection", "Overall EPE", 0.691),
    cell("fusion", "1x1conv-unidirection", "ORB EPE", 1.91),
    cell("fusion", "1x1conv-unidirection", "Extra Params (M)", 2.34),
    cell("fusion", "1x1conv", "Overall EPE", 0.676),
    cell("fusion", "1x1conv", "ORB EPE", 1.822),
    cell("fusion", "1x1conv", "Extra Params (M)", 2.41),
    cell("fusion", "concat", "Overall EPE", 0.688),
    cell("fusion", "concat", "ORB EPE", 1.83),
    cell("fusion", "concat", "Extra Params (M)", 2.67),
    cell("fusion", "SA", "Overall EPE", 0.696),
    cell("fusion", "SA", "ORB EPE", 1.874),
    cell("fusion", "SA", "Extra Params (M)", 9.33),
    cell("fusion", "CA", "Overall EPE", 0.682),
    cell("fusion", "CA", "ORB EPE", 1.809),
    cell("fusion", "CA", "Extra Params (M)", 9.37),
    // input: table:ablation_input_mask
    cell("input", "frame", "Overall EPE", 0.686),
    cell("input", "frame", "ORB EPE", 1.966),
    cell("input", "neighborE", "Overall EPE", 0.691),
    cell("input", "neighborE", "ORB EPE", 1.949),
    cell("input", "neighborG", "Overall EPE", 0.671),
    cell("input", "neighborG", "ORB EPE", 1.927),
    cell("input", "context", "Overall EPE", 0.704),
    cell("input", "context", "ORB EPE", 1.897),
    cell("input", "point", "Overall EPE", 0.688),
    cell("input", "point", "ORB EPE", 1.83),
    // training: table:training methods (FocusRAFT; RAFT rows under RAFT columns)
    cell("training", "scratch", "Overall EPE", 0.741),
    cell("training", "scratch", "ORB EPE", 2.045),
    cell("training", "scratch", "Params (M)", 7.92),
    cell("training", "fine-tune", "Overall EPE", 0.704),
    cell("training", "fine-tune", "ORB EPE", 1.897),
    cell("training", "fine-tune", "Params (M)", 7.92),
    cell("training", "fine-tune + branch init", "Overall EPE", 0.709),
    cell("training", "fine-tune + branch init", "ORB EPE", 1.981),
    cell("training", "fine-tune + branch init", "Params (M)", 7.92),
    cell("training", "prompt tune", "Overall EPE", 0.82),
    cell("training", "prompt tune", "ORB EPE", 2.379),
    cell("training", "prompt tune", "Params (M)", 3.41),
    cell("training", "RAFT scratch", "Overall EPE", 0.756),
    cell("training", "RAFT scratch", "ORB EPE", 2.073),
    cell("training", "RAFT scratch", "Params (M)", 5.25),
    cell("training", "RAFT fine-tune", "Overall EPE", 0.701),
    cell("training", "RAFT fine-tune", "ORB EPE", 2.027),
    cell("training", "RAFT fine-tune", "Params (M)", 5.25),
    // detector: FocusRAFT (and RAFT) rows of table:experiment_keypoint_type
    cell("detector", "orb", "ORB EPE", 1.82),
    cell("detector", "orb", "RAFT ORB EPE", 3.08),
    cell("detector", "sift", "SIFT EPE", 1.02),
    cell("detector", "sift", "RAFT SIFT EPE", 1.37),
    cell("detector", "goodfeature", "GFTT EPE", 1.27),
    cell("detector", "goodfeature", "RAFT GFTT EPE", 2.29),
    cell("detector", "silk", "SiLK EPE", 1.47),
    cell("detector", "silk", "RAFT SiLK EPE", 2.4),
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
                "RAFT scratch",
                "RAFT fine-tune",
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
