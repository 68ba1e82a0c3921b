//! The three GEMM formulations of a 2-D convolution, shared by `conv2d` and
//! `conv_transpose2d`. With `X` the `[K, P]` im2col matrix of one block of output rows of one
//! image and group, `W` the group's `[Cout_g, K]` weights and `Y` its `[Cout_g, P]` output:
//!
//! - forward: `Y = W X`, computed as `Y^T = X^T W^T` so that pixels are the GEMM's M dimension
//!   (M is the long side, and `Y^T` is column-major = NCHW in place);
//! - input gradient: `dX = W^T dY`, then `col2im(dX)` adds it onto the input gradient;
//! - weight gradient: `dW += dY X^T`, summed over blocks.
//!
//! Work is split into blocks of output rows (tiles, `conv_tile`) of each image and group and
//! spread over rayon; each block's GEMM then runs on one thread and its im2col buffer stays in
//! cache.
//! The input gradient's blocks overlap in the input rows they write (the kernel's halo), so
//! they run in a few rounds ("colors") of blocks far enough apart to write disjoint rows.
//!
//! Stride-1 convs (all but 1x1) skip im2col: [`forward`], [`grad_input`] and [`grad_weight`]
//! hand them to `conv_implicit`, which reads the padded input in place. A 1x1 stride-1
//! unpadded conv needs no im2col at all (its input planes are the `[K, P]` matrix).

use std::rc::Rc;

use ndarray::ArrayD;
use rayon::prelude::*;

use super::conv_implicit as implicit;
use super::conv_input::Planes;
use super::conv_taps::{Orientation, TapMajor};
use super::conv_tile::{block_par, tiles, Tile};
use super::im2col::ConvGeom;
use super::lane_sum::lane_sum;
use super::send_ptr::SendPtr;
use crate::autograd::gemm::{gemm_strided, Strided};
use crate::autograd::ordered::{runs_per_part, sum_parts};
use crate::autograd::Float;

/// The conv's shape as the profile names it (`FOCUSFLOW_PROFILE`): `kh x kw / stride`,
/// `cin -> cout`, the input's `n x h x w`, and which kernels run it.
pub(super) fn profile_key(geom: &ConvGeom) -> String {
    let path = match () {
        _ if geom.pointwise() => "1x1",
        _ if implicit::applies(geom) => "implicit",
        _ => "im2col",
    };
    let groups = match geom.groups {
        1 => String::new(),
        g => format!(" g{g}"),
    };
    format!(
        "{}x{}/{} {}->{}{groups} {}x{}x{} {path}",
        geom.kh, geom.kw, geom.stride.0, geom.cin, geom.cout, geom.n, geom.h, geom.w
    )
}

/// The tap-major weights of a stride-1 conv's forward (see [`forward`]), `None` for convs that
/// take the im2col path. Cached per weight buffer ([`TapMajor::cached`]).
pub(crate) fn forward_taps<F: Float>(
    geom: &ConvGeom,
    w: &Rc<ArrayD<F>>,
) -> Option<Rc<TapMajor<F>>> {
    implicit::applies(geom).then(|| TapMajor::cached(geom, w, Orientation::Plain))
}

/// The tap-major weights of a stride-1 conv's input gradient (see [`grad_input`]), `None` for
/// convs that take the col2im path.
pub(crate) fn grad_input_taps<F: Float>(
    geom: &ConvGeom,
    w: &Rc<ArrayD<F>>,
) -> Option<Rc<TapMajor<F>>> {
    let adj = implicit::adjoint(geom)?;
    Some(TapMajor::cached(&adj, w, Orientation::Flipped))
}

/// `y = conv2d(x, w) + b` for NCHW `x` and `[cout, cin/g, kh, kw]` `w`; returns NCHW `y`.
/// Stride-1 convs take the implicit-GEMM path with `taps` (from [`forward_taps`]), others im2col.
pub(crate) fn forward<F: Float>(
    geom: &ConvGeom,
    x: &[F],
    w: &[F],
    taps: Option<&TapMajor<F>>,
    bias: Option<&[F]>,
) -> Vec<F> {
    match taps {
        Some(taps) => {
            let planes = Planes::contiguous(x, geom.cin, geom.h * geom.w);
            implicit::forward(geom, &planes, taps, bias)
        }
        None => forward_im2col(geom, x, w, bias),
    }
}

/// `dL/dx` of `conv2d` given `dL/dy` (`gy`, NCHW). For stride 1 it is a stride-1 conv of `gy`
/// with flipped weights (`taps`, from [`grad_input_taps`]); otherwise `col2im(W^T dY)`.
pub(crate) fn grad_input<F: Float>(
    geom: &ConvGeom,
    gy: &[F],
    w: &[F],
    taps: Option<&TapMajor<F>>,
) -> Vec<F> {
    match (taps, implicit::adjoint(geom)) {
        (Some(taps), Some(adj)) => {
            let planes = Planes::contiguous(gy, adj.cin, adj.h * adj.w);
            implicit::forward(&adj, &planes, taps, None)
        }
        _ => grad_input_col2im(geom, gy, w),
    }
}

/// `dL/dw` of `conv2d` given the input `x` and `dL/dy`.
pub(crate) fn grad_weight<F: Float>(geom: &ConvGeom, x: &[F], gy: &[F]) -> Vec<F> {
    if implicit::applies(geom) {
        let planes = Planes::contiguous(x, geom.cin, geom.h * geom.w);
        super::conv_weight_grad::grad_weight(geom, &planes, gy)
    } else {
        grad_weight_im2col(geom, x, gy)
    }
}

/// [`forward`] through im2col, for any geometry.
pub(crate) fn forward_im2col<F: Float>(
    geom: &ConvGeom,
    x: &[F],
    w: &[F],
    bias: Option<&[F]>,
) -> Vec<F> {
    let (cout_g, k, plane) = (geom.cout_g(), geom.k(), geom.ho * geom.wo);
    let mut y = vec![F::zero(); geom.n * geom.cout * plane];
    let yp = SendPtr(y.as_mut_ptr());
    let all = tiles(geom);
    let par = block_par(&all);
    all.par_iter().for_each_init(Vec::new, |buf, t| {
        let (cols, col_rs) = t.columns(geom, x, buf);
        let p = t.pixels(geom);
        // SAFETY: the block owns output pixels r0..r1 of its image's channels of group g;
        // no other block writes them. All offsets stay inside `y` (n * cout * ho * wo).
        let dst = unsafe { yp.get().add(t.out_offset(geom)) };
        let beta = match bias {
            Some(b) => {
                for co in 0..cout_g {
                    let v = b[t.g * cout_g + co];
                    // SAFETY: channel co's `p` pixels of this block (rows r0..r1 of its plane)
                    // lie inside `y`, and only this block reads or writes them.
                    let row = unsafe { std::slice::from_raw_parts_mut(dst.add(co * plane), p) };
                    row.fill(v);
                }
                F::one()
            }
            None => F::zero(),
        };
        let lhs = Strided {
            ptr: cols,
            rs: 1,
            cs: col_rs,
        };
        let rhs = Strided {
            ptr: w[t.g * cout_g * k..].as_ptr(),
            rs: 1,
            cs: k as isize,
        };
        // SAFETY: dst is the block's p x cout_g pixels (row stride 1, column stride one plane),
        // written by this block alone; lhs is the block's `[K, P]` matrix read as `P x K`
        // (`columns`: `buf` or the input planes) and rhs the group's `cout_g x K` weights.
        unsafe { gemm_strided(p, cout_g, k, dst, 1, plane as isize, beta, lhs, rhs, par) };
    });
    y
}

/// [`grad_input`] as `col2im(W^T dY)` per block, for any geometry.
pub(crate) fn grad_input_col2im<F: Float>(geom: &ConvGeom, gy: &[F], w: &[F]) -> Vec<F> {
    let (cout_g, k, plane) = (geom.cout_g(), geom.k(), geom.ho * geom.wo);
    let (h, wd) = (geom.h, geom.w);
    let mut dx = vec![F::zero(); geom.n * geom.cin * h * wd];
    let dxp = SendPtr(dx.as_mut_ptr());
    let all = tiles(geom);
    // Blocks `colors` apart in the same image and group write disjoint input rows.
    let rows = all.first().map_or(1, |t| t.r1 - t.r0);
    let halo = (geom.dilation.0 * (geom.kh - 1) + 1).saturating_sub(geom.stride.0);
    let colors = 1 + halo.div_ceil(rows * geom.stride.0);
    for color in 0..colors {
        let round: Vec<Tile> = all
            .iter()
            .copied()
            .filter(|t| t.index % colors == color)
            .collect();
        let par = block_par(&round);
        round
            .par_iter()
            .for_each_init(Vec::new, |buf: &mut Vec<F>, t| {
                let p = t.pixels(geom);
                let lhs = Strided {
                    ptr: gy[t.out_offset(geom)..].as_ptr(),
                    rs: 1,
                    cs: plane as isize,
                };
                let rhs = Strided {
                    ptr: w[t.g * cout_g * k..].as_ptr(),
                    rs: k as isize,
                    cs: 1,
                };
                // SAFETY: the image and group's first input plane, inside `dx`. Below: this
                // round's blocks of one image and group write input rows at least `halo` apart
                // (see `colors`), other images and groups other planes.
                let planes = unsafe { dxp.get().add(t.in_offset(geom)) };
                if geom.pointwise() {
                    // SAFETY: row r0 of plane 0 of this image and group, inside `dx`.
                    let dst = unsafe { planes.add(t.r0 * wd) };
                    // SAFETY: a pointwise conv's block reads and writes only its own input rows
                    // r0..r1 (= its output rows) of the group's `k` planes: `p` pixels at
                    // stride 1 per plane, planes `h w` apart, all inside `dx`; lhs is `gy`'s
                    // block and rhs the group's weights, neither aliasing `dx`.
                    unsafe {
                        gemm_strided(
                            p,
                            k,
                            cout_g,
                            dst,
                            1,
                            (h * wd) as isize,
                            F::zero(),
                            lhs,
                            rhs,
                            par,
                        )
                    };
                    return;
                }
                buf.resize(k * p, F::zero());
                // SAFETY: `buf` is this task's own `k x p` buffer (p pixels, k rows); lhs reads
                // the block's `p x cout_g` output gradient and rhs the group's weights.
                unsafe {
                    gemm_strided(
                        p,
                        k,
                        cout_g,
                        buf.as_mut_ptr(),
                        1,
                        p as isize,
                        F::zero(),
                        lhs,
                        rhs,
                        par,
                    )
                };
                // SAFETY: row (ci, iy) of this image and group lies inside `dx`; in this round no
                // other block writes it (see `colors`), and col2im is done with each row before
                // it asks for the next.
                geom.col2im(buf, t.r0, t.r1, |ci, iy| unsafe {
                    std::slice::from_raw_parts_mut(planes.add((ci * h + iy) * wd), wd)
                });
            });
    }
    dx
}

/// [`grad_weight`] as the sum over blocks of `dY X^T`, for any geometry.
pub(crate) fn grad_weight_im2col<F: Float>(geom: &ConvGeom, x: &[F], gy: &[F]) -> Vec<F> {
    let (cout_g, k, plane) = (geom.cout_g(), geom.k(), geom.ho * geom.wo);
    let len = geom.cout * k;
    let all = tiles(geom);
    let par = block_par(&all);
    // One partial gradient per fixed run of blocks, added in run order (`ordered`): a `fold`
    // here made one per rayon split, and the sum then depended on work stealing.
    let parts: Vec<Vec<F>> = all
        .par_chunks(runs_per_part(all.len()))
        .map(|run| {
            let (mut dw, mut buf) = (vec![F::zero(); len], Vec::new());
            for t in run {
                let (cols, col_rs) = t.columns(geom, x, &mut buf);
                let p = t.pixels(geom);
                let lhs = Strided {
                    ptr: cols,
                    rs: col_rs,
                    cs: 1,
                };
                let rhs = Strided {
                    ptr: gy[t.out_offset(geom)..].as_ptr(),
                    rs: 1,
                    cs: plane as isize,
                };
                let dst = dw[t.g * cout_g * k..].as_mut_ptr();
                // SAFETY: dst is this run's own k x cout_g block of weights (`[co, k]` order).
                unsafe { gemm_strided(k, cout_g, p, dst, 1, k as isize, F::one(), lhs, rhs, par) };
            }
            dw
        })
        .collect();
    sum_parts(parts).unwrap_or_else(|| vec![F::zero(); len])
}

/// `dL/db`: the output gradient summed over images and pixels, per channel.
pub(crate) fn grad_bias<F: Float>(geom: &ConvGeom, gy: &[F]) -> Vec<F> {
    let plane = geom.ho * geom.wo;
    // Per channel in parallel, each plane with eight partial sums in f64 (one running sum is a
    // chain of dependent adds that cannot vectorize).
    (0..geom.cout)
        .into_par_iter()
        .map(|co| {
            let planes = (0..geom.n).map(|n| &gy[(n * geom.cout + co) * plane..][..plane]);
            F::cast(planes.map(|p| lane_sum(p, p, |v, _| v.as_f64())).sum())
        })
        .collect()
}
