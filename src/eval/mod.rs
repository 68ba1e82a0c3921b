//! Evaluation as the paper reports it: the validation splits, the metrics (Overall EPE,
//! key-point EPE, `L_c`), the evaluation of any predictor over a split, flow files of any
//! method (`focusflow eval-flows`) and the pictures of a pair. Knows nothing of training.

pub mod checks;
pub mod evaluate;
// test-only fixtures: tiny Sintel and KITTI trees, shared with `train` and `cli` tests
#[cfg(test)]
pub(crate) mod fixtures;
pub mod flow_masks;
pub mod flows;
pub mod metrics;
pub mod sets;
pub mod viz;
