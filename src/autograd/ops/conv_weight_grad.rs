//! The weight gradient of a stride-1 conv as implicit GEMMs (see `conv_implicit`): per block
//! of output rows and kernel tap, `dW_tap += xp^T dY'`, where `xp` are the block's padded input
//! rows read from the tap's offset and `dY'` its output gradient on the padded width (zeros
//! where `ox >= wo`). The sum runs over blocks, so the two ways to split the work are:
//!
//! - by block ([`by_block`], many blocks): each worker sums its blocks into its own copy of the
//!   gradient, and the copies are added at the end; a block's rows stay in cache for all taps;
//! - by tap ([`by_tap`], few blocks, as on RAFT's 1/8-resolution maps): each worker owns some
//!   taps and output channels of the gradient and sums every block into them, with no copies to
//!   add. Measured on the SepConvGRU's 1x5 conv at 2x12x16 (`focusflow bench ops --only conv1x5`).

use rayon::prelude::*;

use super::conv_gemm::{block_par, tiles, Tile};
use super::conv_implicit::{block_in_rows, block_rows, fill_padded, padded_width, taps};
use super::conv_taps::TapMajor;
use super::im2col::ConvGeom;
use crate::autograd::gemm::{gemm_strided, Par, Strided};
use crate::autograd::Float;

/// `dL/dw` (PyTorch layout) of a stride-1 conv given its input `x` and output gradient `gy`.
pub(crate) fn grad_weight<F: Float>(geom: &ConvGeom, x: &[F], gy: &[F]) -> Vec<F> {
    let all = tiles(geom);
    let sum = if all.len() <= 2 * rayon::current_num_threads() {
        by_tap(geom, x, gy, &all)
    } else {
        by_block(geom, x, gy, &all)
    };
    sum.to_pytorch()
}

/// A block's output gradient `dY'` on the padded width, `[co][p']` with `block_rows` pixels.
fn padded_grad<F: Float>(geom: &ConvGeom, gy: &[F], t: &Tile, out: &mut Vec<F>) {
    let (co_n, wp, m) = (geom.cout_g(), padded_width(geom), block_rows(geom, t));
    out.clear();
    out.resize(co_n * m, F::zero());
    for co in 0..co_n {
        let base = ((t.n * geom.cout + t.g * co_n + co) * geom.ho + t.r0) * geom.wo;
        let src = &gy[base..][..(t.r1 - t.r0) * geom.wo];
        for (oy, s) in src.chunks_exact(geom.wo).enumerate() {
            out[co * m + oy * wp..][..geom.wo].copy_from_slice(s);
        }
    }
}

/// `dst (+)= xp_tap^T dY'[co0..co0 + cols]` for one block: `dst` is `[ci, co]` with column
/// stride `cin_g`, `accumulate` picks beta 1 (else 0).
#[allow(clippy::too_many_arguments)]
fn tap_product<F: Float>(
    geom: &ConvGeom,
    t: &Tile,
    (xp, grad): (&[F], &[F]),
    (offset, co0, cols): (usize, usize, usize),
    dst: *mut F,
    accumulate: bool,
    par: Par,
) {
    let (c, m) = (geom.cin_g(), block_rows(geom, t));
    let lhs = Strided {
        ptr: xp[offset..].as_ptr(),
        rs: (block_in_rows(geom, t) * padded_width(geom)) as isize,
        cs: 1,
    };
    let rhs = Strided {
        ptr: grad[co0 * m..].as_ptr(),
        rs: 1,
        cs: m as isize,
    };
    let beta = if accumulate { F::one() } else { F::zero() };
    // SAFETY: lhs reads c padded planes from the tap's offset up to the block's last pixel, rhs
    // `cols` channels of the block's `m`-pixel gradient; the caller owns `dst` (c x cols).
    unsafe { gemm_strided(c, cols, m, dst, 1, c as isize, beta, lhs, rhs, par) };
}

/// Split by block: a fold per worker, added at the end.
fn by_block<F: Float>(geom: &ConvGeom, x: &[F], gy: &[F], all: &[Tile]) -> TapMajor<F> {
    let (co_n, par) = (geom.cout_g(), block_par(all));
    all.par_iter()
        .fold(
            || (TapMajor::zeros(geom), Vec::new(), Vec::new()),
            |(mut acc, mut xp, mut grad): (TapMajor<F>, Vec<F>, Vec<F>), t| {
                fill_padded(geom, x, t, &mut xp);
                padded_grad(geom, gy, t, &mut grad);
                for (offset, tap) in taps(geom) {
                    let (dst, _) = acc.tap_mut(t.g, tap);
                    let operands = (xp.as_slice(), grad.as_slice());
                    tap_product(geom, t, operands, (offset, 0, co_n), dst, true, par);
                }
                (acc, xp, grad)
            },
        )
        .map(|(acc, _, _)| acc)
        .reduce(
            || TapMajor::zeros(geom),
            |mut a, b| {
                a.data.iter_mut().zip(&b.data).for_each(|(x, y)| *x += *y);
                a
            },
        )
}

/// Output channels per task of [`by_tap`] when that still leaves the GEMM 64 columns.
const MIN_TAP_COLUMNS: usize = 64;

/// Split by tap (and output channel range): each task sums every block of its group into its
/// own part of the gradient.
fn by_tap<F: Float>(geom: &ConvGeom, x: &[F], gy: &[F], all: &[Tile]) -> TapMajor<F> {
    let (co_n, c) = (geom.cout_g(), geom.cin_g());
    let blocks: Vec<(Vec<F>, Vec<F>)> = all
        .par_iter()
        .map(|t| {
            let (mut xp, mut grad) = (Vec::new(), Vec::new());
            fill_padded(geom, x, t, &mut xp);
            padded_grad(geom, gy, t, &mut grad);
            (xp, grad)
        })
        .collect();
    let offsets = taps(geom);
    // Enough tasks for every thread (2 per thread and tap count), each >= MIN_TAP_COLUMNS wide.
    let wanted = (2 * rayon::current_num_threads()).div_ceil(offsets.len());
    let chunks = wanted.min(co_n / MIN_TAP_COLUMNS).max(1);
    let rows = co_n.div_ceil(chunks);
    let mut out = TapMajor::zeros(geom);
    out.data
        .par_chunks_mut(co_n * c)
        .enumerate()
        .for_each(|(gt, slab)| {
            let (g, (offset, _)) = (gt / offsets.len(), offsets[gt % offsets.len()]);
            slab.par_chunks_mut(rows * c)
                .enumerate()
                .for_each(|(j, dst)| {
                    let mut first = true;
                    for (t, (xp, grad)) in all.iter().zip(&blocks).filter(|(t, _)| t.g == g) {
                        let part = (offset, j * rows, dst.len() / c);
                        let operands = (xp.as_slice(), grad.as_slice());
                        let dst = dst.as_mut_ptr();
                        tap_product(geom, t, operands, part, dst, !first, Par::Seq);
                        first = false;
                    }
                });
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::random_input;
    use crate::autograd::ops::conv_gemm::grad_weight_im2col;

    /// Both splits give the im2col weight gradient, with several blocks per image and groups.
    #[test]
    fn by_block_and_by_tap_match_im2col() {
        let (x, w) = ([2, 4, 80, 30], [6, 2, 3, 5]);
        let geom = ConvGeom {
            n: x[0],
            cin: x[1],
            h: x[2],
            w: x[3],
            cout: w[0],
            kh: w[2],
            kw: w[3],
            stride: (1, 1),
            padding: (1, 2),
            dilation: (1, 1),
            groups: 2,
            ho: 80,
            wo: 30,
        };
        let xv = random_input(&x, 1).into_raw_vec_and_offset().0;
        let gy = random_input(&[2, 6, 80, 30], 2).into_raw_vec_and_offset().0;
        let all = tiles(&geom);
        assert!(
            all.len() > 2 * geom.n * geom.groups,
            "want several blocks per image"
        );
        let want = grad_weight_im2col(&geom, &xv, &gy);
        for got in [
            by_block(&geom, &xv, &gy, &all),
            by_tap(&geom, &xv, &gy, &all),
        ] {
            let got = got.to_pytorch();
            for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                assert!((a - b).abs() < 1e-11, "element {i}: {a} vs {b}");
            }
        }
    }
}
