//! Stride-1 convolutions as GEMMs without im2col ("implicit GEMM").
//!
//! The input rows a block of output rows reads are copied (plain row copies) into a
//! zero-padded buffer `xp[ci][y][x]` of `wp` pixels per row (`w + pw`: neighbouring rows share
//! their padding, see [`padded_width`]). Output pixels are
//! indexed on the padded width, `p' = oy * wp + ox`; then, for a kernel tap `(ki, kj)`, the
//! `[pixels, ci]` slice of the matrix im2col would build is `xp` itself read from offset
//! `ki dh wp + kj dw`: pixel stride 1, channel stride one padded plane. The conv is `kh kw`
//! such GEMMs (`K = cin_g` each) accumulated into a block buffer, and the output pixels with
//! `ox >= wo` (which read past the row) are dropped when the block is copied out. This moves
//! `1 / (kh kw)` of the data im2col moves, and its column-major left operand suits the `gemm`
//! crate better than a channels-last one (fewer, longer GEMMs).
//! The input gradient of a stride-1 conv is the stride-1 conv of the output gradient with
//! flipped, transposed weights ([`adjoint`]), so it runs here too.

use rayon::prelude::*;

use super::conv_input::Planes;
use super::conv_kernel::{self, Dst, Product};
use super::conv_taps::TapMajor;
use super::conv_tile::{block_par, tiles, Tile};
use super::im2col::ConvGeom;
use super::send_ptr::SendPtr;
use crate::autograd::gemm::{gemm_strided, Par, Strided};
use crate::autograd::Float;

/// Whether the implicit formulation applies: stride 1, not the cheaper 1x1 case, at least
/// [`MIN_CHANNELS`] input channels per group, and the full output size (a transposed conv's
/// adjoint may keep fewer rows; see `conv_transpose`).
pub(crate) fn applies(geom: &ConvGeom) -> bool {
    let (k, p, d) = ((geom.kh, geom.kw), geom.padding, geom.dilation);
    geom.stride == (1, 1)
        && !geom.pointwise()
        && geom.cin_g() >= MIN_CHANNELS
        && ConvGeom::out_len(geom.h, k.0, 1, p.0, d.0) == Some(geom.ho)
        && ConvGeom::out_len(geom.w, k.1, 1, p.1, d.1) == Some(geom.wo)
}

/// Fewest input channels per group for the implicit GEMMs: each tap's GEMM is `cin_g` deep,
/// so RAFT's 7x7 conv of the 2-channel flow made 49 two-deep products (its weight gradient ran
/// at 11 GFLOP/s); im2col's one `cin_g kh kw`-deep product is the better choice there.
const MIN_CHANNELS: usize = 8;

/// Padded width `wp`, the row stride of the padded rows. Rows share their padding: the `pw`
/// zeros before a row are also the right padding of the row above it (a tap past a row's end
/// reads the next row's left zeros, the last row's the slack of [`fill_padded`]), so `wp =
/// w + pw`, not `w + 2 pw`: 10% fewer GEMM rows for RAFT's 1x5 GRU convs at 12x16. That needs
/// `wo <= wp`, i.e. `pw <= dw (kw - 1)`; a conv padded more than that keeps both sides.
pub(super) fn padded_width(geom: &ConvGeom) -> usize {
    let (pw, span) = (geom.padding.1, geom.dilation.1 * (geom.kw - 1));
    if pw <= span {
        geom.w + pw
    } else {
        geom.w + 2 * pw
    }
}

/// Zeros after a block's padded rows: the last row's right padding (see [`padded_width`]) and
/// the rounding of the GEMM rows ([`GEMM_ROWS`]).
fn slack(geom: &ConvGeom) -> usize {
    geom.padding.1 + GEMM_ROWS
}

/// Padded rows a block reads: `r0 .. r1 - 1 + dh (kh - 1)` (padded coordinates).
pub(super) fn block_in_rows(geom: &ConvGeom, t: &Tile) -> usize {
    t.r1 - t.r0 + geom.dilation.0 * (geom.kh - 1)
}

/// Fills `buf` with the zero-padded input rows a block reads, `[cin_g, rows, wp]` (row `j`'s
/// pixels at `j wp + pw`), and [`slack`] zeros after them. The rows are read from `x`'s
/// planes (the parts of a concatenation, through a relu: neither is made as a tensor).
pub(super) fn fill_padded<F: Float>(geom: &ConvGeom, x: &Planes<F>, t: &Tile, buf: &mut Vec<F>) {
    let wp = padded_width(geom);
    let (c, h, w) = (geom.cin_g(), geom.h, geom.w);
    let (ph, pw) = geom.padding;
    let rows = block_in_rows(geom, t);
    // Every element is written once: the pixels copied, the padding zeroed (zeroing the whole
    // buffer first would be a second pass over it).
    let len = c * rows * wp;
    buf.clear();
    buf.reserve(len + slack(geom));
    for ci in 0..c {
        let plane = x.plane(t.n, t.g * c + ci);
        for j in 0..rows {
            match (t.r0 + j).checked_sub(ph).filter(|&iy| iy < h) {
                Some(iy) => {
                    buf.extend(std::iter::repeat_n(F::zero(), pw));
                    let row = &plane[iy * w..][..w];
                    match x.relu {
                        true => buf.extend(row.iter().map(|v| v.max(F::zero()))),
                        false => buf.extend_from_slice(row),
                    }
                    buf.extend(std::iter::repeat_n(F::zero(), wp - pw - w));
                }
                None => buf.extend(std::iter::repeat_n(F::zero(), wp)),
            }
        }
    }
    buf.extend(std::iter::repeat_n(F::zero(), slack(geom)));
    debug_assert_eq!(buf.len(), len + slack(geom));
}

/// Offsets of one block's kernel taps in its padded rows (see the module doc), with the tap.
pub(super) fn taps(geom: &ConvGeom) -> Vec<(usize, usize)> {
    let wp = padded_width(geom);
    let mut out = Vec::with_capacity(geom.kh * geom.kw);
    for ki in 0..geom.kh {
        for kj in 0..geom.kw {
            out.push((
                ki * geom.dilation.0 * wp + kj * geom.dilation.1,
                ki * geom.kw + kj,
            ));
        }
    }
    out
}

/// GEMM rows of a block: every padded-width pixel but the last row's overhang.
pub(super) fn block_rows(geom: &ConvGeom, t: &Tile) -> usize {
    (t.r1 - t.r0 - 1) * padded_width(geom) + geom.wo
}

/// The forward GEMMs' row count is rounded up to a multiple of this (one AVX-512 register of
/// f32): the `gemm` crate then reads the left operand in place instead of copying it first.
/// The extra rows
/// read the next channel's padded rows (or the slack of [`fill_padded`]) and are dropped.
const GEMM_ROWS: usize = 16;

/// One block's forward product: `tmp` (`m x co_n`, column-major) = the sum over taps of the
/// padded input rows `xp` from the tap's offset (`chan` apart per channel) times the tap's
/// weights.
struct Block<'a, F> {
    xp: &'a [F],
    chan: usize,
    m: usize,
    c: usize,
    co_n: usize,
}

impl<F: Float> Block<'_, F> {
    /// All taps in one pass of our kernel (`taps`: input offset, weight offset in `w.data`).
    fn product_on_kernel(&self, w: &TapMajor<F>, taps: &[(usize, usize)], tmp: &mut [F]) {
        let p = Product {
            m: self.m,
            n: self.co_n,
            k: self.c,
            a: self.xp.as_ptr(),
            a_ks: self.chan,
            b: w.data.as_ptr(),
            b_ns: self.c,
            taps,
        };
        assert!(tmp.len() >= self.m * self.co_n);
        let dst = Dst {
            ptr: tmp.as_mut_ptr(),
            rs: 1,
            cs: self.m,
            accumulate: false,
        };
        // SAFETY: as for the GEMMs of `product_on_gemm` (A: each tap's `m` rows of every
        // channel's padded rows, within the slack of `fill_padded`; B: each tap's `[co][ci]`
        // weights inside `w.data`); `tmp` holds the block's m x co_n (asserted above).
        unsafe { conv_kernel::run(&p, dst) };
    }

    /// One `gemm` crate GEMM per tap of group `g`, summed into `tmp`.
    fn product_on_gemm(
        &self,
        w: &TapMajor<F>,
        g: usize,
        taps: &[(usize, usize)],
        par: Par,
        tmp: &mut [F],
    ) {
        assert!(tmp.len() >= self.m * self.co_n);
        for (i, &(xo, tap)) in taps.iter().enumerate() {
            let lhs = Strided {
                ptr: self.xp[xo..].as_ptr(),
                rs: 1,
                cs: self.chan as isize,
            };
            // tap `tap` of group g: `w`'s `[c, co_n]` matrix (row stride 1, column stride c)
            let rhs = w.tap(g, tap);
            let beta = if i == 0 { F::zero() } else { F::one() };
            // SAFETY: tmp is m x co_n column-major (asserted above); lhs reads at most up to
            // the last pixel of each channel's padded rows (see `block_rows`) plus the
            // rounding, which stays in the slack of `fill_padded`; rhs is this tap's weights
            // inside `w.data`, which outlives the call and is not written during it.
            unsafe {
                gemm_strided(
                    self.m,
                    self.co_n,
                    self.c,
                    tmp.as_mut_ptr(),
                    1,
                    self.m as isize,
                    beta,
                    lhs,
                    rhs,
                    par,
                )
            };
        }
    }
}

/// `conv2d` forward for a stride-1 geometry (see the module doc), weights tap-major.
pub(crate) fn forward<F: Float>(
    geom: &ConvGeom,
    x: &Planes<F>,
    w: &TapMajor<F>,
    bias: Option<&[F]>,
) -> Vec<F> {
    let (co_n, plane, wp, c) = (
        geom.cout_g(),
        geom.ho * geom.wo,
        padded_width(geom),
        geom.cin_g(),
    );
    // Not zeroed first (a memset would be a second pass over the output): every element is
    // written below, once.
    let len = geom.n * geom.cout * plane;
    let mut y: Vec<F> = Vec::with_capacity(len);
    let yp = SendPtr(y.as_mut_ptr());
    let init = || (Vec::new(), Vec::new());
    let all = tiles(geom);
    let par = block_par(&all);
    let taps = taps(geom);
    // Our kernel runs a block on its own thread (with fewer blocks than threads, the `gemm`
    // crate's GEMMs thread themselves). Its taps: input offset and weight offset in `w.data`.
    let ours = par == Par::Seq && conv_kernel::available::<F>();
    let kernel_taps: Vec<Vec<(usize, usize)>> = match ours {
        true => (0..geom.groups).map(|g| w.tap_offsets(g, &taps)).collect(),
        false => Vec::new(),
    };
    all.par_iter()
        .for_each_init(init, |(xp, tmp): &mut (Vec<F>, Vec<F>), t| {
            fill_padded(geom, x, t, xp);
            let m = block_rows(geom, t).next_multiple_of(GEMM_ROWS);
            tmp.resize(co_n * m, F::zero());
            let chan = block_in_rows(geom, t) * wp;
            let block = Block {
                xp: &xp[..],
                chan,
                m,
                c,
                co_n,
            };
            if ours {
                block.product_on_kernel(w, &kernel_taps[t.g], tmp);
            } else {
                block.product_on_gemm(w, t.g, &taps, par, tmp);
            }
            for co in 0..co_n {
                let b = bias.map_or(F::zero(), |b| b[t.g * co_n + co]);
                let base = ((t.n * geom.cout + t.g * co_n + co) * geom.ho + t.r0) * geom.wo;
                for oy in 0..t.r1 - t.r0 {
                    let src = &tmp[co * m + oy * wp..][..geom.wo];
                    for (ox, &s) in src.iter().enumerate() {
                        // SAFETY: in bounds (`base` is row r0 of channel co, oy < r1 - r0, ox <
                        // wo), and this block alone writes output rows r0..r1 of its channels.
                        unsafe { yp.get().add(base + oy * geom.wo + ox).write(s + b) };
                    }
                }
            }
        });
    // SAFETY: the blocks cover every (image, group, row) once, and each wrote all `cout_g`
    // channels of its rows, every column: all `len` elements are initialized.
    unsafe { y.set_len(len) };
    y
}

/// The conv whose forward is the input gradient of a stride-1 `geom`: the stride-1 conv of the
/// output gradient (`[n, cout, ho, wo]` -> `[n, cin, h, w]`) with padding `d (k - 1) - p` and the
/// weights flipped and transposed per group ([`Orientation::Flipped`]). `None` when the
/// implicit path does not apply or that padding would be negative (padding larger than the
/// dilated kernel).
pub(crate) fn adjoint(geom: &ConvGeom) -> Option<ConvGeom> {
    if !applies(geom) {
        return None;
    }
    let (dh, dw) = geom.dilation;
    let ph = (dh * (geom.kh - 1)).checked_sub(geom.padding.0)?;
    let pw = (dw * (geom.kw - 1)).checked_sub(geom.padding.1)?;
    Some(ConvGeom {
        n: geom.n,
        cin: geom.cout,
        h: geom.ho,
        w: geom.wo,
        cout: geom.cin,
        padding: (ph, pw),
        ho: geom.h,
        wo: geom.w,
        ..*geom
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::random_input;
    use crate::autograd::ops::conv_gemm;
    use crate::autograd::ops::conv_taps::Orientation;

    fn close(a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len());
        for (i, (p, q)) in a.iter().zip(b).enumerate() {
            assert!((p - q).abs() < 1e-12, "element {i}: {p} vs {q}");
        }
    }

    /// The implicit GEMMs agree with the im2col GEMMs on forward, input and weight gradients.
    #[test]
    fn implicit_matches_im2col() {
        // A conv of few input channels goes to im2col.
        let few = ConvGeom::stride1([1, 7, 5, 5], [2, 7, 3, 3], (1, 1), (1, 1), 1);
        assert!(!applies(&few));
        let cases = [
            ([2, 8, 9, 11], [4, 8, 3, 3], (1, 1), (1, 1), 1),
            ([1, 16, 8, 30], [6, 8, 1, 5], (0, 2), (1, 1), 2),
            ([2, 9, 33, 7], [2, 9, 5, 1], (2, 0), (1, 1), 1),
            ([1, 8, 12, 13], [3, 8, 3, 3], (2, 4), (2, 3), 1),
            ([1, 24, 6, 5], [3, 8, 2, 3], (0, 0), (2, 1), 3),
            // Padded wider than the kernel's span: both sides of every row kept.
            ([1, 8, 6, 7], [4, 8, 1, 3], (0, 3), (1, 1), 1),
        ];
        for (s, (xs, ws, p, d, g)) in cases.into_iter().enumerate() {
            let geom = ConvGeom::stride1(xs, ws, p, d, g);
            let x = random_input(&xs, 3 * s as u64).into_raw_vec_and_offset().0;
            let w = random_input(&ws, 3 * s as u64 + 1)
                .into_raw_vec_and_offset()
                .0;
            let b = random_input(&[ws[0]], 3 * s as u64 + 2)
                .into_raw_vec_and_offset()
                .0;
            let plain = TapMajor::gather(&geom, &w, Orientation::Plain);
            let planes = Planes::contiguous(&x, xs[1], xs[2] * xs[3]);
            let y = forward(&geom, &planes, &plain, Some(&b));
            close(&y, &conv_gemm::forward_im2col(&geom, &x, &w, Some(&b)));
            // Padding wider than the kernel's span has no stride-1 adjoint (its input gradient
            // takes col2im); every other case has one.
            let span = d.1 * (ws[3] - 1);
            assert_eq!(
                adjoint(&geom).is_some(),
                p.1 <= span && p.0 <= d.0 * (ws[2] - 1)
            );
            if let Some(adj) = adjoint(&geom) {
                let flipped = TapMajor::gather(&adj, &w, Orientation::Flipped);
                close(
                    &forward(
                        &adj,
                        &Planes::contiguous(&y, adj.cin, adj.h * adj.w),
                        &flipped,
                        None,
                    ),
                    &conv_gemm::grad_input_col2im(&geom, &y, &w),
                );
            }
            close(
                &super::super::conv_weight_grad::grad_weight(&geom, &planes, &y),
                &conv_gemm::grad_weight_im2col(&geom, &x, &y),
            );
        }
    }
}
