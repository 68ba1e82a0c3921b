//! The `OPTIMIZER` (AdamW) and `SCHEDULER` (OneCycleLR) sections of an experiment config, with
//! the official YAML's keys and defaults (`ff-raft/train.py`).

use serde::{Deserialize, Serialize};

/// `OPTIMIZER` section (AdamW).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct Optimizer {
    /// Learning rate.
    pub lr: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// Adam epsilon.
    pub epsilon: f64,
}

impl Default for Optimizer {
    fn default() -> Self {
        Optimizer {
            lr: 4e-4,
            weight_decay: 1e-5,
            epsilon: 1e-8,
        }
    }
}

/// `SCHEDULER` section (OneCycleLR, `total_steps = NUM_STEPS + EXTRA_STEPS`, `pct_start = 0.05`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct Scheduler {
    /// Peak learning rate.
    pub lr: f64,
    /// Fraction of steps spent warming up.
    pub pct_start: f64,
    /// `linear` or `cos`.
    pub anneal_strategy: String,
    /// Steps added to `NUM_STEPS` for OneCycleLR's total: the official code's 100 (a run then
    /// ends before the learning rate has annealed: at about a third of the peak after 200
    /// steps), or 0 (the schedule ends exactly at the last step).
    pub extra_steps: usize,
}

impl Default for Scheduler {
    fn default() -> Self {
        Scheduler {
            lr: 4e-4,
            pct_start: 0.05,
            anneal_strategy: "linear".into(),
            extra_steps: 100,
        }
    }
}
