//! RAFT's sequence loss (`L_p` of RAFT and FlowFormer, princeton-vl/RAFT `train.py`):
//!
//! `L = sum_i gamma^(n-i-1) * mean(valid * |f_i - f_gt|)`,
//!
//! where the mean runs over all `N * 2 * H * W` elements (invalid pixels count in the
//! denominator, as the reference's `.mean()` does) and `valid` excludes pixels whose
//! ground truth is invalid or has magnitude `>= max_flow`.

use ndarray::ArrayD;

use super::{sequence_weights, FlowTarget};
use crate::autograd::{Float, Var};

/// RAFT's L1 sequence loss.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SequenceLoss {
    /// Decay of earlier predictions' weights (RAFT: 0.8).
    pub gamma: f64,
    /// Ground-truth magnitudes at or above this are not supervised (RAFT: 400).
    pub max_flow: f64,
}

impl Default for SequenceLoss {
    fn default() -> Self {
        SequenceLoss {
            gamma: 0.8,
            max_flow: 400.0,
        }
    }
}

impl SequenceLoss {
    /// The loss over all predictions (earliest first, as RAFT returns them).
    pub fn loss<F: Float>(&self, preds: &[Var<F>], target: &FlowTarget<F>) -> Var<F> {
        let supervised = Var::constant(target.supervised(self.max_flow));
        let gt = target.flow_var();
        let weights = sequence_weights(preds.len(), self.gamma);
        let terms: Vec<Var<F>> = preds
            .iter()
            .zip(weights)
            .map(|(pred, w)| {
                l1_error(pred, &gt)
                    .mul(&supervised)
                    .mean_all()
                    .mul_scalar(w)
            })
            .collect();
        sum_terms(terms)
    }
}

/// `|pred - gt|` per element, `[N, 2, H, W]`; checks the shapes first.
pub fn l1_error<F: Float>(pred: &Var<F>, gt: &Var<F>) -> Var<F> {
    assert_eq!(
        pred.shape(),
        gt.shape(),
        "loss: prediction {:?} and ground truth {:?} differ in shape",
        pred.shape(),
        gt.shape()
    );
    pred.sub(gt).abs()
}

/// Adds up a non-empty list of scalar terms.
pub fn sum_terms<F: Float>(terms: Vec<Var<F>>) -> Var<F> {
    let mut it = terms.into_iter();
    let first = it.next().expect("loss: no predictions");
    it.fold(first, |acc, t| acc.add(&t))
}

/// Per-pixel end-point error `|f - f_gt|_2`, `[N, H, W]` (no tape).
pub fn epe_map<F: Float>(pred: &ArrayD<F>, gt: &ArrayD<F>) -> ArrayD<F> {
    let d = pred - gt;
    let du = d.index_axis(ndarray::Axis(1), 0);
    let dv = d.index_axis(ndarray::Axis(1), 1);
    ndarray::Zip::from(&du)
        .and(&dv)
        .map_collect(|&a, &b| (a * a + b * b).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_away_from, random_input};
    use ndarray::{ArrayD, IxDyn};

    fn target(seed: u64) -> FlowTarget<f64> {
        let flow = random_input(&[2, 2, 3, 5], seed).mapv(|x| 3.0 * x);
        let mut valid = ArrayD::ones(IxDyn(&[2, 3, 5]));
        valid[[0, 1, 2]] = 0.0;
        valid[[1, 0, 4]] = 0.0;
        FlowTarget::new(flow, valid).unwrap()
    }

    #[test]
    fn matches_hand_computation() {
        let t = target(1);
        let pred = t.flow.mapv(|x| x + 0.5);
        let loss = SequenceLoss::default().loss(&[Var::constant(pred)], &t);
        // every supervised element is off by 0.5; 2 of 30 pixels (4 of 60 elements) are invalid
        let expect = 0.5 * 56.0 / 60.0;
        assert!((loss.value().sum() - expect).abs() < 1e-12);
    }

    #[test]
    fn max_flow_excludes_large_displacements() {
        let mut t = target(2);
        t.flow[[0, 0, 0, 0]] = 500.0;
        let pred = t.flow.mapv(|x| x + 1.0);
        let loss = SequenceLoss::default().loss(&[Var::constant(pred)], &t);
        assert!((loss.value().sum() - 54.0 / 60.0).abs() < 1e-12);
    }

    #[test]
    fn gamma_weights_later_predictions_more() {
        let t = target(3);
        let off = |d: f64| Var::constant(t.flow.mapv(|x| x + d));
        let loss = SequenceLoss::default().loss(&[off(1.0), off(2.0)], &t);
        let per = 56.0 / 60.0;
        assert!((loss.value().sum() - (0.8 * per + 2.0 * per)).abs() < 1e-12);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let t = target(4);
        // predictions kept away from the |.| kink at the ground truth
        let d1 = random_away_from(&[2, 2, 3, 5], 5, 0.0, 0.05);
        let d2 = random_away_from(&[2, 2, 3, 5], 6, 0.0, 0.05);
        let p1 = &t.flow + &d1;
        let p2 = &t.flow + &d2;
        gradcheck("sequence_loss", &[p1, p2], |v| {
            SequenceLoss::default().loss(v, &t)
        });
    }
}
