//! Ops RAFT needs that the autograd did not have yet when RAFT was written, built as
//! compositions of existing differentiable ops (shape, reduce, element-wise, conv2d), so their
//! gradients follow from those ops' checked backward passes. Each cites the PyTorch function
//! it reproduces; the tests compare them with direct loops.

use ndarray::{Array1, ArrayD, IxDyn};

use crate::autograd::ops::Conv2dOpts;
use crate::autograd::{Float, Var};

/// `F.avg_pool2d(x, 2, stride=2)` on `[N, C, H, W]` (odd trailing rows/columns dropped).
pub fn avg_pool2x2<F: Float>(x: &Var<F>) -> Var<F> {
    let s = x.shape().to_vec();
    let (n, c, h, w) = (s[0], s[1], s[2] / 2, s[3] / 2);
    let x = if s[2] % 2 == 1 || s[3] % 2 == 1 {
        x.narrow(2, 0, 2 * h).narrow(3, 0, 2 * w)
    } else {
        x.clone()
    };
    x.reshape(&[n, c, h, 2, w, 2]).mean_axes(&[3, 5], false)
}

/// `F.unfold(x, 3, padding=1)` viewed as `[N, C, 9, H, W]` (tap `i * 3 + j` = offset
/// `(i - 1, j - 1)`, zero padding).
pub fn unfold3x3<F: Float>(x: &Var<F>) -> Var<F> {
    let s = x.shape().to_vec();
    let (n, c, h, w) = (s[0], s[1], s[2], s[3]);
    let p = x.pad(&[(0, 0), (0, 0), (1, 1), (1, 1)], 0.0);
    let taps: Vec<Var<F>> = (0..9)
        .map(|t| {
            p.narrow(2, t / 3, h)
                .narrow(3, t % 3, w)
                .reshape(&[n, c, 1, h, w])
        })
        .collect();
    Var::concat(&taps.iter().collect::<Vec<_>>(), 2)
}

/// Source indices and weights of a 1-D `align_corners=True` linear resize `n -> m`.
fn linear_taps(n: usize, m: usize) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let scale = if m > 1 {
        (n as f64 - 1.0) / (m as f64 - 1.0)
    } else {
        0.0
    };
    let mut i0 = Vec::with_capacity(m);
    let mut i1 = Vec::with_capacity(m);
    let mut lam = Vec::with_capacity(m);
    for o in 0..m {
        let src = scale * o as f64;
        let a = (src.floor() as usize).min(n - 1);
        i0.push(a);
        i1.push((a + 1).min(n - 1));
        lam.push(src - a as f64);
    }
    (i0, i1, lam)
}

/// Linear resize of `axis` (2 or 3) of a 4-D tensor to `m`, `align_corners=True`.
fn resize_axis<F: Float>(x: &Var<F>, axis: usize, m: usize) -> Var<F> {
    let (i0, i1, lam) = linear_taps(x.shape()[axis], m);
    let mut shape = vec![1usize; 4];
    shape[axis] = m;
    let l1 = ArrayD::from_shape_vec(IxDyn(&shape), lam.iter().map(|&l| F::cast(l)).collect())
        .expect("weights");
    let l0 = l1.mapv(|l| F::one() - l);
    let a = x.index_select(axis, &i0).mul(&Var::constant(l0));
    let b = x.index_select(axis, &i1).mul(&Var::constant(l1));
    a.add(&b)
}

/// `F.interpolate(x, (oh, ow), mode='bilinear', align_corners=True)` on `[N, C, H, W]`.
pub fn resize_bilinear_align_corners<F: Float>(x: &Var<F>, oh: usize, ow: usize) -> Var<F> {
    resize_axis(&resize_axis(x, 3, ow), 2, oh)
}

/// `torch.matmul(f1^T, f2)` for `[B, C, P]` and `[B, C, Q]` -> `[B, P, Q]`, as one 1x1
/// convolution per batch element (`f2` as the image, `f1^T` as `P` filters).
pub fn gram<F: Float>(f1: &Var<F>, f2: &Var<F>) -> Var<F> {
    let (s1, s2) = (f1.shape().to_vec(), f2.shape().to_vec());
    let (b, c, p, q) = (s1[0], s1[1], s1[2], s2[2]);
    let parts: Vec<Var<F>> = (0..b)
        .map(|i| {
            let w = f1
                .narrow(0, i, 1)
                .reshape(&[c, p])
                .transpose(0, 1)
                .reshape(&[p, c, 1, 1]);
            let img = f2.narrow(0, i, 1).reshape(&[1, c, 1, q]);
            img.conv2d(&w, None, Conv2dOpts::default())
                .reshape(&[1, p, q])
        })
        .collect();
    Var::concat(&parts.iter().collect::<Vec<_>>(), 0)
}

/// `(x - mean) / sqrt(var + eps)` with statistics (biased variance) over `axes`.
fn standardize<F: Float>(x: &Var<F>, axes: &[usize], eps: f64) -> Var<F> {
    let mean = x.mean_axes(axes, true);
    let d = x.sub(&mean);
    let var = d.mul(&d).mean_axes(axes, true);
    d.div(&var.add_scalar(eps).sqrt())
}

fn per_channel<F: Float>(v: &Var<F>) -> Var<F> {
    let c = v.shape()[0];
    v.reshape(&[1, c, 1, 1])
}

/// `F.instance_norm(x, eps=eps)` (affine=False, no running statistics).
pub fn instance_norm<F: Float>(x: &Var<F>, eps: f64) -> Var<F> {
    standardize(x, &[2, 3], eps)
}

/// `F.group_norm(x, groups, weight, bias, eps)`.
pub fn group_norm<F: Float>(x: &Var<F>, groups: usize, w: &Var<F>, b: &Var<F>, eps: f64) -> Var<F> {
    let s = x.shape().to_vec();
    let g = x.reshape(&[s[0], groups, s[1] / groups * s[2] * s[3]]);
    let y = standardize(&g, &[2], eps).reshape(&s);
    y.mul(&per_channel(w)).add(&per_channel(b))
}

/// `F.batch_norm(training=False)`: `(x - running_mean) / sqrt(running_var + eps) * w + b`.
pub fn batch_norm_eval<F: Float>(
    x: &Var<F>,
    rm: &ArrayD<F>,
    rv: &ArrayD<F>,
    w: &Var<F>,
    b: &Var<F>,
    eps: f64,
) -> Var<F> {
    let c = rm.len();
    let e = F::cast(eps);
    let inv = rv.mapv(|v| F::one() / (v + e)).mapv(|v| v.sqrt());
    let shape = [1, c, 1, 1];
    let rm = Var::constant(
        rm.clone()
            .into_shape_with_order(IxDyn(&shape))
            .expect("shape"),
    );
    let inv = Var::constant(inv.into_shape_with_order(IxDyn(&shape)).expect("shape"));
    x.sub(&rm)
        .mul(&inv)
        .mul(&per_channel(w))
        .add(&per_channel(b))
}

/// `F.batch_norm(training=True)`: normalises with the batch statistics and returns them
/// (mean, unbiased variance) for the running-statistics update.
pub fn batch_norm_train<F: Float>(
    x: &Var<F>,
    w: &Var<F>,
    b: &Var<F>,
    eps: f64,
) -> (Var<F>, Array1<F>, Array1<F>) {
    let s = x.shape();
    let count = (s[0] * s[2] * s[3]) as f64;
    let mean = x.mean_axes(&[0, 2, 3], true);
    let d = x.sub(&mean);
    let var = d.mul(&d).mean_axes(&[0, 2, 3], true);
    let y = d.div(&var.add_scalar(eps).sqrt());
    let unbias = F::cast(count / (count - 1.0).max(1.0));
    let mean1 = Array1::from_iter(mean.value().iter().copied());
    let var1 = Array1::from_iter(var.value().iter().map(|&v| v * unbias));
    (y.mul(&per_channel(w)).add(&per_channel(b)), mean1, var1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::random_input;

    fn close(a: &ArrayD<f64>, b: &ArrayD<f64>) {
        assert_eq!(a.shape(), b.shape());
        let e = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(e < 1e-12, "max diff {e}");
    }

    #[test]
    fn avg_pool_and_unfold_match_loops() {
        let x = random_input(&[2, 3, 5, 7], 1);
        let p = avg_pool2x2(&Var::constant(x.clone()));
        let want = ArrayD::from_shape_fn(IxDyn(&[2, 3, 2, 3]), |i| {
            let at = |dy, dx| x[[i[0], i[1], 2 * i[2] + dy, 2 * i[3] + dx]];
            (at(0, 0) + at(0, 1) + at(1, 0) + at(1, 1)) / 4.0
        });
        close(p.value(), &want);
        let u = unfold3x3(&Var::constant(x.clone()));
        let want = ArrayD::from_shape_fn(IxDyn(&[2, 3, 9, 5, 7]), |i| {
            let (y, xx) = (
                i[3] as isize + i[2] as isize / 3 - 1,
                i[4] as isize + i[2] as isize % 3 - 1,
            );
            if y < 0 || xx < 0 || y >= 5 || xx >= 7 {
                0.0
            } else {
                x[[i[0], i[1], y as usize, xx as usize]]
            }
        });
        close(u.value(), &want);
    }

    #[test]
    fn resize_matches_formula_and_gram_matches_matmul() {
        let x = random_input(&[1, 2, 3, 4], 2);
        let r = resize_bilinear_align_corners(&Var::constant(x.clone()), 9, 7);
        let f = |o: usize, n: usize, m: usize| (o as f64) * (n as f64 - 1.0) / (m as f64 - 1.0);
        let want = ArrayD::from_shape_fn(IxDyn(&[1, 2, 9, 7]), |i| {
            let (sy, sx) = (f(i[2], 3, 9), f(i[3], 4, 7));
            let (y0, x0) = ((sy.floor() as usize).min(2), (sx.floor() as usize).min(3));
            let (y1, x1) = ((y0 + 1).min(2), (x0 + 1).min(3));
            let (ly, lx) = (sy - y0 as f64, sx - x0 as f64);
            let v = |y, xx| x[[0, i[1], y, xx]];
            (1.0 - ly) * ((1.0 - lx) * v(y0, x0) + lx * v(y0, x1))
                + ly * ((1.0 - lx) * v(y1, x0) + lx * v(y1, x1))
        });
        close(r.value(), &want);
        let (a, b) = (random_input(&[2, 3, 4], 3), random_input(&[2, 3, 5], 4));
        let g = gram(&Var::constant(a.clone()), &Var::constant(b.clone()));
        let want = ArrayD::from_shape_fn(IxDyn(&[2, 4, 5]), |i| {
            (0..3)
                .map(|c| a[[i[0], c, i[1]]] * b[[i[0], c, i[2]]])
                .sum()
        });
        close(g.value(), &want);
    }

    #[test]
    fn norms_standardize() {
        let x = random_input(&[2, 4, 3, 5], 5);
        let y = instance_norm(&Var::constant(x), 0.0);
        for n in 0..2 {
            for c in 0..4 {
                let v: Vec<f64> = (0..15).map(|k| y.value()[[n, c, k / 5, k % 5]]).collect();
                let m = v.iter().sum::<f64>() / 15.0;
                let var = v.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / 15.0;
                assert!(m.abs() < 1e-12 && (var - 1.0).abs() < 1e-9);
            }
        }
    }
}
