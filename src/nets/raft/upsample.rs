//! RAFT's flow upsampling from 1/8 resolution: convex upsampling (`RAFT.upsample_flow`,
//! paper Sec. 3.3) and the bilinear `upflow8` used by raft-small.

use ndarray::{ArrayD, IxDyn};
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
    let weights = softmax_weights(&mask.value().as_standard_layout().view(), &geom);
    let mut out = vec![F::zero(); n * c * h * w * UP * UP];
    out.par_chunks_mut(c * h * w * UP * UP)
        .zip(flow_v.as_slice().expect("standard").par_chunks(c * h * w))
        .zip(weights.par_chunks(TAPS * UP * UP * h * w))
        .for_each(|((out, flow), p)| geom.forward(flow, p, out));
    let out = ArrayD::from_shape_vec(IxDyn(&[n, c, UP * h, UP * w]), out).expect("sizes");
    Var::from_op("convex_upsample", out, &[flow, mask], move |g, need| {
        let g = g.as_standard_layout();
        let g = g.as_slice().expect("standard");
        let flow = flow_v.as_slice().expect("standard");
        let mut dflow = vec![F::zero(); flow.len()];
        let mut dmask = vec![F::zero(); weights.len()];
        dflow
            .par_chunks_mut(c * h * w)
            .zip(dmask.par_chunks_mut(TAPS * UP * UP * h * w))
            .enumerate()
            .for_each(|(i, (dflow, dmask))| {
                let (small, big) = (c * h * w, c * h * w * UP * UP);
                let flow = &flow[i * small..][..small];
                let p = &weights[i * dmask.len()..][..dmask.len()];
                geom.backward(flow, p, &g[i * big..][..big], dflow, dmask);
            });
        let shape = |v: Vec<F>, s: &[usize]| ArrayD::from_shape_vec(IxDyn(s), v).expect("sizes");
        vec![
            need[0].then(|| shape(dflow, &[n, c, h, w])),
            need[1].then(|| shape(dmask, &[n, TAPS * UP * UP, h, w])),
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

/// Softmax over the 9 taps of every (sub-pixel, coarse pixel), same layout as the mask.
fn softmax_weights<F: Float>(mask: &ndarray::ArrayViewD<'_, F>, geom: &Geom) -> Vec<F> {
    let mask = mask.as_slice().expect("standard layout");
    let plane = geom.h * geom.w;
    let mut p = mask.to_vec();
    p.par_chunks_mut(TAPS * UP * UP * plane).for_each(|p| {
        for s in 0..UP * UP * plane {
            let at = |k: usize| k * UP * UP * plane + s;
            let max = (0..TAPS).map(|k| p[at(k)]).fold(F::neg_infinity(), F::max);
            let mut sum = F::zero();
            for k in 0..TAPS {
                let e = (p[at(k)] - max).exp();
                p[at(k)] = e;
                sum += e;
            }
            for k in 0..TAPS {
                p[at(k)] /= sum;
            }
        }
    });
    p
}

impl Geom {
    /// Calls `f(k, sub, coarse, neighbour)` for every tap `k` whose neighbour of coarse pixel
    /// `(y, x)` is inside the map, `sub = 8 i + j` and `out` the full-resolution index
    /// `(8y + i) 8w + 8x + j` (one channel).
    fn visit(&self, mut f: impl FnMut(usize, usize, usize, usize, usize)) {
        let (h, w) = (self.h, self.w);
        for y in 0..h {
            for x in 0..w {
                for k in 0..TAPS {
                    let (yy, xx) = ((y + k / 3).checked_sub(1), (x + k % 3).checked_sub(1));
                    let (Some(yy), Some(xx)) = (yy, xx) else {
                        continue;
                    };
                    if yy >= h || xx >= w {
                        continue;
                    }
                    for sub in 0..UP * UP {
                        let out = (UP * y + sub / UP) * UP * w + UP * x + sub % UP;
                        f(k, sub, y * w + x, yy * w + xx, out);
                    }
                }
            }
        }
    }

    /// Index of `p_k` for sub-pixel `sub` of coarse pixel `at` in the weights.
    fn weight(&self, k: usize, sub: usize, at: usize) -> usize {
        (k * UP * UP + sub) * self.h * self.w + at
    }

    fn forward<F: Float>(&self, flow: &[F], p: &[F], out: &mut [F]) {
        let (plane, big) = (self.h * self.w, self.h * self.w * UP * UP);
        let eight = F::from(UP as f64).expect("8");
        self.visit(|k, sub, at, nb, o| {
            let pk = p[self.weight(k, sub, at)] * eight;
            for ch in 0..self.c {
                out[ch * big + o] += pk * flow[ch * plane + nb];
            }
        });
    }

    fn backward<F: Float>(&self, flow: &[F], p: &[F], g: &[F], dflow: &mut [F], dmask: &mut [F]) {
        let (plane, big) = (self.h * self.w, self.h * self.w * UP * UP);
        let eight = F::from(UP as f64).expect("8");
        // v_k = sum_c 8 flow_c(k) g_c, stored in dmask; then the softmax backward in place.
        self.visit(|k, sub, at, nb, o| {
            let wi = self.weight(k, sub, at);
            let mut v = F::zero();
            for ch in 0..self.c {
                let gc = g[ch * big + o];
                v += eight * flow[ch * plane + nb] * gc;
                dflow[ch * plane + nb] += eight * p[wi] * gc;
            }
            dmask[wi] = v;
        });
        for sub in 0..UP * UP * plane {
            let at = |k: usize| k * UP * UP * plane + sub;
            let mean = (0..TAPS).map(|k| p[at(k)] * dmask[at(k)]).sum::<F>();
            for k in 0..TAPS {
                dmask[at(k)] = p[at(k)] * (dmask[at(k)] - mean);
            }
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
