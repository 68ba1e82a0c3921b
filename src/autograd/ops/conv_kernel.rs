//! The stride-1 convs' f32 products on an AVX-512 micro-kernel of our own, summing all of a
//! conv's kernel taps in registers (the `gemm` crate's path stays for f64, other CPUs and
//! `FOCUSFLOW_CONV_KERNEL=gemm-crate`, and is what the tests compare with besides the
//! reference conv).
//!
//! A [`Product`] is `C = sum_t A_t B_t`: for tap `t`, `A_t` (`m x k`) has its rows contiguous
//! (element `(i, l)` at `a + a_off_t + l a_ks + i`) and `B_t` (`k x n`) its columns
//! (`(l, j)` at `b + b_off_t + j b_ns + l`). That is the shape of all three implicit GEMMs:
//!
//! - forward (and the input gradient, the adjoint conv's forward): `A_t` the padded input rows
//!   from the tap's offset (pixels contiguous, `a_ks` one padded channel), `B_t` the tap's
//!   tap-major weights `[co][ci]`: the `kh kw` GEMMs of a block become one pass, with no
//!   packing of either operand and the accumulators never leaving the registers between taps;
//! - weight gradient: `A` the pixel-major input `[p][ci]` (channels contiguous), `B` the output
//!   gradient `[co][p]`, one tap per product.
//!
//! The micro-tile is up to 64 rows (four 16-lane registers, fewer for the last rows, masked
//! past `m`) by 6 columns: per step of `l`, four loads of `A`, six broadcasts of `B` and 24
//! FMAs. The `gemm` crate packs `B` for every tap of every block and ran its 16-row edge
//! kernel (`x1x6`) on the last 16 of the 208 rows a 12x16 block has (`docs/performance.md`).
//!
//! Each element of `C` is one running sum, taps in order, `l` ascending within a tap: the same
//! bits for any thread count.

use std::any::TypeId;
use std::sync::OnceLock;

/// Rows per micro-tile (four 16-lane registers) and columns.
const ROWS: usize = 64;
const COLS: usize = 6;

/// `C = sum_t A_t B_t`, see the module doc. Offsets and strides are in elements.
#[derive(Clone, Copy, Debug)]
pub(super) struct Product<'a, F> {
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub a: *const F,
    pub a_ks: usize,
    pub b: *const F,
    pub b_ns: usize,
    /// `(a_off, b_off)` of each tap, summed in this order.
    pub taps: &'a [(usize, usize)],
}

/// Where a product's result goes: element `(i, j)` at `ptr + i rs + j cs`, added to what is
/// there if `accumulate`, else written over it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Dst<F> {
    pub ptr: *mut F,
    pub rs: usize,
    pub cs: usize,
    pub accumulate: bool,
}

/// Whether [`run`] takes products of `F`: f32 on a CPU with AVX-512F, unless
/// `FOCUSFLOW_CONV_KERNEL=gemm-crate` asks for the `gemm` crate's kernels.
pub(super) fn available<F: 'static>() -> bool {
    TypeId::of::<F>() == TypeId::of::<f32>() && cpu_has_it()
}

fn cpu_has_it() -> bool {
    static ON: OnceLock<bool> = OnceLock::new();
    *ON.get_or_init(|| {
        let off = std::env::var("FOCUSFLOW_CONV_KERNEL").is_ok_and(|v| v == "gemm-crate");
        #[cfg(target_arch = "x86_64")]
        let cpu = std::arch::is_x86_feature_detected!("avx512f");
        #[cfg(not(target_arch = "x86_64"))]
        let cpu = false;
        cpu && !off
    })
}

/// Runs `p` into `dst` on the calling thread.
///
/// # Safety
/// [`available::<F>`] must hold; every element `p` addresses (`A_t`: `m x k`, `B_t`: `k x n`,
/// for every tap) must be readable, every element of `dst` (`m x n`) writable, not aliasing
/// the operands and touched by no other thread during the call.
pub(super) unsafe fn run<F: 'static>(p: &Product<F>, dst: Dst<F>) {
    assert!(
        available::<F>(),
        "conv kernel: not available for this type or CPU"
    );
    if p.m == 0 || p.n == 0 {
        return;
    }
    // F is f32 (checked above), so these are the same pointers with their own type.
    let p32 = Product {
        m: p.m,
        n: p.n,
        k: p.k,
        a: p.a.cast::<f32>(),
        a_ks: p.a_ks,
        b: p.b.cast::<f32>(),
        b_ns: p.b_ns,
        taps: p.taps,
    };
    let dst32 = Dst {
        ptr: dst.ptr.cast::<f32>(),
        rs: dst.rs,
        cs: dst.cs,
        accumulate: dst.accumulate,
    };
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX-512F is present (`available`); the caller's contract is this function's.
    unsafe {
        avx512::run(&p32, dst32)
    };
    #[cfg(not(target_arch = "x86_64"))]
    unreachable!("{p32:?} {dst32:?}: `available` is false off x86-64");
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{Dst, Product, COLS, ROWS};

    /// The micro-tiles of `p`: rows in tiles of [`ROWS`] (outer), columns of [`COLS`] (inner),
    /// so that a tile's rows of `A` stay in cache while every column tile reads them. (Passes
    /// over 64 steps of the depth at a time, adding onto the previous pass's result, were
    /// slower: raft-small train 2x96x128 0.43 s against 0.37 s in turns on a loaded machine;
    /// likely the weight gradient's strided read-modify-writes, then made once per pass.)
    ///
    /// # Safety
    /// As [`super::run`], and the CPU has AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn run(p: &Product<f32>, dst: Dst<f32>) {
        for i0 in (0..p.m).step_by(ROWS) {
            let rows = (p.m - i0).min(ROWS);
            // Lane masks of the tile's four registers: full, then the rows left, then none.
            let masks: [u16; 4] = std::array::from_fn(|v| {
                let lanes = rows.saturating_sub(16 * v).min(16);
                ((1u32 << lanes) - 1) as u16
            });
            for j0 in (0..p.n).step_by(COLS) {
                let cols = (p.n - j0).min(COLS);
                let t = (i0, j0, rows, cols);
                // SAFETY: the tile's rows i0..i0 + rows < m and columns j0..j0 + cols < n lie
                // inside the product; AVX-512F is present.
                unsafe {
                    match rows.div_ceil(16) {
                        4 => tile::<4>(p, dst, t, &masks),
                        3 => tile::<3>(p, dst, t, &masks),
                        2 => tile::<2>(p, dst, t, &masks),
                        _ => tile::<1>(p, dst, t, &masks),
                    }
                }
            }
        }
    }

    /// One micro-tile of `V` registers (`rows` of them valid) by `cols <= COLS` columns at
    /// `(i0, j0)`. Columns past `cols` read column `cols - 1` again and are not stored.
    ///
    /// # Safety
    /// As [`run`], with `16 (V - 1) < rows <= 16 V`, `i0 + rows <= m`, `j0 + cols <= n`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn tile<const V: usize>(
        p: &Product<f32>,
        dst: Dst<f32>,
        (i0, j0, rows, cols): (usize, usize, usize, usize),
        masks: &[u16; 4],
    ) {
        let mut acc = [[_mm512_setzero_ps(); V]; COLS];
        let col = |j: usize| (j0 + j.min(cols - 1)) * p.b_ns;
        let cols_b = [col(0), col(1), col(2), col(3), col(4), col(5)];
        for &(a_off, b_off) in p.taps {
            // SAFETY: this and the pointer arithmetic and loads below address element
            // (i0 + i, l) of A_t for the valid rows i < rows (the masks load no other lane;
            // each register's first lane is a valid row, so its address is in bounds) and
            // l < k, and element (l, j0 + j) of B_t for j < cols (columns past `cols` read
            // column cols - 1): inside the operands by the caller's contract.
            let (mut al, b) = unsafe { (p.a.add(a_off + i0), p.b.add(b_off)) };
            for l in 0..p.k {
                let mut av = [_mm512_setzero_ps(); V];
                for (v, r) in av.iter_mut().enumerate() {
                    // SAFETY: rows i0 + 16 v.. of step l, the valid ones only (see above).
                    *r = unsafe { _mm512_maskz_loadu_ps(masks[v], al.add(16 * v)) };
                }
                // One column at a time, written out: with the six broadcasts in a loop over
                // an array of column pointers LLVM kept them all live and spilled 12 of the
                // 24 accumulators to the stack in every step.
                macro_rules! column {
                    ($j:literal) => {
                        // SAFETY: element (l, column) of B_t, a valid column (see above).
                        let bv = _mm512_set1_ps(unsafe { *b.add(cols_b[$j] + l) });
                        for v in 0..V {
                            acc[$j][v] = _mm512_fmadd_ps(av[v], bv, acc[$j][v]);
                        }
                    };
                }
                column!(0);
                column!(1);
                column!(2);
                column!(3);
                column!(4);
                column!(5);
                // Wrapping: after the last step this points past A_t (never read), maybe past
                // its allocation, where `add` would be undefined.
                al = al.wrapping_add(p.a_ks);
            }
        }
        if dst.rs == 1 {
            for (j, acc) in acc.iter().enumerate().take(cols) {
                for (v, &r) in acc.iter().enumerate() {
                    // SAFETY: rows i0 + 16 v .. of column j0 + j, contiguous (`rs` 1), the
                    // masked lanes exactly the valid rows: inside `dst`, which only this call
                    // touches.
                    unsafe {
                        let at = dst.ptr.add(i0 + 16 * v + (j0 + j) * dst.cs);
                        let r = match dst.accumulate {
                            true => _mm512_add_ps(_mm512_maskz_loadu_ps(masks[v], at), r),
                            false => r,
                        };
                        _mm512_mask_storeu_ps(at, masks[v], r);
                    }
                }
            }
            return;
        }
        // Strided rows (the weight gradient into PyTorch's layout): through a scratch tile.
        let mut out = [[0f32; 64]; COLS];
        for (o, acc) in out.iter_mut().zip(&acc) {
            for (v, &r) in acc.iter().enumerate() {
                // SAFETY: 16 floats at 16 v < 64 of a 64-float row.
                unsafe { _mm512_storeu_ps(o.as_mut_ptr().add(16 * v), r) };
            }
        }
        for (j, o) in out.iter().enumerate().take(cols) {
            for (i, &v) in o.iter().enumerate().take(rows) {
                // SAFETY: element (i0 + i, j0 + j) of `dst`, i < rows, j < cols.
                unsafe {
                    let at = dst.ptr.add((i0 + i) * dst.rs + (j0 + j) * dst.cs);
                    *at = if dst.accumulate { *at + v } else { v };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::random_input;

    fn rand(len: usize, seed: u64) -> Vec<f32> {
        let v = random_input(&[len], seed).into_raw_vec_and_offset().0;
        v.into_iter().map(|x: f64| x as f32).collect()
    }

    /// The product against plain loops in f64, on every tile shape: rows that fill 1-4
    /// registers and end mid-register, 1-6 columns in the last column tile, several taps,
    /// contiguous and strided destinations, overwritten and accumulated.
    #[test]
    fn matches_plain_loops() {
        if !available::<f32>() {
            eprintln!("conv kernel: no AVX-512F here, nothing to compare");
            return;
        }
        assert!(!available::<f64>());
        for (case, (m, n, k)) in [
            (64, 6, 9),
            (208, 96, 17),
            (50, 11, 3),
            (1, 1, 1),
            (130, 13, 40),
        ]
        .into_iter()
        .enumerate()
        {
            let (a_ks, b_ns) = (m + 3, k + 2);
            let taps = [(0, 0), (5, 7 * b_ns), (a_ks + 1, 1)];
            let a = rand(taps[2].0 + k * a_ks + m, 3 * case as u64);
            let b = rand(taps[1].1 + n * b_ns + k, 3 * case as u64 + 1);
            let start = rand(m * n * 3, 3 * case as u64 + 2);
            let p = Product {
                m,
                n,
                k,
                a: a.as_ptr(),
                a_ks,
                b: b.as_ptr(),
                b_ns,
                taps: &taps,
            };
            for (rs, cs) in [(1, m + 1), (n * 3, 2)] {
                for accumulate in [false, true] {
                    let mut c = start.clone();
                    let dst = Dst {
                        ptr: c.as_mut_ptr(),
                        rs,
                        cs,
                        accumulate,
                    };
                    // SAFETY: the operands hold every tap's elements (sized above), `c` holds
                    // (m - 1) rs + (n - 1) cs + 1 <= 3 m n elements and nothing else uses it.
                    unsafe { run(&p, dst) };
                    for i in 0..m {
                        for j in 0..n {
                            let mut want = if accumulate {
                                start[i * rs + j * cs] as f64
                            } else {
                                0.0
                            };
                            let mut mag = want.abs();
                            for &(ao, bo) in &taps {
                                for l in 0..k {
                                    let t =
                                        a[ao + l * a_ks + i] as f64 * b[bo + j * b_ns + l] as f64;
                                    want += t;
                                    mag += t.abs();
                                }
                            }
                            let got = c[i * rs + j * cs] as f64;
                            assert!(
                                (got - want).abs() <= 1e-6 * mag.max(1e-30),
                                "case {case} ({i}, {j}): {got} vs {want}"
                            );
                        }
                    }
                    // Nothing outside the m x n elements was written.
                    let mut inside = vec![false; c.len()];
                    (0..m).for_each(|i| (0..n).for_each(|j| inside[i * rs + j * cs] = true));
                    for (e, (&got, &was)) in c.iter().zip(&start).enumerate() {
                        assert!(inside[e] || got == was, "case {case}: element {e} written");
                    }
                }
            }
        }
    }
}
