//! PWC-Net's training loss as the official FocusFlow `ff-pwcnet/losses/losses.py`
//! (`EPELoss.multiscaleEPE`, and its `CPCL` / `MixLoss` variants), on the five flows of
//! [`crate::nets::pwcnet::PwcNet`] (finest first, in the net's
//! [`crate::nets::pwcnet::InputConvention::flow_unit`]: 20 px for sniklaus, 1 px official).
//!
//! Per scale `l` with prediction `f_l` `[N, 2, h, w]` and weight `w_l` ([0.005, 0.01, 0.02,
//! 0.08, 0.32] finest first): the target divided by `div_flow` (20 or 1) is downsampled to `h x w`
//! (`F.interpolate(mode='area')`, or the sparse max/min pooling for KITTI), the EPE map is
//! `|f - t|_2` (`pretrain`) or `(|f - t|_1 + eps)^q` (fine-tune), and the term is
//! `sum(EPE) / N` (sparse: over pixels whose target is not exactly (0, 0)).
//! CPCL: the mask is resized bilinearly to `h x w`, binarised (> 0), convolved with the
//! official kernel, and the term is `sum(EPE alpha) / sum(alpha) * h w`. Mix:
//! `sum(EPE) + lambda sum(EPE alpha) / sum(alpha) h w` (the official code drops the `/ N`
//! there); an empty mask leaves only `sum(EPE)`.

use ndarray::{Array4, ArrayD, Axis};

use super::cpcl::{as_nchw_mask, Cpcl};
use crate::autograd::ops::resize_bilinear;
use crate::autograd::{Float, Var};

/// `LOSS_MODE`: the EPE map's definition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EpeMode {
    /// `torch.norm(t - f, 2, 1)`.
    Pretrain,
    /// `(torch.norm(t - f, 1, 1) + epsilon) ** q` (`LOSS_Q`, `LOSS_EPSILON`).
    Robust { q: f64, epsilon: f64 },
}

/// Which key-point term is added per scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KeypointTerm {
    None,
    /// `CPCL`: the key-point term alone.
    Cpcl(Cpcl),
    /// `MixLoss`: EPE plus `lambda` times the key-point term.
    Mix {
        cpcl: Cpcl,
        lambda: f64,
    },
}

/// The multi-scale loss.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MultiscaleEpe {
    /// `LOSS_WEIGHTS`, finest first.
    pub weights: [f64; 5],
    pub mode: EpeMode,
    /// The targets are divided by this: the network's flow unit (sniklaus PWC-Net: 20; the
    /// official FocusPWC: 1; `pwc_loss::multiscale_loss` sets it from the convention).
    pub div_flow: f64,
    /// KITTI: sparse max pooling and (0, 0) = invalid.
    pub sparse: bool,
    pub keypoints: KeypointTerm,
}

impl Default for MultiscaleEpe {
    fn default() -> Self {
        MultiscaleEpe {
            weights: [0.005, 0.01, 0.02, 0.08, 0.32],
            mode: EpeMode::Pretrain,
            div_flow: 20.0,
            sparse: false,
            keypoints: KeypointTerm::None,
        }
    }
}

/// `[lo, hi)` of PyTorch's adaptive pooling bin `i` of `out` over `len`.
fn bin(i: usize, out: usize, len: usize) -> (usize, usize) {
    (i * len / out, ((i + 1) * len).div_ceil(out))
}

/// `F.interpolate(x, (h, w), mode='area')` (= `adaptive_avg_pool2d`), or with `sparse` the
/// official `sparse_max_pool`: `amax(x * (x > 0)) - amax(-x * (x < 0))` per bin.
pub fn downsample_target<F: Float>(x: &ArrayD<F>, h: usize, w: usize, sparse: bool) -> ArrayD<F> {
    let s = x.shape();
    let (n, c, hi, wi) = (s[0], s[1], s[2], s[3]);
    Array4::from_shape_fn((n, c, h, w), |(b, ch, oy, ox)| {
        let ((y0, y1), (x0, x1)) = (bin(oy, h, hi), bin(ox, w, wi));
        let cells = (y0..y1).flat_map(|y| (x0..x1).map(move |xx| (y, xx)));
        if sparse {
            let (mut pos, mut neg) = (F::zero(), F::zero());
            for (y, xx) in cells {
                let v = x[[b, ch, y, xx]];
                pos = pos.max(v.max(F::zero()));
                neg = neg.max((-v).max(F::zero()));
            }
            pos - neg
        } else {
            let sum: F = cells.map(|(y, xx)| x[[b, ch, y, xx]]).sum();
            sum / F::cast(((y1 - y0) * (x1 - x0)) as f64)
        }
    })
    .into_dyn()
}

impl MultiscaleEpe {
    /// The EPE map `[N, h, w]` of `pred` against the (already scaled) target.
    fn epe_map<F: Float>(&self, pred: &Var<F>, target: &ArrayD<F>) -> Var<F> {
        let d = pred.sub(&Var::constant(target.clone()));
        match self.mode {
            EpeMode::Pretrain => d.mul(&d).sum_axes(&[1], false).sqrt(),
            EpeMode::Robust { q, epsilon } => d
                .abs()
                .sum_axes(&[1], false)
                .add_scalar(epsilon)
                .pow_scalar(q),
        }
    }

    /// The weighted sum over the scales. `target` is the flow in pixels `[N, 2, H, W]`;
    /// `mask` frame one's key-point mask (`[N, 1, H, W]` or `[N, H, W]`), required by the
    /// CPCL and mix variants.
    pub fn loss<F: Float>(
        &self,
        preds: &[Var<F>],
        target: &ArrayD<F>,
        mask: Option<&ArrayD<F>>,
    ) -> Result<Var<F>, String> {
        if preds.len() != self.weights.len() {
            return Err(format!("multiscale EPE needs 5 flows, got {}", preds.len()));
        }
        let s = target.shape();
        if s.len() != 4 || s[1] != 2 {
            return Err(format!("flow target must be [N, 2, H, W], got {s:?}"));
        }
        let mask = match (self.keypoints, mask) {
            (KeypointTerm::None, _) => None,
            (_, Some(m)) => Some(as_nchw_mask(m)),
            (_, None) => return Err("the CPCL / mix loss needs the key-point mask".into()),
        };
        let scaled = target.mapv(|v| v * F::cast(1.0 / self.div_flow));
        let batch = s[0] as f64;
        let mut total: Option<Var<F>> = None;
        for (pred, &weight) in preds.iter().zip(&self.weights) {
            let ps = pred.shape();
            if ps.len() != 4 || ps[0] != s[0] || ps[1] != 2 {
                return Err(format!("prediction {ps:?} does not match target {s:?}"));
            }
            let (h, w) = (ps[2], ps[3]);
            let t = downsample_target(&scaled, h, w, self.sparse);
            let mut epe = self.epe_map(pred, &t);
            if self.sparse {
                let valid = t.map_axis(Axis(1), |v| {
                    if v.iter().all(|x| *x == F::zero()) {
                        F::zero()
                    } else {
                        F::one()
                    }
                });
                epe = epe.mul(&Var::constant(valid));
            }
            let keypoint = |cpcl: &Cpcl| {
                let m = resize_bilinear(mask.as_ref().expect("mask checked above"), h, w, false);
                let alpha = cpcl.weights(&m).index_axis_move(Axis(1), 0);
                let denom = alpha.sum();
                (denom > F::zero()).then(|| {
                    epe.mul(&Var::constant(alpha))
                        .sum_all()
                        .mul_scalar((h * w) as f64 / denom.as_f64())
                })
            };
            let term = match self.keypoints {
                KeypointTerm::None => epe.sum_all().mul_scalar(1.0 / batch),
                KeypointTerm::Cpcl(c) => {
                    keypoint(&c).unwrap_or_else(|| epe.sum_all().mul_scalar(0.0))
                }
                KeypointTerm::Mix { cpcl, lambda } => match keypoint(&cpcl) {
                    Some(k) => epe.sum_all().add(&k.mul_scalar(lambda)),
                    None => epe.sum_all(),
                },
            };
            let term = term.mul_scalar(weight);
            total = Some(match total {
                Some(acc) => acc.add(&term),
                None => term,
            });
        }
        Ok(total.expect("five scales"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_away_from};

    fn shapes() -> Vec<[usize; 4]> {
        [(8, 12), (4, 6), (2, 3), (1, 2), (1, 1)]
            .iter()
            .map(|&(h, w)| [2, 2, h, w])
            .collect()
    }

    #[test]
    fn multiscale_area_downsampling_matches_adaptive_avg_pool() {
        // F.interpolate(arange(5.).view(1,1,1,5), (1, 3), mode='area') = [0.5, 2, 3.5].
        let x = Array4::from_shape_fn((1, 1, 1, 5), |(_, _, _, i)| i as f64).into_dyn();
        let y = downsample_target(&x, 1, 3, false);
        assert_eq!(y.iter().copied().collect::<Vec<_>>(), [0.5, 2.0, 3.5]);
        let z = Array4::from_shape_vec((1, 1, 1, 4), vec![0.0, -3.0, 2.0, 0.0]).unwrap();
        let p = downsample_target(&z.into_dyn(), 1, 2, true);
        assert_eq!(p.iter().copied().collect::<Vec<_>>(), [-3.0, 2.0]);
    }

    #[test]
    fn multiscale_pretrain_value_and_gradient() {
        // A constant target of (20, 0) px is (1, 0) at every scale: the loss of zero
        // predictions is sum_l w_l h_l w_l (one per pixel, per sample, mean over the batch).
        let target = ArrayD::from_shape_fn(ndarray::IxDyn(&[2, 2, 16, 24]), |i| {
            if i[1] == 0 {
                20.0
            } else {
                0.0
            }
        });
        let loss = MultiscaleEpe::default();
        let zeros: Vec<Var<f64>> = shapes()
            .iter()
            .map(|s| Var::constant(ArrayD::zeros(ndarray::IxDyn(s))))
            .collect();
        let v = loss.loss(&zeros, &target, None).unwrap().value().sum();
        let want: f64 = [96.0, 24.0, 6.0, 2.0, 1.0]
            .iter()
            .zip(loss.weights)
            .map(|(a, b)| a * b)
            .sum();
        assert!((v - want).abs() < 1e-12, "{v} vs {want}");
        let inputs: Vec<_> = shapes()
            .iter()
            .enumerate()
            .map(|(i, s)| random_away_from(s, 30 + i as u64, 0.5, 0.05))
            .collect();
        gradcheck("multiscale_pretrain", &inputs, |p| {
            loss.loss(p, &target, None).unwrap()
        });
    }

    #[test]
    fn multiscale_robust_mix_gradient() {
        let target = random_away_from(&[2, 2, 16, 24], 40, 0.5, 0.05).mapv(|v| 20.0 * v);
        let mask = ArrayD::from_shape_fn(ndarray::IxDyn(&[2, 1, 16, 24]), |i| {
            if (i[2] * 7 + i[3] * 3) % 11 == 0 {
                255.0
            } else {
                0.0
            }
        });
        let loss = MultiscaleEpe {
            mode: EpeMode::Robust {
                q: 0.4,
                epsilon: 0.01,
            },
            keypoints: KeypointTerm::Mix {
                cpcl: Cpcl::default(),
                lambda: 1.0,
            },
            ..MultiscaleEpe::default()
        };
        // Predictions far from the downsampled target keep |d| away from the abs kink.
        let inputs: Vec<_> = shapes()
            .iter()
            .enumerate()
            .map(|(i, s)| random_away_from(s, 50 + i as u64, 0.0, 0.1).mapv(|v| v + 3.0))
            .collect();
        gradcheck("multiscale_robust_mix", &inputs, |p| {
            loss.loss(p, &target, Some(&mask)).unwrap()
        });
        assert!(loss.loss(&[], &target, Some(&mask)).is_err());
    }
}
