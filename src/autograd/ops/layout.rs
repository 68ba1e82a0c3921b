//! Flat standard-layout buffers, what the conv and pooling kernels compute on: the elements
//! of an array in row-major order (copied only when the array is not in that order), and an
//! array made back from a kernel's output.

use std::borrow::Cow;

use ndarray::{ArrayD, IxDyn};

use crate::autograd::Float;

/// Standard-layout contiguous elements of `a` (a copy only if `a` is not standard layout).
pub(crate) fn contiguous<F: Float>(a: &ArrayD<F>) -> Cow<'_, [F]> {
    match a.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(a.iter().copied().collect()),
    }
}

pub(crate) fn array<F: Float>(shape: &[usize], data: Vec<F>) -> ArrayD<F> {
    ArrayD::from_shape_vec(IxDyn(shape), data).expect("conv: result size matches its shape")
}
