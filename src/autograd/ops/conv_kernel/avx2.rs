//! The AVX2 + FMA micro-kernel (see the module doc of `conv_kernel`): tiles of 16 rows (two
//! 8-lane registers, the last one masked past the last row) by 6 columns, so 12 accumulators,
//! which with the two loads of `A` and a broadcast of `B` take 15 of the 16 ymm registers.
//! Every element of `C` gets the AVX-512 kernel's fused multiply-adds in its order (taps in
//! order, `l` ascending, from zero, then one add onto an accumulated destination), so the two
//! give the same bits; only the tile, and so which elements share a register, differs.

use std::arch::x86_64::*;

use super::{Dst, Product, COLS};

/// Rows per micro-tile: two 8-lane registers.
const ROWS: usize = 16;

/// The micro-tiles of `p`: rows in tiles of [`ROWS`] (outer), columns of [`COLS`] (inner), as
/// in the AVX-512 kernel.
///
/// # Safety
/// As [`super::run`], and the CPU has AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn run(p: &Product<f32>, dst: Dst<f32>) {
    let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    for i0 in (0..p.m).step_by(ROWS) {
        let rows = (p.m - i0).min(ROWS);
        let regs = rows.div_ceil(8);
        // The last register's valid rows (1..=8) and its lane mask: all ones (the sign bit
        // `maskload` / `maskstore` read) for those rows, zero past them.
        let last = rows - 8 * (regs - 1);
        let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(last as i32), lane);
        for j0 in (0..p.n).step_by(COLS) {
            let cols = (p.n - j0).min(COLS);
            let t = (i0, j0, rows, cols);
            // SAFETY: the tile's rows i0..i0 + rows <= m and columns j0..j0 + cols <= n lie
            // inside the product, `regs` registers hold exactly `rows` rows (the last one
            // `last` of them, masked unless it is full); AVX2 and FMA are present.
            unsafe {
                match (regs, last == 8) {
                    (2, true) => tile::<2, false>(p, dst, t, mask),
                    (2, false) => tile::<2, true>(p, dst, t, mask),
                    (_, true) => tile::<1, false>(p, dst, t, mask),
                    (_, false) => tile::<1, true>(p, dst, t, mask),
                }
            }
        }
    }
}

/// One micro-tile of `V` registers (`rows` of their lanes valid; if `MASKED`, the last
/// register only where `mask` is set) by `cols <= COLS` columns at `(i0, j0)`. Columns past
/// `cols` read column `cols - 1` again and are not stored.
///
/// # Safety
/// As [`run`], with `8 (V - 1) < rows <= 8 V`, `rows == 8 V` unless `MASKED`, `mask` set on
/// the last register's lanes below `rows - 8 (V - 1)` only, `i0 + rows <= m`, `j0 + cols <= n`.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn tile<const V: usize, const MASKED: bool>(
    p: &Product<f32>,
    dst: Dst<f32>,
    (i0, j0, rows, cols): (usize, usize, usize, usize),
    mask: __m256i,
) {
    let mut acc = [[_mm256_setzero_ps(); V]; COLS];
    let col = |j: usize| (j0 + j.min(cols - 1)) * p.b_ns;
    let cols_b = [col(0), col(1), col(2), col(3), col(4), col(5)];
    for &(a_off, b_off) in p.taps {
        // SAFETY: these offsets and the loads below address (i0 + i, l) of A_t for valid rows
        // i < rows (masked lanes are not read; each register's first lane is a valid row) and
        // l < k, and (l, j0 + j) of B_t for j < cols (later columns reread column cols - 1):
        // inside the operands by the caller's contract.
        let (mut al, b) = unsafe { (p.a.add(a_off + i0), p.b.add(b_off)) };
        for l in 0..p.k {
            let mut av = [_mm256_setzero_ps(); V];
            for (v, r) in av.iter_mut().enumerate() {
                // SAFETY: rows i0 + 8 v.. of step l, the valid ones only (see above).
                *r = unsafe {
                    match MASKED && v == V - 1 {
                        true => _mm256_maskload_ps(al.add(8 * v), mask),
                        false => _mm256_loadu_ps(al.add(8 * v)),
                    }
                };
            }
            // One column at a time, written out, as in the AVX-512 kernel (which spilled
            // accumulators with the broadcasts in a loop).
            macro_rules! column {
                ($j:literal) => {
                    // SAFETY: element (l, column) of B_t, a valid column (see above).
                    let bv = _mm256_set1_ps(unsafe { *b.add(cols_b[$j] + l) });
                    for v in 0..V {
                        acc[$j][v] = _mm256_fmadd_ps(av[v], bv, acc[$j][v]);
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
                // SAFETY: rows i0 + 8 v .. of column j0 + j, contiguous (`rs` 1): the whole
                // register's rows are valid, or the last one's masked lanes exactly the valid
                // rows; inside `dst`, which only this call touches.
                unsafe {
                    let at = dst.ptr.add(i0 + 8 * v + (j0 + j) * dst.cs);
                    if MASKED && v == V - 1 {
                        let r = match dst.accumulate {
                            true => _mm256_add_ps(_mm256_maskload_ps(at, mask), r),
                            false => r,
                        };
                        _mm256_maskstore_ps(at, mask, r);
                    } else {
                        let r = match dst.accumulate {
                            true => _mm256_add_ps(_mm256_loadu_ps(at), r),
                            false => r,
                        };
                        _mm256_storeu_ps(at, r);
                    }
                }
            }
        }
        return;
    }
    // Strided rows (the weight gradient into PyTorch's layout): through a scratch tile.
    let mut out = [[0f32; ROWS]; COLS];
    for (o, acc) in out.iter_mut().zip(&acc) {
        for (v, &r) in acc.iter().enumerate() {
            // SAFETY: 8 floats at 8 v < 16 of a 16-float row.
            unsafe { _mm256_storeu_ps(o.as_mut_ptr().add(8 * v), r) };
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
