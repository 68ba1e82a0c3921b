//! The Conditional Point Control Loss (paper Eq. CPCL):
//!
//! `L_cpcl = sum_i alpha_i |f_i - f_gt,i|_p / sum_i alpha_i`,
//!
//! with key-point weights `alpha_i` (paper Eq. alpha): for every key point `j` within
//! `|i - j|_2 <= (mu - 1) / 2`, add `1 / (sigma sqrt(2 pi)) exp(-|i - j|^2 / (2 sigma^2))`;
//! zero elsewhere. Two modes, side by side:
//!
//! | | `Official` (default; the released code's `CPCL`/`MixLoss`) | `Paper` (the equation as printed) |
//! |---|---|---|
//! | weights | binary mask convolved with `get_kernel(mu, sigma)`: a `mu x mu` square of `exp(-(x^2+y^2)/2 sigma^2)` sampled at `linspace(-3 sigma, 3 sigma, mu)`, normalized to sum 1 | the Gaussian above at pixel distances, on the disc of radius `(mu-1)/2`, unnormalized |
//! | numerator | `sum(valid * alpha * |d|_1)` over both flow channels | the same |
//! | denominator | `sum(alpha)` over all pixels, valid or not | `sum(alpha * valid)` |
//!
//! They agree when `mu = 1` and every pixel is valid (both are then the mean L1 error over
//! the key points). With `sigma = (mu - 1) / 6` the official kernel samples the Gaussian at
//! whole-pixel offsets too, and differs only by its square support. The paper's main
//! setting is `mu = 1, sigma = 0.01` (point supervision).
//!
//! An empty key-point mask gives a zero loss in both modes (the official RAFT code divides
//! by zero there; its PWC-Net code returns 0, which we follow).

use ndarray::{ArrayD, Axis};

use super::sequence::{l1_error, sum_terms};
use super::{sequence_weights, FlowTarget, SequenceLoss};
use crate::autograd::{Float, Var};

/// Which definition of CPCL to use (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum CpclMode {
    /// The released code (`FocusFlow_official`, `losses.py`).
    #[default]
    Official,
    /// The paper's equations as printed.
    Paper,
}

/// The CPCL of one or more predictions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cpcl {
    /// Neighbourhood diameter `mu` in pixels (odd; official `LOSS_KERNEL_SIZE`).
    pub kernel_size: usize,
    /// Gaussian `sigma` in pixels (official `LOSS_SIGMA`).
    pub sigma: f64,
    /// Definition to follow.
    pub mode: CpclMode,
}

impl Default for Cpcl {
    /// The paper's setting: point supervision, `mu = 1`, `sigma = 0.01`.
    fn default() -> Self {
        Cpcl {
            kernel_size: 1,
            sigma: 0.01,
            mode: CpclMode::Official,
        }
    }
}

impl Cpcl {
    /// Checks the parameters (the official code needs an odd kernel: an even one changes the
    /// map's size).
    pub fn validate(&self) -> Result<(), String> {
        if self.kernel_size.is_multiple_of(2) {
            return Err(format!(
                "CPCL kernel size (mu) must be odd, got {}",
                self.kernel_size
            ));
        }
        if self.sigma.is_nan() || self.sigma <= 0.0 {
            return Err(format!("CPCL sigma must be positive, got {}", self.sigma));
        }
        Ok(())
    }

    /// The per-pixel weights `alpha`, `[N, 1, H, W]`, of a key-point mask `[N, 1, H, W]`
    /// (positive = key point).
    pub fn weights<F: Float>(&self, mask: &ArrayD<F>) -> ArrayD<F> {
        let k = self.kernel_size as isize;
        let r = k / 2;
        let kernel = match self.mode {
            CpclMode::Official => official_kernel(self.kernel_size, self.sigma),
            CpclMode::Paper => paper_kernel(self.kernel_size, self.sigma),
        };
        let s = mask.shape();
        let (h, w) = (s[2] as isize, s[3] as isize);
        let mut alpha = ArrayD::<F>::zeros(mask.raw_dim());
        for n in 0..s[0] {
            for y in 0..h {
                for x in 0..w {
                    if mask[[n, 0, y as usize, x as usize]] <= F::zero() {
                        continue;
                    }
                    // splat the (symmetric) kernel: the same as F.conv2d of the padded mask
                    for dy in -r..=r {
                        for dx in -r..=r {
                            let (yy, xx) = (y + dy, x + dx);
                            if yy >= 0 && yy < h && xx >= 0 && xx < w {
                                let kv = kernel[((dy + r) * k + dx + r) as usize];
                                alpha[[n, 0, yy as usize, xx as usize]] += F::cast(kv);
                            }
                        }
                    }
                }
            }
        }
        alpha
    }

    /// CPCL of one prediction given precomputed weights `alpha` and the supervised pixels.
    pub fn term<F: Float>(
        &self,
        pred: &Var<F>,
        gt: &Var<F>,
        alpha: &ArrayD<F>,
        supervised: &ArrayD<F>,
    ) -> Var<F> {
        let weighted = alpha * supervised;
        let denominator = match self.mode {
            CpclMode::Official => alpha.sum(),
            CpclMode::Paper => weighted.sum(),
        };
        let sum = l1_error(pred, gt).mul(&Var::constant(weighted)).sum_all();
        if denominator > F::zero() {
            sum.mul_scalar(1.0 / denominator.as_f64())
        } else {
            sum.mul_scalar(0.0)
        }
    }

    /// `sum_i gamma^(n-i-1) L_cpcl(f_i)` over a sequence of predictions, with the sequence's
    /// `gamma` and `max_flow`; `mask` is frame 1's key-point mask `[N, 1, H, W]` (or `[N, H, W]`).
    pub fn loss<F: Float>(
        &self,
        preds: &[Var<F>],
        target: &FlowTarget<F>,
        mask: &ArrayD<F>,
        sequence: &SequenceLoss,
    ) -> Var<F> {
        let alpha = self.weights(&as_nchw_mask(mask));
        let supervised = target.supervised(sequence.max_flow);
        let gt = target.flow_var();
        let terms = preds
            .iter()
            .zip(sequence_weights(preds.len(), sequence.gamma))
            .map(|(p, w)| self.term(p, &gt, &alpha, &supervised).mul_scalar(w))
            .collect();
        sum_terms(terms)
    }
}

/// A mask as `[N, 1, H, W]` (accepts `[N, H, W]`).
pub fn as_nchw_mask<F: Float>(mask: &ArrayD<F>) -> ArrayD<F> {
    match mask.ndim() {
        3 => mask.clone().insert_axis(Axis(1)),
        4 => mask.clone(),
        _ => panic!(
            "key-point mask must be [N, 1, H, W] or [N, H, W], got {:?}",
            mask.shape()
        ),
    }
}

/// The official `get_kernel(kernel_size, sigma)`: `exp(-(x^2 + y^2) / (2 sigma^2))` on the grid
/// `linspace(-3 sigma, 3 sigma, k)^2`, normalized to sum 1 (row-major, `k * k`).
pub fn official_kernel(k: usize, sigma: f64) -> Vec<f64> {
    let axis: Vec<f64> = if k == 1 {
        vec![-3.0 * sigma] // np.linspace(a, b, 1) == [a]
    } else {
        (0..k)
            .map(|i| -3.0 * sigma + 6.0 * sigma * i as f64 / (k - 1) as f64)
            .collect()
    };
    let g: Vec<f64> = axis
        .iter()
        .flat_map(|y| {
            axis.iter()
                .map(move |x| (-(x * x + y * y) / (2.0 * sigma * sigma)).exp())
        })
        .collect();
    let z: f64 = g.iter().sum();
    g.into_iter().map(|v| v / z).collect()
}

/// The paper's weights around one key point: `1/(sigma sqrt(2 pi)) exp(-d^2 / 2 sigma^2)` for
/// pixel offsets with `d <= (mu - 1) / 2`, zero outside the disc (row-major, `k * k`).
pub fn paper_kernel(k: usize, sigma: f64) -> Vec<f64> {
    let r = (k / 2) as isize;
    let radius = (k as f64 - 1.0) / 2.0;
    let c = 1.0 / (sigma * (2.0 * std::f64::consts::PI).sqrt());
    (-r..=r)
        .flat_map(|dy| {
            (-r..=r).map(move |dx| {
                let d2 = (dx * dx + dy * dy) as f64;
                if d2.sqrt() <= radius {
                    c * (-d2 / (2.0 * sigma * sigma)).exp()
                } else {
                    0.0
                }
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_away_from, random_input};
    use ndarray::IxDyn;

    fn all_valid(flow: ArrayD<f64>) -> FlowTarget<f64> {
        let s = flow.shape().to_vec();
        FlowTarget::new(flow, ArrayD::ones(IxDyn(&[s[0], s[2], s[3]]))).unwrap()
    }

    fn one_point_mask(n: usize, h: usize, w: usize, y: usize, x: usize) -> ArrayD<f64> {
        let mut m = ArrayD::zeros(IxDyn(&[n, 1, h, w]));
        m[[0, 0, y, x]] = 255.0;
        m
    }

    #[test]
    fn point_supervision_is_the_l1_error_at_the_point() {
        let t = all_valid(random_input(&[1, 2, 4, 6], 1));
        let pred = random_input(&[1, 2, 4, 6], 2);
        let mask = one_point_mask(1, 4, 6, 2, 3);
        let loss = Cpcl::default().loss(
            &[Var::constant(pred.clone())],
            &t,
            &mask,
            &SequenceLoss::default(),
        );
        let expect = (pred[[0, 0, 2, 3]] - t.flow[[0, 0, 2, 3]]).abs()
            + (pred[[0, 1, 2, 3]] - t.flow[[0, 1, 2, 3]]).abs();
        assert!((loss.value().sum() - expect).abs() < 1e-12);
    }

    #[test]
    fn official_5x5_by_hand() {
        // mu = 5, sigma = 1: the kernel samples exp(-(x^2+y^2)/2) at x, y in {-3, -1.5, 0, 1.5, 3}.
        let cpcl = Cpcl {
            kernel_size: 5,
            sigma: 1.0,
            mode: CpclMode::Official,
        };
        let flow = ArrayD::zeros(IxDyn(&[1, 2, 5, 5]));
        let t = all_valid(flow);
        let mut pred = ArrayD::zeros(IxDyn(&[1, 2, 5, 5]));
        pred[[0, 0, 2, 2]] = 1.0; // error 1 at the key point
        pred[[0, 1, 2, 3]] = -2.0; // error 2 one pixel to its right (v channel)
        pred[[0, 0, 0, 0]] = 4.0; // error 4 in the corner, two pixels away diagonally
        let mask = one_point_mask(1, 5, 5, 2, 2);
        let loss = cpcl.loss(&[Var::constant(pred)], &t, &mask, &SequenceLoss::default());
        let z1: f64 = 1.0 + 2.0 * (-1.125f64).exp() + 2.0 * (-4.5f64).exp();
        let z = z1 * z1; // the 2-D kernel's sum
        let expect = (1.0 + 2.0 * (-1.125f64).exp() + 4.0 * (-9.0f64).exp()) / z;
        assert!(
            (loss.value().sum() - expect).abs() < 1e-12,
            "{} vs {expect}",
            loss.value().sum()
        );
    }

    #[test]
    fn paper_5x5_by_hand() {
        // mu = 5: the disc of radius 2 (13 pixels), weights c * exp(-d^2 / 2).
        let cpcl = Cpcl {
            kernel_size: 5,
            sigma: 1.0,
            mode: CpclMode::Paper,
        };
        let t = all_valid(ArrayD::zeros(IxDyn(&[1, 2, 5, 5])));
        let mut pred = ArrayD::zeros(IxDyn(&[1, 2, 5, 5]));
        pred[[0, 0, 2, 2]] = 1.0;
        pred[[0, 1, 2, 3]] = -2.0;
        pred[[0, 0, 0, 0]] = 4.0; // outside the disc: no weight
        let mask = one_point_mask(1, 5, 5, 2, 2);
        let loss = cpcl.loss(&[Var::constant(pred)], &t, &mask, &SequenceLoss::default());
        let e = |d2: f64| (-d2 / 2.0).exp();
        let total = 1.0 + 4.0 * e(1.0) + 4.0 * e(2.0) + 4.0 * e(4.0);
        let expect = (1.0 + 2.0 * e(1.0)) / total;
        assert!((loss.value().sum() - expect).abs() < 1e-12);
    }

    #[test]
    fn modes_agree_for_point_supervision_when_all_valid() {
        let t = all_valid(random_input(&[2, 2, 6, 7], 3));
        let pred = random_input(&[2, 2, 6, 7], 4);
        let mask = random_input(&[2, 1, 6, 7], 5).mapv(|x| if x > 0.6 { 255.0 } else { 0.0 });
        let run = |mode| {
            let c = Cpcl {
                kernel_size: 1,
                sigma: 0.01,
                mode,
            };
            c.loss(
                &[Var::constant(pred.clone())],
                &t,
                &mask,
                &SequenceLoss::default(),
            )
            .value()
            .sum()
        };
        assert!((run(CpclMode::Official) - run(CpclMode::Paper)).abs() < 1e-12);
    }

    #[test]
    fn official_denominator_counts_invalid_pixels_paper_does_not() {
        let mut t = all_valid(ArrayD::zeros(IxDyn(&[1, 2, 3, 3])));
        t.valid[[0, 1, 1]] = 0.0;
        let pred = ArrayD::from_elem(IxDyn(&[1, 2, 3, 3]), 1.0);
        let mut mask = ArrayD::zeros(IxDyn(&[1, 1, 3, 3]));
        mask[[0, 0, 1, 1]] = 1.0;
        mask[[0, 0, 0, 0]] = 1.0;
        let run = |mode| {
            let c = Cpcl {
                kernel_size: 1,
                sigma: 0.01,
                mode,
            };
            c.loss(
                &[Var::constant(pred.clone())],
                &t,
                &mask,
                &SequenceLoss::default(),
            )
            .value()
            .sum()
        };
        assert!((run(CpclMode::Official) - 1.0).abs() < 1e-12); // 2 / 2 key points
        assert!((run(CpclMode::Paper) - 2.0).abs() < 1e-12); // 2 / 1 valid key point
    }

    #[test]
    fn empty_mask_gives_zero() {
        let t = all_valid(random_input(&[1, 2, 3, 4], 6));
        let mask = ArrayD::zeros(IxDyn(&[1, 1, 3, 4]));
        let pred = Var::constant(random_input(&[1, 2, 3, 4], 7));
        let loss = Cpcl::default().loss(&[pred], &t, &mask, &SequenceLoss::default());
        assert_eq!(loss.value().sum(), 0.0);
    }

    #[test]
    fn official_kernel_matches_get_kernel_values() {
        // np.linspace(-3*0.8, 3*0.8, 5) = [-2.4, -1.2, 0, 1.2, 2.4]; centre / sum
        let k = official_kernel(5, 0.8);
        let g1: f64 = [-2.4f64, -1.2, 0.0, 1.2, 2.4]
            .iter()
            .map(|x| (-x * x / (2.0 * 0.64)).exp())
            .sum();
        assert!((k[12] - 1.0 / (g1 * g1)).abs() < 1e-15);
        assert!((k.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(official_kernel(1, 0.01), vec![1.0]);
    }

    #[test]
    fn rejects_even_kernels() {
        let c = Cpcl {
            kernel_size: 4,
            ..Cpcl::default()
        };
        assert!(c.validate().unwrap_err().contains("odd"));
    }

    #[test]
    fn gradient_matches_finite_differences() {
        for mode in [CpclMode::Official, CpclMode::Paper] {
            let mut t = all_valid(random_input(&[2, 2, 5, 6], 8));
            t.valid[[1, 2, 3]] = 0.0;
            let mask = random_input(&[2, 1, 5, 6], 9).mapv(|x| if x > 0.5 { 1.0 } else { 0.0 });
            let c = Cpcl {
                kernel_size: 3,
                sigma: 0.5,
                mode,
            };
            let p1 = &t.flow + &random_away_from(&[2, 2, 5, 6], 10, 0.0, 0.05);
            let p2 = &t.flow + &random_away_from(&[2, 2, 5, 6], 11, 0.0, 0.05);
            gradcheck("cpcl", &[p1, p2], |v| {
                c.loss(v, &t, &mask, &SequenceLoss::default())
            });
        }
    }
}
