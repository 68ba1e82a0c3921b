//! RAFT's flow upsampling from 1/8 resolution: convex upsampling (`RAFT.upsample_flow`,
//! paper Sec. 3.3) and the bilinear `upflow8` used by raft-small.

use ndarray::{s, Array3, ArrayD, ArrayView1, ArrayView3, ArrayViewMut1, Axis, IxDyn, Zip};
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
    // every core: forward and the flow gradient write one output row each, the mask
    // gradient one lane of taps each.
    let (small, big) = (c * h * w, c * h * w * UP * UP);
    let mut out = vec![F::zero(); n * big];
    let (flow_s, p) = (flow_v.as_slice().expect("standard"), weights.view());
    out.par_chunks_mut(UP * UP * w)
        .enumerate()
        .for_each(|(i, rows)| {
            let (img, ch, y) = (i / (c * h), i / h % c, i % h);
            geom.forward_row(&flow_s[img * small..][..small], &p, img, ch, y, rows);
        });
    let out = ArrayD::from_shape_vec(IxDyn(&[n, c, UP * h, UP * w]), out).expect("sizes");
    Var::from_op("convex_upsample", out, &[flow, mask], move |g, need| {
        let g = g.as_standard_layout();
        let g = g.as_slice().expect("standard");
        let flow = flow_v.as_slice().expect("standard");
        let p = weights.view();
        let mut dflow = vec![F::zero(); n * small];
        if need[0] {
            dflow.par_chunks_mut(w).enumerate().for_each(|(i, row)| {
                let (img, ch, y) = (i / (c * h), i / h % c, i % h);
                geom.flow_grad_row(&p, &g[img * big..][..big], img, ch, y, row);
            });
        }
        let dmask = need[1].then(|| {
            let mut dmask = Array3::<F>::zeros((n, TAPS, UP * UP * h * w));
            Zip::indexed(dmask.lanes_mut(Axis(1)))
                .and(p.lanes(Axis(1)))
                .par_for_each(|(img, s), dm, pk| {
                    let flow = &flow[img * small..][..small];
                    geom.mask_grad_lane(flow, &g[img * big..][..big], s, pk, dm);
                });
            dmask.into_shape_with_order(IxDyn(&[n, TAPS * UP * UP, h, w]))
        });
        vec![
            need[0].then(|| ArrayD::from_shape_vec(IxDyn(&[n, c, h, w]), dflow).expect("sizes")),
            dmask.map(|d| d.expect("sizes")),
        ]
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
/// layout with its channels split into (tap, sub-pixel).
fn softmax_weights<F: Float>(mask: ArrayD<F>, n: usize) -> Array3<F> {
    let per_tap = mask.len() / (n * TAPS).max(1);
    let mut p = mask
        .into_shape_with_order((n, TAPS, per_tap))
        .expect("standard layout");
    Zip::from(p.lanes_mut(Axis(1))).par_for_each(|mut lane| {
        let max = lane.fold(F::neg_infinity(), |m, &v| m.max(v));
        lane.mapv_inplace(|v| (v - max).exp());
        let sum = lane.sum();
        lane.mapv_inplace(|v| v / sum);
    });
    p
}

impl Geom {
    /// The coarse neighbour of `(y, x)` at tap `k` (`F.unfold` order), if inside the map.
    fn neighbour(&self, k: usize, y: usize, x: usize) -> Option<usize> {
        let yy = (y + k / 3).checked_sub(1).filter(|&v| v < self.h)?;
        let xx = (x + k % 3).checked_sub(1).filter(|&v| v < self.w)?;
        Some(yy * self.w + xx)
    }

    /// Index of sub-pixel `sub = 8 i + j` of coarse pixel `at` in one full-resolution
    /// channel: `(8y + i) 8w + 8x + j`.
    fn fine(&self, sub: usize, at: usize) -> usize {
        let (y, x) = (at / self.w, at % self.w);
        (UP * y + sub / UP) * UP * self.w + UP * x + sub % UP
    }

    /// Output rows `8y .. 8y + 8` of channel `ch`: `out = sum_k 8 p_k flow(neighbour k)`.
    fn forward_row<F: Float>(
        &self,
        flow: &[F],
        p: &ArrayView3<F>,
        img: usize,
        ch: usize,
        y: usize,
        rows: &mut [F],
    ) {
        let plane = self.h * self.w;
        let eight = F::from(UP as f64).expect("8");
        for x in 0..self.w {
            let at = y * self.w + x;
            for k in 0..TAPS {
                let Some(nb) = self.neighbour(k, y, x) else {
                    continue;
                };
                let f = eight * flow[ch * plane + nb];
                let pk = p.slice(s![img, k, ..]);
                let pk = pk.as_slice().expect("standard layout");
                for (i, out_row) in rows.chunks_exact_mut(UP * self.w).enumerate() {
                    let out = &mut out_row[UP * x..][..UP];
                    let pk = &pk[i * UP * plane + at..];
                    for (j, o) in out.iter_mut().enumerate() {
                        *o += pk[j * plane] * f;
                    }
                }
            }
        }
    }

    /// Row `y` of `dflow` channel `ch`, gathered: coarse pixel `nb` is tap `k` of the pixel
    /// `at` on its opposite side (tap `8 - k` of `nb` is `at`), so
    /// `dflow(nb) = sum_k sum_sub 8 p_k(sub, at) g(sub, at)`.
    fn flow_grad_row<F: Float>(
        &self,
        p: &ArrayView3<F>,
        g: &[F],
        img: usize,
        ch: usize,
        y: usize,
        row: &mut [F],
    ) {
        let (plane, big) = (self.h * self.w, self.h * self.w * UP * UP);
        let eight = F::from(UP as f64).expect("8");
        let g = &g[ch * big..][..big];
        for (x, d) in row.iter_mut().enumerate() {
            let mut acc = F::zero();
            for k in 0..TAPS {
                let Some(at) = self.neighbour(TAPS - 1 - k, y, x) else {
                    continue;
                };
                let pk = p.slice(s![img, k, ..]);
                let pk = pk.as_slice().expect("standard layout");
                let o = self.fine(0, at);
                for i in 0..UP {
                    let g = &g[o + i * UP * self.w..][..UP];
                    let pk = &pk[i * UP * plane + at..];
                    for (j, &gj) in g.iter().enumerate() {
                        acc += pk[j * plane] * gj;
                    }
                }
            }
            *d = eight * acc;
        }
    }

    /// The mask gradient of one (sub-pixel, coarse pixel) `s`: with
    /// `v_k = sum_c 8 flow_c(neighbour k) g_c`, the softmax backward `p_k (v_k - sum_j p_j v_j)`.
    fn mask_grad_lane<F: Float>(
        &self,
        flow: &[F],
        g: &[F],
        s: usize,
        p: ArrayView1<F>,
        mut dm: ArrayViewMut1<F>,
    ) {
        let (plane, big) = (self.h * self.w, self.h * self.w * UP * UP);
        let (sub, at) = (s / plane, s % plane);
        let (y, x, o) = (at / self.w, at % self.w, self.fine(sub, at));
        let eight = F::from(UP as f64).expect("8");
        for k in 0..TAPS {
            dm[k] = self.neighbour(k, y, x).map_or(F::zero(), |nb| {
                (0..self.c)
                    .map(|ch| eight * flow[ch * plane + nb] * g[ch * big + o])
                    .sum()
            });
        }
        let mean = (0..TAPS).map(|k| p[k] * dm[k]).sum::<F>();
        for k in 0..TAPS {
            dm[k] = p[k] * (dm[k] - mean);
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
