//! A tensor as a checkpoint file stores it, shared by the two readers (safetensors in
//! `params`, PyTorch `.pth` in `pth`) and the writers: its element type decides how it loads,
//! and half-precision files are widened to f32 on reading.

use std::any::Any;

use ndarray::ArrayD;

use crate::autograd::Float;

/// A tensor as stored in a file: its element type decides how it loads.
#[derive(Debug, Clone, PartialEq)]
pub enum StoredTensor {
    F32(ArrayD<f32>),
    F64(ArrayD<f64>),
    I64(ArrayD<i64>),
}

impl StoredTensor {
    /// The shape.
    pub fn shape(&self) -> &[usize] {
        match self {
            StoredTensor::F32(a) => a.shape(),
            StoredTensor::F64(a) => a.shape(),
            StoredTensor::I64(a) => a.shape(),
        }
    }

    /// Wraps a float array without changing its element type.
    pub fn from_float<F: Float>(a: &ArrayD<F>) -> Self {
        let any = a as &dyn Any;
        if let Some(a) = any.downcast_ref::<ArrayD<f32>>() {
            StoredTensor::F32(a.as_standard_layout().into_owned())
        } else if let Some(a) = any.downcast_ref::<ArrayD<f64>>() {
            StoredTensor::F64(a.as_standard_layout().into_owned())
        } else {
            StoredTensor::F64(a.mapv(|x| x.as_f64()))
        }
    }

    /// The values as floats of type `F`, or `None` for an integer tensor.
    pub fn to_float<F: Float>(&self) -> Option<ArrayD<F>> {
        match self {
            StoredTensor::F32(a) => Some(a.mapv(|x| F::cast(x as f64))),
            StoredTensor::F64(a) => Some(a.mapv(F::cast)),
            StoredTensor::I64(_) => None,
        }
    }
}

/// IEEE half precision to single (exact: every f16 value is an f32 value).
pub(crate) fn f16_to_f32(h: u16) -> f32 {
    let sign = if h >> 15 == 1 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let mant = (h & 0x3ff) as f32;
    match exp {
        // Zero and subnormals: mant * 2^-24.
        0 => sign * mant * 2f32.powi(-24),
        31 if mant == 0.0 => sign * f32::INFINITY,
        31 => f32::NAN,
        e => sign * (1.0 + mant / 1024.0) * 2f32.powi(e - 15),
    }
}

/// bfloat16 is the upper half of an f32.
pub(crate) fn bf16_to_f32(b: u16) -> f32 {
    f32::from_bits((b as u32) << 16)
}
