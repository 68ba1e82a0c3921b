//! The one matrix-product kernel every op calls: `C = beta * C + A B`.
//!
//! Every product here runs the [`gemm`](https://docs.rs/gemm) crate (0.19, with its AVX2 and
//! AVX-512 micro-kernels chosen at run time). The stride-1 convs' f32 products on AVX-512 and
//! AVX2 + FMA CPUs run a kernel of our own instead (`ops/conv_kernel/`); `docs/performance.md`
//! has the history of both.
//! Operands are strided views, so a transposed operand (`a.t()`) or a channel-major image
//! (im2col's `[K, pixels]` layout read as `[pixels, K]`) costs no copy.
//!
//! Products above [`PARALLEL_FLOPS`] spread over the rayon pool unless the caller already runs
//! in parallel (the conv kernels call [`Par::Seq`] from inside their own parallel loop over tiles).

use ndarray::{Array2, ArrayView2, ArrayViewMut2};

use super::Float;

/// Products with fewer multiply-adds than this run on one thread even with [`Par::Auto`].
pub const PARALLEL_FLOPS: usize = 1 << 21;

/// Whether a product may use more than one thread.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Par {
    /// One thread: the caller parallelizes over independent products.
    Seq,
    /// The whole rayon pool, for products larger than [`PARALLEL_FLOPS`].
    Auto,
}

/// A strided read-only operand: element `(i, j)` is at `ptr + i * rs + j * cs`.
#[derive(Clone, Copy, Debug)]
pub struct Strided<F> {
    pub ptr: *const F,
    pub rs: isize,
    pub cs: isize,
}

/// `dst = beta * dst + lhs * rhs` for an `m x k` `lhs` and a `k x n` `rhs` given by pointers and
/// strides (in elements). `beta` is 0 (overwrite, `dst` may hold garbage) or 1 (accumulate).
///
/// # Safety
/// Every element addressed by `dst` (`m x n`), `lhs` (`m x k`) and `rhs` (`k x n`) through its
/// strides must be valid, `dst` writable and not aliasing `lhs` or `rhs`, and no other thread
/// may touch the `dst` elements during the call.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_strided<F: Float>(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut F,
    dst_rs: isize,
    dst_cs: isize,
    beta: F,
    lhs: Strided<F>,
    rhs: Strided<F>,
    par: Par,
) {
    if m == 0 || n == 0 {
        return;
    }
    let accumulate = beta != F::zero();
    assert!(
        !accumulate || beta == F::one(),
        "gemm: beta must be 0 or 1, got {beta}"
    );
    if k == 0 {
        if !accumulate {
            for i in 0..m as isize {
                for j in 0..n as isize {
                    // SAFETY: element (i, j) of the `m x n` `dst`, valid and writable by the
                    // caller's contract.
                    unsafe { *dst.offset(i * dst_rs + j * dst_cs) = F::zero() };
                }
            }
        }
        return;
    }
    let parallelism = match par {
        Par::Auto if m * n * k >= PARALLEL_FLOPS => gemm::Parallelism::Rayon(0),
        _ => gemm::Parallelism::None,
    };
    // The crate computes dst = alpha * dst + beta * lhs * rhs (its names; ours are BLAS's).
    // SAFETY: the crate's contract is ours (every strided element valid, `dst` writable and
    // unaliased, untouched by other threads), which the caller guarantees; its `read_dst`
    // (`accumulate`) is false when `dst` may hold garbage.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            dst_cs,
            dst_rs,
            accumulate,
            lhs.ptr,
            lhs.cs,
            lhs.rs,
            rhs.ptr,
            rhs.cs,
            rhs.rs,
            F::one(),
            F::one(),
            false,
            false,
            false,
            parallelism,
        );
    }
}

fn strided<F>(a: &ArrayView2<F>) -> Strided<F> {
    let s = a.strides();
    Strided {
        ptr: a.as_ptr(),
        rs: s[0],
        cs: s[1],
    }
}

/// `c = beta * c + a b` on ndarray views of any strides (`beta` 0 or 1).
///
/// Panics if the shapes do not chain (`a`: m x k, `b`: k x n, `c`: m x n).
pub fn matmul_into<F: Float>(
    mut c: ArrayViewMut2<F>,
    a: ArrayView2<F>,
    b: ArrayView2<F>,
    beta: F,
    par: Par,
) {
    let (m, k) = a.dim();
    let (k2, n) = b.dim();
    assert!(
        k == k2 && c.dim() == (m, n),
        "matmul: shapes {:?} x {:?} -> {:?} do not chain",
        a.shape(),
        b.shape(),
        c.shape()
    );
    let cs = c.strides().to_vec();
    // SAFETY: the three views address exactly their m x n, m x k and k x n elements, `c` is a
    // unique mutable borrow (so it aliases neither input), and the call is synchronous.
    unsafe {
        gemm_strided(
            m,
            n,
            k,
            c.as_mut_ptr(),
            cs[0],
            cs[1],
            beta,
            strided(&a),
            strided(&b),
            par,
        )
    }
}

/// `a b` as a new standard-layout array, using the whole pool for large products.
pub fn matmul<F: Float>(a: ArrayView2<F>, b: ArrayView2<F>) -> Array2<F> {
    let mut c = Array2::zeros((a.nrows(), b.ncols()));
    matmul_into(c.view_mut(), a, b, F::zero(), Par::Auto);
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::random_input;
    use ndarray::{s, Ix2};

    fn naive(a: ArrayView2<f64>, b: ArrayView2<f64>) -> Array2<f64> {
        Array2::from_shape_fn((a.nrows(), b.ncols()), |(i, j)| {
            (0..a.ncols()).map(|l| a[(i, l)] * b[(l, j)]).sum()
        })
    }

    fn rand2(r: usize, c: usize, seed: u64) -> Array2<f64> {
        random_input(&[r, c], seed)
            .into_dimensionality::<Ix2>()
            .unwrap()
    }

    fn assert_close(x: &Array2<f64>, y: &Array2<f64>) {
        assert_eq!(x.shape(), y.shape());
        for (p, q) in x.iter().zip(y) {
            assert!((p - q).abs() <= 1e-12 * (1.0 + q.abs()), "{p} vs {q}");
        }
    }

    #[test]
    fn matches_naive_product_on_every_layout() {
        let a = rand2(37, 19, 1);
        let b = rand2(19, 23, 2);
        let want = naive(a.view(), b.view());
        assert_close(&matmul(a.view(), b.view()), &want);
        // Transposed operands are strided views, not copies.
        let at = a.t().to_owned();
        let bt = b.t().to_owned();
        assert_close(&matmul(at.t(), bt.t()), &want);
        // Column-major destination, and accumulation.
        let mut c = Array2::<f64>::ones((23, 37));
        matmul_into(
            c.view_mut().reversed_axes(),
            a.view(),
            b.view(),
            1.0,
            Par::Seq,
        );
        assert_close(&c.t().to_owned(), &want.mapv(|x| x + 1.0));
        // Non-unit strides on every operand.
        let big = rand2(74, 38, 3);
        let sub = big.slice(s![..;2, ..;2]);
        assert_close(&matmul(sub, b.view()), &naive(sub, b.view()));
    }

    #[test]
    fn large_parallel_product_is_exact_enough() {
        let a = rand2(160, 150, 4);
        let b = rand2(150, 140, 5);
        assert_close(&matmul(a.view(), b.view()), &naive(a.view(), b.view()));
    }

    #[test]
    fn empty_inner_dimension_gives_zeros() {
        let a = Array2::<f32>::zeros((3, 0));
        let b = Array2::<f32>::zeros((0, 4));
        let mut c = Array2::<f32>::from_elem((3, 4), 7.0);
        matmul_into(c.view_mut(), a.view(), b.view(), 0.0, Par::Seq);
        assert!(c.iter().all(|&x| x == 0.0));
    }

    #[test]
    #[should_panic(expected = "do not chain")]
    fn mismatched_shapes_panic_with_both_shapes() {
        let a = Array2::<f32>::zeros((3, 4));
        let b = Array2::<f32>::zeros((5, 2));
        matmul(a.view(), b.view());
    }
}
