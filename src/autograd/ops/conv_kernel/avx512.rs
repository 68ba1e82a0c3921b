//! The AVX-512F micro-kernel (see the module doc of `conv_kernel`): tiles of up to 64 rows
//! (four 16-lane registers, masked past the last row) by 6 columns.

use std::arch::x86_64::*;

use super::{Dst, Product, COLS, TILE_ROWS};

/// Rows per micro-tile: four 16-lane registers.
const ROWS: usize = TILE_ROWS;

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
            // SAFETY: the tile's rows i0..i0 + rows <= m and columns j0..j0 + cols <= n lie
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
        // SAFETY: these offsets and the loads below address (i0 + i, l) of A_t for valid rows
        // i < rows (masked lanes are not read; each register's first lane is a valid row) and
        // l < k, and (l, j0 + j) of B_t for j < cols (later columns reread column cols - 1):
        // inside the operands by the caller's contract.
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
