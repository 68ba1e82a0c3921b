//! PWC-Net's local cost volume (sniklaus/pytorch-pwc `correlation.py`, `FunctionCorrelation`):
//! for every displacement `(dy, dx)` in `-4..=4` squared,
//! `cv[n, (dy + 4) 9 + (dx + 4), y, x] = (1 / C) sum_c f1[n, c, y, x] f2[n, c, y + dy, x + dx]`,
//! with `f2` zero outside the image (the CUDA kernel's zero padding of 4), 81 channels, mean
//! over the feature channels as the kernel's `/ SIZE_1(rbot0)`. One differentiable op.

use ndarray::{ArrayD, IxDyn};
use rayon::prelude::*;

use crate::autograd::{Float, Var};

/// Largest displacement searched in each direction.
pub const MAX_DISPLACEMENT: isize = 4;
/// `(2 MAX_DISPLACEMENT + 1)^2` = 81 output channels.
pub const CHANNELS: usize = 81;
const SIDE: usize = 9;

fn dense<F: Float>(a: &ArrayD<F>) -> Vec<F> {
    a.as_standard_layout().iter().copied().collect()
}

/// The index range `[lo, hi)` of `y` such that `0 <= y + d < len`.
fn valid(len: usize, d: isize) -> (usize, usize) {
    let lo = (-d).max(0) as usize;
    let hi = (len as isize - d.max(0)).max(lo as isize) as usize;
    (lo, hi)
}

/// Displacement of output channel `k`: `(dy, dx)`.
fn displacement(k: usize) -> (isize, isize) {
    (
        (k / SIDE) as isize - MAX_DISPLACEMENT,
        (k % SIDE) as isize - MAX_DISPLACEMENT,
    )
}

/// `FunctionCorrelation(tenFirst=f1, tenSecond=f2)`: `[N, C, H, W]` x 2 -> `[N, 81, H, W]`.
pub fn correlation<F: Float>(f1: &Var<F>, f2: &Var<F>) -> Var<F> {
    let s = f1.shape().to_vec();
    assert!(
        s.len() == 4 && f2.shape() == s.as_slice() && s[1] > 0,
        "pwc_correlation: features {:?} and {:?} must be equal 4-D shapes",
        s,
        f2.shape()
    );
    let (n, c, h, w) = (s[0], s[1], s[2], s[3]);
    let hw = h * w;
    let inv_c = F::cast(1.0 / c as f64);
    let a = dense(f1.value());
    let b = dense(f2.value());
    let mut out = vec![F::zero(); n * CHANNELS * hw];
    out.par_chunks_mut(hw).enumerate().for_each(|(i, plane)| {
        let (bi, k) = (i / CHANNELS, i % CHANNELS);
        let (dy, dx) = displacement(k);
        let (y0, y1) = valid(h, dy);
        let (x0, x1) = valid(w, dx);
        for ci in 0..c {
            let pa = &a[(bi * c + ci) * hw..][..hw];
            let pb = &b[(bi * c + ci) * hw..][..hw];
            for y in y0..y1 {
                let yb = (y as isize + dy) as usize;
                for x in x0..x1 {
                    let xb = (x as isize + dx) as usize;
                    plane[y * w + x] += pa[y * w + x] * pb[yb * w + xb];
                }
            }
        }
        plane.iter_mut().for_each(|v| *v *= inv_c);
    });
    let value = ArrayD::from_shape_vec(IxDyn(&[n, CHANNELS, h, w]), out)
        .expect("pwc_correlation: output size");
    Var::from_op("pwc_correlation", value, &[f1, f2], move |g, need| {
        let g = dense(g);
        let grad = |src: &[F], first: bool| -> ArrayD<F> {
            // first: d f1[c, y, x] = sum_k g[k, y, x] f2[c, y + dy, x + dx] / C;
            // else:  d f2[c, y + dy, x + dx] += g[k, y, x] f1[c, y, x] / C.
            let mut d = vec![F::zero(); n * c * hw];
            d.par_chunks_mut(hw).enumerate().for_each(|(i, dp)| {
                let (bi, ci) = (i / c, i % c);
                let sp = &src[(bi * c + ci) * hw..][..hw];
                for k in 0..CHANNELS {
                    let gp = &g[(bi * CHANNELS + k) * hw..][..hw];
                    let (dy, dx) = displacement(k);
                    let (y0, y1) = valid(h, dy);
                    let (x0, x1) = valid(w, dx);
                    for y in y0..y1 {
                        let yb = (y as isize + dy) as usize;
                        for x in x0..x1 {
                            let xb = (x as isize + dx) as usize;
                            if first {
                                dp[y * w + x] += gp[y * w + x] * sp[yb * w + xb];
                            } else {
                                dp[yb * w + xb] += gp[y * w + x] * sp[y * w + x];
                            }
                        }
                    }
                }
                dp.iter_mut().for_each(|v| *v *= inv_c);
            });
            ArrayD::from_shape_vec(IxDyn(&[n, c, h, w]), d).expect("pwc_correlation: grad size")
        };
        vec![
            need[0].then(|| grad(&b, true)),
            need[1].then(|| grad(&a, false)),
        ]
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};

    #[test]
    fn pwc_correlation_matches_direct_sum() {
        let f1 = random_input(&[2, 3, 5, 7], 1);
        let f2 = random_input(&[2, 3, 5, 7], 2);
        let cv = correlation(&Var::constant(f1.clone()), &Var::constant(f2.clone()));
        assert_eq!(cv.shape(), &[2, 81, 5, 7]);
        let v = cv.value();
        for (n, k, y, x) in [(0, 40, 2, 3), (1, 0, 4, 6), (1, 80, 0, 0), (0, 13, 1, 5)] {
            let (dy, dx) = displacement(k);
            let (yb, xb) = (y as isize + dy, x as isize + dx);
            let mut want = 0.0;
            if (0..5).contains(&yb) && (0..7).contains(&xb) {
                for c in 0..3 {
                    want += f1[[n, c, y, x]] * f2[[n, c, yb as usize, xb as usize]] / 3.0;
                }
            }
            assert!(
                (v[[n, k, y, x]] - want).abs() < 1e-12,
                "cv[{n},{k},{y},{x}]"
            );
        }
    }

    #[test]
    fn pwc_correlation_gradient() {
        let inputs = [
            random_input(&[2, 3, 5, 6], 3),
            random_input(&[2, 3, 5, 6], 4),
        ];
        gradcheck("pwc_correlation", &inputs, |v| correlation(&v[0], &v[1]));
    }
}
