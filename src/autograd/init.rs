//! Weight initialisation with PyTorch's `torch.nn.init` semantics, drawn from a seeded RNG.
//!
//! - PyTorch's default for `nn.Conv2d` / `nn.Linear` weights is
//!   `kaiming_uniform_(w, a=sqrt(5))`: gain = sqrt(2 / (1 + a^2)) = sqrt(1/3),
//!   bound = gain * sqrt(3 / fan_in) = 1 / sqrt(fan_in); [`Init::KaimingUniform`].
//! - Their default bias is `uniform_(-1/sqrt(fan_in), 1/sqrt(fan_in))`; [`Init::default_bias`].
//! - RAFT's encoders call `kaiming_normal_(w, mode='fan_out', nonlinearity='relu')`:
//!   std = sqrt(2) / sqrt(fan_out); [`Init::KaimingNormalFanOut`].
//!
//! `fan_in` = in_channels / groups * kh * kw, `fan_out` = out_channels / groups * kh * kw
//! (PyTorch's `_calculate_fan_in_and_fan_out`); [`conv_fans`] computes both.
//! The values cannot equal PyTorch's draw for draw (a different generator); the distributions do.

use ndarray::ArrayD;
use rand::Rng;

use super::tensor::{normal, uniform};
use super::Float;

/// How a parameter or buffer is filled when it is registered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// `kaiming_uniform_(a=sqrt(5))`: U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
    KaimingUniform { fan_in: usize },
    /// `kaiming_normal_(mode='fan_out', nonlinearity='relu')`: N(0, 2 / fan_out).
    KaimingNormalFanOut { fan_out: usize },
    /// U(lo, hi).
    Uniform(f64, f64),
    /// N(0, std^2).
    Normal(f64),
    /// Every element equal (`constant_`, `zeros_`, `ones_`).
    Const(f64),
}

impl Init {
    /// PyTorch's default bias of a conv or linear layer with this `fan_in`.
    pub fn default_bias(fan_in: usize) -> Init {
        let bound = 1.0 / (fan_in.max(1) as f64).sqrt();
        Init::Uniform(-bound, bound)
    }

    /// An array of `shape` filled by this rule.
    pub fn sample<F: Float>(&self, shape: &[usize], rng: &mut impl Rng) -> ArrayD<F> {
        match *self {
            Init::KaimingUniform { fan_in } => {
                let bound = 1.0 / (fan_in.max(1) as f64).sqrt();
                uniform(shape, -bound, bound, rng)
            }
            Init::KaimingNormalFanOut { fan_out } => {
                normal(shape, (2.0 / fan_out.max(1) as f64).sqrt(), rng)
            }
            Init::Uniform(lo, hi) if lo < hi => uniform(shape, lo, hi, rng),
            Init::Uniform(lo, _) => ArrayD::from_elem(shape, F::cast(lo)),
            Init::Normal(std) => normal(shape, std, rng),
            Init::Const(v) => ArrayD::from_elem(shape, F::cast(v)),
        }
    }
}

/// `(fan_in, fan_out)` of a weight shaped `[out, in / groups, k...]` (conv) or `[out, in]`
/// (linear), as PyTorch's `_calculate_fan_in_and_fan_out`. `ConvTranspose2d` weights are
/// `[in, out / groups, kh, kw]`, so for them PyTorch's fan_in is `out / groups * kh * kw`.
pub fn conv_fans(shape: &[usize]) -> (usize, usize) {
    let receptive: usize = shape.iter().skip(2).product();
    let dim = |i: usize| shape.get(i).copied().unwrap_or(1);
    (dim(1) * receptive, dim(0) * receptive)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn stats(a: &ArrayD<f64>) -> (f64, f64, f64, f64) {
        let n = a.len() as f64;
        let mean = a.sum() / n;
        let var = a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let lo = a.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = a.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        (mean, var.sqrt(), lo, hi)
    }

    #[test]
    fn kaiming_uniform_has_pytorch_default_bound() {
        // Conv2d(64, 96, 3): fan_in = 64 * 9, bound = 1 / 24.
        let shape = [96, 64, 3, 3];
        let (fan_in, fan_out) = conv_fans(&shape);
        assert_eq!((fan_in, fan_out), (576, 864));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let w: ArrayD<f64> = Init::KaimingUniform { fan_in }.sample(&shape, &mut rng);
        let (mean, std, lo, hi) = stats(&w);
        let bound = 1.0 / 24.0;
        assert!(lo >= -bound && hi < bound && hi > 0.99 * bound && lo < -0.99 * bound);
        // U(-b, b) has std b / sqrt(3).
        assert!(
            (std - bound / 3f64.sqrt()).abs() < 0.01 * bound,
            "std {std}"
        );
        assert!(mean.abs() < 0.01 * bound);
    }

    #[test]
    fn kaiming_normal_fan_out_has_relu_std() {
        let shape = [64, 3, 7, 7];
        let (_, fan_out) = conv_fans(&shape);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let w: ArrayD<f64> = Init::KaimingNormalFanOut { fan_out }.sample(&shape, &mut rng);
        let (mean, std, _, _) = stats(&w);
        let want = (2.0 / (64.0 * 49.0f64)).sqrt();
        assert!((std - want).abs() < 0.03 * want, "std {std} vs {want}");
        assert!(mean.abs() < 0.05 * want);
    }

    #[test]
    fn default_bias_and_constants() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let b: ArrayD<f32> = Init::default_bias(16).sample(&[1000], &mut rng);
        assert!(b.iter().all(|&x| x.abs() <= 0.25) && b.iter().any(|&x| x.abs() > 0.24));
        let c: ArrayD<f32> = Init::Const(1.5).sample(&[2, 3], &mut rng);
        assert!(c.iter().all(|&x| x == 1.5));
        assert_eq!(conv_fans(&[10, 20]), (20, 10));
    }
}
