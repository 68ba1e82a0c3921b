//! The copy behind `Var::permute`: a permuted view written out in standard layout.
//!
//! ndarray's `as_standard_layout` walks a dynamic-rank view element by element with a
//! multi-index, which made `permute` 5% of a FlowFormer step (its attention heads and token
//! layouts are permuted back and forth). Here the axes are first simplified (size-1 axes
//! dropped, neighbours that stay adjacent in the input merged), then the copy is either row
//! copies (the last axis keeps stride 1) or 2-D transposes in [`BLOCK`]-square tiles between
//! the output's last axis and the axis that has stride 1 in the input, so that both sides are
//! read and written a cache line at a time.

use ndarray::{ArrayD, ArrayViewD};
use rayon::prelude::*;

use crate::autograd::Float;

/// Side of the square tiles of the transposing copy (16 f32 = one cache line per tile row).
const BLOCK: usize = 16;

/// Elements from which the copy is split over the pool along the outermost output axis.
const PAR_ELEMENTS: usize = 1 << 15;

/// `a.permuted_axes(perm)` in standard layout. The fast path reads `a`'s elements as the
/// slice they are in memory; a view that is not contiguous in memory, or walks an axis
/// backwards, takes ndarray's copy.
pub(super) fn permuted<F: Float>(a: ArrayViewD<'_, F>, perm: &[usize]) -> ArrayD<F> {
    let view = a.permuted_axes(perm.to_vec());
    let forward = view.strides().iter().all(|&s| s >= 0);
    let memory = view.as_slice_memory_order().filter(|_| forward);
    let (Some(input), false) = (memory, view.is_standard_layout()) else {
        return view.as_standard_layout().into_owned();
    };
    // With non-negative strides the first element is the lowest address: offset 0 of `input`.
    let strides: Vec<usize> = view.strides().iter().map(|&s| s as usize).collect();
    let (dims, st) = simplify(view.shape(), &strides);
    let mut out = vec![F::zero(); view.len()];
    copy(input, &dims, &st, &mut out);
    ArrayD::from_shape_vec(view.raw_dim(), out).expect("one output per element")
}

/// Drops size-1 axes and merges output axes `k, k+1` whose input strides satisfy
/// `st[k] == st[k+1] * dims[k+1]` (they walk the input as one axis).
fn simplify(shape: &[usize], strides: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let mut dims: Vec<usize> = Vec::new();
    let mut st: Vec<usize> = Vec::new();
    for (&d, &s) in shape.iter().zip(strides) {
        if d == 1 {
            continue;
        }
        match (dims.last_mut(), st.last_mut()) {
            (Some(pd), Some(ps)) if *ps == s * d => {
                *pd *= d;
                *ps = s;
            }
            _ => {
                dims.push(d);
                st.push(s);
            }
        }
    }
    if dims.is_empty() {
        dims.push(1);
        st.push(1);
    }
    (dims, st)
}

/// Writes the standard-layout copy of the view (`dims`, input strides `st`) of `input` into
/// `out`, in parallel over the outermost axis for large copies.
fn copy<F: Float>(input: &[F], dims: &[usize], st: &[usize], out: &mut [F]) {
    let outer = dims[0];
    let inner: usize = dims[1..].iter().product();
    if dims.len() > 1 && outer > 1 && out.len() >= PAR_ELEMENTS {
        out.par_chunks_mut(inner)
            .enumerate()
            .for_each(|(i, o)| copy_seq(&input[i * st[0]..], &dims[1..], &st[1..], o));
    } else {
        copy_seq(input, dims, st, out);
    }
}

/// [`copy`] on one thread: row copies if the last axis has stride 1, else tiled transposes of
/// the last axis against the one of stride 1 (or a strided gather if there is none).
fn copy_seq<F: Float>(input: &[F], dims: &[usize], st: &[usize], out: &mut [F]) {
    let last = dims.len() - 1;
    let (n, s) = (dims[last], st[last]);
    // Output strides (standard layout).
    let out_st: Vec<usize> = (0..dims.len())
        .map(|k| dims[k + 1..].iter().product())
        .collect();
    if s == 1 {
        for_each_outer(dims, (st, &out_st), last, |src, dst| {
            out[dst..dst + n].copy_from_slice(&input[src..src + n])
        });
        return;
    }
    let Some(p) = (0..last).rev().find(|&k| st[k] == 1) else {
        for_each_outer(dims, (st, &out_st), last, |src, dst| {
            for (j, o) in out[dst..dst + n].iter_mut().enumerate() {
                *o = input[src + j * s];
            }
        });
        return;
    };
    // Tiles of axis p (input stride 1) x the last axis (output stride 1), for every index of
    // the other axes (axis p taken out of the outer loop: length 1).
    let (m, op) = (dims[p], out_st[p]);
    let mut rest = dims.to_vec();
    rest[p] = 1;
    for_each_outer(&rest, (st, &out_st), last, |src, dst| {
        for i0 in (0..m).step_by(BLOCK) {
            for j0 in (0..n).step_by(BLOCK) {
                for j in j0..(j0 + BLOCK).min(n) {
                    let row = &input[src + j * s + i0..][..BLOCK.min(m - i0)];
                    for (i, &v) in row.iter().enumerate() {
                        out[dst + (i0 + i) * op + j] = v;
                    }
                }
            }
        }
    });
}

/// Calls `f(input offset, output offset)` for every index of the axes before `last`, the
/// offsets by the input and output strides `(st, out_st)`.
fn for_each_outer(
    dims: &[usize],
    (st, out_st): (&[usize], &[usize]),
    last: usize,
    mut f: impl FnMut(usize, usize),
) {
    let count: usize = dims[..last].iter().product();
    let mut idx = vec![0usize; last];
    let (mut src, mut dst) = (0, 0);
    for _ in 0..count {
        f(src, dst);
        // Next multi-index, innermost first, keeping both offsets in step.
        for k in (0..last).rev() {
            idx[k] += 1;
            src += st[k];
            dst += out_st[k];
            if idx[k] < dims[k] {
                break;
            }
            src -= st[k] * dims[k];
            dst -= out_st[k] * dims[k];
            idx[k] = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::random_input;
    use ndarray::{s, Axis};

    fn check(shape: &[usize], perm: &[usize]) {
        let a = random_input(shape, shape.iter().sum::<usize>() as u64);
        let want = a
            .view()
            .permuted_axes(perm.to_vec())
            .as_standard_layout()
            .into_owned();
        let got = permuted(a.view(), perm);
        assert!(got.is_standard_layout());
        assert_eq!(got, want, "shape {shape:?}, perm {perm:?}");
    }

    /// Every permutation kind the nets use, tile edges, size-1 axes, and large (parallel) copies.
    #[test]
    fn matches_ndarray_on_every_kind_of_permutation() {
        check(&[2, 3, 4], &[0, 2, 1]);
        check(&[2, 37, 19], &[0, 2, 1]);
        check(&[2, 5, 3, 7], &[0, 2, 1, 3]);
        check(&[2, 5, 3, 7], &[0, 2, 3, 1]);
        check(&[2, 5, 3, 7], &[0, 3, 1, 2]);
        check(&[1, 2, 3, 4, 5, 6], &[0, 1, 3, 2, 4, 5]);
        check(&[3, 1, 4, 1], &[3, 2, 1, 0]);
        check(&[4, 5], &[1, 0]);
        check(&[7], &[0]);
        check(&[2, 96, 12, 16], &[0, 2, 3, 1]);
        check(&[2, 192, 8, 33], &[0, 2, 1, 3]);
        check(&[3, 40, 50, 9], &[2, 0, 3, 1]);
    }

    /// Views that are not standard layout themselves (a transposed or sliced input).
    #[test]
    fn strided_inputs() {
        let a = random_input(&[6, 8, 10], 3);
        let t = a.view().reversed_axes();
        let want = t
            .clone()
            .permuted_axes(vec![1, 0, 2])
            .as_standard_layout()
            .into_owned();
        assert_eq!(permuted(t, &[1, 0, 2]), want);
        let sl = a.slice(s![.., 1..7;2, ..]).into_dyn();
        let want = sl
            .clone()
            .permuted_axes(vec![2, 0, 1])
            .as_standard_layout()
            .into_owned();
        assert_eq!(permuted(sl, &[2, 0, 1]), want);
        let col = a.index_axis(Axis(2), 3);
        let want = col.t().as_standard_layout().into_owned();
        assert_eq!(permuted(col, &[1, 0]), want);
    }
}
