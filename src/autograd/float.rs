//! The element type of every tensor: `f32` for training and inference, `f64` for gradient checks.

use std::fmt::{Debug, Display};
use std::iter::Sum;
use std::ops::{AddAssign, DivAssign, MulAssign, SubAssign};

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// A floating-point element type (`f32` or `f64`). Sealed: the GEMM and the parity tests
/// are only written for these two.
pub trait Float:
    num_traits::Float
    + ndarray::LinalgScalar
    + ndarray::ScalarOperand
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Sum
    + Default
    + Debug
    + Display
    + Send
    + Sync
    + 'static
    + sealed::Sealed
{
    /// Converts from `f64` (rounding to nearest for `f32`).
    fn cast(x: f64) -> Self;
    /// Widens to `f64`.
    fn as_f64(self) -> f64;
    /// The error function, as `torch.erf` (used by exact GELU).
    fn erf(self) -> Self;
    /// `out[i] = exp(x[i])`: for f32 the vectorized form of [`super::vmath`] (within 2 ulp),
    /// for f64 the exact `f64::exp`.
    fn exp_into(x: &[Self], out: &mut [Self]);
    /// `out[i] = tanh(x[i])`: for f32 the vectorized form of [`super::vmath`] (within
    /// 3 ulp), for f64 the exact `f64::tanh`.
    fn tanh_into(x: &[Self], out: &mut [Self]);
    /// `out[i] = 1 / (1 + exp(-x[i]))`: f32 as [`Float::tanh_into`] (within 3 ulp), f64 exact.
    fn sigmoid_into(x: &[Self], out: &mut [Self]);
    /// Exact GELU, `out[i] = x[i] (1 + erf(x[i] / sqrt 2)) / 2`: f32 on the vectorized `erf` of
    /// [`super::vmath`] (within 3 ulp), f64 on libm's.
    fn gelu_into(x: &[Self], out: &mut [Self]);
    /// `out[i] = g[i] gelu'(x[i])`, GELU's backward, f32 and f64 as [`Float::gelu_into`].
    fn gelu_grad_into(x: &[Self], g: &[Self], out: &mut [Self]);
}

impl Float for f32 {
    fn cast(x: f64) -> Self {
        x as f32
    }
    fn as_f64(self) -> f64 {
        self as f64
    }
    fn erf(self) -> Self {
        libm::erff(self)
    }
    fn exp_into(x: &[Self], out: &mut [Self]) {
        super::vmath::exp_into(x, out)
    }
    fn tanh_into(x: &[Self], out: &mut [Self]) {
        super::vmath::tanh_into(x, out)
    }
    fn sigmoid_into(x: &[Self], out: &mut [Self]) {
        super::vmath::sigmoid_into(x, out)
    }
    fn gelu_into(x: &[Self], out: &mut [Self]) {
        super::vmath::gelu_into(x, out)
    }
    fn gelu_grad_into(x: &[Self], g: &[Self], out: &mut [Self]) {
        super::vmath::gelu_grad_into(x, g, out)
    }
}

impl Float for f64 {
    fn cast(x: f64) -> Self {
        x
    }
    fn as_f64(self) -> f64 {
        self
    }
    fn erf(self) -> Self {
        libm::erf(self)
    }
    fn exp_into(x: &[Self], out: &mut [Self]) {
        assert_eq!(x.len(), out.len(), "exp_into: lengths differ");
        for (o, &v) in out.iter_mut().zip(x) {
            *o = v.exp();
        }
    }
    fn tanh_into(x: &[Self], out: &mut [Self]) {
        assert_eq!(x.len(), out.len(), "tanh_into: lengths differ");
        for (o, &v) in out.iter_mut().zip(x) {
            *o = v.tanh();
        }
    }
    fn sigmoid_into(x: &[Self], out: &mut [Self]) {
        assert_eq!(x.len(), out.len(), "sigmoid_into: lengths differ");
        for (o, &v) in out.iter_mut().zip(x) {
            *o = 1.0 / (1.0 + (-v).exp());
        }
    }
    fn gelu_into(x: &[Self], out: &mut [Self]) {
        assert_eq!(x.len(), out.len(), "gelu_into: lengths differ");
        for (o, &v) in out.iter_mut().zip(x) {
            *o = v * 0.5 * (1.0 + libm::erf(v * std::f64::consts::FRAC_1_SQRT_2));
        }
    }
    fn gelu_grad_into(x: &[Self], g: &[Self], out: &mut [Self]) {
        assert!(
            x.len() == out.len() && g.len() == out.len(),
            "gelu_grad_into: lengths differ"
        );
        let inv_sqrt_2pi = 1.0 / (2.0 * std::f64::consts::PI).sqrt();
        for ((o, &v), &g) in out.iter_mut().zip(x).zip(g) {
            let cdf = 0.5 * (1.0 + libm::erf(v * std::f64::consts::FRAC_1_SQRT_2));
            *o = g * (cdf + v * inv_sqrt_2pi * (-0.5 * v * v).exp());
        }
    }
}
