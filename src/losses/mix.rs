//! The mix loss (paper Eq. mix): `L_mix = L_p + lambda * L_cpcl`, applied to every prediction
//! of the sequence with RAFT's weights `gamma^(n-i-1)`, as the official `MixLoss`.

use ndarray::ArrayD;

use super::sequence::{l1_error, sum_terms};
use super::{sequence_weights, Cpcl, FlowTarget, SequenceLoss};
use crate::autograd::{Float, Var};

/// `L_p + lambda * L_cpcl` per prediction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixLoss {
    /// The supervised part `L_p` (RAFT's L1 sequence loss; its gamma and max_flow are shared
    /// with the key-point part).
    pub sequence: SequenceLoss,
    /// The key-point part.
    pub cpcl: Cpcl,
    /// `lambda` (official `LOSS_LAMDA`; paper: 1).
    pub lambda: f64,
}

impl Default for MixLoss {
    /// The paper's setting: `mu = 1, sigma = 0.01, lambda = 1`.
    fn default() -> Self {
        MixLoss {
            sequence: SequenceLoss::default(),
            cpcl: Cpcl::default(),
            lambda: 1.0,
        }
    }
}

impl MixLoss {
    /// The loss over all predictions; `mask` is frame 1's key-point mask.
    pub fn loss<F: Float>(
        &self,
        preds: &[Var<F>],
        target: &FlowTarget<F>,
        mask: &ArrayD<F>,
    ) -> Var<F> {
        let supervised = target.supervised(self.sequence.max_flow);
        let alpha = self.cpcl.weights(&super::cpcl::as_nchw_mask(mask));
        let gt = target.flow_var();
        let supervised_var = Var::constant(supervised.clone());
        let terms = preds
            .iter()
            .zip(sequence_weights(preds.len(), self.sequence.gamma))
            .map(|(p, w)| {
                let lp = l1_error(p, &gt).mul(&supervised_var).mean_all();
                let lc = self.cpcl.term(p, &gt, &alpha, &supervised);
                lp.add(&lc.mul_scalar(self.lambda)).mul_scalar(w)
            })
            .collect();
        sum_terms(terms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_away_from, random_input};
    use ndarray::IxDyn;

    fn setup() -> (FlowTarget<f64>, ArrayD<f64>, Vec<ArrayD<f64>>) {
        let flow = random_input(&[2, 2, 4, 5], 1).mapv(|x| 2.0 * x);
        let mut valid = ArrayD::ones(IxDyn(&[2, 4, 5]));
        valid[[0, 3, 1]] = 0.0;
        let t = FlowTarget::new(flow, valid).unwrap();
        let mask = random_input(&[2, 1, 4, 5], 2).mapv(|x| if x > 0.4 { 255.0 } else { 0.0 });
        let preds = (0..3)
            .map(|i| &t.flow + &random_away_from(&[2, 2, 4, 5], 3 + i, 0.0, 0.05))
            .collect();
        (t, mask, preds)
    }

    #[test]
    fn lambda_zero_is_the_sequence_loss() {
        let (t, mask, preds) = setup();
        let preds: Vec<Var<f64>> = preds.into_iter().map(Var::constant).collect();
        let mix = MixLoss {
            lambda: 0.0,
            ..MixLoss::default()
        };
        let a = mix.loss(&preds, &t, &mask).value().sum();
        let b = SequenceLoss::default().loss(&preds, &t).value().sum();
        assert!((a - b).abs() < 1e-12);
    }

    #[test]
    fn is_sequence_plus_lambda_cpcl() {
        let (t, mask, preds) = setup();
        let preds: Vec<Var<f64>> = preds.into_iter().map(Var::constant).collect();
        let mix = MixLoss {
            lambda: 2.5,
            ..MixLoss::default()
        };
        let a = mix.loss(&preds, &t, &mask).value().sum();
        let lp = SequenceLoss::default().loss(&preds, &t).value().sum();
        let lc = Cpcl::default()
            .loss(&preds, &t, &mask, &SequenceLoss::default())
            .value()
            .sum();
        assert!((a - (lp + 2.5 * lc)).abs() < 1e-12);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let (t, mask, preds) = setup();
        let mix = MixLoss::default();
        gradcheck("mix_loss", &preds, |v| mix.loss(v, &t, &mask));
    }
}
