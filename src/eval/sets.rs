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
    /// Consecutive pairs pooled into one key-point mean before the mean over groups: 1 (a
    /// mean of per-pair means, the default) or the official evaluation's batch
    /// ([`KeypointMean::batch`]).
    pub keypoint_batch: usize,
}

/// How key-point EPE is averaged over the pairs (`--keypoint-mean`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum KeypointMean {
    /// The mean over pairs of each pair's key-point mean (pairs without key points skipped).
    #[default]
    Pair,
    /// As the official `evaluate.py`: the key-point mean of each DataLoader batch (the key
    /// points of its pairs pooled), then the mean over batches; `validate_sintel` loads 4
    /// pairs per batch, `validate_chairs` and `validate_kitti` 1 (there it equals `pair`).
    Official,
}

impl KeypointMean {
    /// Pairs per group on `dataset`.
    pub fn batch(self, dataset: EvalDataset) -> usize {
        match (self, dataset) {
            (KeypointMean::Official, EvalDataset::Sintel) => 4,
            _ => 1,
        }
    }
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
