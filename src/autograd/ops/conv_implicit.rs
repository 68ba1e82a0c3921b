//! Stride-1 convolutions as GEMMs without im2col ("implicit GEMM").
//!
//! The input rows a block of output rows reads are copied (plain row copies) into a
//! zero-padded buffer `xp[ci][y][x]` of `wp = w + 2 pw` pixels per row. Output pixels are
//! indexed on the padded width, `p' = oy * wp + ox`; then, for a kernel tap `(ki, kj)`, the
//! `[pixels, ci]` slice of the matrix im2col would build is `xp` itself read from offset
//! `ki dh wp + kj dw`: pixel stride 1, channel stride one padded plane. The conv is `kh kw`
//! such GEMMs (`K = cin_g` each) accumulated into a block buffer, and the output pixels with
//! `ox >= wo` (which read past the row) are dropped when the block is copied out. This moves
//! `1 / (kh kw)` of the data im2col moves, and its column-major left operand was measured
//! faster with the `gemm` crate than a channels-last one (fewer, longer GEMMs).
//! The input gradient of a stride-1 conv is the stride-1 conv of the output gradient with
//! flipped, transposed weights ([`grad_input`]), so it runs here too.

use rayon::prelude::*;

use super::conv_gemm::{block_par, tiles, SendPtr, Tile};
use super::im2col::ConvGeom;
use crate::autograd::gemm::{gemm_strided, Strided};
use crate::autograd::Float;

/// Whether the implicit formulation applies: stride 1, not the cheaper 1x1 case, and the
/// full output size (a transposed conv's adjoint may keep fewer rows; see `conv_transpose`).
pub(crate) fn applies(geom: &ConvGeom) -> bool {
    let (k, p, d) = ((geom.kh, geom.kw), geom.padding, geom.dilation);
    geom.stride == (1, 1)
        && !geom.pointwise()
        && ConvGeom::out_len(geom.h, k.0, 1, p.0, d.0) == Some(geom.ho)
        && ConvGeom::out_len(geom.w, k.1, 1, p.1, d.1) == Some(geom.wo)
}

/// Padded width `wp`.
fn padded_width(geom: &ConvGeom) -> usize {
    geom.w + 2 * geom.padding.1
}

/// Padded rows a block reads: `r0 .. r1 - 1 + dh (kh - 1)` (padded coordinates).
fn block_in_rows(geom: &ConvGeom, t: &Tile) -> usize {
    t.r1 - t.r0 + geom.dilation.0 * (geom.kh - 1)
}

/// Fills `buf` with the zero-padded input rows a block reads, `[cin_g, rows, wp]`.
fn fill_padded<F: Float>(geom: &ConvGeom, x: &[F], t: &Tile, buf: &mut Vec<F>) {
    let wp = padded_width(geom);
    let (c, h, w) = (geom.cin_g(), geom.h, geom.w);
    let (ph, pw) = geom.padding;
    let rows = block_in_rows(geom, t);
    buf.clear();
    buf.resize(c * rows * wp, F::zero());
    let planes = &x[(t.n * geom.cin + t.g * c) * h * w..][..c * h * w];
    for (ci, dst) in buf.chunks_exact_mut(rows * wp).enumerate() {
        for (j, d) in dst.chunks_exact_mut(wp).enumerate() {
            if let Some(iy) = (t.r0 + j).checked_sub(ph).filter(|&iy| iy < h) {
                d[pw..pw + w].copy_from_slice(&planes[(ci * h + iy) * w..][..w]);
            }
        }
    }
}

/// Where weight `(group g, output channel co, input channel ci, tap ki, kj)` lives in a
/// PyTorch `[cout, cin_g, kh, kw]` buffer: `base + g group + co co_s + ci ci_s + ki ki_s + kj kj_s`.
/// The tap GEMMs read the weights through these strides (the `gemm` crate packs its right
/// operand whenever its row stride is not 1, so a reordered copy would only add a pass over
/// the weights: measured, that pass cost more than the GEMMs on RAFT's 1/8-resolution maps).
#[derive(Clone, Copy, Debug)]
pub(crate) struct WeightView {
    base: isize,
    group: isize,
    co_s: isize,
    ci_s: isize,
    ki_s: isize,
    kj_s: isize,
}

impl WeightView {
    /// The weights of `geom` as stored.
    fn plain(geom: &ConvGeom) -> Self {
        let tap = (geom.kh * geom.kw) as isize;
        let co_s = geom.cin_g() as isize * tap;
        WeightView {
            base: 0,
            group: geom.cout_g() as isize * co_s,
            co_s,
            ci_s: tap,
            ki_s: geom.kw as isize,
            kj_s: 1,
        }
    }

    /// Offset of element `(g, co 0, ci 0, ki, kj)`.
    fn offset(&self, g: usize, ki: usize, kj: usize) -> isize {
        self.base + g as isize * self.group + ki as isize * self.ki_s + kj as isize * self.kj_s
    }

    /// The GEMM right operand `[ci, co]` of tap `(ki, kj)` of group `g`.
    fn tap<F>(&self, w: &[F], g: usize, ki: usize, kj: usize) -> Strided<F> {
        Strided {
            // SAFETY: every (g, ki, kj) of the view's geometry addresses an element of `w`.
            ptr: unsafe { w.as_ptr().offset(self.offset(g, ki, kj)) },
            rs: self.ci_s,
            cs: self.co_s,
        }
    }
}

/// Offsets of one block's kernel taps in its padded rows (see the module doc), with the tap.
fn taps(geom: &ConvGeom) -> Vec<(usize, usize, usize)> {
    let wp = padded_width(geom);
    let mut out = Vec::with_capacity(geom.kh * geom.kw);
    for ki in 0..geom.kh {
        for kj in 0..geom.kw {
            out.push((ki * geom.dilation.0 * wp + kj * geom.dilation.1, ki, kj));
        }
    }
    out
}

/// GEMM rows of a block: every padded-width pixel but the last row's overhang.
fn block_rows(geom: &ConvGeom, t: &Tile) -> usize {
    (t.r1 - t.r0 - 1) * padded_width(geom) + geom.wo
}

/// `conv2d` forward for a stride-1 geometry (see the module doc).
pub(crate) fn forward<F: Float>(geom: &ConvGeom, x: &[F], w: &[F], bias: Option<&[F]>) -> Vec<F> {
    forward_view(geom, x, w, WeightView::plain(geom), bias)
}

/// [`forward`] with the weights read through `view`.
fn forward_view<F: Float>(
    geom: &ConvGeom,
    x: &[F],
    w: &[F],
    view: WeightView,
    bias: Option<&[F]>,
) -> Vec<F> {
    let (co_n, plane, wp, c) = (
        geom.cout_g(),
        geom.ho * geom.wo,
        padded_width(geom),
        geom.cin_g(),
    );
    let mut y = vec![F::zero(); geom.n * geom.cout * plane];
    let yp = SendPtr(y.as_mut_ptr());
    let init = || (Vec::new(), Vec::new());
    let all = tiles(geom);
    let par = block_par(&all);
    all.par_iter()
        .for_each_init(init, |(xp, tmp): &mut (Vec<F>, Vec<F>), t| {
            fill_padded(geom, x, t, xp);
            let m = block_rows(geom, t);
            tmp.resize(co_n * m, F::zero());
            let chan = (block_in_rows(geom, t) * wp) as isize;
            for (i, (xo, ki, kj)) in taps(geom).into_iter().enumerate() {
                let lhs = Strided {
                    ptr: xp[xo..].as_ptr(),
                    rs: 1,
                    cs: chan,
                };
                let rhs = view.tap(w, t.g, ki, kj);
                let beta = if i == 0 { F::zero() } else { F::one() };
                // SAFETY: tmp is m x co_n column-major; lhs reads at most up to the last pixel of
                // each channel's padded rows (see `block_rows`), rhs stays in this group's weights.
                unsafe {
                    gemm_strided(
                        m,
                        co_n,
                        c,
                        tmp.as_mut_ptr(),
                        1,
                        m as isize,
                        beta,
                        lhs,
                        rhs,
                        par,
                    )
                };
            }
            for co in 0..co_n {
                let b = bias.map_or(F::zero(), |b| b[t.g * co_n + co]);
                let base = ((t.n * geom.cout + t.g * co_n + co) * geom.ho + t.r0) * geom.wo;
                // SAFETY: this block alone writes output rows r0..r1 of its channels.
                let dst = unsafe {
                    std::slice::from_raw_parts_mut(yp.get().add(base), (t.r1 - t.r0) * geom.wo)
                };
                for (oy, d) in dst.chunks_exact_mut(geom.wo).enumerate() {
                    let src = &tmp[co * m + oy * wp..][..geom.wo];
                    d.iter_mut().zip(src).for_each(|(d, &s)| *d = s + b);
                }
            }
        });
    y
}

/// `dL/dx` for a stride-1 geometry: the stride-1 conv of the output gradient `gy`
/// (`[n, cout, ho, wo]` -> `[n, cin, h, w]`) with padding `d (k - 1) - p` and the weights
/// flipped and transposed per group, `w'[ci, co, ki, kj] = w[co, ci, kh - 1 - ki, kw - 1 - kj]`
/// (read through negative strides, never copied). `None` when that padding would be
/// negative (padding larger than the dilated kernel).
pub(crate) fn grad_input<F: Float>(geom: &ConvGeom, gy: &[F], w: &[F]) -> Option<Vec<F>> {
    let (dh, dw) = geom.dilation;
    let ph = (dh * (geom.kh - 1)).checked_sub(geom.padding.0)?;
    let pw = (dw * (geom.kw - 1)).checked_sub(geom.padding.1)?;
    let adj = ConvGeom {
        n: geom.n,
        cin: geom.cout,
        h: geom.ho,
        w: geom.wo,
        cout: geom.cin,
        padding: (ph, pw),
        ho: geom.h,
        wo: geom.w,
        ..*geom
    };
    let plain = WeightView::plain(geom);
    let flipped = WeightView {
        base: (geom.kh as isize - 1) * plain.ki_s + (geom.kw as isize - 1),
        group: plain.group,
        co_s: plain.ci_s,
        ci_s: plain.co_s,
        ki_s: -plain.ki_s,
        kj_s: -1,
    };
    Some(forward_view(&adj, gy, w, flipped, None))
}

/// `dL/dw` for a stride-1 geometry: per block and kernel tap, `dW_tap += xp^T dY'`, where `dY'`
/// is the block's output gradient on the padded width (zeros where `ox >= wo`).
pub(crate) fn grad_weight<F: Float>(geom: &ConvGeom, x: &[F], gy: &[F]) -> Vec<F> {
    let (co_n, wp, c) = (geom.cout_g(), padded_width(geom), geom.cin_g());
    let len = geom.cout * geom.k();
    let view = WeightView::plain(geom);
    let all = tiles(geom);
    let par = block_par(&all);
    all.par_iter()
        .fold(
            || (vec![F::zero(); len], Vec::new(), Vec::new()),
            |(mut acc, mut xp, mut tmp): (Vec<F>, Vec<F>, Vec<F>), t| {
                fill_padded(geom, x, t, &mut xp);
                let m = block_rows(geom, t);
                tmp.clear();
                tmp.resize(co_n * m, F::zero());
                for co in 0..co_n {
                    let base = ((t.n * geom.cout + t.g * co_n + co) * geom.ho + t.r0) * geom.wo;
                    let src = &gy[base..][..(t.r1 - t.r0) * geom.wo];
                    for (oy, s) in src.chunks_exact(geom.wo).enumerate() {
                        tmp[co * m + oy * wp..][..geom.wo].copy_from_slice(s);
                    }
                }
                let chan = (block_in_rows(geom, t) * wp) as isize;
                for (xo, ki, kj) in taps(geom) {
                    let lhs = Strided {
                        ptr: xp[xo..].as_ptr(),
                        rs: chan,
                        cs: 1,
                    };
                    let rhs = Strided {
                        ptr: tmp.as_ptr(),
                        rs: 1,
                        cs: m as isize,
                    };
                    // SAFETY: dst is tap (ki, kj) of group g in this fold's own weight
                    // gradient, `[ci, co]` through the strides of `view`.
                    unsafe {
                        let dst = acc.as_mut_ptr().offset(view.offset(t.g, ki, kj));
                        gemm_strided(
                            c,
                            co_n,
                            m,
                            dst,
                            view.ci_s,
                            view.co_s,
                            F::one(),
                            lhs,
                            rhs,
                            par,
                        )
                    };
                }
                (acc, xp, tmp)
            },
        )
        .map(|(acc, _, _)| acc)
        .reduce(
            || vec![F::zero(); len],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += *y);
                a
            },
        )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::random_input;
    use crate::autograd::ops::conv_gemm;

    fn geom(
        x: [usize; 4],
        w: [usize; 4],
        p: (usize, usize),
        d: (usize, usize),
        groups: usize,
    ) -> ConvGeom {
        let ho = ConvGeom::out_len(x[2], w[2], 1, p.0, d.0).unwrap();
        let wo = ConvGeom::out_len(x[3], w[3], 1, p.1, d.1).unwrap();
        ConvGeom {
            n: x[0],
            cin: x[1],
            h: x[2],
            w: x[3],
            cout: w[0],
            kh: w[2],
            kw: w[3],
            stride: (1, 1),
            padding: p,
            dilation: d,
            groups,
            ho,
            wo,
        }
    }

    fn close(a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len());
        for (i, (p, q)) in a.iter().zip(b).enumerate() {
            assert!((p - q).abs() < 1e-12, "element {i}: {p} vs {q}");
        }
    }

    /// The implicit GEMMs agree with the im2col GEMMs on forward, input and weight gradients.
    #[test]
    fn implicit_matches_im2col() {
        let cases = [
            ([2, 3, 9, 11], [4, 3, 3, 3], (1, 1), (1, 1), 1),
            ([1, 4, 8, 30], [6, 2, 1, 5], (0, 2), (1, 1), 2),
            ([2, 3, 33, 7], [2, 3, 5, 1], (2, 0), (1, 1), 1),
            ([1, 2, 12, 13], [3, 2, 3, 3], (2, 4), (2, 3), 1),
            ([1, 3, 6, 5], [3, 1, 2, 3], (0, 0), (2, 1), 3),
        ];
        for (s, (xs, ws, p, d, g)) in cases.into_iter().enumerate() {
            let geom = geom(xs, ws, p, d, g);
            let x = random_input(&xs, 3 * s as u64).into_raw_vec_and_offset().0;
            let w = random_input(&ws, 3 * s as u64 + 1)
                .into_raw_vec_and_offset()
                .0;
            let b = random_input(&[ws[0]], 3 * s as u64 + 2)
                .into_raw_vec_and_offset()
                .0;
            let y = forward(&geom, &x, &w, Some(&b));
            close(&y, &conv_gemm::forward_im2col(&geom, &x, &w, Some(&b)));
            close(
                &grad_input(&geom, &y, &w).unwrap(),
                &conv_gemm::grad_input_col2im(&geom, &y, &w),
            );
            close(
                &grad_weight(&geom, &x, &y),
                &conv_gemm::grad_weight_im2col(&geom, &x, &y),
            );
        }
    }
}
