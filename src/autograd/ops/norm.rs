//! Normalization layers, exactly as PyTorch computes them.
//!
//! Each norm is one normalization `x_hat = (x - mean) / sqrt(var + eps)` (biased variance)
//! over a group of elements, followed by an optional per-channel affine `x_hat * w + b`:
//! - `batch_norm_train`: per channel over (N, H, W); also returns the batch mean and the
//!   unbiased variance for the running-stat update `r = (1 - 0.1) r + 0.1 stat`.
//! - `batch_norm_eval`: the running statistics instead of the batch's.
//! - `instance_norm` (affine=False): per (sample, channel) over (H, W).
//! - `group_norm`: per (sample, group) over (C / G, H, W), affine per channel.
//! - `layer_norm`: over the last axis, affine per element of it.
//!
//! The affine is its own op, `channel_affine` (in `affine.rs`).
//!
//! The backward of the normalization of one group of `M` elements with gradient `g` of
//! `x_hat` is `dx = (g - mean(g) - x_hat * mean(g * x_hat)) / sqrt(var + eps)`.

use std::rc::Rc;

use ndarray::{Array1, ArrayBase, ArrayD, Data, Dimension, IxDyn};
use rayon::prelude::*;

use super::lane_sum::lane_sum;
use crate::autograd::tensor::collect_runs;
use crate::autograd::{Float, Var};

/// Which elements form a normalization group: runs of `run` consecutive elements, run `k`
/// in group `k % groups`.
#[derive(Clone, Copy)]
struct Runs {
    run: usize,
    groups: usize,
}

impl Runs {
    /// Elements per group in a buffer of `len`.
    fn count(&self, len: usize) -> usize {
        len / self.groups
    }

    /// The runs of group `gi` in `a` (of length `len`).
    fn runs<'a, F>(
        self,
        a: &'a [F],
        len: usize,
        gi: usize,
    ) -> impl Iterator<Item = &'a [F]> + use<'a, F> {
        let (run, step) = (self.run, self.run * self.groups);
        (gi * run..len).step_by(step).map(move |s| &a[s..s + run])
    }

    /// `sum f(v)` over group `gi`, in f64.
    fn sum<F: Float>(&self, a: &[F], len: usize, gi: usize, f: impl Fn(F) -> f64) -> f64 {
        let f = |v: &F| f(*v);
        self.runs(a, len, gi)
            .map(|r| lane_sum(r, r, |v, _| f(v)))
            .sum()
    }

    /// `sum a * b` over group `gi`, in f64.
    fn sum_pairs<F: Float>(&self, a: &[F], b: &[F], len: usize, gi: usize) -> f64 {
        self.runs(a, len, gi)
            .zip(self.runs(b, len, gi))
            .map(|(x, y)| lane_sum(x, y, |p, q| p.as_f64() * q.as_f64()))
            .sum()
    }
}

/// `x` (standard layout) viewed as `[outer, x.shape()[axis], inner]`.
pub(super) fn three_axes(shape: &[usize], axis: usize) -> (usize, usize, usize) {
    let outer = shape[..axis].iter().product();
    let inner = shape[axis + 1..].iter().product();
    (outer, shape[axis], inner)
}

pub(super) fn check_channel_param<F: Float>(op: &str, p: &Var<F>, channels: usize, x: &[usize]) {
    assert_eq!(
        p.shape(),
        &[channels],
        "{op}: parameter shape {:?} does not match input shape {x:?}",
        p.shape()
    );
}

impl<F: Float> Var<F> {
    /// Normalizes groups of elements to zero mean and unit biased variance. The input (in
    /// standard layout) is a sequence of runs of `run` elements; run `k` belongs to group
    /// `k % groups` (instance, group and layer norm: one run per group; batch norm on NCHW:
    /// the runs are the `H * W` planes and the groups the channels, so no transpose is
    /// needed). Returns the result (the backward keeps only it) and each group's mean and
    /// biased variance.
    fn normalize(
        &self,
        op: &'static str,
        run: usize,
        groups: usize,
        eps: f64,
    ) -> (Var<F>, Vec<f64>, Vec<f64>) {
        let len = self.value().len();
        assert!(
            run > 0 && groups > 0 && len.is_multiple_of(run * groups) && len > 0,
            "{op}: cannot normalize shape {:?} in {groups} groups of runs of {run}",
            self.shape()
        );
        let x = self.value().as_standard_layout();
        let x = x.as_slice().expect("standard layout");
        let layout = Runs { run, groups };
        let stats: Vec<(f64, f64)> = (0..groups)
            .into_par_iter()
            .map(|gi| {
                let m = layout.count(len) as f64;
                let mean = layout.sum(x, len, gi, |v| v.as_f64()) / m;
                (
                    mean,
                    layout.sum(x, len, gi, |v| (v.as_f64() - mean).powi(2)) / m,
                )
            })
            .collect();
        let rstd: Vec<F> = stats
            .iter()
            .map(|&(_, v)| F::cast(1.0 / (v + eps).sqrt()))
            .collect();
        let mean: Vec<F> = stats.iter().map(|&(m, _)| F::cast(m)).collect();
        // SAFETY: `x` has the `len` elements of the output, so `x[k run ..]` is at least as
        // long as run `k` and the zip writes all of it.
        let xhat = unsafe {
            collect_runs(len, run, |k, out| {
                let (m, r) = (mean[k % groups], rstd[k % groups]);
                for (o, &v) in out.iter_mut().zip(&x[k * run..]) {
                    o.write((v - m) * r);
                }
            })
        };
        let xhat = Rc::new(ArrayD::from_shape_vec(IxDyn(self.shape()), xhat).expect("same shape"));
        let kept = Rc::clone(&xhat);
        let y = Var::from_op_shared(op, xhat, &[self], move |g, _| {
            let g = g.as_standard_layout();
            let g = g.as_slice().expect("standard layout");
            let xh = kept.as_slice().expect("standard layout");
            let m = layout.count(len) as f64;
            let means: Vec<(F, F)> = (0..groups)
                .into_par_iter()
                .map(|gi| {
                    let mean_g = layout.sum(g, len, gi, |v| v.as_f64()) / m;
                    let mean_gx = layout.sum_pairs(g, xh, len, gi) / m;
                    (F::cast(mean_g), F::cast(mean_gx))
                })
                .collect();
            assert!(
                g.len() == len && xh.len() == len,
                "{op}: gradient of {} elements for {len}",
                g.len()
            );
            // SAFETY: `g` and `xh` have the `len` elements of the output (asserted just
            // above), so the zip writes every element of each run.
            let gx = unsafe {
                collect_runs(len, run, |k, out| {
                    let ((mean_g, mean_gx), r) = (means[k % groups], rstd[k % groups]);
                    let (gr, xr) = (&g[k * run..], &xh[k * run..]);
                    for ((o, &gi), &xi) in out.iter_mut().zip(gr).zip(xr) {
                        o.write((gi - mean_g - xi * mean_gx) * r);
                    }
                })
            };
            vec![Some(
                ArrayD::from_shape_vec(kept.raw_dim(), gx).expect("same shape"),
            )]
        });
        let (mean, var) = stats.into_iter().unzip();
        (y, mean, var)
    }

    /// `F.batch_norm(x, None, None, weight, bias, training=True, eps=eps)` on `[N, C, ...]`:
    /// normalizes with the batch statistics (biased variance). Also returns the batch mean and
    /// the unbiased batch variance, which the caller blends into its running statistics.
    pub fn batch_norm_train(
        &self,
        weight: Option<&Var<F>>,
        bias: Option<&Var<F>>,
        eps: f64,
    ) -> (Var<F>, Array1<F>, Array1<F>) {
        assert!(
            self.ndim() >= 2,
            "batch_norm: input shape {:?} has no channel axis",
            self.shape()
        );
        let per_channel = self.value().len() / self.shape()[1].max(1);
        assert!(
            per_channel > 1,
            "batch_norm: expected more than 1 value per channel when training, got input shape {:?}",
            self.shape()
        );
        let (c, plane) = (self.shape()[1], self.shape()[2..].iter().product());
        let (xhat, mean, var) = self.normalize("batch_norm", plane, c, eps);
        let m = per_channel as f64;
        let mean = mean.into_iter().map(F::cast).collect();
        let unbiased = var
            .into_iter()
            .map(|v| F::cast(v * m / (m - 1.0)))
            .collect();
        let y = xhat.channel_affine(1, weight, bias);
        (y, mean, unbiased)
    }

    /// `F.batch_norm(x, running_mean, running_var, weight, bias, training=False, eps=eps)`:
    /// `(x - running_mean[c]) / sqrt(running_var[c] + eps) * w[c] + b[c]`.
    pub fn batch_norm_eval<S: Data<Elem = F>, D: Dimension, T: Data<Elem = F>, E: Dimension>(
        &self,
        running_mean: &ArrayBase<S, D>,
        running_var: &ArrayBase<T, E>,
        weight: Option<&Var<F>>,
        bias: Option<&Var<F>>,
        eps: f64,
    ) -> Var<F> {
        let shape = self.shape().to_vec();
        assert!(
            shape.len() >= 2,
            "batch_norm_eval: input shape {shape:?} has no channel axis"
        );
        let (_, c, i) = three_axes(&shape, 1);
        assert!(
            running_mean.len() == c && running_var.len() == c,
            "batch_norm_eval: running stats of shapes {:?} and {:?} do not match input shape {shape:?}",
            running_mean.shape(),
            running_var.shape()
        );
        let mean: Vec<F> = running_mean.iter().copied().collect();
        let rstd: Vec<F> = running_var
            .iter()
            .map(|&v| F::cast(1.0 / (v.as_f64() + eps).sqrt()))
            .collect();
        // In standard layout the input is a sequence of runs of `i` values of one channel each.
        let scale_runs = move |a: &ArrayD<F>, shift: bool| {
            let mut a = a.as_standard_layout().into_owned();
            let runs = a.as_slice_mut().expect("standard layout");
            runs.par_chunks_mut(i.max(1))
                .enumerate()
                .for_each(|(k, run)| {
                    let ch = k % c;
                    let m = if shift { mean[ch] } else { F::zero() };
                    run.iter_mut().for_each(|v| *v = (*v - m) * rstd[ch]);
                });
            a
        };
        let y = scale_runs(self.value(), true);
        let xhat = Var::from_op("batch_norm_eval", y, &[self], move |g, _| {
            vec![Some(scale_runs(g, false))]
        });
        xhat.channel_affine(1, weight, bias)
    }

    /// `F.instance_norm(x, eps=eps)` (affine=False, no running stats) on `[N, C, ...]`.
    pub fn instance_norm(&self, eps: f64) -> Var<F> {
        assert!(
            self.ndim() >= 3,
            "instance_norm: input shape {:?} has no spatial axes",
            self.shape()
        );
        let spatial: usize = self.shape()[2..].iter().product();
        let rows = self.value().len() / spatial.max(1);
        self.normalize("instance_norm", spatial, rows, eps).0
    }

    /// `F.group_norm(x, groups, weight, bias, eps)` on `[N, C, ...]`; `C % groups == 0`.
    pub fn group_norm(
        &self,
        groups: usize,
        weight: Option<&Var<F>>,
        bias: Option<&Var<F>>,
        eps: f64,
    ) -> Var<F> {
        let shape = self.shape();
        assert!(
            shape.len() >= 2 && groups > 0 && shape[1].is_multiple_of(groups),
            "group_norm: {groups} groups do not divide the channels of shape {shape:?}"
        );
        let rows = shape[0] * groups;
        let per_group = self.value().len() / rows.max(1);
        self.normalize("group_norm", per_group, rows, eps)
            .0
            .channel_affine(1, weight, bias)
    }

    /// `F.layer_norm(x, [D], weight, bias, eps)`: normalizes over the last axis (length D).
    pub fn layer_norm(&self, weight: Option<&Var<F>>, bias: Option<&Var<F>>, eps: f64) -> Var<F> {
        assert!(self.ndim() >= 1, "layer_norm: input is a scalar");
        let last = self.ndim() - 1;
        let cols = self.shape()[last];
        self.normalize("layer_norm", cols, self.value().len() / cols.max(1), eps)
            .0
            .channel_affine(last, weight, bias)
    }
}

#[cfg(test)]
mod tests {
    use ndarray::{arr1, ArrayD, IxDyn};

    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::Var;

    fn input() -> ArrayD<f64> {
        random_input(&[2, 6, 5, 7], 31).mapv(|v| 2.0 * v + 0.3)
    }

    #[test]
    fn batch_norm_gradients() {
        let (w, b) = (random_input(&[6], 32), random_input(&[6], 33));
        gradcheck("batch_norm", &[input(), w.clone(), b.clone()], |v| {
            v[0].batch_norm_train(Some(&v[1]), Some(&v[2]), 1e-5).0
        });
        gradcheck("batch_norm", &[random_input(&[5, 3], 34)], |v| {
            v[0].batch_norm_train(None, None, 1e-3).0
        });
        let (rm, rv) = (
            random_input(&[6], 35),
            random_input(&[6], 36).mapv(|v| v.abs() + 0.5),
        );
        gradcheck("batch_norm_eval", &[input(), w, b], |v| {
            v[0].batch_norm_eval(&rm, &rv, Some(&v[1]), Some(&v[2]), 1e-5)
        });
    }

    #[test]
    fn batch_norm_statistics() {
        let x = ArrayD::from_shape_vec(IxDyn(&[2, 2]), vec![1.0, 10.0, 3.0, 20.0]).unwrap();
        let (y, mean, var) = Var::constant(x).batch_norm_train(None, None, 0.0);
        assert_eq!(mean, arr1(&[2.0, 15.0]));
        assert_eq!(var, arr1(&[2.0, 50.0]));
        let expect = [-1.0f64, -1.0, 1.0, 1.0];
        for (a, b) in y.value().iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn instance_group_layer_norm_gradients() {
        gradcheck("instance_norm", &[input()], |v| v[0].instance_norm(1e-5));
        let (w, b) = (random_input(&[6], 37), random_input(&[6], 38));
        gradcheck("group_norm", &[input(), w, b], |v| {
            v[0].group_norm(3, Some(&v[1]), Some(&v[2]), 1e-5)
        });
        let (w, b) = (random_input(&[7], 39), random_input(&[7], 40));
        gradcheck("layer_norm", &[input(), w.clone(), b], |v| {
            v[0].layer_norm(Some(&v[1]), Some(&v[2]), 1e-5)
        });
        gradcheck("layer_norm", &[input()], |v| {
            v[0].layer_norm(None, None, 1e-5)
        });
    }

    #[test]
    #[should_panic(
        expected = "group_norm: 4 groups do not divide the channels of shape [2, 6, 5, 7]"
    )]
    fn group_norm_rejects_uneven_groups() {
        Var::constant(input()).group_norm(4, None, None, 1e-5);
    }
}
