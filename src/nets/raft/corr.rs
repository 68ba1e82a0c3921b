//! RAFT's correlation block (`core/corr.py`): the all-pairs volume
//! `corr(p, q) = <f1(p), f2(q)> / sqrt(C)`, a pyramid of `levels` 2x2 average poolings over
//! `q`, and the lookup of a `(2r+1)^2` window around `coords / 2^l` at every level by bilinear
//! sampling (`F.grid_sample(align_corners=True)`, zeros outside).
//!
//! [`OnTheFlyCorr`](super::OnTheFlyCorr) is RAFT's `alternate_corr`: since pooling and
//! bilinear sampling are linear,
//! `lookup(pool_l(corr))(p, x) = <f1(p), bilinear(pool_l(f2), x)> / sqrt(C)`, so the lookup is
//! computed from the pooled feature maps without ever storing the `(HW)^2` volume.
//!
//! Reference quirks reproduced: the window offset `delta[a][c] = (dy_a, dx_c)` is *added to
//! (x, y)* (`torch.meshgrid(dy, dx)` stacked as `(x, y)`), so channel `a * (2r+1) + c` samples
//! at `(x + a - r, y + c - r)`; positions go through the pixel -> [-1, 1] -> pixel round trip of
//! `bilinear_sampler` + `grid_sample`. A pyramid level of width or height 1 makes that
//! normalisation divide by zero, so PyTorch samples NaN/inf positions and returns 0: we return 0
//! too. A level of size 0 (feature maps smaller than `2^(levels-1)`, where PyTorch's
//! `avg_pool2d` raises) is likewise all zeros.

use ndarray::{Array3, ArrayD, Axis, IxDyn};
use rayon::prelude::*;

use crate::autograd::ops::bilinear_taps;
use crate::autograd::{Float, Var};

/// The pixel position `grid_sample` samples for `(px, py)`, through RAFT's normalisation.
fn unnormalized<F: Float>(px: F, py: F, hl: usize, wl: usize) -> (F, F) {
    let one = F::one();
    let half_w = (F::cast(wl as f64) - one) / F::cast(2.0);
    let half_h = (F::cast(hl as f64) - one) / F::cast(2.0);
    // bilinear_sampler: 2 * x / (W - 1) - 1; grid_sample (CPU): (g + 1) * ((W - 1) / 2)
    let gx = F::cast(2.0) * px / (F::cast(wl as f64) - one) - one;
    let gy = F::cast(2.0) * py / (F::cast(hl as f64) - one) - one;
    ((gx + one) * half_w, (gy + one) * half_h)
}

/// Four bilinear taps (flat index in the plane, weight); out-of-bounds taps have weight 0.
fn taps<F: Float>(px: F, py: F, hl: usize, wl: usize) -> [(usize, F); 4] {
    let (ix, iy) = unnormalized(px, py, hl, wl);
    bilinear_taps(ix, iy, hl, wl).map(|t| t.map_or((0, F::zero()), |t| (t.index, t.weight)))
}

/// Geometry of one lookup: query grid `[b, h, w]`, level `[hl, wl]`, radius, level scale.
/// One query's window: its top-left corner and the bilinear weights all its elements share.
#[derive(Clone, Copy, Debug)]
pub(super) struct Window<F> {
    x0: isize,
    y0: isize,
    wx: F,
    wy: F,
}

impl<F: Float> Window<F> {
    /// Calls `f(element, [(corner, weight); 4])` for every window element of a `side x side`
    /// window on an `hl x wl` plane; corners outside it are left out.
    fn for_each(&self, side: usize, hl: usize, wl: usize, mut f: impl FnMut(usize, usize, F)) {
        let one = F::one();
        let weights = [
            (0, 0, (one - self.wx) * (one - self.wy)),
            (1, 0, self.wx * (one - self.wy)),
            (0, 1, (one - self.wx) * self.wy),
            (1, 1, self.wx * self.wy),
        ];
        let inside = |v: isize, len: usize| usize::try_from(v).ok().filter(|&v| v < len);
        for a in 0..side {
            for c in 0..side {
                for &(dx, dy, wt) in &weights {
                    let x = inside(self.x0 + (a + dx) as isize, wl);
                    let y = inside(self.y0 + (c + dy) as isize, hl);
                    if let (Some(x), Some(y)) = (x, y) {
                        f(a * side + c, y * wl + x, wt);
                    }
                }
            }
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Lookup {
    pub(super) b: usize,
    pub(super) h: usize,
    pub(super) w: usize,
    pub(super) hl: usize,
    pub(super) wl: usize,
    pub(super) r: usize,
    pub(super) level: usize,
}

impl Lookup {
    fn side(&self) -> usize {
        2 * self.r + 1
    }
    pub(super) fn k(&self) -> usize {
        self.side() * self.side()
    }
    /// Query `n = (bi * h + y) * w + x`'s position at this level, `coords / 2^level`.
    fn query<F: Float>(&self, coords: &[F], n: usize) -> (F, F) {
        let hw = self.h * self.w;
        let (bi, p) = (n / hw, n % hw);
        let scale = F::cast(0.5f64.powi(self.level as i32));
        let cx = coords[(bi * 2) * hw + p] * scale;
        let cy = coords[(bi * 2 + 1) * hw + p] * scale;
        (cx, cy)
    }
    /// The taps of window element `kk` for query `n`.
    pub(super) fn taps_of<F: Float>(&self, coords: &[F], n: usize, kk: usize) -> [(usize, F); 4] {
        if self.hl == 0 || self.wl == 0 {
            return [(0, F::zero()); 4];
        }
        let (cx, cy) = self.query(coords, n);
        let r = self.r as f64;
        let (a, c) = ((kk / self.side()) as f64, (kk % self.side()) as f64);
        taps(cx + F::cast(a - r), cy + F::cast(c - r), self.hl, self.wl)
    }
    /// The bilinear window of query `n`: every window element is the query position shifted by
    /// whole pixels, so all share one set of weights (`wx`, `wy`) and one corner `(x0, y0)`.
    /// Normalising once per query instead of once per element took the lookup from 8% to 4% of
    /// raft inference at 368x496 (`FOCUSFLOW_PROFILE=1 focusflow bench model`). Window element
    /// `kk = a (2r + 1) + c` is at `x0 + a`, `y0 + c` (RAFT's swapped meshgrid: the first window
    /// axis moves along x).
    pub(super) fn window<F: Float>(&self, coords: &[F], n: usize) -> Option<Window<F>> {
        if self.hl == 0 || self.wl == 0 {
            return None;
        }
        let (cx, cy) = self.query(coords, n);
        let r = F::cast(self.r as f64);
        let (ix, iy) = unnormalized(cx - r, cy - r, self.hl, self.wl);
        let (x0, y0) = (ix.floor(), iy.floor());
        Some(Window {
            x0: x0.to_isize().unwrap_or(isize::MIN / 2),
            y0: y0.to_isize().unwrap_or(isize::MIN / 2),
            wx: ix - x0,
            wy: iy - y0,
        })
    }
    /// The `[b, k, h, w]` lookup whose window values for query `n` `fill(n, row)` adds into
    /// a zeroed row of `k`. Each task takes a run of [`QUERIES`] pixels and writes every plane
    /// of it, so the planes are written along their rows (writing all rows first and then
    /// transposing them read the rows `k` elements apart).
    pub(super) fn gather_nchw<F: Float>(self, fill: impl Fn(usize, &mut [F]) + Sync) -> ArrayD<F> {
        let (hw, k) = (self.h * self.w, self.k());
        let mut out = Array3::<F>::zeros((self.b, k, hw));
        out.axis_chunks_iter_mut(Axis(2), QUERIES)
            .into_par_iter()
            .enumerate()
            .for_each(|(chunk, mut planes)| {
                let mut row = vec![F::zero(); k];
                for bi in 0..self.b {
                    for j in 0..planes.shape()[2] {
                        row.fill(F::zero());
                        fill(bi * hw + chunk * QUERIES + j, &mut row);
                        for (kk, &v) in row.iter().enumerate() {
                            planes[[bi, kk, j]] = v;
                        }
                    }
                }
            });
        let shape = IxDyn(&[self.b, k, self.h, self.w]);
        out.into_shape_with_order(shape).expect("lookup shape")
    }
}

/// Query pixels per task of [`Lookup::gather_nchw`].
const QUERIES: usize = 64;

pub(super) fn coords_vec<F: Float>(coords: &ArrayD<F>, op: &str) -> (Vec<F>, usize, usize, usize) {
    let s = coords.shape();
    assert!(
        s.len() == 4 && s[1] == 2,
        "{op}: coords must be [B, 2, H, W], got {s:?}"
    );
    (coords.iter().copied().collect(), s[0], s[2], s[3])
}

/// Looks up level `level` (`[B*H*W, hl, wl]`, or `[B*H*W, 1, hl, wl]` as PyTorch keeps it;
/// already pooled `level` times) of the all-pairs pyramid around `coords` (`[B, 2, H, W]`,
/// pixels, not differentiated: RAFT detaches it). Returns `[B, (2r+1)^2, H, W]`; the gradient
/// flows to the volume.
pub fn lookup_level<F: Float>(corr: &Var<F>, coords: &ArrayD<F>, level: usize, r: usize) -> Var<F> {
    let (cv, b, h, w) = coords_vec(coords, "corr_lookup");
    let s = corr.shape().to_vec();
    let plane_dims = match s.len() {
        3 => Some((s[1], s[2])),
        4 if s[1] == 1 => Some((s[2], s[3])),
        _ => None,
    };
    let Some((hl, wl)) = plane_dims.filter(|_| s[0] == b * h * w) else {
        panic!(
            "corr_lookup: volume {s:?} does not match coords {:?}",
            coords.shape()
        )
    };
    let g = Lookup {
        b,
        h,
        w,
        hl,
        wl,
        r,
        level,
    };
    let plane = g.hl * g.wl;
    let vol = corr.value_rc();
    let vs = vol
        .as_slice()
        .expect("corr_lookup: volume must be standard layout");
    let k = g.k();
    let side = 2 * r + 1;
    let out = g.gather_nchw(|n, row| {
        let pl = &vs[n * plane..(n + 1) * plane];
        if let Some(window) = g.window(&cv, n) {
            window.for_each(side, g.hl, g.wl, |kk, i, wt| row[kk] += pl[i] * wt);
        }
    });
    Var::from_op("corr_lookup", out, &[corr], move |gout, _| {
        let gs = gout.as_standard_layout();
        let gs = gs.as_slice().expect("standard layout");
        let hw = g.h * g.w;
        let mut grad = vec![F::zero(); g.b * hw * plane];
        grad.par_chunks_mut(plane).enumerate().for_each(|(n, gp)| {
            let (bi, p) = (n / hw, n % hw);
            if let Some(window) = g.window(&cv, n) {
                window.for_each(side, g.hl, g.wl, |kk, i, wt| {
                    gp[i] += gs[(bi * k + kk) * hw + p] * wt
                });
            }
        });
        vec![Some(
            ArrayD::from_shape_vec(IxDyn(&s), grad).expect("shape"),
        )]
    })
}

/// The all-pairs correlation pyramid (`CorrBlock`).
pub struct CorrPyramid<F: Float> {
    levels: Vec<Var<F>>,
    radius: usize,
}

impl<F: Float> CorrPyramid<F> {
    /// Builds `corr = fmap1^T fmap2 / sqrt(C)` (one batched GEMM) and `levels - 1` poolings.
    pub fn new(fmap1: &Var<F>, fmap2: &Var<F>, levels: usize, radius: usize) -> Self {
        let s = fmap1.shape().to_vec();
        assert_eq!(s, fmap2.shape(), "CorrPyramid: fmap shapes differ");
        let (b, c, h, w) = (s[0], s[1], s[2], s[3]);
        let f2 = fmap2.reshape(&[b, c, h * w]);
        // The 1/sqrt(C) scale goes on fmap1 (C x HW) rather than on the (HW)^2 volume: the
        // same product up to rounding, on 1/HW of the elements.
        let f1 = fmap1
            .mul_scalar(1.0 / (c as f64).sqrt())
            .reshape(&[b, c, h * w])
            .transpose(1, 2);
        let mut cur = f1.matmul_reshaped(&f2, &[b * h * w, 1, h, w]);
        let mut out = Vec::with_capacity(levels);
        for l in 0..levels {
            if l > 0 {
                let (hl, wl) = (cur.shape()[2], cur.shape()[3]);
                cur = if hl >= 2 && wl >= 2 {
                    cur.avg_pool2d((2, 2), (2, 2))
                } else {
                    Var::constant(ArrayD::zeros(IxDyn(&[b * h * w, 1, hl / 2, wl / 2])))
                };
            }
            out.push(cur.clone());
        }
        CorrPyramid {
            levels: out,
            radius,
        }
    }

    /// Level `l` as `[B*H*W, 1, hl, wl]` (as PyTorch's `corr_pyramid[l]`).
    pub fn level(&self, l: usize) -> Var<F> {
        self.levels[l].clone()
    }

    /// `corr_fn(coords)`: `[B, levels * (2r+1)^2, H, W]`.
    pub fn lookup(&self, coords: &ArrayD<F>) -> Var<F> {
        let parts: Vec<Var<F>> = (0..self.levels.len())
            .map(|l| lookup_level(&self.levels[l], coords, l, self.radius))
            .collect();
        Var::concat(&parts.iter().collect::<Vec<_>>(), 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};

    fn coords(b: usize, h: usize, w: usize, seed: u64) -> ArrayD<f64> {
        // away from integer positions so the bilinear weights are smooth in the volume
        let noise = random_input(&[b, 2, h, w], seed);
        ArrayD::from_shape_fn(IxDyn(&[b, 2, h, w]), |ix| {
            let base = if ix[1] == 0 { ix[3] } else { ix[2] } as f64;
            base + 1.7 * noise[&ix] + 0.31
        })
    }

    #[test]
    fn corr_lookup_gradient() {
        let (b, h, w) = (2, 3, 4);
        let c = coords(b, h, w, 3);
        let vol = random_input(&[b * h * w, 5, 6], 4);
        gradcheck("corr_lookup", std::slice::from_ref(&vol), |v| {
            lookup_level(&v[0], &c, 1, 2)
        });
        // the same volume with PyTorch's channel axis of 1: the same lookup and gradient shape
        let vol4 = vol
            .clone()
            .into_shape_with_order(IxDyn(&[b * h * w, 1, 5, 6]))
            .unwrap();
        let (three, four) = (Var::constant(vol), Var::constant(vol4.clone()));
        let (l3, l4) = (
            lookup_level(&three, &c, 1, 2),
            lookup_level(&four, &c, 1, 2),
        );
        assert_eq!(*l3.value(), *l4.value());
        gradcheck("corr_lookup", &[vol4], |v| lookup_level(&v[0], &c, 1, 2));
    }

    #[test]
    fn lookup_matches_direct_bilinear_and_zero_outside() {
        // volume = x + 10 y is reproduced exactly by bilinear sampling inside the plane
        let (h, w) = (2, 3);
        let vol = ArrayD::from_shape_fn(IxDyn(&[h * w, 4, 5]), |ix| (ix[2] + 10 * ix[1]) as f64);
        let c = coords(1, h, w, 9).mapv(|v| v.clamp(0.6, 1.4));
        let out = lookup_level(&Var::constant(vol), &c, 0, 1);
        let o = out.value();
        for y in 0..h {
            for x in 0..w {
                let (cx, cy) = (c[[0, 0, y, x]], c[[0, 1, y, x]]);
                for a in 0..3 {
                    for cc in 0..3 {
                        let (px, py) = (cx + a as f64 - 1.0, cy + cc as f64 - 1.0);
                        let v = o[[0, a * 3 + cc, y, x]];
                        if px >= 0.0 && py >= 0.0 && px <= 3.0 && py <= 3.0 {
                            assert!((v - (px + 10.0 * py)).abs() < 1e-9, "{v} at ({px}, {py})");
                        } else if px < -1.0 || py < -1.0 {
                            assert_eq!(v, 0.0);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn width_one_level_is_zero() {
        let vol = ArrayD::from_elem(IxDyn(&[2, 3, 1]), 1.0);
        let c = ArrayD::zeros(IxDyn(&[1, 2, 1, 2]));
        let out = lookup_level(&Var::constant(vol), &c, 0, 1);
        assert!(out.value().iter().all(|&v| v == 0.0));
    }
}
