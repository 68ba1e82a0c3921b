//! The convolutions as their definitions: plain nested loops in f64, one multiply-add per
//! term, no blocking, no layout changes, no threads. Read this first; the fast paths
//! (`conv_gemm`, `conv_implicit`, `conv_weight_grad`, `conv_taps`, `im2col`) are checked
//! against it by the property tests of `reference_tests.rs`.
//!
//! `conv2d`, as `torch.nn.functional.conv2d`, with input `x` `[N, Cin, H, W]`, weights `w`
//! `[Cout, Cin / G, kh, kw]`, bias `b` `[Cout]`, stride `s`, zero padding `p`, dilation `d`,
//! `G` groups (`Cin_g = Cin / G`, `Cout_g = Cout / G`, group `g = co / Cout_g`):
//!
//! ```text
//! y[n, co, oy, ox] = b[co] + sum_{ci < Cin_g, ki < kh, kj < kw}
//!     w[co, ci, ki, kj] * x[n, g Cin_g + ci, oy s_h - p_h + ki d_h, ox s_w - p_w + kj d_w]
//! ```
//!
//! where `x` outside `0..H` / `0..W` is zero, and `Ho = (H + 2 p_h - d_h (kh - 1) - 1) / s_h + 1`
//! (likewise `Wo`). Every term is a product of one `x`, one `w` and, for the loss, one `dL/dy`,
//! so the gradients are the same sum read the other ways:
//!
//! ```text
//! dL/dx[n, g Cin_g + ci, iy, ix] += dL/dy[n, co, oy, ox] * w[co, ci, ki, kj]
//! dL/dw[co, ci, ki, kj]          += dL/dy[n, co, oy, ox] * x[n, g Cin_g + ci, iy, ix]
//! dL/db[co]                      += dL/dy[n, co, oy, ox]
//! ```
//!
//! over the same index tuples. `conv_transpose2d` (`torch.nn.functional.conv_transpose2d`,
//! weights `[Cin, Cout / G, kh, kw]`) is written from its own definition, each input pixel
//! scattered onto the output, not as the adjoint of `conv2d` (which is how the fast path
//! computes it, so the check is independent):
//!
//! ```text
//! y[n, g Cout_g + co, iy s_h - p_h + ki d_h, ix s_w - p_w + kj d_w] += x[n, ci, iy, ix] w[ci, co, ki, kj]
//! ```
//!
//! with `g = ci / Cin_g` and `Ho = (H - 1) s_h - 2 p_h + d_h (kh - 1) + output_padding_h + 1`.

use ndarray::{ArrayD, IxDyn};

use super::{Conv2dOpts, ConvTranspose2dOpts};
use crate::autograd::Float;

/// The gradients of a conv with respect to its input, weights and bias (f64).
#[derive(Clone, Debug)]
pub struct ConvGrads {
    pub x: ArrayD<f64>,
    pub w: ArrayD<f64>,
    pub b: ArrayD<f64>,
}

/// One term `w[t.w] x[t.x]` of the sum that gives `y[t.y]`: flat (row-major) indices.
#[derive(Clone, Copy, Debug)]
struct Term {
    y: usize,
    x: usize,
    w: usize,
}

fn dims4(what: &str, a: &[usize]) -> [usize; 4] {
    a.try_into()
        .unwrap_or_else(|_| panic!("reference: {what} {a:?} must be 4-D"))
}

fn f64s<F: Float>(a: &ArrayD<F>) -> Vec<f64> {
    a.iter().map(|v| v.as_f64()).collect()
}

/// `Ho` of `conv2d` along one axis (see the module doc).
fn conv_out(i: usize, k: usize, s: usize, p: usize, d: usize) -> usize {
    let span = d * (k - 1) + 1;
    assert!(
        i + 2 * p >= span,
        "reference: kernel larger than the padded input"
    );
    (i + 2 * p - span) / s + 1
}

/// The output shape `[N, Cout, Ho, Wo]` of `conv2d`.
fn conv2d_shape(x: &[usize], w: &[usize], o: Conv2dOpts) -> [usize; 4] {
    let ([n, cin, h, wd], [cout, cin_g, kh, kw]) = (dims4("input", x), dims4("weight", w));
    let g = o.groups;
    assert!(
        g > 0 && cin_g * g == cin && cout % g == 0,
        "reference: channels and groups"
    );
    let ho = conv_out(h, kh, o.stride.0, o.padding.0, o.dilation.0);
    let wo = conv_out(wd, kw, o.stride.1, o.padding.1, o.dilation.1);
    [n, cout, ho, wo]
}

/// Every term of `conv2d` (module doc): `f(term)` once per `(n, co, oy, ox, ci, ki, kj)` whose
/// input pixel lies inside the image.
fn conv2d_terms(x: &[usize], w: &[usize], o: Conv2dOpts, f: &mut dyn FnMut(Term)) {
    let ([n, cin, h, wd], [cout, cin_g, kh, kw]) = (dims4("input", x), dims4("weight", w));
    let [_, _, ho, wo] = conv2d_shape(x, w, o);
    let cout_g = cout / o.groups;
    for b in 0..n {
        for co in 0..cout {
            let group = co / cout_g;
            for oy in 0..ho {
                for ox in 0..wo {
                    for ci in 0..cin_g {
                        for ki in 0..kh {
                            for kj in 0..kw {
                                let iy = (oy * o.stride.0 + ki * o.dilation.0) as isize
                                    - o.padding.0 as isize;
                                let ix = (ox * o.stride.1 + kj * o.dilation.1) as isize
                                    - o.padding.1 as isize;
                                if iy < 0 || ix < 0 || iy >= h as isize || ix >= wd as isize {
                                    continue; // zero padding
                                }
                                let c = group * cin_g + ci;
                                f(Term {
                                    y: ((b * cout + co) * ho + oy) * wo + ox,
                                    x: ((b * cin + c) * h + iy as usize) * wd + ix as usize,
                                    w: ((co * cin_g + ci) * kh + ki) * kw + kj,
                                });
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The output shape `[N, Cout, Ho, Wo]` of `conv_transpose2d`.
fn conv_transpose2d_shape(x: &[usize], w: &[usize], o: ConvTranspose2dOpts) -> [usize; 4] {
    let ([n, cin, h, wd], [cin_w, cout_g, kh, kw]) = (dims4("input", x), dims4("weight", w));
    let g = o.groups;
    assert!(
        g > 0 && cin_w == cin && cin % g == 0 && h > 0 && wd > 0,
        "reference: channels and groups"
    );
    let len = |i: usize, k: usize, s: usize, p: usize, op: usize, d: usize| {
        ((i - 1) * s + d * (k - 1) + op + 1)
            .checked_sub(2 * p)
            .filter(|&l| l > 0)
            .expect("reference: empty output")
    };
    let (s, p, d, op) = (o.stride, o.padding, o.dilation, o.output_padding);
    let ho = len(h, kh, s.0, p.0, op.0, d.0);
    let wo = len(wd, kw, s.1, p.1, op.1, d.1);
    [n, cout_g * g, ho, wo]
}

/// Every term of `conv_transpose2d` (module doc): `f(term)` once per
/// `(n, ci, iy, ix, co, ki, kj)` whose output pixel lies inside the output.
fn conv_transpose2d_terms(
    x: &[usize],
    w: &[usize],
    o: ConvTranspose2dOpts,
    f: &mut dyn FnMut(Term),
) {
    let ([n, cin, h, wd], [_, cout_g, kh, kw]) = (dims4("input", x), dims4("weight", w));
    let [_, cout, ho, wo] = conv_transpose2d_shape(x, w, o);
    let cin_g = cin / o.groups;
    let (s, p, d) = (o.stride, o.padding, o.dilation);
    for b in 0..n {
        for ci in 0..cin {
            let group = ci / cin_g;
            for iy in 0..h {
                for ix in 0..wd {
                    for co in 0..cout_g {
                        for ki in 0..kh {
                            for kj in 0..kw {
                                let oy = (iy * s.0 + ki * d.0) as isize - p.0 as isize;
                                let ox = (ix * s.1 + kj * d.1) as isize - p.1 as isize;
                                if oy < 0 || ox < 0 || oy >= ho as isize || ox >= wo as isize {
                                    continue; // cropped by the padding
                                }
                                let c = group * cout_g + co;
                                f(Term {
                                    y: ((b * cout + c) * ho + oy as usize) * wo + ox as usize,
                                    x: ((b * cin + ci) * h + iy) * wd + ix,
                                    w: ((ci * cout_g + co) * kh + ki) * kw + kj,
                                });
                            }
                        }
                    }
                }
            }
        }
    }
}

/// `y[t.y] += w[t.w] x[t.x]` over the `terms`, plus `b[co]` on every output of channel `co`.
fn forward<F: Float>(
    (x, w, b): (&ArrayD<F>, &ArrayD<F>, Option<&ArrayD<F>>),
    shape: [usize; 4],
    terms: impl FnOnce(&mut dyn FnMut(Term)),
) -> ArrayD<f64> {
    let (xv, wv) = (f64s(x), f64s(w));
    let mut y = vec![0.0; shape.iter().product()];
    terms(&mut |t: Term| y[t.y] += wv[t.w] * xv[t.x]);
    if let Some(b) = b {
        let (bv, plane) = (f64s(b), shape[2] * shape[3]);
        for (i, v) in y.iter_mut().enumerate() {
            *v += bv[i / plane % shape[1]];
        }
    }
    ArrayD::from_shape_vec(IxDyn(&shape), y).expect("output shape")
}

/// `dL/dx[t.x] += dL/dy[t.y] w[t.w]` and `dL/dw[t.w] += dL/dy[t.y] x[t.x]` over the `terms`;
/// `dL/db[co]` sums `dL/dy` over every output of channel `co` (each has a bias term).
fn backward<F: Float>(
    (x, w, gy): (&ArrayD<F>, &ArrayD<F>, &ArrayD<F>),
    shape: [usize; 4],
    terms: impl FnOnce(&mut dyn FnMut(Term)),
) -> ConvGrads {
    assert_eq!(gy.shape(), shape, "reference: dL/dy has the output's shape");
    let (xv, wv, gv) = (f64s(x), f64s(w), f64s(gy));
    let (mut dx, mut dw) = (vec![0.0; xv.len()], vec![0.0; wv.len()]);
    terms(&mut |t: Term| {
        dx[t.x] += gv[t.y] * wv[t.w];
        dw[t.w] += gv[t.y] * xv[t.x];
    });
    let (mut db, plane) = (vec![0.0; shape[1]], shape[2] * shape[3]);
    for (i, g) in gv.iter().enumerate() {
        db[i / plane % shape[1]] += g;
    }
    let arr = |s: &[usize], v| ArrayD::from_shape_vec(IxDyn(s), v).expect("shape");
    ConvGrads {
        x: arr(x.shape(), dx),
        w: arr(w.shape(), dw),
        b: arr(&[shape[1]], db),
    }
}

/// `F.conv2d(x, w, b, stride, padding, dilation, groups)` by its definition (module doc).
pub fn conv2d<F: Float>(
    x: &ArrayD<F>,
    w: &ArrayD<F>,
    b: Option<&ArrayD<F>>,
    o: Conv2dOpts,
) -> ArrayD<f64> {
    let shape = conv2d_shape(x.shape(), w.shape(), o);
    forward((x, w, b), shape, |f| {
        conv2d_terms(x.shape(), w.shape(), o, f)
    })
}

/// The gradients of [`conv2d`] given `dL/dy`.
pub fn conv2d_backward<F: Float>(
    x: &ArrayD<F>,
    w: &ArrayD<F>,
    gy: &ArrayD<F>,
    o: Conv2dOpts,
) -> ConvGrads {
    let shape = conv2d_shape(x.shape(), w.shape(), o);
    backward((x, w, gy), shape, |f| {
        conv2d_terms(x.shape(), w.shape(), o, f)
    })
}

/// `F.conv_transpose2d(x, w, b, stride, padding, output_padding, groups, dilation)` by its
/// definition (module doc).
pub fn conv_transpose2d<F: Float>(
    x: &ArrayD<F>,
    w: &ArrayD<F>,
    b: Option<&ArrayD<F>>,
    o: ConvTranspose2dOpts,
) -> ArrayD<f64> {
    let shape = conv_transpose2d_shape(x.shape(), w.shape(), o);
    forward((x, w, b), shape, |f| {
        conv_transpose2d_terms(x.shape(), w.shape(), o, f)
    })
}

/// The gradients of [`conv_transpose2d`] given `dL/dy`.
pub fn conv_transpose2d_backward<F: Float>(
    x: &ArrayD<F>,
    w: &ArrayD<F>,
    gy: &ArrayD<F>,
    o: ConvTranspose2dOpts,
) -> ConvGrads {
    let shape = conv_transpose2d_shape(x.shape(), w.shape(), o);
    backward((x, w, gy), shape, |f| {
        conv_transpose2d_terms(x.shape(), w.shape(), o, f)
    })
}

/// `relu(x + relu(branch))` ([`Var::residual_relu`](crate::autograd::Var::residual_relu)) and
/// its gradients given `dL/dout`: `dL/dx = g [out > 0]`, `dL/dbranch = g [out > 0] [branch > 0]`.
pub fn residual_relu<F: Float>(
    x: &ArrayD<F>,
    branch: &ArrayD<F>,
    g: &ArrayD<F>,
) -> (ArrayD<f64>, ArrayD<f64>, ArrayD<f64>) {
    assert_eq!(x.shape(), branch.shape(), "reference: residual_relu shapes");
    let (xv, bv, gv) = (f64s(x), f64s(branch), f64s(g));
    let (mut out, mut dx, mut db) = (
        vec![0.0; xv.len()],
        vec![0.0; xv.len()],
        vec![0.0; xv.len()],
    );
    for i in 0..xv.len() {
        out[i] = (xv[i] + bv[i].max(0.0)).max(0.0);
        if out[i] > 0.0 {
            dx[i] = gv[i];
            if bv[i] > 0.0 {
                db[i] = gv[i];
            }
        }
    }
    let arr = |v| ArrayD::from_shape_vec(IxDyn(x.shape()), v).expect("shape");
    (arr(out), arr(dx), arr(db))
}

#[cfg(test)]
#[path = "reference_tests.rs"]
mod tests;
