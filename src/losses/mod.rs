//! The training objectives: each host network's original loss `L_p`, the paper's Conditional
//! Point Control Loss (CPCL) and the mix loss `L_mix = L_p + lambda * L_cpcl` (paper Eq. mix).
//!
//! Predictions are tracked [`Var`](crate::autograd::Var)s, `[N, 2, H, W]`; the ground truth is
//! a [`FlowTarget`] of plain arrays (no gradient flows into data).

pub mod cpcl;
pub mod mix;
pub mod multiscale;
pub mod sequence;

pub use cpcl::{Cpcl, CpclMode};
pub use mix::MixLoss;
pub use sequence::SequenceLoss;

use ndarray::{ArrayD, Axis, Zip};

use crate::autograd::Float;

/// Ground truth of one batch.
#[derive(Clone, Debug)]
pub struct FlowTarget<F: Float> {
    /// `[N, 2, H, W]`, (u, v) in pixels.
    pub flow: ArrayD<F>,
    /// `[N, H, W]`, 1 where the ground truth is valid (KITTI's sparse validity, or all ones).
    pub valid: ArrayD<F>,
}

impl<F: Float> FlowTarget<F> {
    /// Checks the shapes: flow `[N, 2, H, W]`, valid `[N, H, W]`.
    pub fn new(flow: ArrayD<F>, valid: ArrayD<F>) -> Result<Self, String> {
        let s = flow.shape();
        if s.len() != 4 || s[1] != 2 {
            return Err(format!("flow target must be [N, 2, H, W], got {s:?}"));
        }
        if valid.shape() != [s[0], s[2], s[3]] {
            return Err(format!(
                "valid mask must be [{}, {}, {}], got {:?}",
                s[0],
                s[2],
                s[3],
                valid.shape()
            ));
        }
        Ok(FlowTarget { flow, valid })
    }

    /// The pixels that are supervised, `[N, 1, H, W]` in {0, 1}: valid and with
    /// `|gt| < max_flow`, as RAFT's `valid = (valid >= 0.5) & (mag < max_flow)`.
    pub fn supervised(&self, max_flow: f64) -> ArrayD<F> {
        let u = self.flow.index_axis(Axis(1), 0);
        let v = self.flow.index_axis(Axis(1), 1);
        let max_flow = F::cast(max_flow);
        let half = F::cast(0.5);
        let mask = Zip::from(&u)
            .and(&v)
            .and(&self.valid)
            .map_collect(|&u, &v, &ok| {
                if ok >= half && (u * u + v * v).sqrt() < max_flow {
                    F::one()
                } else {
                    F::zero()
                }
            });
        mask.insert_axis(Axis(1))
    }

    /// `[N, 2, H, W]` as a constant for the tape.
    pub fn flow_var(&self) -> crate::autograd::Var<F> {
        crate::autograd::Var::constant(self.flow.clone())
    }
}

/// The weights `gamma^(n - i - 1)` of a sequence of `n` predictions (RAFT's sequence loss).
pub fn sequence_weights(n: usize, gamma: f64) -> Vec<f64> {
    (0..n).map(|i| gamma.powi((n - i - 1) as i32)).collect()
}
