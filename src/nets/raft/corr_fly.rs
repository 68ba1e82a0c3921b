//! RAFT's memory-light correlation (`AlternateCorrBlock`, `alternate_corr`): the pyramid
//! lookup computed on the fly from the pooled feature maps,
//! `out(p, k) = sum_j w_j <f1(p), pool_l(f2)(q_j)> / sqrt(C)` over the four bilinear taps
//! `q_j` of window element `k`, equal (up to rounding) to [`super::corr::CorrPyramid`]'s lookup
//! because pooling and bilinear sampling are linear. Memory: the pooled maps plus the
//! `[B, levels (2r+1)^2, H, W]` output, never the `(HW)^2` volume.

use ndarray::{ArrayD, IxDyn};
use rayon::prelude::*;

use super::corr::{coords_vec, Lookup};
use crate::autograd::{Float, Var};

/// `[B, C, H, W]` -> channel-last `[B, H*W, C]` as a flat vector.
fn channel_last<F: Float>(a: &ArrayD<F>) -> Vec<F> {
    let s = a.shape();
    a.view()
        .permuted_axes(IxDyn(&[0, 2, 3, 1]))
        .as_standard_layout()
        .iter()
        .copied()
        .collect::<Vec<F>>()
        .into_iter()
        .take(s.iter().product())
        .collect()
}

fn channel_first<F: Float>(v: Vec<F>, b: usize, h: usize, w: usize, c: usize) -> ArrayD<F> {
    ArrayD::from_shape_vec(IxDyn(&[b, h, w, c]), v)
        .expect("shape")
        .permuted_axes(IxDyn(&[0, 3, 1, 2]))
        .as_standard_layout()
        .into_owned()
}

fn dot<F: Float>(a: &[F], b: &[F]) -> F {
    a.iter().zip(b).fold(F::zero(), |s, (&x, &y)| s + x * y)
}

/// One level of the on-the-fly lookup: `f1` `[B, C, H, W]`, `f2l` `[B, C, hl, wl]` (fmap2
/// pooled `level` times), `coords` `[B, 2, H, W]` (not differentiated). Returns
/// `[B, (2r+1)^2, H, W]`, differentiable in both feature maps.
pub fn lookup_on_the_fly<F: Float>(
    f1: &Var<F>,
    f2l: &Var<F>,
    coords: &ArrayD<F>,
    level: usize,
    r: usize,
) -> Var<F> {
    let (cv, b, h, w) = coords_vec(coords, "corr_on_the_fly");
    let (s1, s2) = (f1.shape().to_vec(), f2l.shape().to_vec());
    assert!(
        s1 == [b, s1[1], h, w] && s2.len() == 4 && s2[0] == b && s2[1] == s1[1],
        "corr_on_the_fly: fmap1 {s1:?}, fmap2 level {s2:?}, coords {:?}",
        coords.shape()
    );
    let c = s1[1];
    let g = Lookup {
        b,
        h,
        w,
        hl: s2[2],
        wl: s2[3],
        r,
        level,
    };
    let (hw, plane, k) = (h * w, g.hl * g.wl, g.k());
    let scale = F::cast(1.0 / (c as f64).sqrt());
    let a1 = channel_last(f1.value());
    let a2 = channel_last(f2l.value());
    let out = g.gather_nchw(|n, row| {
        let q = &a1[n * c..(n + 1) * c];
        let base = (n / hw) * plane;
        for (kk, o) in row.iter_mut().enumerate() {
            let mut acc = F::zero();
            for (i, wt) in g.taps_of(&cv, n, kk) {
                if wt != F::zero() {
                    acc += wt * dot(q, &a2[(base + i) * c..(base + i + 1) * c]);
                }
            }
            *o = acc * scale;
        }
    });
    Var::from_op("corr_on_the_fly", out, &[f1, f2l], move |gout, need| {
        let gs = gout.as_standard_layout();
        let gs = gs.as_slice().expect("standard layout");
        let go = |n: usize, kk: usize| gs[((n / hw) * k + kk) * hw + n % hw] * scale;
        let g1 = need[0].then(|| {
            let mut d = vec![F::zero(); b * hw * c];
            d.par_chunks_mut(c).enumerate().for_each(|(n, dq)| {
                let base = (n / hw) * plane;
                for kk in 0..k {
                    let gv = go(n, kk);
                    for (i, wt) in g.taps_of(&cv, n, kk) {
                        if wt != F::zero() {
                            let f = &a2[(base + i) * c..(base + i + 1) * c];
                            dq.iter_mut().zip(f).for_each(|(d, &x)| *d += gv * wt * x);
                        }
                    }
                }
            });
            channel_first(d, b, h, w, c)
        });
        let g2 = need[1].then(|| {
            let mut d = vec![F::zero(); b * plane * c];
            d.par_chunks_mut(plane * c)
                .enumerate()
                .for_each(|(bi, db)| {
                    for n in bi * hw..(bi + 1) * hw {
                        let q = &a1[n * c..(n + 1) * c];
                        for kk in 0..k {
                            let gv = go(n, kk);
                            for (i, wt) in g.taps_of(&cv, n, kk) {
                                if wt != F::zero() {
                                    let dst = &mut db[i * c..(i + 1) * c];
                                    dst.iter_mut().zip(q).for_each(|(d, &x)| *d += gv * wt * x);
                                }
                            }
                        }
                    }
                });
            channel_first(d, b, g.hl, g.wl, c)
        });
        vec![g1, g2]
    })
}

/// `AlternateCorrBlock`: fmap1 plus fmap2 pooled 0..levels times.
pub struct OnTheFlyCorr<F: Float> {
    fmap1: Var<F>,
    pooled: Vec<Var<F>>,
    radius: usize,
}

impl<F: Float> OnTheFlyCorr<F> {
    pub fn new(fmap1: &Var<F>, fmap2: &Var<F>, levels: usize, radius: usize) -> Self {
        let mut pooled = vec![fmap2.clone()];
        for _ in 1..levels {
            let last = pooled.last().expect("level 0").clone();
            let s = last.shape().to_vec();
            pooled.push(if s[2] >= 2 && s[3] >= 2 {
                last.avg_pool2d((2, 2), (2, 2))
            } else {
                Var::constant(ArrayD::zeros(IxDyn(&[s[0], s[1], s[2] / 2, s[3] / 2])))
            });
        }
        OnTheFlyCorr {
            fmap1: fmap1.clone(),
            pooled,
            radius,
        }
    }

    /// `corr_fn(coords)`: `[B, levels * (2r+1)^2, H, W]`.
    pub fn lookup(&self, coords: &ArrayD<F>) -> Var<F> {
        let parts: Vec<Var<F>> = self
            .pooled
            .iter()
            .enumerate()
            .map(|(l, f2)| lookup_on_the_fly(&self.fmap1, f2, coords, l, self.radius))
            .collect();
        Var::concat(&parts.iter().collect::<Vec<_>>(), 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::nets::raft::corr::CorrPyramid;

    fn coords(b: usize, h: usize, w: usize) -> ArrayD<f64> {
        let noise = random_input(&[b, 2, h, w], 11);
        ArrayD::from_shape_fn(IxDyn(&[b, 2, h, w]), |ix| {
            (if ix[1] == 0 { ix[3] } else { ix[2] }) as f64 + 2.3 * noise[&ix] + 0.27
        })
    }

    #[test]
    fn corr_on_the_fly_gradient() {
        let c = coords(2, 3, 4);
        let f1 = random_input(&[2, 5, 3, 4], 1);
        let f2 = random_input(&[2, 5, 4, 3], 2);
        gradcheck("corr_on_the_fly", &[f1, f2], |v| {
            lookup_on_the_fly(&v[0], &v[1], &c, 1, 1)
        });
    }

    #[test]
    fn equals_all_pairs_pyramid() {
        let (b, ch, h, w) = (2, 7, 8, 11);
        let f1 = Var::constant(random_input(&[b, ch, h, w], 5));
        let f2 = Var::constant(random_input(&[b, ch, h, w], 6));
        let c = coords(b, h, w);
        let a = CorrPyramid::new(&f1, &f2, 4, 2).lookup(&c);
        let o = OnTheFlyCorr::new(&f1, &f2, 4, 2).lookup(&c);
        assert_eq!(a.shape(), o.shape());
        let err = a
            .value()
            .iter()
            .zip(o.value())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "max diff {err}");
        assert!(a.value().iter().any(|&v| v.abs() > 0.1));
    }
}
