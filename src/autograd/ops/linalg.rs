//! Matrix products: `matmul` (as `torch.matmul` for 2-D, batched with equal batch dims, and
//! `[B.., M, K] x [K, N]`) and `linear` (`F.linear`: `x W^T + b` over the last dim).
//!
//! Backward of `C = A B`: `dA = dC B^T`, `dB = A^T dC` (summed over the batch when `B` is
//! shared). Every product goes through [`gemm`](crate::autograd::gemm); transposes are views.

use std::rc::Rc;

use ndarray::{Array3, ArrayD, ArrayView2, ArrayView3, ArrayViewD, Axis, IxDyn};
use rayon::prelude::*;

use crate::autograd::gemm::{matmul_into, Par, PARALLEL_FLOPS};
use crate::autograd::{Float, Var};

/// `c[i] = a[i] b[i]` for every batch entry, with transposes given as flags (views, no copy).
/// Small products run one per thread; large ones one at a time on the whole pool.
fn batched<F: Float>(a: ArrayView3<F>, ta: bool, b: ArrayView3<F>, tb: bool) -> Array3<F> {
    fn pick<F>(x: ArrayView2<'_, F>, t: bool) -> ArrayView2<'_, F> {
        if t {
            x.reversed_axes()
        } else {
            x
        }
    }
    let m = if ta { a.shape()[2] } else { a.shape()[1] };
    let n = if tb { b.shape()[1] } else { b.shape()[2] };
    let k = if ta { a.shape()[1] } else { a.shape()[2] };
    let mut c = Array3::zeros((a.shape()[0], m, n));
    let each = |(c, (a, b)): (ndarray::ArrayViewMut2<F>, (ArrayView2<F>, ArrayView2<F>)), par| {
        matmul_into(c, pick(a, ta), pick(b, tb), F::zero(), par)
    };
    let triples = c.outer_iter_mut().zip(a.outer_iter().zip(b.outer_iter()));
    if m * n * k >= PARALLEL_FLOPS || a.shape()[0] == 1 {
        triples.for_each(|t| each(t, Par::Auto));
    } else {
        let c_par = c.axis_iter_mut(Axis(0)).into_par_iter();
        let ab = a
            .axis_iter(Axis(0))
            .into_par_iter()
            .zip(b.axis_iter(Axis(0)));
        c_par.zip(ab).for_each(|t| each(t, Par::Seq));
    }
    c
}

/// A standard-layout array seen as `[batch, rows, cols]` (the last two dims are the matrix);
/// with `merge`, as one matrix `[1, batch * rows, cols]`.
fn as3<F: Float>(a: ArrayViewD<'_, F>, merge: bool) -> ArrayView3<'_, F> {
    let s = a.shape();
    let (r, c) = (s[s.len() - 2], s[s.len() - 1]);
    let batch = a.len().checked_div(r * c).unwrap_or(0);
    let shape = if merge {
        (1, batch * r, c)
    } else {
        (batch, r, c)
    };
    a.into_shape_with_order(shape)
        .expect("matmul: operands are standard layout")
}

/// The value of `v` in standard layout, shared when it already is.
fn standard<F: Float>(v: &Var<F>) -> Rc<ArrayD<F>> {
    if v.value().is_standard_layout() {
        v.value_rc()
    } else {
        Rc::new(v.value().as_standard_layout().into_owned())
    }
}

fn reshaped<F: Float>(c: Array3<F>, shape: &[usize]) -> ArrayD<F> {
    c.into_shape_with_order(IxDyn(shape))
        .expect("matmul: result size")
}

impl<F: Float> Var<F> {
    /// `torch.matmul(self, other)` for `[M, K] x [K, N]`, `[B.., M, K] x [B.., K, N]` (equal
    /// batch dims) and `[B.., M, K] x [K, N]`.
    pub fn matmul(&self, other: &Var<F>) -> Var<F> {
        self.matmul_as(other, None)
    }

    /// [`Var::matmul`] with its result laid out as `shape` (the same elements in row-major
    /// order), which a separate reshape would copy: RAFT's all-pairs volume `[B, HW, HW]` is
    /// built as `[B*HW, 1, H, W]` (32 MB at 368x496).
    pub fn matmul_reshaped(&self, other: &Var<F>, shape: &[usize]) -> Var<F> {
        self.matmul_as(other, Some(shape))
    }

    fn matmul_as(&self, other: &Var<F>, shape: Option<&[usize]>) -> Var<F> {
        let (sa, sb) = (self.shape().to_vec(), other.shape().to_vec());
        let ok = sa.len() >= 2
            && sb.len() >= 2
            && sa[sa.len() - 1] == sb[sb.len() - 2]
            && (sb.len() == 2 || sa[..sa.len() - 2] == sb[..sb.len() - 2]);
        assert!(ok, "matmul: shapes {sa:?} and {sb:?} do not multiply");
        // [B.., M, K] x [K, N] is one [B.. M, K] x [K, N] product.
        let merge = sb.len() == 2 && sa.len() > 2;
        let (a, b) = (standard(self), standard(other));
        let mut out_shape = sa.clone();
        *out_shape.last_mut().expect("2-D at least") = sb[sb.len() - 1];
        let laid_out = shape.unwrap_or(&out_shape);
        assert_eq!(
            laid_out.iter().product::<usize>(),
            out_shape.iter().product::<usize>(),
            "matmul: the product {out_shape:?} cannot be laid out as {laid_out:?}"
        );
        let (a3, b3) = (as3(a.view(), merge), as3(b.view(), false));
        let ((products, m, k), n) = (a3.dim(), b3.dim().2);
        let flops = move |p| crate::autograd::profile::count_gemm_flops(p * products, m, k, n);
        flops(1);
        let y = batched(a3, false, b3, false);
        let y = reshaped(y, laid_out);
        Var::from_op("matmul", y, &[self, other], move |g, need| {
            flops(need[0] as usize + need[1] as usize);
            let g = g.as_standard_layout();
            let g = g
                .view()
                .into_shape_with_order(IxDyn(&out_shape))
                .expect("standard layout");
            let g3 = as3(g, merge);
            let (a3, b3) = (as3(a.view(), merge), as3(b.view(), false));
            vec![
                need[0].then(|| reshaped(batched(g3, false, b3, true), &sa)),
                need[1].then(|| reshaped(batched(a3, true, g3, false), &sb)),
            ]
        })
    }

    /// `F.linear(self, weight, bias)`: `self [.., in]`, `weight [out, in]`, `bias [out]`.
    pub fn linear(&self, weight: &Var<F>, bias: Option<&Var<F>>) -> Var<F> {
        let (sx, sw) = (self.shape().to_vec(), weight.shape().to_vec());
        assert!(
            !sx.is_empty() && sw.len() == 2 && sx[sx.len() - 1] == sw[1],
            "linear: input {sx:?} does not match weight {sw:?}"
        );
        if let Some(b) = bias {
            assert!(
                b.shape() == [sw[0]],
                "linear: bias {:?} does not match weight {sw:?}",
                b.shape()
            );
        }
        let (fin, fout) = (sw[1], sw[0]);
        let rows = self.value().len() / fin.max(1);
        let (x, w) = (standard(self), standard(weight));
        fn mat<F: Float>(a: &ArrayD<F>, r: usize, c: usize) -> ArrayView2<'_, F> {
            a.view()
                .into_shape_with_order((r, c))
                .expect("linear: sizes")
        }
        let mut y = ndarray::Array2::zeros((rows, fout));
        let beta = match bias {
            Some(b) => {
                y += &b
                    .value()
                    .view()
                    .into_dimensionality::<ndarray::Ix1>()
                    .expect("1-D");
                F::one()
            }
            None => F::zero(),
        };
        let (x2, w2) = (mat(&x, rows, fin), mat(&w, fout, fin));
        let flops = move |p| crate::autograd::profile::count_gemm_flops(p, rows, fin, fout);
        flops(1);
        matmul_into(y.view_mut(), x2, w2.t(), beta, Par::Auto);
        let mut out_shape = sx.clone();
        *out_shape.last_mut().expect("non-empty") = fout;
        let y = y
            .into_shape_with_order(IxDyn(&out_shape))
            .expect("linear: output size");
        let mut inputs = vec![self, weight];
        inputs.extend(bias);
        Var::from_op("linear", y, &inputs, move |g, need| {
            flops(need[0] as usize + need[1] as usize);
            let (x2, w2) = (mat(&x, rows, fin), mat(&w, fout, fin));
            let g = g.as_standard_layout();
            let g = g
                .view()
                .into_shape_with_order((rows, fout))
                .expect("grad size");
            let mut grads = vec![
                need[0].then(|| {
                    let mut dx = ndarray::Array2::zeros((rows, fin));
                    matmul_into(dx.view_mut(), g.view(), w2, F::zero(), Par::Auto);
                    dx.into_shape_with_order(IxDyn(&sx)).expect("dx size")
                }),
                need[1].then(|| {
                    let mut dw = ndarray::Array2::zeros((fout, fin));
                    matmul_into(dw.view_mut(), g.t(), x2, F::zero(), Par::Auto);
                    dw.into_dyn()
                }),
            ];
            if need.len() == 3 {
                grads.push(need[2].then(|| g.sum_axis(Axis(0)).into_dyn()));
            }
            grads
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::Var;
    use ndarray::{ArrayD, IxDyn};

    #[test]
    fn matmul_gradients_every_form() {
        let (a, b) = (random_input(&[3, 5], 1), random_input(&[5, 4], 2));
        gradcheck("matmul", &[a, b], |v| v[0].matmul(&v[1]));
        let (a, b) = (
            random_input(&[2, 3, 3, 5], 3),
            random_input(&[2, 3, 5, 2], 4),
        );
        gradcheck("matmul", &[a, b], |v| v[0].matmul(&v[1]));
        let (a, b) = (random_input(&[2, 3, 4, 5], 5), random_input(&[5, 3], 6));
        gradcheck("matmul", &[a.clone(), b.clone()], |v| v[0].matmul(&v[1]));
        // laid out as another shape: the same values, in row-major order
        gradcheck("matmul", &[a.clone(), b.clone()], |v| {
            v[0].matmul_reshaped(&v[1], &[6, 1, 2, 6])
        });
        let (a, b) = (Var::constant(a), Var::constant(b));
        let (plain, laid_out) = (a.matmul(&b), a.matmul_reshaped(&b, &[6, 1, 2, 6]));
        assert_eq!(laid_out.shape(), &[6, 1, 2, 6]);
        assert!(plain.value().iter().eq(laid_out.value().iter()));
    }

    #[test]
    fn batched_matmul_matches_per_matrix_products() {
        // Large enough for the parallel-over-batch path and the whole-pool path.
        for (m, k, n) in [(7, 9, 5), (130, 140, 120)] {
            let (a, b) = (random_input(&[3, m, k], 7), random_input(&[3, k, n], 8));
            let y = Var::constant(a.clone()).matmul(&Var::constant(b.clone()));
            for i in 0..3 {
                let (ai, bi) = (
                    a.index_axis(ndarray::Axis(0), i),
                    b.index_axis(ndarray::Axis(0), i),
                );
                let want = ai
                    .into_dimensionality::<ndarray::Ix2>()
                    .unwrap()
                    .dot(&bi.into_dimensionality::<ndarray::Ix2>().unwrap());
                let got = y.value().index_axis(ndarray::Axis(0), i);
                for (p, q) in got.iter().zip(want.iter()) {
                    assert!((p - q).abs() < 1e-10, "{p} vs {q}");
                }
            }
        }
    }

    #[test]
    fn linear_gradients() {
        let (x, w, b) = (
            random_input(&[2, 3, 5], 9),
            random_input(&[4, 5], 10),
            random_input(&[4], 11),
        );
        gradcheck("linear", &[x.clone(), w.clone(), b], |v| {
            v[0].linear(&v[1], Some(&v[2]))
        });
        gradcheck("linear", &[x, w], |v| v[0].linear(&v[1], None));
    }

    #[test]
    #[should_panic(expected = "matmul: shapes [2, 3, 4] and [3, 4, 2] do not multiply")]
    fn batch_mismatch_names_both_shapes() {
        let a = Var::constant(ArrayD::<f32>::zeros(IxDyn(&[2, 3, 4])));
        let b = Var::constant(ArrayD::<f32>::zeros(IxDyn(&[3, 4, 2])));
        a.matmul(&b);
    }
}
