//! The validation splits that evaluation runs on: which dataset, and one copy of its pairs per
//! detector's key-point masks.

use crate::data::datasets::FlowDataset;
use crate::data::keypoints::tree::Dataset;

/// A validation split with one mask set per detector of `CRITERION.VAL_MASKS`.
pub struct ValidationSet {
    /// Dataset name for reports (`chairs`, `sintel-clean`, `kitti`; `-train` for the train split).
    pub name: String,
    /// The pairs, each copy carrying the masks of one detector.
    pub by_detector: Vec<(String, FlowDataset)>,
    /// KITTI: sparse ground truth, evaluated with KITTI's protocol (padding at the bottom,
    /// Overall EPE as a mean of per-image means, Fl-all).
    pub sparse: bool,
}

/// The datasets `focusflow eval` knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalDataset {
    /// FlyingChairs (`FlyingChairs_train_val.txt`).
    Chairs,
    /// MPI-Sintel with the paper's `Sintel_split.txt`.
    Sintel,
    /// KITTI 2015 with the paper's `KITTI_split.txt`.
    Kitti,
}

impl EvalDataset {
    /// The `focusflow keypoints --dataset` name and the official layout, for error messages.
    pub(crate) fn describe(self) -> (Dataset, &'static str) {
        match self {
            EvalDataset::Chairs => (Dataset::Chairs, "FlyingChairs_release/data/*.ppm, *.flo"),
            EvalDataset::Sintel => (
                Dataset::Sintel,
                "Sintel[-custom]/training/{clean,final,flow}/<scene>/",
            ),
            EvalDataset::Kitti => (
                Dataset::Kitti,
                "KITTI[-custom]/training/{image_2,flow_occ}/",
            ),
        }
    }
}
