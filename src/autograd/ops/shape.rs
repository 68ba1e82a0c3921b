//! Shape ops: they move or copy elements without arithmetic, so each backward is the adjoint
//! movement (reshape back, inverse permutation, slice out, scatter back).

use ndarray::{concatenate, ArrayD, ArrayViewD, Axis, IxDyn, Slice};

use super::permute::permuted;
use crate::autograd::tensor::{broadcast_shape, reshaped, sum_to_shape};
use crate::autograd::{Float, Var};

/// `a` in standard (row-major) layout, copying only when it is not already.
pub(crate) fn standard<F: Float>(a: ArrayD<F>) -> ArrayD<F> {
    if a.is_standard_layout() {
        a
    } else {
        a.as_standard_layout().into_owned()
    }
}

/// Elements before and after `axis` of `shape`: (outer count, inner block length).
fn around_axis(shape: &[usize], axis: usize) -> (usize, usize) {
    let outer = shape[..axis].iter().product();
    let inner = shape[axis + 1..].iter().product();
    (outer, inner)
}

/// `torch.cat(parts, axis)`. Standard-layout parts are joined by block copies (one per part and
/// outer index), not `ndarray::concatenate`'s generic element-wise path (RAFT's GRU inputs are
/// joined every iteration; `docs/performance.md`).
pub(super) fn cat<F: Float>(parts: &[ArrayViewD<'_, F>], axis: usize) -> ArrayD<F> {
    let Some(slices) = parts
        .iter()
        .map(|p| p.as_slice())
        .collect::<Option<Vec<_>>>()
    else {
        return standard(concatenate(Axis(axis), parts).expect("shapes checked"));
    };
    let mut shape = parts[0].shape().to_vec();
    shape[axis] = parts.iter().map(|p| p.shape()[axis]).sum();
    let (outer, inner) = around_axis(&shape, axis);
    let mut out = Vec::with_capacity(shape.iter().product());
    for o in 0..outer {
        for (p, s) in parts.iter().zip(&slices) {
            let block = p.shape()[axis] * inner;
            out.extend_from_slice(&s[o * block..][..block]);
        }
    }
    ArrayD::from_shape_vec(IxDyn(&shape), out).expect("cat: sizes add up")
}

/// Elements `start..start + len` of `a` along `axis`, as a standard-layout array (block
/// copies when `a` is standard layout).
pub(super) fn slice_owned<F: Float>(
    a: &ArrayD<F>,
    axis: usize,
    start: usize,
    len: usize,
) -> ArrayD<F> {
    let Some(src) = a.as_slice() else {
        let range = Slice::from(start..start + len);
        return standard(a.slice_axis(Axis(axis), range).to_owned());
    };
    let mut shape = a.shape().to_vec();
    let (outer, inner) = around_axis(&shape, axis);
    let (full, part) = (shape[axis] * inner, len * inner);
    shape[axis] = len;
    let mut out = Vec::with_capacity(outer * part);
    for o in 0..outer {
        out.extend_from_slice(&src[o * full + start * inner..][..part]);
    }
    ArrayD::from_shape_vec(IxDyn(&shape), out).expect("slice: sizes add up")
}

/// The permutation that undoes `perm`.
fn inverse_permutation(perm: &[usize]) -> Vec<usize> {
    let mut inverse = vec![0; perm.len()];
    for (i, &p) in perm.iter().enumerate() {
        inverse[p] = i;
    }
    inverse
}

impl<F: Float> Var<F> {
    fn check_axis(&self, op: &str, axis: usize) {
        assert!(
            axis < self.ndim(),
            "{op}: axis {axis} is out of range for shape {:?}",
            self.shape()
        );
    }

    /// `x.reshape(shape)` (row-major, as PyTorch).
    pub fn reshape(&self, shape: &[usize]) -> Var<F> {
        let from = self.shape().to_vec();
        assert_eq!(
            from.iter().product::<usize>(),
            shape.iter().product::<usize>(),
            "reshape: cannot reshape {from:?} to {shape:?}"
        );
        let y = reshaped(self.value(), shape);
        Var::from_op("reshape", y, &[self], move |g, _| {
            vec![Some(reshaped(g, &from))]
        })
    }

    /// `x.permute(perm)`: output axis `i` is input axis `perm[i]`.
    pub fn permute(&self, perm: &[usize]) -> Var<F> {
        let mut sorted = perm.to_vec();
        sorted.sort_unstable();
        assert!(
            sorted.iter().copied().eq(0..self.ndim()),
            "permute: {perm:?} is not a permutation of the axes of shape {:?}",
            self.shape()
        );
        let y = permuted(self.value().view(), perm);
        let inverse = inverse_permutation(perm);
        Var::from_op("permute", y, &[self], move |g, _| {
            vec![Some(permuted(g.view(), &inverse))]
        })
    }

    /// `x.transpose(a, b)`: swaps two axes (a permutation).
    pub fn transpose(&self, a: usize, b: usize) -> Var<F> {
        self.check_axis("transpose", a.max(b));
        let mut perm: Vec<usize> = (0..self.ndim()).collect();
        perm.swap(a, b);
        self.permute(&perm)
    }

    /// `torch.cat(parts, dim=axis)`.
    pub fn concat(parts: &[&Var<F>], axis: usize) -> Var<F> {
        assert!(!parts.is_empty(), "concat: no inputs");
        let first = parts[0].shape();
        parts[0].check_axis("concat", axis);
        for p in parts {
            let same = p.ndim() == first.len()
                && (0..first.len()).all(|i| i == axis || p.shape()[i] == first[i]);
            assert!(
                same,
                "concat: shapes {first:?} and {:?} differ off axis {axis}",
                p.shape()
            );
        }
        let views: Vec<_> = parts.iter().map(|p| p.value().view()).collect();
        let y = cat(&views, axis);
        let lens: Vec<usize> = parts.iter().map(|p| p.shape()[axis]).collect();
        Var::from_op("concat", y, parts, move |g, need| {
            let mut start = 0;
            lens.iter()
                .zip(need)
                .map(|(&len, &n)| {
                    let piece = n.then(|| slice_owned(g, axis, start, len));
                    start += len;
                    piece
                })
                .collect()
        })
    }

    /// `x.narrow(axis, start, len)`: elements `start..start + len` along `axis`.
    pub fn narrow(&self, axis: usize, start: usize, len: usize) -> Var<F> {
        self.check_axis("narrow", axis);
        let shape = self.shape().to_vec();
        assert!(
            start + len <= shape[axis],
            "narrow: {start}..{} exceeds axis {axis} of shape {shape:?}",
            start + len
        );
        let range = Slice::from(start..start + len);
        let y = slice_owned(self.value(), axis, start, len);
        Var::from_op("narrow", y, &[self], move |g, _| {
            let mut gx = ArrayD::zeros(IxDyn(&shape));
            gx.slice_axis_mut(Axis(axis), range).assign(g);
            vec![Some(gx)]
        })
    }

    /// `x.split(sizes, dim=axis)`: consecutive pieces whose lengths are `sizes`.
    pub fn split(&self, axis: usize, sizes: &[usize]) -> Vec<Var<F>> {
        self.check_axis("split", axis);
        assert_eq!(
            sizes.iter().sum::<usize>(),
            self.shape()[axis],
            "split: sizes {sizes:?} do not add up to axis {axis} of shape {:?}",
            self.shape()
        );
        let mut start = 0;
        sizes
            .iter()
            .map(|&len| {
                let piece = self.narrow(axis, start, len);
                start += len;
                piece
            })
            .collect()
    }

    /// `F.pad(x, ..., mode='constant', value)` with one `(before, after)` pair per axis, in
    /// axis order (PyTorch lists the pairs from the last axis backwards).
    pub fn pad(&self, pads: &[(usize, usize)], value: f64) -> Var<F> {
        let shape = self.shape().to_vec();
        assert_eq!(
            pads.len(),
            shape.len(),
            "pad: {} pairs for shape {shape:?}",
            pads.len()
        );
        let out: Vec<usize> = shape
            .iter()
            .zip(pads)
            .map(|(&d, &(b, a))| d + b + a)
            .collect();
        let window: Vec<Slice> = shape
            .iter()
            .zip(pads)
            .map(|(&d, &(b, _))| Slice::from(b..b + d))
            .collect();
        let mut y = ArrayD::from_elem(IxDyn(&out), F::cast(value));
        y.slice_each_axis_mut(|ax| window[ax.axis.index()])
            .assign(self.value());
        Var::from_op("pad", y, &[self], move |g, _| {
            vec![Some(standard(
                g.slice_each_axis(|ax| window[ax.axis.index()]).to_owned(),
            ))]
        })
    }

    /// `x.broadcast_to(shape)` (NumPy rules); backward sums over the broadcast axes.
    pub fn broadcast_to(&self, shape: &[usize]) -> Var<F> {
        let from = self.shape().to_vec();
        assert!(
            broadcast_shape(&from, shape).as_deref() == Some(shape),
            "broadcast_to: cannot broadcast {from:?} to {shape:?}"
        );
        let y = self
            .value()
            .broadcast(IxDyn(shape))
            .expect("checked")
            .to_owned();
        Var::from_op("broadcast_to", standard(y), &[self], move |g, _| {
            vec![Some(sum_to_shape(g, &from))]
        })
    }

    /// `x.index_select(axis, indices)`; repeated indices accumulate their gradients.
    pub fn index_select(&self, axis: usize, indices: &[usize]) -> Var<F> {
        self.check_axis("index_select", axis);
        let shape = self.shape().to_vec();
        assert!(
            indices.iter().all(|&i| i < shape[axis]),
            "index_select: indices {indices:?} exceed axis {axis} of shape {shape:?}"
        );
        let y = standard(self.value().select(Axis(axis), indices));
        let indices = indices.to_vec();
        Var::from_op("index_select", y, &[self], move |g, _| {
            let mut gx = ArrayD::zeros(IxDyn(&shape));
            for (j, &i) in indices.iter().enumerate() {
                let mut dst = gx.index_axis_mut(Axis(axis), i);
                dst += &g.index_axis(Axis(axis), j);
            }
            vec![Some(gx)]
        })
    }
}

#[cfg(test)]
mod tests {
    use ndarray::{arr2, ArrayD, IxDyn};

    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::Var;

    #[test]
    fn reshape_permute_transpose() {
        let x = random_input(&[2, 3, 5, 7], 21);
        gradcheck("reshape", std::slice::from_ref(&x), |v| {
            v[0].reshape(&[6, 35])
        });
        gradcheck("permute", std::slice::from_ref(&x), |v| {
            v[0].permute(&[2, 0, 3, 1])
        });
        gradcheck("permute", std::slice::from_ref(&x), |v| {
            v[0].transpose(1, 3)
        });
    }

    #[test]
    fn permute_moves_elements() {
        let x = Var::constant(arr2(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]).into_dyn());
        let t = x.transpose(0, 1);
        assert_eq!(
            t.value(),
            &arr2(&[[1.0, 4.0], [2.0, 5.0], [3.0, 6.0]]).into_dyn()
        );
        assert!(t.value().is_standard_layout());
        assert_eq!(x.reshape(&[3, 2]).value()[[2, 0]], 5.0);
    }

    #[test]
    fn concat_narrow_split() {
        let a = random_input(&[2, 3, 5, 7], 22);
        let b = random_input(&[2, 4, 5, 7], 23);
        gradcheck("concat", &[a.clone(), b.clone()], |v| {
            Var::concat(&[&v[0], &v[1], &v[0]], 1)
        });
        gradcheck("narrow", std::slice::from_ref(&a), |v| v[0].narrow(3, 2, 4));
        gradcheck("narrow", std::slice::from_ref(&b), |v| {
            let parts = v[0].split(1, &[1, 3]);
            assert_eq!(parts[1].shape(), &[2, 3, 5, 7]);
            parts[1].mul(&parts[0])
        });
        let y = Var::concat(&[&Var::constant(a.clone()), &Var::constant(b)], 1);
        assert_eq!(y.shape(), &[2, 7, 5, 7]);
        assert_eq!(y.value()[[1, 2, 4, 6]], a[[1, 2, 4, 6]]);
    }

    #[test]
    fn pad_constant() {
        let x = random_input(&[2, 3, 5, 7], 24);
        gradcheck("pad", std::slice::from_ref(&x), |v| {
            v[0].pad(&[(0, 0), (1, 0), (2, 1), (0, 3)], 0.5)
        });
        let y = Var::constant(x.clone()).pad(&[(0, 0), (1, 0), (2, 1), (0, 3)], 0.5);
        assert_eq!(y.shape(), &[2, 4, 8, 10]);
        assert_eq!(y.value()[[0, 0, 3, 3]], 0.5);
        assert_eq!(y.value()[[1, 3, 6, 6]], x[[1, 2, 4, 6]]);
        assert_eq!(y.value()[[1, 3, 7, 6]], 0.5);
    }

    #[test]
    fn broadcast_and_index_select() {
        let x = random_input(&[3, 1, 7], 25);
        gradcheck("broadcast_to", std::slice::from_ref(&x), |v| {
            v[0].broadcast_to(&[2, 3, 5, 7])
        });
        let y = random_input(&[2, 3, 5, 7], 26);
        gradcheck("index_select", std::slice::from_ref(&y), |v| {
            v[0].index_select(2, &[4, 0, 4, 2])
        });
        let picked = Var::constant(y.clone()).index_select(3, &[6, 1]);
        assert_eq!(picked.value()[[1, 2, 3, 0]], y[[1, 2, 3, 6]]);
        let zero: ArrayD<f64> = ArrayD::zeros(IxDyn(&[2, 3]));
        assert_eq!(
            Var::constant(zero).broadcast_to(&[4, 2, 3]).shape(),
            &[4, 2, 3]
        );
    }

    #[test]
    #[should_panic(expected = "concat: shapes [2, 3] and [3, 3] differ off axis 1")]
    fn concat_names_both_shapes() {
        let a = Var::constant(ArrayD::<f32>::zeros(IxDyn(&[2, 3])));
        let b = Var::constant(ArrayD::<f32>::zeros(IxDyn(&[3, 3])));
        Var::concat(&[&a, &b], 1);
    }
}
