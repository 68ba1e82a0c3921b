//! Array helpers shared by the ops: construction, broadcasting, parallel element maps.

use std::mem::MaybeUninit;

use ndarray::{ArrayD, Axis, IxDyn, Zip};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use super::Float;

/// Arrays with at least this many elements are mapped in parallel.
const PAR_THRESHOLD: usize = 1 << 15;

/// `f(x)` for every element, in parallel for large arrays. The result is standard layout.
pub fn map<F: Float>(a: &ArrayD<F>, f: impl Fn(F) -> F + Sync + Send) -> ArrayD<F> {
    match a.as_slice() {
        Some(x) => {
            // SAFETY: `x` has the `len` elements of the output, so the zip writes every element
            // of each chunk.
            let out = unsafe {
                collect_chunks(x.len(), |start, out| {
                    let x = &x[start..][..out.len()];
                    out.iter_mut().zip(x).for_each(|(o, &v)| {
                        o.write(f(v));
                    });
                })
            };
            ArrayD::from_shape_vec(a.raw_dim(), out).expect("one output per element")
        }
        None if a.len() >= PAR_THRESHOLD => Zip::from(a).par_map_collect(|&x| f(x)),
        None => Zip::from(a).map_collect(|&x| f(x)),
    }
}

/// `a` reshaped (row-major order) into a new array of `shape` (same element count, checked by
/// the caller). A standard-layout `a` is copied in parallel chunks (single-threaded, the
/// copies of RAFT's 32 MB all-pairs volume were 1.5% of its inference at 368x496).
pub fn reshaped<F: Float>(a: &ArrayD<F>, shape: &[usize]) -> ArrayD<F> {
    match a.as_slice() {
        Some(x) => {
            // SAFETY: `src` is as long as the chunk, so every element of it is written.
            let out = unsafe {
                collect_chunks(x.len(), |start, out| {
                    let src = &x[start..][..out.len()];
                    for (o, &v) in out.iter_mut().zip(src) {
                        o.write(v);
                    }
                })
            };
            ArrayD::from_shape_vec(IxDyn(shape), out).expect("element counts match")
        }
        None => a
            .to_shape(IxDyn(shape))
            .expect("element counts match")
            .into_owned(),
    }
}

/// A vector of `len` elements, every one written by `fill(start, chunk)` for the chunk of
/// the output that begins at `start`: chunks in parallel for large lengths, with no zeroing
/// pass before, and plain slice loops inside (which the compiler vectorizes).
///
/// # Safety
/// `fill(start, chunk)` must initialize every element of `chunk` (as [`collect_runs`]).
unsafe fn collect_chunks<F: Float>(
    len: usize,
    fill: impl Fn(usize, &mut [MaybeUninit<F>]) + Sync + Send,
) -> Vec<F> {
    if len >= PAR_THRESHOLD {
        // SAFETY: run `k` begins at `k * PAR_THRESHOLD`, and `fill` writes all of it (this
        // function's contract).
        unsafe {
            collect_runs(len, PAR_THRESHOLD, |k, chunk| {
                fill(k * PAR_THRESHOLD, chunk)
            })
        }
    } else {
        let mut out = Vec::with_capacity(len);
        fill(0, &mut out.spare_capacity_mut()[..len]);
        // SAFETY: the capacity is at least `len`, and `fill` initialized its whole chunk, here
        // all `len` elements (this function's contract).
        unsafe { out.set_len(len) };
        out
    }
}

/// A vector of `len` elements written in parallel runs of `run` (the last may be shorter):
/// `fill(k, chunk)` writes run `k`, elements `k * run ..` of the result. No zeroing pass comes
/// first: with large blocks reused from the heap (see `src/bin/focusflow.rs`), a zeroed `vec!`
/// is a single-threaded memset of the whole output.
///
/// # Safety
/// `fill(k, chunk)` must initialize every element of `chunk` (with [`MaybeUninit::write`])
/// before it returns: the result is read as `len` initialized values. A panic in `fill` is
/// safe (the vector is dropped with length 0).
pub unsafe fn collect_runs<F: Float>(
    len: usize,
    run: usize,
    fill: impl Fn(usize, &mut [MaybeUninit<F>]) + Sync + Send,
) -> Vec<F> {
    let mut out = Vec::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(run.max(1))
        .enumerate()
        .for_each(|(k, chunk)| fill(k, chunk));
    // SAFETY: the capacity is at least `len`; the chunks partition `0..len`, each is handed to
    // `fill` once, and `fill` initializes all of it (this function's contract).
    unsafe { out.set_len(len) };
    out
}

/// `kernel(x, out)` over the elements of `a` (a slice kernel such as [`Float::tanh_into`]),
/// on chunks in parallel for large arrays. The result is standard layout.
pub fn map_slices<F: Float>(a: &ArrayD<F>, kernel: fn(&[F], &mut [F])) -> ArrayD<F> {
    let x = a.as_standard_layout();
    let x = x.as_slice().expect("standard layout is contiguous");
    let mut out = vec![F::zero(); x.len()];
    if x.len() >= PAR_THRESHOLD {
        out.par_chunks_mut(PAR_THRESHOLD)
            .zip(x.par_chunks(PAR_THRESHOLD))
            .for_each(|(o, x)| kernel(x, o));
    } else {
        kernel(x, &mut out);
    }
    ArrayD::from_shape_vec(a.raw_dim(), out).expect("one output per element")
}

/// `kernel(a, b, out)` over the elements of two arrays of the same shape (a slice kernel such
/// as [`Float::gelu_grad_into`]), on chunks in parallel for large arrays; standard layout.
pub fn map_slices2<F: Float>(
    a: &ArrayD<F>,
    b: &ArrayD<F>,
    kernel: fn(&[F], &[F], &mut [F]),
) -> ArrayD<F> {
    assert_eq!(a.shape(), b.shape(), "map_slices2: shapes differ");
    let (a_std, b_std) = (a.as_standard_layout(), b.as_standard_layout());
    let x = a_std.as_slice().expect("standard layout is contiguous");
    let y = b_std.as_slice().expect("standard layout is contiguous");
    let mut out = vec![F::zero(); x.len()];
    if x.len() >= PAR_THRESHOLD {
        out.par_chunks_mut(PAR_THRESHOLD)
            .zip(x.par_chunks(PAR_THRESHOLD).zip(y.par_chunks(PAR_THRESHOLD)))
            .for_each(|(o, (x, y))| kernel(x, y, o));
    } else {
        kernel(x, y, &mut out);
    }
    ArrayD::from_shape_vec(a.raw_dim(), out).expect("one output per element")
}

/// `acc += g` for two arrays of the same shape (the caller checks it), in parallel for large
/// arrays (the tape sums the gradients of a value used several times this way: RAFT's hidden
/// state feeds four convs per iteration).
pub fn add_assign<F: Float>(acc: &mut ArrayD<F>, g: &ArrayD<F>) {
    if acc.len() >= PAR_THRESHOLD {
        Zip::from(acc).and(g).par_for_each(|a, &b| *a += b);
    } else {
        *acc += g;
    }
}

/// `f(x, y)` for two arrays of the same shape, in parallel for large arrays.
pub fn zip_map<F: Float>(
    a: &ArrayD<F>,
    b: &ArrayD<F>,
    f: impl Fn(F, F) -> F + Sync + Send,
) -> ArrayD<F> {
    assert_eq!(a.shape(), b.shape(), "zip_map: shapes differ");
    match (a.as_slice(), b.as_slice()) {
        (Some(x), Some(y)) => {
            // SAFETY: `x` and `y` have the output's `len` elements (same shape, asserted above),
            // so both slices are as long as the chunk and the zip writes all of it.
            let out = unsafe {
                collect_chunks(x.len(), |start, out| {
                    let (x, y) = (&x[start..][..out.len()], &y[start..][..out.len()]);
                    out.iter_mut()
                        .zip(x.iter().zip(y))
                        .for_each(|(o, (&u, &v))| {
                            o.write(f(u, v));
                        });
                })
            };
            ArrayD::from_shape_vec(a.raw_dim(), out).expect("one output per element")
        }
        _ if a.len() >= PAR_THRESHOLD => Zip::from(a).and(b).par_map_collect(|&x, &y| f(x, y)),
        _ => Zip::from(a).and(b).map_collect(|&x, &y| f(x, y)),
    }
}

/// The shape two arrays broadcast to (NumPy rules), or `None` if they do not.
pub fn broadcast_shape(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let n = a.len().max(b.len());
    let dim = |s: &[usize], i: usize| {
        if i < n - s.len() {
            1
        } else {
            s[i - (n - s.len())]
        }
    };
    (0..n)
        .map(|i| match (dim(a, i), dim(b, i)) {
            (x, y) if x == y => Some(x),
            (1, y) => Some(y),
            (x, 1) => Some(x),
            _ => None,
        })
        .collect()
}

/// Sums `g` down to `shape`: the adjoint of broadcasting `shape` to `g.shape()`.
pub fn sum_to_shape<F: Float>(g: &ArrayD<F>, shape: &[usize]) -> ArrayD<F> {
    if g.shape() == shape {
        return g.clone();
    }
    let lead = g.ndim() - shape.len();
    let mut out = g.clone();
    for _ in 0..lead {
        out = out.sum_axis(Axis(0));
    }
    for (i, &s) in shape.iter().enumerate() {
        if s == 1 && out.shape()[i] != 1 {
            out = out.sum_axis(Axis(i)).insert_axis(Axis(i));
        }
    }
    out
}

/// An array of the given shape with elements drawn uniformly from `[lo, hi)`.
pub fn uniform<F: Float>(shape: &[usize], lo: f64, hi: f64, rng: &mut impl Rng) -> ArrayD<F> {
    ArrayD::from_shape_simple_fn(IxDyn(shape), || F::cast(rng.gen_range(lo..hi)))
}

/// An array of the given shape with standard-normal elements times `std`.
pub fn normal<F: Float>(shape: &[usize], std: f64, rng: &mut impl Rng) -> ArrayD<F> {
    ArrayD::from_shape_simple_fn(IxDyn(shape), || {
        let z: f64 = StandardNormal.sample(rng);
        F::cast(z * std)
    })
}

/// Converts an array between element types.
pub fn convert<A: Float, B: Float>(a: &ArrayD<A>) -> ArrayD<B> {
    a.mapv(|x| B::cast(x.as_f64()))
}
