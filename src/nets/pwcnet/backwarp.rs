//! PWC-Net's backward warping (sniklaus/pytorch-pwc `run.py`, `backwarp`), one op.
//!
//! The reference appends an all-ones channel to the input, samples at
//! `grid = linspace(-1 + 1/W, 1 - 1/W, W) + flow_x / ((W - 1) / 2)` (and likewise in y) with
//! `F.grid_sample(mode='bilinear', padding_mode='zeros', align_corners=False)`, thresholds the
//! sampled ones channel (`> 0.999` -> 1, else 0) and multiplies the sampled features by it.
//! `align_corners=False` maps the grid to pixels as `ix = ((gx + 1) W - 1) / 2`, i.e.
//! `ix = x + flow_x W / (W - 1)`. The mask is piecewise constant, so it carries no gradient
//! (the reference overwrites it in place); the features and the flow get exact gradients.

use ndarray::{ArrayD, IxDyn};
use rayon::prelude::*;

use crate::autograd::{Float, Var};

fn dense<F: Float>(a: &ArrayD<F>) -> Vec<F> {
    a.as_standard_layout().iter().copied().collect()
}

/// One output pixel's bilinear footprint: corner `(x0, y0)`, fractions, validity mask.
#[derive(Clone, Copy)]
struct Tap<F> {
    x0: isize,
    y0: isize,
    fx: F,
    fy: F,
    mask: F,
}

/// `F.grid_sample`'s unnormalisation for `align_corners=False` of the reference's grid.
fn pixel<F: Float>(i: usize, len: usize, flow: F) -> F {
    let l = len as f64;
    let base = F::cast(-1.0 + 1.0 / l + 2.0 * i as f64 / l);
    let g = base + flow / F::cast((l - 1.0) / 2.0);
    ((g + F::one()) * F::cast(l) - F::one()) / F::cast(2.0)
}

/// The four corner weights `[(dy, dx, weight)]` of a tap.
fn corners<F: Float>(t: &Tap<F>) -> [(isize, isize, F); 4] {
    let (one, fx, fy) = (F::one(), t.fx, t.fy);
    [
        (0, 0, (one - fx) * (one - fy)),
        (0, 1, fx * (one - fy)),
        (1, 0, (one - fx) * fy),
        (1, 1, fx * fy),
    ]
}

/// `backwarp(tenInput=input, tenFlow=flow)`: `[N, C, H, W]`, `[N, 2, H, W]` -> `[N, C, H, W]`.
pub fn backwarp<F: Float>(input: &Var<F>, flow: &Var<F>) -> Var<F> {
    let s = input.shape().to_vec();
    assert!(
        s.len() == 4 && flow.shape() == [s[0], 2, s[2], s[3]] && s[2] > 1 && s[3] > 1,
        "pwc_backwarp: input {:?} and flow {:?} must be [N, C, H, W] and [N, 2, H, W], H, W > 1",
        s,
        flow.shape()
    );
    let (n, c, h, w) = (s[0], s[1], s[2], s[3]);
    let hw = h * w;
    let fl = dense(flow.value());
    let threshold = F::cast(0.999);
    let taps: Vec<Tap<F>> = (0..n * hw)
        .map(|i| {
            let (b, p) = (i / hw, i % hw);
            let ix = pixel(p % w, w, fl[(b * 2) * hw + p]);
            let iy = pixel(p / w, h, fl[(b * 2 + 1) * hw + p]);
            let (x0, y0) = (ix.floor(), iy.floor());
            let mut t = Tap {
                x0: x0.as_f64() as isize,
                y0: y0.as_f64() as isize,
                fx: ix - x0,
                fy: iy - y0,
                mask: F::zero(),
            };
            let inside: F = corners(&t)
                .iter()
                .filter(|(dy, dx, _)| in_bounds(t.y0 + dy, t.x0 + dx, h, w))
                .map(|&(_, _, wt)| wt)
                .sum();
            t.mask = if inside > threshold {
                F::one()
            } else {
                F::zero()
            };
            t
        })
        .collect();
    let x = dense(input.value());
    let mut out = vec![F::zero(); n * c * hw];
    out.par_chunks_mut(hw).enumerate().for_each(|(i, plane)| {
        let b = i / c;
        let src = &x[i * hw..][..hw];
        for (p, t) in taps[b * hw..][..hw].iter().enumerate() {
            if t.mask == F::zero() {
                continue;
            }
            plane[p] = corners(t)
                .iter()
                .filter(|(dy, dx, _)| in_bounds(t.y0 + dy, t.x0 + dx, h, w))
                .map(|&(dy, dx, wt)| wt * src[at(t.y0 + dy, t.x0 + dx, w)])
                .sum();
        }
    });
    let value = ArrayD::from_shape_vec(IxDyn(&s), out).expect("pwc_backwarp: output size");
    let shape = s.clone();
    Var::from_op("pwc_backwarp", value, &[input, flow], move |g, need| {
        let g = dense(g);
        let d_input = need[0].then(|| {
            let mut d = vec![F::zero(); n * c * hw];
            d.par_chunks_mut(hw).enumerate().for_each(|(i, dp)| {
                let gp = &g[i * hw..][..hw];
                for (p, t) in taps[(i / c) * hw..][..hw].iter().enumerate() {
                    if t.mask == F::zero() {
                        continue;
                    }
                    for (dy, dx, wt) in corners(t) {
                        if in_bounds(t.y0 + dy, t.x0 + dx, h, w) {
                            dp[at(t.y0 + dy, t.x0 + dx, w)] += wt * gp[p];
                        }
                    }
                }
            });
            ArrayD::from_shape_vec(IxDyn(&shape), d).expect("pwc_backwarp: grad size")
        });
        let d_flow = need[1].then(|| {
            // d ix / d flow_x = W / (W - 1), d iy / d flow_y = H / (H - 1).
            let (sx, sy) = (
                F::cast(w as f64 / (w as f64 - 1.0)),
                F::cast(h as f64 / (h as f64 - 1.0)),
            );
            let mut d = vec![F::zero(); n * 2 * hw];
            d.par_chunks_mut(2 * hw).enumerate().for_each(|(b, dp)| {
                for (p, t) in taps[b * hw..][..hw].iter().enumerate() {
                    if t.mask == F::zero() {
                        continue;
                    }
                    let v = |ci: usize, dy: isize, dx: isize| {
                        let (yy, xx) = (t.y0 + dy, t.x0 + dx);
                        if in_bounds(yy, xx, h, w) {
                            x[(b * c + ci) * hw + at(yy, xx, w)]
                        } else {
                            F::zero()
                        }
                    };
                    let one = F::one();
                    let (mut gx, mut gy) = (F::zero(), F::zero());
                    for ci in 0..c {
                        let gv = g[(b * c + ci) * hw + p];
                        let (v00, v01, v10, v11) =
                            (v(ci, 0, 0), v(ci, 0, 1), v(ci, 1, 0), v(ci, 1, 1));
                        gx += gv * ((v01 - v00) * (one - t.fy) + (v11 - v10) * t.fy);
                        gy += gv * ((v10 - v00) * (one - t.fx) + (v11 - v01) * t.fx);
                    }
                    dp[p] = gx * sx;
                    dp[hw + p] = gy * sy;
                }
            });
            ArrayD::from_shape_vec(IxDyn(&[n, 2, h, w]), d).expect("pwc_backwarp: flow grad size")
        });
        vec![d_input, d_flow]
    })
}

fn in_bounds(y: isize, x: isize, h: usize, w: usize) -> bool {
    y >= 0 && x >= 0 && (y as usize) < h && (x as usize) < w
}

fn at(y: isize, x: isize, w: usize) -> usize {
    y as usize * w + x as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};
    use ndarray::Array4;
    use rand::{Rng, SeedableRng};

    /// Flows whose sampling positions keep their fractional part in [0.2, 0.8] (away from the
    /// bilinear kinks) and whose partly-outside samples stay far below the 0.999 threshold.
    fn safe_flow(n: usize, h: usize, w: usize, seed: u64) -> ArrayD<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Array4::from_shape_fn((n, 2, h, w), |(_, k, _, _)| {
            let len = if k == 0 { w } else { h } as f64;
            let d = rng.gen_range(-1i32..=1) as f64 + rng.gen_range(0.2..0.8);
            d * (len - 1.0) / len
        })
        .into_dyn()
    }

    #[test]
    fn pwc_backwarp_zero_flow_is_identity_and_shift_masks_border() {
        let x = random_input(&[1, 2, 4, 5], 7);
        let zero = ArrayD::zeros(IxDyn(&[1, 2, 4, 5]));
        let y = backwarp(&Var::constant(x.clone()), &Var::constant(zero));
        assert!((y.value() - &x).iter().all(|d| d.abs() < 1e-12));
        // One pixel to the right (in pixels: flow_x (W - 1) / W): the last column leaves the image.
        let mut f = ArrayD::zeros(IxDyn(&[1, 2, 4, 5]));
        f.index_axis_mut(ndarray::Axis(1), 0).fill(4.0 / 5.0);
        let y = backwarp(&Var::constant(x.clone()), &Var::constant(f));
        for c in 0..2 {
            for r in 0..4 {
                for col in 0..4 {
                    assert!((y.value()[[0, c, r, col]] - x[[0, c, r, col + 1]]).abs() < 1e-12);
                }
                assert_eq!(y.value()[[0, c, r, 4]], 0.0);
            }
        }
    }

    #[test]
    fn pwc_backwarp_gradient() {
        let inputs = [random_input(&[2, 3, 5, 6], 11), safe_flow(2, 5, 6, 12)];
        gradcheck("pwc_backwarp", &inputs, |v| backwarp(&v[0], &v[1]));
    }
}
