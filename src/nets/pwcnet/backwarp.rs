//! PWC-Net's backward warping of frame two's features by the upsampled flow, in the two
//! definitions PWC-Net's references use ([`Warp`]; `docs/pwcnet.md`).
//!
//! Both sample the input bilinearly with zero padding at a position `(ix, iy)` derived from
//! the pixel `(x, y)` and the flow, sample an all-ones image at the same position, and
//! multiply the features by a 0/1 mask thresholded from it (pixels whose footprint leaves
//! the image are zeroed). The mask is piecewise constant, so it carries no gradient (the
//! references overwrite it in place); the features and the flow get exact gradients.

use ndarray::{ArrayD, IxDyn};
use rayon::prelude::*;

use crate::autograd::ops::{bilinear_taps, BilinearTap};
use crate::autograd::{Float, Var};

fn dense<F: Float>(a: &ArrayD<F>) -> Vec<F> {
    a.as_standard_layout().iter().copied().collect()
}

/// Which sampling position and mask threshold the warp uses.
///
/// | | sampling position | mask kept where the sampled ones are |
/// |---|---|---|
/// | [`Warp::Exact`] | `ix = x + flow_x` | `>= 0.9999` |
/// | [`Warp::FocusFlow`] | `ix = x + flow_x W / (W - 1)` | `> 0.999` |
///
/// (and likewise in `y` with `H`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Warp {
    /// NVlabs/PWC-Net `PyTorch/models/PWCNet.py` `PWCDCNet.warp` (commit 07df6eb, the file
    /// last changed in bae13f3): `vgrid = grid + flo` normalised as `2 vgrid / (W - 1) - 1`,
    /// `F.grid_sample(x, vgrid)` under PyTorch 0.2 (the README's version, before the
    /// `align_corners` argument; its behaviour is `align_corners=True`, which maps back as
    /// `ix = (g + 1) (W - 1) / 2`), so `ix = x + flow_x` exactly; the mask is
    /// `grid_sample(ones)` with `mask[mask < 0.9999] = 0; mask[mask > 0] = 1`. sniklaus/
    /// pytorch-pwc `run.py` samples at the same position since ed3af4f (2023-06-15:
    /// `linspace(-1, 1, W) + flow * 2 / (W - 1)`, `align_corners=True`), with its own
    /// `> 0.999` mask; ptlflow `ptlflow/models/pwcnet/pwcnet.py` (069b237) is NVlabs's with
    /// `align_corners=True`. The definition the released PWC-Net weights were trained under.
    Exact,
    /// sniklaus/pytorch-pwc `run.py` before ed3af4f (e.g. c5cae30) and the official
    /// FocusFlow `core/models/ff-pwcnet/PWCNet_Core/ff_pwcnet.py` `backwarp` (ZhonghuaYi/
    /// FocusFlow_official 429cbd7): `grid = linspace(-1 + 1/W, 1 - 1/W, W) + flow_x / ((W -
    /// 1) / 2)` with `align_corners=False` (`ix = ((g + 1) W - 1) / 2`), i.e.
    /// `ix = x + flow_x W / (W - 1)`; the mask is the sampled ones channel `> 0.999`.
    FocusFlow,
}

impl Warp {
    /// Sampling-position pixels per unit of flow along a side of `len` pixels.
    pub fn flow_scale(self, len: usize) -> f64 {
        match self {
            Warp::Exact => 1.0,
            Warp::FocusFlow => len as f64 / (len as f64 - 1.0),
        }
    }

    /// Whether a pixel whose sampled all-ones value is `inside` is kept.
    fn keeps<F: Float>(self, inside: F) -> bool {
        match self {
            Warp::Exact => inside >= F::cast(0.9999),
            Warp::FocusFlow => inside > F::cast(0.999),
        }
    }
}

impl std::str::FromStr for Warp {
    type Err = String;

    /// `exact` or `focusflow` (`MODEL.PWC_WARP`, `infer --pwc-warp`).
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "exact" => Ok(Warp::Exact),
            "focusflow" => Ok(Warp::FocusFlow),
            other => Err(format!(
                "unknown PWC warp `{other}` (exact: x + flow with a >= 0.9999 mask, as NVlabs \
                 PWC-Net, whose weights expect it; focusflow: x + flow W / (W - 1) with a \
                 > 0.999 mask, as the official FocusPWC code)"
            )),
        }
    }
}

/// One output pixel's bilinear footprint: its four taps (`None` outside the frame), the
/// fractions of its position, and the validity mask.
#[derive(Clone, Copy)]
struct Footprint<F> {
    taps: [Option<BilinearTap<F>>; 4],
    fx: F,
    fy: F,
    mask: F,
}

/// The sampling position of pixel `i` along a side of `len` pixels.
fn pixel<F: Float>(warp: Warp, i: usize, len: usize, flow: F) -> F {
    match warp {
        Warp::Exact => F::cast(i as f64) + flow,
        Warp::FocusFlow => {
            // `F.grid_sample`'s unnormalisation for `align_corners=False` of the reference's
            // grid, evaluated as the reference does.
            let l = len as f64;
            let base = F::cast(-1.0 + 1.0 / l + 2.0 * i as f64 / l);
            let g = base + flow / F::cast((l - 1.0) / 2.0);
            ((g + F::one()) * F::cast(l) - F::one()) / F::cast(2.0)
        }
    }
}

/// `backwarp(tenInput=input, tenFlow=flow)` / `warp(x, flo)` under `warp`:
/// `[N, C, H, W]`, `[N, 2, H, W]` -> `[N, C, H, W]`.
pub fn backwarp<F: Float>(input: &Var<F>, flow: &Var<F>, warp: Warp) -> Var<F> {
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
    let taps: Vec<Footprint<F>> = (0..n * hw)
        .map(|i| {
            let (b, p) = (i / hw, i % hw);
            let ix = pixel(warp, p % w, w, fl[(b * 2) * hw + p]);
            let iy = pixel(warp, p / w, h, fl[(b * 2 + 1) * hw + p]);
            let taps = bilinear_taps(ix, iy, h, w);
            // the sampled all-ones channel: the weights of the taps inside the frame
            let inside: F = taps.iter().flatten().map(|t| t.weight).sum();
            Footprint {
                taps,
                fx: ix - ix.floor(),
                fy: iy - iy.floor(),
                mask: if warp.keeps(inside) {
                    F::one()
                } else {
                    F::zero()
                },
            }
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
            plane[p] = t
                .taps
                .iter()
                .flatten()
                .map(|k| k.weight * src[k.index])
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
                    for k in t.taps.iter().flatten() {
                        dp[k.index] += k.weight * gp[p];
                    }
                }
            });
            ArrayD::from_shape_vec(IxDyn(&shape), d).expect("pwc_backwarp: grad size")
        });
        let d_flow = need[1].then(|| {
            // d ix / d flow_x and d iy / d flow_y.
            let (sx, sy) = (F::cast(warp.flow_scale(w)), F::cast(warp.flow_scale(h)));
            let mut d = vec![F::zero(); n * 2 * hw];
            d.par_chunks_mut(2 * hw).enumerate().for_each(|(b, dp)| {
                for (p, t) in taps[b * hw..][..hw].iter().enumerate() {
                    if t.mask == F::zero() {
                        continue;
                    }
                    // the value at tap `k` of channel `ci` (zero outside the frame)
                    let v = |ci: usize, k: usize| {
                        t.taps[k].map_or(F::zero(), |k| x[(b * c + ci) * hw + k.index])
                    };
                    let one = F::one();
                    let (mut gx, mut gy) = (F::zero(), F::zero());
                    for ci in 0..c {
                        let gv = g[(b * c + ci) * hw + p];
                        // taps in bilinear_taps' order: (x0, y0), (x0+1, y0), (x0, y0+1), ...
                        let (v00, v01, v10, v11) = (v(ci, 0), v(ci, 1), v(ci, 2), v(ci, 3));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};
    use ndarray::Array4;
    use rand::{Rng, SeedableRng};

    const BOTH: [Warp; 2] = [Warp::Exact, Warp::FocusFlow];

    /// Flows whose sampling positions keep their fractional part in [0.2, 0.8] (away from the
    /// bilinear kinks) and whose partly-outside samples stay far below either threshold.
    fn safe_flow(warp: Warp, n: usize, h: usize, w: usize, seed: u64) -> ArrayD<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Array4::from_shape_fn((n, 2, h, w), |(_, k, _, _)| {
            let len = if k == 0 { w } else { h };
            let d = rng.gen_range(-1i32..=1) as f64 + rng.gen_range(0.2..0.8);
            d / warp.flow_scale(len)
        })
        .into_dyn()
    }

    /// A flow of `fx` px along x everywhere.
    fn constant_flow(shape: &[usize], fx: f64) -> ArrayD<f64> {
        let mut f = ArrayD::zeros(IxDyn(shape));
        f.index_axis_mut(ndarray::Axis(1), 0).fill(fx);
        f
    }

    #[test]
    fn pwc_backwarp_zero_flow_is_identity_and_shift_masks_border() {
        let x = random_input(&[1, 2, 4, 5], 7);
        for warp in BOTH {
            let zero = ArrayD::zeros(IxDyn(&[1, 2, 4, 5]));
            let y = backwarp(&Var::constant(x.clone()), &Var::constant(zero), warp);
            assert!((y.value() - &x).iter().all(|d| d.abs() < 1e-12));
            // One pixel to the right (exact: flow 1; focusflow: flow (W - 1) / W): the last
            // column leaves the image.
            let f = constant_flow(&[1, 2, 4, 5], 1.0 / warp.flow_scale(5));
            let y = backwarp(&Var::constant(x.clone()), &Var::constant(f), warp);
            for c in 0..2 {
                for r in 0..4 {
                    for col in 0..4 {
                        let d = y.value()[[0, c, r, col]] - x[[0, c, r, col + 1]];
                        assert!(d.abs() < 1e-12, "{warp:?}");
                    }
                    assert_eq!(y.value()[[0, c, r, 4]], 0.0);
                }
            }
        }
    }

    #[test]
    fn pwc_warps_differ_in_position_and_threshold() {
        let x = random_input(&[1, 1, 4, 6], 9);
        let run = |warp, f: &ArrayD<f64>| {
            backwarp(&Var::constant(x.clone()), &Var::constant(f.clone()), warp)
                .value()
                .clone()
        };
        // Half a pixel to the right: exact samples halfway between columns c and c + 1,
        // focusflow 0.5 * 6 / 5 = 0.6 of the way.
        let f = constant_flow(&[1, 2, 4, 6], 0.5);
        let (exact, focus) = (run(Warp::Exact, &f), run(Warp::FocusFlow, &f));
        for r in 0..4 {
            for c in 0..5 {
                let (a, b) = (x[[0, 0, r, c]], x[[0, 0, r, c + 1]]);
                assert!((exact[[0, 0, r, c]] - (0.5 * a + 0.5 * b)).abs() < 1e-12);
                assert!((focus[[0, 0, r, c]] - (0.4 * a + 0.6 * b)).abs() < 1e-12);
            }
        }
        assert!((&exact - &focus).iter().any(|d| d.abs() > 1e-3));
        // 0.0005 px past the last column: 99.95 % of the footprint inside, kept by the
        // focusflow mask (> 0.999), zeroed by the exact one (>= 0.9999).
        let at = |warp: Warp| {
            let f = constant_flow(&[1, 2, 4, 6], 0.0005 / warp.flow_scale(6));
            run(warp, &f)[[0, 0, 1, 5]]
        };
        assert!((at(Warp::FocusFlow) - 0.9995 * x[[0, 0, 1, 5]]).abs() < 1e-9);
        assert_eq!(at(Warp::Exact), 0.0);
    }

    #[test]
    fn pwc_warp_names_parse() {
        assert_eq!("exact".parse(), Ok(Warp::Exact));
        assert_eq!("focusflow".parse(), Ok(Warp::FocusFlow));
        let e = "sniklaus".parse::<Warp>().unwrap_err();
        assert!(e.contains("unknown PWC warp `sniklaus`"), "{e}");
    }

    #[test]
    fn pwc_backwarp_gradient() {
        for (k, warp) in BOTH.into_iter().enumerate() {
            let seed = 11 + 2 * k as u64;
            let inputs = [
                random_input(&[2, 3, 5, 6], seed),
                safe_flow(warp, 2, 5, 6, seed + 1),
            ];
            gradcheck("pwc_backwarp", &inputs, |v| backwarp(&v[0], &v[1], warp));
        }
    }
}
