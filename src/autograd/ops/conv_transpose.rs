//! `conv_transpose2d`, as `torch.nn.functional.conv_transpose2d` (PWC-Net's up-sampling
//! deconvolutions): the adjoint of `conv2d` with respect to its input. With weights
//! `[Cin, Cout/groups, kh, kw]` it maps `[n, Cin, h, w]` to `[n, Cout, ho, wo]`,
//! `ho = (h - 1) s - 2 p + d (kh - 1) + output_padding + 1`.
//!
//! So it reuses the conv kernels with the roles swapped: the conv it is the adjoint of reads
//! the `[n, Cout, ho, wo]` output and writes `[n, Cin, h, w]` with the same weight tensor
//! (`[Cin, Cout/g, kh, kw]` is exactly that conv's `[cout, cin/g, kh, kw]`). Forward is that
//! conv's input gradient (col2im of a GEMM), the input gradient is that conv's forward, and
//! the weight gradient is that conv's weight gradient with input and output swapped.

use super::conv::{check_bias, geometry};
use super::conv_gemm;
use super::layout::{array, contiguous};
use crate::autograd::{Float, Var};

/// Hyper-parameters of [`Var::conv_transpose2d`], each `(height, width)`, as PyTorch's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvTranspose2dOpts {
    pub stride: (usize, usize),
    pub padding: (usize, usize),
    /// Extra rows / columns added at the bottom / right of the output (`< stride` or
    /// `< dilation`, as PyTorch requires).
    pub output_padding: (usize, usize),
    pub dilation: (usize, usize),
    pub groups: usize,
}

impl Default for ConvTranspose2dOpts {
    /// Stride 1, no padding, no output padding, no dilation, one group.
    fn default() -> Self {
        ConvTranspose2dOpts {
            stride: (1, 1),
            padding: (0, 0),
            output_padding: (0, 0),
            dilation: (1, 1),
            groups: 1,
        }
    }
}

impl ConvTranspose2dOpts {
    /// Same as [`ConvTranspose2dOpts::default`].
    pub fn new() -> Self {
        Self::default()
    }
    /// The same stride along both axes.
    pub fn stride(mut self, s: usize) -> Self {
        self.stride = (s, s);
        self
    }
    /// The same padding on both axes.
    pub fn padding(mut self, p: usize) -> Self {
        self.padding = (p, p);
        self
    }
    /// Padding `(ph, pw)`.
    pub fn padding2(mut self, p: (usize, usize)) -> Self {
        self.padding = p;
        self
    }
    /// Output padding `(oph, opw)`.
    pub fn output_padding2(mut self, p: (usize, usize)) -> Self {
        self.output_padding = p;
        self
    }
    /// Stride `(sh, sw)`.
    pub fn stride2(mut self, s: (usize, usize)) -> Self {
        self.stride = s;
        self
    }
    /// Dilation `(dh, dw)`.
    pub fn dilation2(mut self, d: (usize, usize)) -> Self {
        self.dilation = d;
        self
    }
    /// Number of channel groups.
    pub fn groups(mut self, g: usize) -> Self {
        self.groups = g;
        self
    }
}

/// Output length of a transposed conv along one axis, or `None` if it would be empty.
fn out_len(i: usize, k: usize, s: usize, p: usize, op: usize, d: usize) -> Option<usize> {
    let full = (i.max(1) - 1) * s + d * (k - 1) + op + 1;
    (i > 0 && full > 2 * p).then(|| full - 2 * p)
}

impl<F: Float> Var<F> {
    /// `F.conv_transpose2d(self, weight, bias, stride, padding, output_padding, groups,
    /// dilation)` on an NCHW input with `[Cin, Cout/groups, kh, kw]` weights.
    pub fn conv_transpose2d(
        &self,
        weight: &Var<F>,
        bias: Option<&Var<F>>,
        opts: ConvTranspose2dOpts,
    ) -> Var<F> {
        let (x, w) = (self.shape(), weight.shape());
        let o = opts;
        assert!(
            x.len() == 4 && w.len() == 4 && w[2] > 0 && w[3] > 0 && o.groups > 0,
            "conv_transpose2d: input {x:?} and weight {w:?} must both be 4-D"
        );
        let op_ok = |op: usize, s: usize, d: usize| op < s || op < d;
        assert!(
            op_ok(o.output_padding.0, o.stride.0, o.dilation.0)
                && op_ok(o.output_padding.1, o.stride.1, o.dilation.1),
            "conv_transpose2d: output_padding {:?} must be smaller than stride {:?} or dilation {:?}",
            o.output_padding,
            o.stride,
            o.dilation
        );
        let cout = w[1] * o.groups;
        let ho = out_len(
            x[2],
            w[2],
            o.stride.0,
            o.padding.0,
            o.output_padding.0,
            o.dilation.0,
        );
        let wo = out_len(
            x[3],
            w[3],
            o.stride.1,
            o.padding.1,
            o.output_padding.1,
            o.dilation.1,
        );
        let (Some(ho), Some(wo)) = (ho, wo) else {
            panic!(
                "conv_transpose2d: input {x:?} with weight {w:?} and {o:?} gives an empty output"
            );
        };
        // The conv this op is the adjoint of: [n, cout, ho, wo] -> [n, cin, h, w].
        let mut geom = geometry(
            "conv_transpose2d",
            &[x[0], cout, ho, wo],
            w,
            o.stride,
            o.padding,
            o.dilation,
            o.groups,
        );
        assert!(
            geom.cout == x[1] && geom.ho >= x[2] && geom.wo >= x[3],
            "conv_transpose2d: input {x:?} does not match weight {w:?}"
        );
        // With output_padding >= stride (allowed when < dilation) the conv would produce
        // extra rows; the adjoint only involves the input's own rows and columns.
        (geom.ho, geom.wo) = (x[2], x[3]);
        check_bias("conv_transpose2d", bias, cout);

        let (xv, wv) = (self.value_rc(), weight.value_rc());
        let taps = conv_gemm::grad_input_taps(&geom, &wv);
        let mut y =
            conv_gemm::grad_input(&geom, &contiguous(&xv), &contiguous(&wv), taps.as_deref());
        if let Some(b) = bias {
            for (chunk, i) in y.chunks_exact_mut(ho * wo).zip(0..) {
                let v = b.value()[[i % cout]];
                chunk.iter_mut().for_each(|e| *e += v);
            }
        }
        let y = array(&[x[0], cout, ho, wo], y);
        let mut inputs = vec![self, weight];
        inputs.extend(bias);
        Var::from_op("conv_transpose2d", y, &inputs, move |g, need| {
            let (gy, xs, ws) = (contiguous(g), contiguous(&xv), contiguous(&wv));
            let taps = need[0]
                .then(|| conv_gemm::forward_taps(&geom, &wv))
                .flatten();
            let taps = taps.as_deref();
            let (dx, dw) = rayon::join(
                || need[0].then(|| conv_gemm::forward(&geom, &gy, &ws, taps, None)),
                || need[1].then(|| conv_gemm::grad_weight(&geom, &gy, &xs)),
            );
            let mut grads = vec![
                dx.map(|d| array(xv.shape(), d)),
                dw.map(|d| array(wv.shape(), d)),
            ];
            if need.len() == 3 {
                grads.push(need[2].then(|| {
                    let mut db = vec![F::zero(); cout];
                    for (chunk, i) in gy.chunks_exact(ho * wo).zip(0..) {
                        db[i % cout] += chunk.iter().copied().sum::<F>();
                    }
                    array(&[cout], db)
                }));
            }
            grads
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};
    use ndarray::{ArrayD, IxDyn};

    fn check(x: &[usize], w: &[usize], opts: ConvTranspose2dOpts, bias: bool, seed: u64) {
        let mut inputs = vec![random_input(x, seed), random_input(w, seed + 1)];
        if bias {
            inputs.push(random_input(&[w[1] * opts.groups], seed + 2));
        }
        gradcheck("conv_transpose2d", &inputs, |v| {
            v[0].conv_transpose2d(&v[1], v.get(2), opts)
        });
    }

    #[test]
    fn conv_transpose2d_gradients() {
        // PWC-Net's deconv: 4x4, stride 2, padding 1.
        check(
            &[2, 3, 5, 7],
            &[3, 2, 4, 4],
            ConvTranspose2dOpts::new().stride(2).padding(1),
            true,
            1,
        );
        let o = ConvTranspose2dOpts::new()
            .stride2((2, 3))
            .padding2((1, 0))
            .output_padding2((1, 2));
        check(&[1, 2, 4, 3], &[2, 3, 3, 2], o, true, 2);
        let o = ConvTranspose2dOpts::new()
            .dilation2((2, 1))
            .groups(2)
            .padding(1);
        check(&[2, 4, 3, 5], &[4, 1, 3, 3], o, false, 3);
        // output_padding >= stride is allowed when it is below the dilation.
        let o = ConvTranspose2dOpts::new()
            .dilation2((3, 1))
            .output_padding2((2, 0));
        check(&[1, 2, 3, 4], &[2, 2, 2, 3], o, true, 4);
    }

    /// The definition: every input pixel scatters `w * x` onto the output.
    #[test]
    fn conv_transpose2d_matches_scatter_definition() {
        let (x, w, b) = (
            random_input(&[2, 3, 6, 5], 5),
            random_input(&[3, 2, 3, 4], 6),
            random_input(&[2], 7),
        );
        let (s, p, op, d) = ((2, 1), (1, 2), (1, 0), (1, 2));
        let o = ConvTranspose2dOpts {
            stride: s,
            padding: p,
            output_padding: op,
            dilation: d,
            groups: 1,
        };
        let y = Var::constant(x.clone()).conv_transpose2d(
            &Var::constant(w.clone()),
            Some(&Var::constant(b.clone())),
            o,
        );
        let len = |i: usize, k: usize, s: usize, p: usize, op: usize, d: usize| {
            (i - 1) * s - 2 * p + d * (k - 1) + op + 1
        };
        let (ho, wo) = (
            len(6, 3, s.0, p.0, op.0, d.0),
            len(5, 4, s.1, p.1, op.1, d.1),
        );
        assert_eq!((ho, wo), (12, 7));
        assert_eq!(y.shape(), &[2, 2, ho, wo]);
        let mut want = ArrayD::<f64>::zeros(IxDyn(&[2, 2, ho, wo]));
        for ((n, ci, iy, ix), v) in x
            .clone()
            .into_dimensionality::<ndarray::Ix4>()
            .unwrap()
            .indexed_iter()
        {
            for co in 0..2 {
                for ki in 0..3 {
                    for kj in 0..4 {
                        let oy = (iy * s.0 + ki * d.0) as isize - p.0 as isize;
                        let ox = (ix * s.1 + kj * d.1) as isize - p.1 as isize;
                        if (0..ho as isize).contains(&oy) && (0..wo as isize).contains(&ox) {
                            want[[n, co, oy as usize, ox as usize]] += v * w[[ci, co, ki, kj]];
                        }
                    }
                }
            }
        }
        for ((i, a), e) in y.value().indexed_iter().zip(want.iter()) {
            let e = e + b[[i[1]]];
            assert!((a - e).abs() < 1e-12, "at {i:?}: {a} vs {e}");
        }
    }

    #[test]
    #[should_panic(expected = "output_padding (2, 0) must be smaller")]
    fn large_output_padding_is_rejected() {
        let x = Var::constant(ArrayD::<f32>::zeros(IxDyn(&[1, 2, 3, 3])));
        let w = Var::constant(ArrayD::<f32>::zeros(IxDyn(&[2, 2, 3, 3])));
        x.conv_transpose2d(
            &w,
            None,
            ConvTranspose2dOpts::new().stride(2).output_padding2((2, 0)),
        );
    }
}
