//! Bilinear sampling: `F.grid_sample(mode='bilinear', padding_mode='zeros')` (RAFT's
//! correlation lookup, PWC-Net's backward warp) and `F.interpolate(mode='bilinear')`.
//! Both run in parallel over the batch (grid_sample) or the image planes (resize).

use std::rc::Rc;

use ndarray::{ArrayD, ArrayViewD, IxDyn};
use rayon::prelude::*;

use crate::autograd::{Float, Var};

/// One tap of bilinear sampling: a flat index into an `h x w` plane, its weight, and the
/// weight's derivatives with respect to the pixel coordinates `x` and `y`.
#[derive(Clone, Copy, Debug)]
pub struct Tap<F> {
    pub index: usize,
    pub weight: F,
    pub dw_dx: F,
    pub dw_dy: F,
}

/// The taps of bilinear sampling at pixel position `(x, y)`, in the order `(x0, y0)`,
/// `(x0 + 1, y0)`, `(x0, y0 + 1)`, `(x0 + 1, y0 + 1)` with `x0 = floor(x)`, `y0 = floor(y)`;
/// taps outside the plane are `None` (zeros padding: they contribute nothing, to the value or
/// to the gradients), and so are all four at a non-finite or unrepresentable position. The one
/// bilinear tap of the crate: `grid_sample`, RAFT's correlation lookup and PWC-Net's warp.
pub fn bilinear_taps<F: Float>(x: F, y: F, h: usize, w: usize) -> [Option<Tap<F>>; 4] {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (Some(x0), Some(y0)) = (x0.to_i64(), y0.to_i64()) else {
        return [None; 4];
    };
    let one = F::one();
    let corners = [
        (x0, y0, (one - fx) * (one - fy), -(one - fy), -(one - fx)),
        (x0 + 1, y0, fx * (one - fy), one - fy, -fx),
        (x0, y0 + 1, (one - fx) * fy, -fy, one - fx),
        (x0 + 1, y0 + 1, fx * fy, fy, fx),
    ];
    corners.map(|(cx, cy, weight, dw_dx, dw_dy)| {
        let inside = (0..w as i64).contains(&cx) && (0..h as i64).contains(&cy);
        inside.then(|| Tap {
            index: cy as usize * w + cx as usize,
            weight,
            dw_dx,
            dw_dy,
        })
    })
}

/// PyTorch's `grid_sampler_unnormalize`: a coordinate in [-1, 1] to a pixel position, and
/// d(pixel)/d(coordinate). `align_corners` maps -1 and 1 to the centers of the corner pixels,
/// otherwise to their outer edges.
fn unnormalize<F: Float>(coord: F, size: usize, align_corners: bool) -> (F, F) {
    let (one, two, size) = (F::one(), F::cast(2.0), F::cast(size as f64));
    if align_corners {
        ((coord + one) / two * (size - one), (size - one) / two)
    } else {
        (((coord + one) * size - one) / two, size / two)
    }
}

/// Source positions of a bilinear resize along one axis: `(i0, i1, lambda)` with
/// `value = (1 - lambda) v[i0] + lambda v[i1]`, by PyTorch's `area_pixel_compute_source_index`
/// (align_corners: `dst * (in - 1) / (out - 1)`; otherwise `(dst + 0.5) * in / out - 0.5`,
/// clamped at 0), computed in the element type as PyTorch does.
fn resize_taps<F: Float>(
    input: usize,
    output: usize,
    align_corners: bool,
) -> Vec<(usize, usize, F)> {
    let scale = if align_corners {
        if output > 1 {
            F::cast((input - 1) as f64) / F::cast((output - 1) as f64)
        } else {
            F::zero()
        }
    } else {
        F::cast(input as f64) / F::cast(output as f64)
    };
    let half = F::cast(0.5);
    (0..output)
        .map(|dst| {
            let dst = F::cast(dst as f64);
            let src = if align_corners {
                scale * dst
            } else {
                ((dst + half) * scale - half).max(F::zero())
            };
            let i0 = src.floor().to_usize().unwrap_or(0).min(input - 1);
            let i1 = (i0 + 1).min(input - 1);
            let lambda = (src - F::cast(i0 as f64)).max(F::zero()).min(F::one());
            (i0, i1, lambda)
        })
        .collect()
}

/// One mutable slice per batch element of an optional gradient buffer (`None` for each when
/// the gradient is not needed).
fn batch_chunks<F>(v: &mut Option<Vec<F>>, size: usize, n: usize) -> Vec<Option<&mut [F]>> {
    match v {
        Some(v) => v.chunks_mut(size.max(1)).map(Some).collect(),
        None => (0..n).map(|_| None).collect(),
    }
}

/// The value as a shared standard-layout buffer (no copy when it already is one).
/// `F.interpolate(x, size=(out_h, out_w), mode='bilinear', align_corners)` on an array
/// `[N, C, H, W]` without a tape (inference-time resizing of inputs, outputs and masks): the
/// forward of [`Var::resize_bilinear`].
pub fn resize_bilinear<F: Float>(
    x: &ArrayD<F>,
    out_h: usize,
    out_w: usize,
    align_corners: bool,
) -> ArrayD<F> {
    let s = x.shape();
    assert!(
        s.len() == 4 && s[2] > 0 && s[3] > 0 && out_h > 0 && out_w > 0,
        "resize_bilinear: cannot resize input shape {s:?} to {out_h}x{out_w}"
    );
    let rows: Vec<(usize, usize, F)> = resize_taps(s[2], out_h, align_corners);
    let cols: Vec<(usize, usize, F)> = resize_taps(s[3], out_w, align_corners);
    resize_forward(x.as_standard_layout().view(), &rows, &cols)
}

/// The resize of a standard-layout `[N, C, H, W]` `x` by the taps of its rows and columns.
fn resize_forward<F: Float>(
    x: ArrayViewD<'_, F>,
    rows: &[(usize, usize, F)],
    cols: &[(usize, usize, F)],
) -> ArrayD<F> {
    let s = x.shape();
    let (w, out_h, out_w) = (s[3], rows.len(), cols.len());
    let mut out = vec![F::zero(); s[0] * s[1] * out_h * out_w];
    out.par_chunks_mut(out_h * out_w)
        .zip(x.as_slice().expect("standard").par_chunks(s[2] * w))
        .for_each(|(dst, src)| {
            for (oy, &(y0, y1, ly)) in rows.iter().enumerate() {
                for (ox, &(x0, x1, lx)) in cols.iter().enumerate() {
                    let top = (F::one() - lx) * src[y0 * w + x0] + lx * src[y0 * w + x1];
                    let bottom = (F::one() - lx) * src[y1 * w + x0] + lx * src[y1 * w + x1];
                    dst[oy * out_w + ox] = (F::one() - ly) * top + ly * bottom;
                }
            }
        });
    ArrayD::from_shape_vec(IxDyn(&[s[0], s[1], out_h, out_w]), out).expect("shape")
}

fn standard_rc<F: Float>(v: &Var<F>) -> Rc<ArrayD<F>> {
    if v.value().is_standard_layout() {
        v.value_rc()
    } else {
        Rc::new(v.value().as_standard_layout().into_owned())
    }
}

impl<F: Float> Var<F> {
    /// `F.grid_sample(x, grid, mode='bilinear', padding_mode='zeros', align_corners)`:
    /// `x` is `[N, C, H, W]`, `grid` is `[N, Ho, Wo, 2]` holding `(x, y)` in [-1, 1]; the
    /// result is `[N, C, Ho, Wo]`. Gradients flow to `x` and to the sampling coordinates.
    pub fn grid_sample(&self, grid: &Var<F>, align_corners: bool) -> Var<F> {
        let (xs, gs) = (self.shape().to_vec(), grid.shape().to_vec());
        assert!(
            xs.len() == 4 && gs.len() == 4 && gs[0] == xs[0] && gs[3] == 2,
            "grid_sample: input shape {xs:?} and grid shape {gs:?} do not match"
        );
        let (n, c, h, w, ho, wo) = (xs[0], xs[1], xs[2], xs[3], gs[1], gs[2]);
        let (plane, points) = (h * w, ho * wo);
        let (x, g) = (standard_rc(self), standard_rc(grid));
        let taps_at = move |gb: &[F], p: usize| {
            let (px, sx) = unnormalize(gb[2 * p], w, align_corners);
            let (py, sy) = unnormalize(gb[2 * p + 1], h, align_corners);
            (bilinear_taps(px, py, h, w), sx, sy)
        };
        let mut out = vec![F::zero(); n * c * points];
        {
            let (xv, gv) = (
                x.as_slice().expect("standard"),
                g.as_slice().expect("standard"),
            );
            out.par_chunks_mut((c * points).max(1))
                .enumerate()
                .for_each(|(b, out)| {
                    let (xb, gb) = (&xv[b * c * plane..], &gv[b * points * 2..]);
                    for p in 0..points {
                        let (taps, _, _) = taps_at(gb, p);
                        for ch in 0..c {
                            let src = &xb[ch * plane..];
                            out[ch * points + p] = taps
                                .iter()
                                .flatten()
                                .fold(F::zero(), |s, t| s + t.weight * src[t.index]);
                        }
                    }
                });
        }
        let out = ArrayD::from_shape_vec(IxDyn(&[n, c, ho, wo]), out).expect("output shape");
        Var::from_op("grid_sample", out, &[self, grid], move |gout, need| {
            let gout = gout.as_standard_layout();
            let gout = gout.as_slice().expect("standard");
            let (xv, gv) = (
                x.as_slice().expect("standard"),
                g.as_slice().expect("standard"),
            );
            let mut gx = need[0].then(|| vec![F::zero(); n * c * plane]);
            let mut gg = need[1].then(|| vec![F::zero(); n * points * 2]);
            let per_batch: Vec<_> = batch_chunks(&mut gx, c * plane, n)
                .into_iter()
                .zip(batch_chunks(&mut gg, points * 2, n))
                .enumerate()
                .collect();
            per_batch
                .into_par_iter()
                .for_each(|(b, (mut gxb, mut ggb))| {
                    let (xb, gb) = (&xv[b * c * plane..], &gv[b * points * 2..]);
                    let go = &gout[b * c * points..];
                    for p in 0..points {
                        let (taps, sx, sy) = taps_at(gb, p);
                        let (mut dx, mut dy) = (F::zero(), F::zero());
                        for ch in 0..c {
                            let gi = go[ch * points + p];
                            for t in taps.iter().flatten() {
                                if let Some(gxb) = gxb.as_deref_mut() {
                                    gxb[ch * plane + t.index] += t.weight * gi;
                                }
                                if need[1] {
                                    let v = xb[ch * plane + t.index] * gi;
                                    dx += v * t.dw_dx;
                                    dy += v * t.dw_dy;
                                }
                            }
                        }
                        if let Some(ggb) = ggb.as_deref_mut() {
                            ggb[2 * p] = dx * sx;
                            ggb[2 * p + 1] = dy * sy;
                        }
                    }
                });
            let gx = gx.map(|v| ArrayD::from_shape_vec(IxDyn(&[n, c, h, w]), v).expect("shape"));
            let gg = gg.map(|v| ArrayD::from_shape_vec(IxDyn(&[n, ho, wo, 2]), v).expect("shape"));
            vec![gx, gg]
        })
    }

    /// `F.interpolate(x, size=(out_h, out_w), mode='bilinear', align_corners)` on
    /// `[N, C, H, W]`. The op is linear in `x`; its backward scatters with the same weights.
    pub fn resize_bilinear(&self, out_h: usize, out_w: usize, align_corners: bool) -> Var<F> {
        let s = self.shape().to_vec();
        assert!(
            s.len() == 4 && s[2] > 0 && s[3] > 0 && out_h > 0 && out_w > 0,
            "resize_bilinear: cannot resize input shape {s:?} to {out_h}x{out_w}"
        );
        let (h, w) = (s[2], s[3]);
        let rows: Vec<(usize, usize, F)> = resize_taps(h, out_h, align_corners);
        let cols: Vec<(usize, usize, F)> = resize_taps(w, out_w, align_corners);
        let out = resize_forward(standard_rc(self).view(), &rows, &cols);
        Var::from_op("resize_bilinear", out, &[self], move |g, _| {
            let g = g.as_standard_layout();
            let mut gx = vec![F::zero(); s[0] * s[1] * h * w];
            gx.par_chunks_mut(h * w)
                .zip(g.as_slice().expect("standard").par_chunks(out_h * out_w))
                .for_each(|(dst, src)| {
                    for (oy, &(y0, y1, ly)) in rows.iter().enumerate() {
                        for (ox, &(x0, x1, lx)) in cols.iter().enumerate() {
                            let gi = src[oy * out_w + ox];
                            let (top, bottom) = ((F::one() - ly) * gi, ly * gi);
                            dst[y0 * w + x0] += (F::one() - lx) * top;
                            dst[y0 * w + x1] += lx * top;
                            dst[y1 * w + x0] += (F::one() - lx) * bottom;
                            dst[y1 * w + x1] += lx * bottom;
                        }
                    }
                });
            vec![Some(ArrayD::from_shape_vec(IxDyn(&s), gx).expect("shape"))]
        })
    }
}

#[cfg(test)]
mod tests {
    use ndarray::{ArrayD, IxDyn};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::autograd::gradcheck::{gradcheck, random_input};
    use crate::autograd::Var;

    /// A grid `[n, ho, wo, 2]` whose pixel positions (some outside the `h x w` input, to
    /// exercise the zero padding) keep at least 0.05 px from integer positions, so that no
    /// finite-difference step (at most 2e-4 px here) crosses into another bilinear cell.
    fn grid_away_from_pixels(dims: [usize; 5], align: bool, seed: u64) -> ArrayD<f64> {
        let [n, ho, wo, h, w] = dims;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut coord = |size: usize| {
            let cell = rng.gen_range(-2..=size as i64) as f64;
            let p = cell + rng.gen_range(0.05..0.95);
            let size = size as f64;
            if align {
                p * 2.0 / (size - 1.0) - 1.0
            } else {
                (2.0 * p + 1.0) / size - 1.0
            }
        };
        let v: Vec<f64> = (0..n * ho * wo)
            .flat_map(|_| [coord(w), coord(h)])
            .collect();
        ArrayD::from_shape_vec(IxDyn(&[n, ho, wo, 2]), v).unwrap()
    }

    #[test]
    fn grid_sample_gradients_to_input_and_grid() {
        let x = random_input(&[2, 3, 5, 7], 51);
        for (align, seed) in [(true, 52), (false, 53)] {
            let grid = grid_away_from_pixels([2, 4, 6, 5, 7], align, seed);
            gradcheck("grid_sample", &[x.clone(), grid], |v| {
                v[0].grid_sample(&v[1], align)
            });
        }
    }

    #[test]
    fn identity_grid_reproduces_the_input() {
        let x = random_input(&[1, 2, 3, 4], 54);
        for align in [true, false] {
            let grid = ArrayD::from_shape_fn(IxDyn(&[1, 3, 4, 2]), |i| {
                let (p, size) = if i[3] == 0 { (i[2], 4.0) } else { (i[1], 3.0) };
                if align {
                    p as f64 * 2.0 / (size - 1.0) - 1.0
                } else {
                    (2.0 * p as f64 + 1.0) / size - 1.0
                }
            });
            let y = Var::constant(x.clone()).grid_sample(&Var::constant(grid), align);
            for (a, b) in y.value().iter().zip(x.iter()) {
                assert!((a - b).abs() < 1e-12, "{a} vs {b} (align_corners={align})");
            }
        }
    }

    #[test]
    fn samples_outside_are_zero_padded() {
        let x = ArrayD::from_elem(IxDyn(&[1, 1, 2, 2]), 1.0);
        // Half a pixel beyond the right edge centers (align_corners=True): half the weight.
        let grid = ArrayD::from_shape_vec(IxDyn(&[1, 1, 2, 2]), vec![2.0, -1.0, 0.0, 5.0]).unwrap();
        let y = Var::constant(x).grid_sample(&Var::constant(grid), true);
        assert_eq!(y.value().as_slice().unwrap(), &[0.5, 0.0]);
    }

    #[test]
    fn resize_gradients() {
        let x = random_input(&[2, 3, 5, 7], 55);
        for align in [true, false] {
            for (oh, ow) in [(8, 11), (3, 4), (1, 1)] {
                gradcheck("resize_bilinear", std::slice::from_ref(&x), |v| {
                    v[0].resize_bilinear(oh, ow, align)
                });
            }
        }
    }

    #[test]
    fn resize_values() {
        let x = ArrayD::from_shape_vec(IxDyn(&[1, 1, 2, 2]), vec![0.0, 1.0, 2.0, 3.0]).unwrap();
        let up = Var::constant(x.clone()).resize_bilinear(3, 3, true);
        assert_eq!(up.value()[[0, 0, 1, 1]], 1.5);
        assert_eq!(up.value()[[0, 0, 2, 1]], 2.5);
        // align_corners=False: the one output row samples source row 0.5 (the mean [1, 2] of
        // both rows); 2 -> 4 columns sample -0.25 (clamped to 0), 0.25, 0.75 and 1.25 (the
        // last pixel only).
        let up = Var::constant(x).resize_bilinear(1, 4, false);
        let row: Vec<f64> = up.value().iter().copied().collect();
        assert_eq!(row, vec![1.0, 1.25, 1.75, 2.0]);
    }

    #[test]
    fn array_resize_is_the_op_s_forward_and_pytorch_s_half_pixel_rule() {
        // F.interpolate(arange(4).view(1,1,1,4), (1, 8), bilinear, align_corners=False).
        let x = ndarray::Array4::from_shape_fn((1, 1, 1, 4), |(_, _, _, i)| i as f64).into_dyn();
        let y = super::resize_bilinear(&x, 1, 8, false);
        assert_eq!(
            y.as_slice().unwrap(),
            &[0.0, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.0]
        );
        let x = random_input(&[2, 3, 5, 7], 56);
        for align in [true, false] {
            let op = Var::constant(x.clone()).resize_bilinear(4, 9, align);
            assert_eq!(&super::resize_bilinear(&x, 4, 9, align), op.value());
        }
    }
}
