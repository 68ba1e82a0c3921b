//! RAFT's flow upsampling from 1/8 resolution: convex upsampling (`RAFT.upsample_flow`,
//! paper Sec. 3.3) and the bilinear `upflow8` used by raft-small.

use ndarray::{Array3, Array4, ArrayD, ArrayView2, ArrayViewMut2, Axis, IxDyn};
use rayon::prelude::*;

use crate::autograd::{Float, Var};

/// Taps of the 3x3 neighbourhood, in `F.unfold` order: `k = 3 (dy + 1) + (dx + 1)`.
const TAPS: usize = 9;
/// Full-resolution pixels per coarse pixel along each axis.
const UP: usize = 8;

/// Convex upsampling: every full-resolution pixel is a convex combination (softmax over the 9
/// taps of `mask` `[N, 9*64, H, W]`) of the 3x3 neighbourhood (`F.unfold`, zero padding) of
/// `8 * flow` `[N, 2, H, W]`; result `[N, 2, 8H, 8W]`. RAFT writes it as
///
/// ```text
/// mask = softmax(mask.view(N, 1, 9, 8, 8, H, W), dim=2)
/// up = unfold(8 * flow, [3, 3], padding=1).view(N, 2, 9, 1, 1, H, W)
/// sum(mask * up, dim=2).permute(0, 1, 4, 2, 5, 3).reshape(N, 2, 8H, 8W)
/// ```
///
/// which is how the tests check this op. Here it is one op (its broadcast product and
/// permutation were 9% of a raft training step): with `p_k` the softmax weights of
/// full-resolution pixel `(8y + i, 8x + j)` over mask channels `64 k + 8 i + j`,
/// `out_c = sum_k p_k 8 flow_c(y + dy_k, x + dx_k)`; backward `dflow_c(y + dy_k, ..) += 8 p_k g_c`
/// and `dmask_k = p_k (v_k - sum_j p_j v_j)` with `v_k = sum_c 8 flow_c(k) g_c`.
pub fn convex_upsample<F: Float>(flow: &Var<F>, mask: &Var<F>) -> Var<F> {
    let s = flow.shape().to_vec();
    let (n, c, h, w) = (s[0], s[1], s[2], s[3]);
    assert!(
        mask.shape() == [n, TAPS * UP * UP, h, w],
        "convex_upsample: mask {:?} does not match flow {s:?} (want [{n}, 576, {h}, {w}])",
        mask.shape()
    );
    let geom = Geom { c, h, w };
    let flow_v = flow.value().as_standard_layout().into_owned();
    let weights = softmax_weights(mask.value().as_standard_layout().into_owned(), n);
    // Work is split by rows of the coarse map (not only by image), so a batch of one uses
    // every core. Every inner loop runs along a row of a coarse plane, so it vectorizes.
    let (small, big) = (c * h * w, c * h * w * UP * UP);
    let mut out = vec![F::zero(); n * big];
    let (flow_s, p) = (flow_v.as_slice().expect("standard"), weights.view());
    out.par_chunks_mut(UP * UP * w)
        .enumerate()
        .for_each(|(i, rows)| {
            let (img, ch, y) = (i / (c * h), i / h % c, i % h);
            let p = p.index_axis(Axis(0), img);
            let p = p.as_slice().expect("standard layout");
            let flow = &flow_s[(img * c + ch) * h * w..][..h * w];
            geom.forward_rows(flow, p, y, rows);
        });
    let out = ArrayD::from_shape_vec(IxDyn(&[n, c, UP * h, UP * w]), out).expect("sizes");
    Var::from_op("convex_upsample", out, &[flow, mask], move |g, need| {
        let g = g.as_standard_layout();
        let g = geom.sub_pixel_major(g.as_slice().expect("standard layout"), n);
        let flow = flow_v.as_slice().expect("standard");
        let p = weights.view();
        let plane = h * w;
        let dflow = need[0].then(|| {
            let mut dflow = vec![F::zero(); n * small];
            dflow.par_chunks_mut(plane).enumerate().for_each(|(i, d)| {
                let p = p.index_axis(Axis(0), i / c);
                let p = p.as_slice().expect("standard layout");
                geom.flow_grad(p, &g[i * UP * UP * plane..][..UP * UP * plane], d);
            });
            ArrayD::from_shape_vec(IxDyn(&[n, c, h, w]), dflow).expect("sizes")
        });
        let dmask = need[1].then(|| {
            let mut dmask = Array4::<F>::zeros((n, TAPS, UP * UP, plane));
            dmask
                .axis_iter_mut(Axis(2))
                .into_par_iter()
                .enumerate()
                .for_each(|(sub, mut dm)| {
                    for img in 0..n {
                        let flow = &flow[img * small..][..small];
                        let g = &g[img * big..][..big];
                        let p = p.index_axis(Axis(0), img);
                        let dm = dm.index_axis_mut(Axis(0), img);
                        geom.mask_grad(flow, g, &p, sub, dm);
                    }
                });
            let shape = IxDyn(&[n, TAPS * UP * UP, h, w]);
            dmask.into_shape_with_order(shape).expect("sizes")
        });
        vec![dflow, dmask]
    })
}

/// One image's sizes: flow channels and the coarse map.
#[derive(Clone, Copy)]
struct Geom {
    c: usize,
    h: usize,
    w: usize,
}

/// Softmax over the 9 taps of every (sub-pixel, coarse pixel): `[n, 9, 64 H W]`, the mask's
/// layout with its channels split into (tap, sub-pixel). Computed a chunk of positions at a
/// time, for all 9 taps together, so that every loop runs along contiguous memory.
fn softmax_weights<F: Float>(mask: ArrayD<F>, n: usize) -> Array3<F> {
    let per_tap = mask.len() / (n * TAPS).max(1);
    let mut p = mask
        .into_shape_with_order((n, TAPS, per_tap))
        .expect("standard layout");
    p.axis_chunks_iter_mut(Axis(2), SOFTMAX_CHUNK)
        .into_par_iter()
        .for_each(|mut chunk| {
            let len = chunk.shape()[2];
            let (mut max, mut sum, mut shifted) = (
                vec![F::neg_infinity(); len],
                vec![F::zero(); len],
                vec![F::zero(); len],
            );
            for mut taps in chunk.outer_iter_mut() {
                max.fill(F::neg_infinity());
                sum.fill(F::zero());
                for row in taps.outer_iter() {
                    let row = row.to_slice().expect("contiguous row");
                    max.iter_mut().zip(row).for_each(|(m, &v)| *m = m.max(v));
                }
                for mut row in taps.outer_iter_mut() {
                    let row = row.as_slice_mut().expect("contiguous row");
                    shifted
                        .iter_mut()
                        .zip(row.iter().zip(&max))
                        .for_each(|(s, (&v, &m))| *s = v - m);
                    F::exp_into(&shifted, row);
                    sum.iter_mut().zip(row.iter()).for_each(|(s, &e)| *s += e);
                }
                for mut row in taps.outer_iter_mut() {
                    let row = row.as_slice_mut().expect("contiguous row");
                    row.iter_mut().zip(&sum).for_each(|(e, &s)| *e /= s);
                }
            }
        });
    p
}

/// Positions per task of [`softmax_weights`].
const SOFTMAX_CHUNK: usize = 4096;

impl Geom {
    /// Tap `k`'s offset `(dy, dx) + 1`, in `F.unfold` order.
    fn tap(k: usize) -> (usize, usize) {
        (k / 3, k % 3)
    }

    /// The columns `lo..hi` of a row of `w` whose neighbour `x + dx - 1` is in the row too.
    fn inside_columns(dx: usize, w: usize) -> (usize, usize) {
        (usize::from(dx == 0), w - usize::from(dx == 2))
    }

    /// `dst[x] += a[x] * b[x + dx - 1]` over the `x` whose neighbour `x + dx - 1` is in the row.
    fn shifted_mul_add<F: Float>(dst: &mut [F], a: &[F], b: &[F], dx: usize) {
        let (lo, hi) = Self::inside_columns(dx, dst.len());
        let b = &b[lo + dx - 1..hi + dx - 1];
        for ((d, &a), &b) in dst[lo..hi].iter_mut().zip(&a[lo..hi]).zip(b) {
            *d += a * b;
        }
    }

    /// Output rows `8y .. 8y + 8` of one channel: `out = 8 sum_k p_k flow(neighbour k)`.
    /// `flow` is the channel's coarse plane, `p` the image's softmax weights `[9, 64, H W]`.
    fn forward_rows<F: Float>(&self, flow: &[F], p: &[F], y: usize, rows: &mut [F]) {
        let (plane, w) = (self.h * self.w, self.w);
        let eight = F::from(UP as f64).expect("8");
        let mut acc = vec![F::zero(); w];
        for sub in 0..UP * UP {
            acc.fill(F::zero());
            for k in 0..TAPS {
                let (dy, dx) = Self::tap(k);
                let Some(yy) = (y + dy).checked_sub(1).filter(|&v| v < self.h) else {
                    continue;
                };
                let pk = &p[(k * UP * UP + sub) * plane + y * w..][..w];
                Self::shifted_mul_add(&mut acc, pk, &flow[yy * w..][..w], dx);
            }
            let row = &mut rows[sub / UP * UP * w..][..UP * w];
            for (x, &a) in acc.iter().enumerate() {
                row[UP * x + sub % UP] = eight * a;
            }
        }
    }

    /// The output gradient `[n, c, 8H, 8W]` sub-pixel major, `[n, c, 64, H W]`: element
    /// `(sub, y w + x)` of a channel is full-resolution pixel `(8y + sub / 8, 8x + sub % 8)`.
    fn sub_pixel_major<F: Float>(&self, g: &[F], n: usize) -> Vec<F> {
        let (plane, w) = (self.h * self.w, self.w);
        let mut out = vec![F::zero(); g.len()];
        out.par_chunks_mut(plane).enumerate().for_each(|(i, dst)| {
            let (chan, sub) = (i / (UP * UP), i % (UP * UP));
            let src = &g[chan * UP * UP * plane..][..UP * UP * plane];
            for (y, d) in dst.chunks_exact_mut(w).enumerate() {
                let row = &src[(UP * y + sub / UP) * UP * w + sub % UP..];
                for (x, d) in d.iter_mut().enumerate() {
                    *d = row[UP * x];
                }
            }
        });
        debug_assert_eq!(out.len(), n * self.c * UP * UP * plane);
        out
    }

    /// One channel's flow gradient: `v_k(at) = sum_sub p_k(sub, at) g(sub, at)`, and
    /// `dflow(neighbour k of at) += 8 v_k(at)`. `g` is the channel's `[64, H W]` gradient.
    fn flow_grad<F: Float>(&self, p: &[F], g: &[F], dflow: &mut [F]) {
        let (plane, w) = (self.h * self.w, self.w);
        let eight = F::from(UP as f64).expect("8");
        let mut v = vec![F::zero(); plane];
        for k in 0..TAPS {
            v.fill(F::zero());
            for sub in 0..UP * UP {
                let pk = &p[(k * UP * UP + sub) * plane..][..plane];
                let gs = &g[sub * plane..][..plane];
                v.iter_mut()
                    .zip(pk.iter().zip(gs))
                    .for_each(|(v, (&p, &g))| *v += p * g);
            }
            // v_k(at) goes to at's neighbour (y + dy - 1, x + dx - 1): that row, shifted.
            let (dy, dx) = Self::tap(k);
            for y in 0..self.h {
                let Some(yy) = (y + dy).checked_sub(1).filter(|&v| v < self.h) else {
                    continue;
                };
                let (lo, hi) = Self::inside_columns(dx, w);
                let dst = &mut dflow[yy * w + lo + dx - 1..][..hi - lo];
                let src = &v[y * w + lo..y * w + hi];
                dst.iter_mut().zip(src).for_each(|(d, &s)| *d += eight * s);
            }
        }
    }

    /// Sub-pixel `sub`'s mask gradient `dm` `[9, H W]` of one image: with
    /// `v_k = sum_c 8 flow_c(neighbour k) g_c`, the softmax backward `p_k (v_k - sum_j p_j v_j)`.
    /// `g` is the image's sub-pixel-major gradient, `p` its softmax weights.
    fn mask_grad<F: Float>(
        &self,
        flow: &[F],
        g: &[F],
        p: &ArrayView2<F>,
        sub: usize,
        mut dm: ArrayViewMut2<F>,
    ) {
        let (plane, w) = (self.h * self.w, self.w);
        let eight = F::from(UP as f64).expect("8");
        let mut mean = vec![F::zero(); plane];
        for k in 0..TAPS {
            let mut vk = dm.index_axis_mut(Axis(0), k);
            let vk = vk.as_slice_mut().expect("contiguous row");
            let (dy, dx) = Self::tap(k);
            for ch in 0..self.c {
                let (f, gc) = (
                    &flow[ch * plane..][..plane],
                    &g[(ch * UP * UP + sub) * plane..],
                );
                for y in 0..self.h {
                    let Some(yy) = (y + dy).checked_sub(1).filter(|&v| v < self.h) else {
                        continue;
                    };
                    let dst = &mut vk[y * w..][..w];
                    Self::shifted_mul_add(dst, &gc[y * w..][..w], &f[yy * w..][..w], dx);
                }
            }
            let pk = &p.row(k).to_slice().expect("contiguous")[sub * plane..][..plane];
            vk.iter_mut()
                .zip(pk.iter().zip(mean.iter_mut()))
                .for_each(|(v, (&p, m))| {
                    *v = eight * *v;
                    *m += p * *v;
                });
        }
        for k in 0..TAPS {
            let pk = &p.row(k).to_slice().expect("contiguous")[sub * plane..][..plane];
            let mut dk = dm.index_axis_mut(Axis(0), k);
            let dk = dk.as_slice_mut().expect("contiguous row");
            dk.iter_mut()
                .zip(pk.iter().zip(&mean))
                .for_each(|(d, (&p, &m))| *d = p * (*d - m));
        }
    }
}

/// `upflow8`: `8 * F.interpolate(flow, (8H, 8W), mode='bilinear', align_corners=True)`.
pub fn upflow8<F: Float>(flow: &Var<F>) -> Var<F> {
    let s = flow.shape();
    flow.resize_bilinear(8 * s[2], 8 * s[3], true)
        .mul_scalar(8.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::Tape;

    /// RAFT's composition (see [`convex_upsample`]).
    fn composed(flow: &Var<f64>, mask: &Var<f64>) -> Var<f64> {
        let s = flow.shape().to_vec();
        let (n, h, w) = (s[0], s[2], s[3]);
        let mask = mask.reshape(&[n, 1, 9, 8, 8, h, w]).softmax(2);
        let up = flow
            .mul_scalar(8.0)
            .unfold((3, 3), (1, 1))
            .reshape(&[n, 2, 9, 1, 1, h, w]);
        mask.mul(&up)
            .sum_axes(&[2], false)
            .permute(&[0, 1, 4, 2, 5, 3])
            .reshape(&[n, 2, 8 * h, 8 * w])
    }

    /// Same values and gradients as RAFT's composition, and gradients match finite differences.
    #[test]
    fn convex_upsample_matches_raft_composition() {
        let flow = random_input(&[2, 2, 3, 4], 31);
        let mask = random_input(&[2, 576, 3, 4], 32).mapv(|v| 3.0 * v);
        let seed = random_input(&[2, 2, 24, 32], 33);
        let run = |f: fn(&Var<f64>, &Var<f64>) -> Var<f64>| {
            let tape = Tape::new();
            let (fv, mv) = (tape.leaf(flow.clone()), tape.leaf(mask.clone()));
            let y = f(&fv, &mv);
            let grads = y.backward_with(seed.clone());
            let (df, dm) = (
                grads.get(&fv).unwrap().clone(),
                grads.get(&mv).unwrap().clone(),
            );
            (y.value().clone(), df, dm)
        };
        let (y1, df1, dm1) = run(convex_upsample);
        let (y2, df2, dm2) = run(composed);
        for (a, b) in [(&y1, &y2), (&df1, &df2), (&dm1, &dm2)] {
            assert_eq!(a.shape(), b.shape());
            let err = (a - b).mapv(f64::abs).fold(0.0, |m: f64, &v| m.max(v));
            assert!(err < 1e-12, "fused vs composed differ by {err}");
        }
        let (flow, mask) = (
            random_input(&[1, 2, 2, 2], 34),
            random_input(&[1, 576, 2, 2], 35),
        );
        gradcheck("convex_upsample", &[flow, mask], |v| {
            convex_upsample(&v[0], &v[1])
        });
    }
}
