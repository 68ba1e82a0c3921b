//! RAFT's flow upsampling from 1/8 resolution: convex upsampling (`RAFT.upsample_flow`,
//! paper Sec. 3.3) and the bilinear `upflow8` used by raft-small.

use crate::autograd::{Float, Var};

/// Convex upsampling: every full-resolution pixel is a convex combination (softmax over the 9
/// taps of `mask` `[N, 9*64, H, W]`) of the 3x3 neighbourhood (`F.unfold`, zero padding) of
/// `8 * flow` `[N, 2, H, W]`; result `[N, 2, 8H, 8W]`.
pub fn convex_upsample<F: Float>(flow: &Var<F>, mask: &Var<F>) -> Var<F> {
    let s = flow.shape().to_vec();
    let (n, h, w) = (s[0], s[2], s[3]);
    let mask = mask.reshape(&[n, 1, 9, 8, 8, h, w]).softmax(2);
    let up = flow
        .mul_scalar(8.0)
        .unfold((3, 3), (1, 1))
        .reshape(&[n, 2, 9, 1, 1, h, w]);
    mask.mul(&up)
        .sum_axes(&[2], false)
        .permute(&[0, 1, 4, 2, 5, 3])
        .reshape(&[n, 2, 8 * h, 8 * w])
}

/// `upflow8`: `8 * F.interpolate(flow, (8H, 8W), mode='bilinear', align_corners=True)`.
pub fn upflow8<F: Float>(flow: &Var<F>) -> Var<F> {
    let s = flow.shape();
    flow.resize_bilinear(8 * s[2], 8 * s[3], true)
        .mul_scalar(8.0)
}
