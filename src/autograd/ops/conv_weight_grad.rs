//! The weight gradient of a stride-1 conv as implicit GEMMs (see `conv_implicit`): per block
//! of output rows and kernel tap, `dW_tap += xp^T dY'`, where `xp` are the block's padded input
//! rows read from the tap's offset and `dY'` its output gradient on the padded width (zeros
//! where `ox >= wo`). The sum runs over blocks, so the two ways to split the work are:
//!
//! - by block ([`by_block`], many blocks): each run of blocks is summed into its own copy of
//!   the gradient, and the copies are added at the end; a block's rows stay in cache for all taps;
//! - by tap ([`by_tap`], few blocks, as on RAFT's 1/8-resolution maps): each worker owns some
//!   taps and output channels of the gradient and sums every block into them, with no copies to
//!   add (`focusflow bench ops --only conv1x5` runs the SepConvGRU's 1x5 conv at 2x12x16).
//!
//! The padded rows are transposed once per block to pixel-major `[p][ci]`, so every tap's left
//! operand is column-major; read channel-major it is row-major and the `gemm` crate transposes
//! it into its packing buffer once per tap.

use std::ops::Range;

use rayon::prelude::*;

use super::conv_implicit::{block_in_rows, block_rows, fill_padded, padded_width, taps};
use super::conv_input::Planes;
use super::conv_kernel::{self, Dst, Product, TILE_ROWS};
use super::conv_taps::TapMajor;
use super::conv_tile::{block_par, tiles, Tile};
use super::im2col::ConvGeom;
use super::send_ptr::SendPtr;
use crate::autograd::gemm::{gemm_strided, Par, Strided};
use crate::autograd::ordered::{runs_per_part, sum_parts};
use crate::autograd::Float;

/// `dL/dw` (PyTorch layout) of a stride-1 conv given its input `x` (read in place from the
/// parts of a concatenation, through a relu: [`Planes`]) and output gradient `gy`.
pub(crate) fn grad_weight<F: Float>(geom: &ConvGeom, x: &Planes<F>, gy: &[F]) -> Vec<F> {
    let all = tiles(geom);
    if splits_by_tap(geom, all.len()) {
        by_tap(geom, x, gy)
    } else {
        by_block(geom, x, gy, &all).to_pytorch()
    }
}

/// Whether [`grad_weight`] splits by tap ([`by_tap`]: few blocks on the current pool, at least
/// [`MIN_TAP_ROWS`] input channels per group) rather than by block.
pub(crate) fn splits_by_tap(geom: &ConvGeom, blocks: usize) -> bool {
    blocks <= 2 * rayon::current_num_threads() && geom.cin_g() >= MIN_TAP_ROWS
}

/// The first `keep` pixels of a block's padded input rows (see `fill_padded`, via the scratch
/// `xp`) pixel-major into `out`, `[p][ci]`.
fn padded_pixels<F: Float>(
    geom: &ConvGeom,
    x: &Planes<F>,
    t: &Tile,
    xp: &mut Vec<F>,
    (out, keep): (&mut [F], usize),
) {
    fill_padded(geom, x, t, xp);
    let (c, pixels) = (geom.cin_g(), block_in_rows(geom, t) * padded_width(geom));
    assert!(keep <= pixels && out.len() >= keep * c);
    for c0 in (0..c).step_by(BLOCK) {
        for p0 in (0..keep).step_by(BLOCK) {
            for ci in c0..(c0 + BLOCK).min(c) {
                let src = &xp[ci * pixels + p0..][..BLOCK.min(keep - p0)];
                for (j, &v) in src.iter().enumerate() {
                    out[(p0 + j) * c + ci] = v;
                }
            }
        }
    }
}

/// Side of the square blocks [`padded_pixels`] transposes (both sides then stay in L1).
const BLOCK: usize = 16;

/// A block's output gradient `dY'` on the padded width, `[co][p']` with `block_rows` pixels.
fn padded_grad<F: Float>(geom: &ConvGeom, gy: &[F], t: &Tile, out: &mut Vec<F>) {
    let m = block_rows(geom, t);
    out.clear();
    out.resize(geom.cout_g() * m, F::zero());
    for (co, dst) in out.chunks_exact_mut(m).enumerate() {
        grad_rows(geom, gy, t, co, dst);
    }
}

/// Output channel `co` of a block's output gradient into `dst`, row `oy` at `oy * wp`.
fn grad_rows<F: Float>(geom: &ConvGeom, gy: &[F], t: &Tile, co: usize, dst: &mut [F]) {
    let wp = padded_width(geom);
    let base = ((t.n * geom.cout + t.g * geom.cout_g() + co) * geom.ho + t.r0) * geom.wo;
    let src = &gy[base..][..(t.r1 - t.r0) * geom.wo];
    for (oy, s) in src.chunks_exact(geom.wo).enumerate() {
        dst[oy * wp..][..geom.wo].copy_from_slice(s);
    }
}

/// `dst (+)= xp_tap[ci range]^T dY'[co range]` over `k` pixels, `xp` pixel-major (`cin_g` per
/// pixel) from the tap's offset, `grad` `[co][k]` with column stride `grad_cs`: `dst` is
/// `[ci, co]` with row and column strides `dst_rs`, `dst_cs`; `accumulate` picks beta 1 (else 0).
#[allow(clippy::too_many_arguments)]
fn tap_product<F: Float>(
    geom: &ConvGeom,
    (xp, grad, grad_cs): (&[F], &[F], usize),
    (offset, k): (usize, usize),
    (ci, co): (Range<usize>, Range<usize>),
    (dst, dst_rs, dst_cs): (*mut F, usize, usize),
    accumulate: bool,
    par: Par,
) {
    let c = geom.cin_g();
    assert!(xp.len() >= (offset + k) * c && grad.len() >= (co.end - 1) * grad_cs + k);
    let lhs = Strided {
        ptr: xp[offset * c + ci.start..].as_ptr(),
        rs: 1,
        cs: c as isize,
    };
    let rhs = Strided {
        ptr: grad[co.start * grad_cs..].as_ptr(),
        rs: 1,
        cs: grad_cs as isize,
    };
    let (m, n) = (ci.len(), co.len());
    if par == Par::Seq && conv_kernel::available::<F>() {
        let p = Product {
            m,
            n,
            k,
            a: lhs.ptr,
            a_ks: c,
            b: rhs.ptr,
            b_ns: grad_cs,
            taps: &[(0, 0)],
        };
        let dst = Dst {
            ptr: dst,
            rs: dst_rs,
            cs: dst_cs,
            accumulate,
        };
        // SAFETY: the operands as for the GEMM below (A: rows `ci` contiguous, `c` apart per
        // pixel; B: columns `co`, `grad_cs` apart), `dst` the caller's; the kernel is available.
        unsafe { conv_kernel::run(&p, dst) };
        return;
    }
    let beta = if accumulate { F::one() } else { F::zero() };
    let (rs, cs) = (dst_rs as isize, dst_cs as isize);
    // SAFETY: lhs reads channels `ci` of pixels offset..offset + k and rhs k pixels of channels
    // `co` (both checked above); the caller owns `dst` (m x n, strides dst_rs and dst_cs).
    unsafe { gemm_strided(m, n, k, dst, rs, cs, beta, lhs, rhs, par) };
}

/// Split by block: one partial gradient per run of blocks, added in run order at the end.
fn by_block<F: Float>(geom: &ConvGeom, x: &Planes<F>, gy: &[F], all: &[Tile]) -> TapMajor<F> {
    let (c, par) = (geom.cin_g(), block_par(all));
    // Two runs of consecutive blocks per thread, one copy of the gradient each (rayon's `fold`
    // makes one per split: more copies, and which blocks share one depends on work stealing, so
    // the sum did too). The runs are fixed by the block count and the thread count, and the
    // copies are added in run order (`ordered`): the same bits on every run.
    let parts: Vec<Vec<F>> = all
        .par_chunks(runs_per_part(all.len()))
        .map(|run| {
            let mut acc = TapMajor::zeros(geom);
            let (mut xp, mut pixels, mut grad) = (Vec::new(), Vec::new(), Vec::new());
            for t in run {
                let keep = block_in_rows(geom, t) * padded_width(geom);
                let len = keep * c;
                // The last row's right padding (`pw` zeros per channel, see `padded_width`)
                // follows the block's pixels.
                pixels.resize(len + geom.padding.1 * c, F::zero());
                padded_pixels(geom, x, t, &mut xp, (&mut pixels, keep));
                pixels[len..].fill(F::zero());
                padded_grad(geom, gy, t, &mut grad);
                let m = block_rows(geom, t);
                for (offset, tap) in taps(geom) {
                    let (ptr, cs) = acc.tap_mut(t.g, tap);
                    let dst = (ptr, 1, cs);
                    let operands = (pixels.as_slice(), grad.as_slice(), m);
                    let part = (0..c, 0..geom.cout_g());
                    tap_product(geom, operands, (offset, m), part, dst, true, par);
                }
            }
            acc.data
        })
        .collect();
    let mut out = TapMajor::zeros(geom);
    if let Some(sum) = sum_parts(parts) {
        out.data = sum;
    }
    out
}

/// Input channels per task of [`by_tap`] at least (the AVX-512 micro-kernel's 64 rows).
const MIN_TAP_ROWS: usize = 64;

/// Rows of the `gemm` crate's f32 micro-kernel on this CPU: four 16-lane registers with
/// AVX-512 (`x4x6`), two 8-lane ones with AVX2. With 16 on a Zen 5, RAFT-small's 242 GRU input
/// channels split 80 + 80 + 82, and the 16- and 18-row remainders ran the one- and two-register
/// edge kernels (`x1x6`, `x2x6`: 10.5% of a training step's `perf` samples); with 64, 64 + 64 +
/// 114, and raft-small train 2x96x128 took 3-5% less time in 8 of 9 turns
/// (`docs/performance.md`).
fn row_unit() -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        return 64;
    }
    16
}

/// Split by tap and input channel range, for small maps. The images of each group are laid end
/// to end on the padded grid, so that one GEMM per task sums the whole batch (a GEMM's
/// reduction is then the batch's pixels, not one block's). Each task owns a
/// `[ci range, co]` part of one tap's gradient and writes it into the PyTorch-layout result while
/// it is in cache. Splitting the input channels (the GEMM's rows) keeps the left operand packed
/// once per tap in total.
fn by_tap<F: Float>(geom: &ConvGeom, x: &Planes<F>, gy: &[F]) -> Vec<F> {
    let (co_n, c, kk) = (geom.cout_g(), geom.cin_g(), geom.kh * geom.kw);
    let offsets = taps(geom);
    let whole = |n, g| Tile {
        n,
        g,
        r0: 0,
        r1: geom.ho,
        index: 0,
    };
    let (wp, rows) = (padded_width(geom), block_in_rows(geom, &whole(0, 0)));
    if geom.n == 0 {
        return vec![F::zero(); geom.cout * c * kk];
    }
    // Consecutive images share their vertical padding: image n's padded rows start `h + ph`
    // rows after image n-1's, so its `ph` zero rows on top are the `ph` zero rows below image
    // n-1 (`rows = h + 2 ph` for a full-size stride-1 output, see `conv_implicit::applies`).
    // A conv padded more than its kernel reaches has more output rows than that; its images
    // start `ho` rows apart, so that their output pixels stay apart. The reduction skips the
    // shared rows once per image, and the last image's rows past its last output pixel: for
    // RAFT-small's 3x3 GRU at 2x12x16, 424 pixels instead of 476.
    let per_image = (geom.h + geom.padding.0).max(geom.ho).min(rows) * wp;
    let k = (geom.n - 1) * per_image + block_rows(geom, &whole(0, 0));
    // The last image's taps read past its padded rows by up to the largest tap offset.
    let slack = offsets.iter().map(|&(o, _)| o).max().unwrap_or(0);
    let last = rows * wp;
    let operands: Vec<(Vec<F>, Vec<F>)> = (0..geom.groups)
        .map(|g| {
            let mut pixels = vec![F::zero(); ((geom.n - 1) * per_image + last + slack) * c];
            // Image n writes its first `per_image` pixels (the rest are the next image's top
            // padding, zeros in both), the last image all of its rows.
            let (head, tail) = pixels.split_at_mut((geom.n - 1) * per_image * c);
            let mut parts: Vec<(&mut [F], usize)> = head
                .chunks_exact_mut(per_image * c)
                .map(|out| (out, per_image))
                .collect();
            parts.push((tail, last));
            parts
                .into_par_iter()
                .enumerate()
                .for_each_init(Vec::new, |xp, (n, out)| {
                    padded_pixels(geom, x, &whole(n, g), xp, out)
                });
            let mut grad = vec![F::zero(); co_n * k];
            grad.par_chunks_mut(k).enumerate().for_each(|(co, row)| {
                for n in 0..geom.n {
                    grad_rows(geom, gy, &whole(n, g), co, &mut row[n * per_image..]);
                }
            });
            (pixels, grad)
        })
        .collect();
    let parts = match conv_kernel::available::<F>() {
        true => kernel_parts(geom),
        false => gemm_parts(geom),
    };
    parts_into_layout(geom, &operands, k, &offsets, &parts)
}

/// A task of [`by_tap`]: group, input channels and output channels (within the group).
type Part = (usize, Range<usize>, Range<usize>);

/// [`by_tap`]'s tasks on the `gemm` crate: input channel ranges >= MIN_TAP_ROWS (the GEMM's
/// rows), then output channel ranges until every thread has two.
fn gemm_parts(geom: &ConvGeom) -> Vec<Part> {
    let (co_n, c) = (geom.cout_g(), geom.cin_g());
    let threads = rayon::current_num_threads();
    let ci_chunks = (c / MIN_TAP_ROWS).clamp(1, 4 * threads);
    // Chunk i starts at `i c / ci_chunks` rounded down to a multiple of the micro-kernel's
    // rows ([`row_unit`]), so that every chunk but the last is whole row blocks: with AVX2,
    // RAFT-small's 242 GRU input channels split 80 + 80 + 82 (15 whole row blocks and one of
    // 2 rows) rather than 81 + 81 + 80 (two blocks of a single row, each run by the
    // half-width micro-kernel).
    let unit = row_unit();
    let ci_start = |i: usize| match i {
        i if i >= ci_chunks => c,
        i => i * c / ci_chunks / unit * unit,
    };
    let ci: Vec<Range<usize>> = (0..ci_chunks)
        .map(|i| ci_start(i)..ci_start(i + 1))
        .collect();
    let co_cols = co_n.div_ceil((2 * threads).div_ceil(ci_chunks).min(co_n / 16).max(1));
    parts(geom.groups, &ci, co_n, co_cols)
}

/// [`by_tap`]'s tasks on our kernel (`conv_kernel`): [`TILE_ROWS`] input channels by a range
/// of output channels (a multiple of the kernel's 6 columns, as few as give every thread two
/// tasks). On 2 threads, RAFT-small's 242 GRU input channels make 4 tasks of 64, 64, 64 and 50
/// rows by all output channels; [`gemm_parts`] (for the crate's packing) makes six: rows 64,
/// 64 and 114, each by half the output channels. The split changes no result: each element
/// is one task's own sum.
fn kernel_parts(geom: &ConvGeom) -> Vec<Part> {
    let (co_n, c) = (geom.cout_g(), geom.cin_g());
    let tiles = c.div_ceil(TILE_ROWS);
    let ci: Vec<Range<usize>> = (0..tiles)
        .map(|i| i * TILE_ROWS..((i + 1) * TILE_ROWS).min(c))
        .collect();
    let want = (2 * rayon::current_num_threads()).div_ceil(tiles * geom.groups);
    let co_cols = co_n.div_ceil(want.max(1)).next_multiple_of(6);
    parts(geom.groups, &ci, co_n, co_cols)
}

/// Every group x input channel range x output channel range of `co_cols` columns.
fn parts(groups: usize, ci: &[Range<usize>], co_n: usize, co_cols: usize) -> Vec<Part> {
    let co_chunks = co_n.div_ceil(co_cols);
    let co = |j: usize| j * co_cols..((j + 1) * co_cols).min(co_n);
    (0..groups)
        .flat_map(|g| {
            ci.iter()
                .flat_map(move |ci| (0..co_chunks).map(move |j| (g, ci.clone(), co(j))))
        })
        .collect()
}

/// Runs [`by_tap`]'s tasks on the pool. Each task does every tap of its part, so that its
/// writes into the PyTorch layout (taps innermost) are runs no other thread touches (with
/// one task per tap, threads would write the same cache lines).
fn parts_into_layout<F: Float>(
    geom: &ConvGeom,
    operands: &[(Vec<F>, Vec<F>)],
    k: usize,
    offsets: &[(usize, usize)],
    parts: &[Part],
) -> Vec<F> {
    let (co_n, c, kk) = (geom.cout_g(), geom.cin_g(), geom.kh * geom.kw);
    let mut out = vec![F::zero(); geom.cout * c * kk];
    let (out_len, outp) = (out.len(), SendPtr(out.as_mut_ptr()));
    parts.par_iter().for_each(|(g, ci, co)| {
        let (pixels, grad) = &operands[*g];
        let ops = (pixels.as_slice(), grad.as_slice(), k);
        for &(offset, tap) in offsets {
            // Each tap's GEMM writes its `[ci, co]` part straight into the PyTorch layout
            // (`[co][ci][tap]`: rows `kk` apart, columns `c kk`): a tap-major scratch and
            // its strided copy out were 2% of a raft-small training step.
            let at = ((g * co_n + co.start) * c + ci.start) * kk + tap;
            assert!(at + (co.len() - 1) * c * kk + (ci.len() - 1) * kk < out_len);
            // SAFETY: in bounds (checked above); this task alone owns channels `ci` x `co`
            // of group g, all taps, and writes nothing else.
            let dst = (unsafe { outp.get().add(at) }, kk, c * kk);
            let part = (ci.clone(), co.clone());
            tap_product(geom, ops, (offset, k), part, dst, false, Par::Seq);
        }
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
        let geom = ConvGeom::stride1(x, w, (1, 2), (1, 1), 2);
        let xv = random_input(&x, 1).into_raw_vec_and_offset().0;
        let gy = random_input(&[2, 6, 80, 30], 2).into_raw_vec_and_offset().0;
        let all = tiles(&geom);
        assert!(
            all.len() > 2 * geom.n * geom.groups,
            "want several blocks per image"
        );
        let want = grad_weight_im2col(&geom, &xv, &gy);
        let planes = Planes::contiguous(&xv, x[1], x[2] * x[3]);
        let got = [
            by_block(&geom, &planes, &gy, &all).to_pytorch(),
            by_tap(&geom, &planes, &gy),
        ];
        for got in got {
            for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                assert!((a - b).abs() < 1e-11, "element {i}: {a} vs {b}");
            }
        }
    }

    /// The split by tap, whose images share their vertical padding, on batches of three: same
    /// padding, dilated, no padding, and padded past the kernel's reach (output rows beyond
    /// `h + ph`, so the images are laid `ho` rows apart).
    #[test]
    fn by_tap_with_shared_padding_matches_im2col() {
        let cases = [
            ([3, 8, 7, 6], [4, 8, 3, 3], (1, 1), (1, 1)),
            ([3, 8, 9, 6], [4, 8, 3, 3], (2, 1), (2, 1)),
            ([3, 8, 7, 6], [4, 8, 3, 3], (0, 0), (1, 1)),
            ([3, 8, 6, 7], [4, 8, 1, 3], (2, 1), (1, 1)),
            ([3, 8, 8, 5], [4, 8, 5, 1], (1, 3), (1, 1)),
            // 130 input channels: two ranges, split at a multiple of the micro-kernel's rows.
            ([2, 130, 4, 5], [3, 130, 3, 3], (1, 1), (1, 1)),
        ];
        for (s, (x, w, p, d)) in cases.into_iter().enumerate() {
            let geom = ConvGeom::stride1(x, w, p, d, 1);
            let s = 10 + 2 * s as u64;
            let xv = random_input(&x, s).into_raw_vec_and_offset().0;
            let y = [x[0], w[0], geom.ho, geom.wo];
            let gy = random_input(&y, s + 1).into_raw_vec_and_offset().0;
            let want = grad_weight_im2col(&geom, &xv, &gy);
            let planes = Planes::contiguous(&xv, x[1], x[2] * x[3]);
            for (i, (a, b)) in by_tap(&geom, &planes, &gy).iter().zip(&want).enumerate() {
                assert!((a - b).abs() < 1e-11, "case {s}, element {i}: {a} vs {b}");
            }
        }
    }
}
