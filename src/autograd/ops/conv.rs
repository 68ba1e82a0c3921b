//! `conv2d`, as `torch.nn.functional.conv2d`. Read [`reference`](super::reference) first: the
//! definition as plain nested loops (forward and every gradient, `conv_transpose2d` too),
//! which every fast path below is property-tested against (`reference_tests.rs`).
//!
//! Cross-correlation of an NCHW input with `[Cout, Cin/groups, kh, kw]` weights, zero
//! padding, stride, dilation and channel groups;
//! `y[n, co, oy, ox] = b[co] + sum_{ci, ki, kj} w[co, ci, ki, kj] x[n, g Cin_g + ci,
//! oy s_h - p_h + ki d_h, ox s_w - p_w + kj d_w]` with `g = co / Cout_g`.
//! The work is GEMMs over blocks of output rows: implicit GEMM for stride 1 (`conv_implicit`),
//! im2col + GEMM otherwise (`conv_gemm`); the gradients are GEMMs too.

use std::borrow::Cow;
use std::rc::Rc;

use super::conv_gemm;
use super::conv_implicit;
use super::conv_input::{relu_in_place, ConvInput};
use super::conv_weight_grad;
use super::im2col::ConvGeom;
use super::layout::{array, contiguous};
use crate::autograd::profile::{self, ConvPart};
use crate::autograd::tensor::zip_map;
use crate::autograd::{Float, Var};

/// Hyper-parameters of [`Var::conv2d`] (PyTorch's `stride`, `padding`, `dilation`, `groups`),
/// each `(height, width)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dOpts {
    pub stride: (usize, usize),
    pub padding: (usize, usize),
    pub dilation: (usize, usize),
    pub groups: usize,
}

impl Default for Conv2dOpts {
    /// Stride 1, no padding, no dilation, one group.
    fn default() -> Self {
        Conv2dOpts {
            stride: (1, 1),
            padding: (0, 0),
            dilation: (1, 1),
            groups: 1,
        }
    }
}

impl Conv2dOpts {
    /// Same as [`Conv2dOpts::default`].
    pub fn new() -> Self {
        Self::default()
    }
    /// The same stride along both axes.
    pub fn stride(self, s: usize) -> Self {
        self.stride2((s, s))
    }
    /// Stride `(sh, sw)`.
    pub fn stride2(mut self, s: (usize, usize)) -> Self {
        self.stride = s;
        self
    }
    /// The same zero padding on both axes.
    pub fn padding(self, p: usize) -> Self {
        self.padding2((p, p))
    }
    /// Zero padding `(ph, pw)` (e.g. `(0, 2)` for a 1x5 kernel).
    pub fn padding2(mut self, p: (usize, usize)) -> Self {
        self.padding = p;
        self
    }
    /// The same dilation on both axes.
    pub fn dilation(self, d: usize) -> Self {
        self.dilation2((d, d))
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

/// Checks the shapes of a conv (or of the conv a transposed conv is the adjoint of) and
/// returns its geometry. `x`: `[n, cin, h, w]`, `w`: `[cout, cin/g, kh, kw]`.
pub(crate) fn geometry(
    op: &str,
    x: &[usize],
    w: &[usize],
    stride: (usize, usize),
    padding: (usize, usize),
    dilation: (usize, usize),
    groups: usize,
) -> ConvGeom {
    assert!(
        x.len() == 4 && w.len() == 4,
        "{op}: input {x:?} and weight {w:?} must both be 4-D"
    );
    assert!(
        stride.0 > 0 && stride.1 > 0 && dilation.0 > 0 && dilation.1 > 0 && groups > 0,
        "{op}: stride {stride:?}, dilation {dilation:?} and groups {groups} must be positive"
    );
    let (cout, kh, kw) = (w[0], w[2], w[3]);
    assert!(
        kh > 0
            && kw > 0
            && x[1].is_multiple_of(groups)
            && cout.is_multiple_of(groups)
            && w[1] * groups == x[1],
        "{op}: input {x:?} and weight {w:?} do not match with {groups} group(s)"
    );
    let ho = ConvGeom::out_len(x[2], kh, stride.0, padding.0, dilation.0);
    let wo = ConvGeom::out_len(x[3], kw, stride.1, padding.1, dilation.1);
    let (Some(ho), Some(wo)) = (ho, wo) else {
        panic!("{op}: kernel {w:?} (dilation {dilation:?}) is larger than the padded input {x:?}");
    };
    ConvGeom {
        n: x[0],
        cin: x[1],
        h: x[2],
        w: x[3],
        cout,
        kh,
        kw,
        stride,
        padding,
        dilation,
        groups,
        ho,
        wo,
    }
}

pub(crate) fn check_bias<F: Float>(op: &str, bias: Option<&Var<F>>, channels: usize) {
    if let Some(b) = bias {
        assert!(
            b.shape() == [channels],
            "{op}: bias {:?} does not match {channels} output channels",
            b.shape()
        );
    }
}

impl<F: Float> Var<F> {
    /// `F.conv2d(self, weight, bias, stride, padding, dilation, groups)` on an NCHW input.
    pub fn conv2d(&self, weight: &Var<F>, bias: Option<&Var<F>>, opts: Conv2dOpts) -> Var<F> {
        Var::conv2d_cat(&[self], weight, bias, opts)
    }

    /// `F.conv2d(torch.cat(parts, 1), weight, bias, ...)` without keeping the concatenation:
    /// the backward keeps the parts and joins them again (`conv_input::ConvInput`). RAFT's GRU reads
    /// `cat[h, x]` this way; each step's joined inputs were a quarter of a training step's
    /// saved activations.
    pub fn conv2d_cat(
        parts: &[&Var<F>],
        weight: &Var<F>,
        bias: Option<&Var<F>>,
        opts: Conv2dOpts,
    ) -> Var<F> {
        let input = ConvInput::new("conv2d", parts, false);
        conv2d_of(input, parts, weight, bias, opts, false)
    }

    /// `F.relu(F.conv2d(self, weight, bias, ...))` as one op: the relu is applied to the
    /// conv's output buffer in place, so no second tensor is made (RAFT's motion encoder and
    /// flow head; `docs/performance.md`, *Why the conv code is shaped so*).
    pub fn conv2d_relu(&self, weight: &Var<F>, bias: Option<&Var<F>>, opts: Conv2dOpts) -> Var<F> {
        Var::conv2d_cat_relu(&[self], weight, bias, opts)
    }

    /// `F.relu(F.conv2d(torch.cat(parts, 1), ...))`: [`Var::conv2d_cat`] then the in-place
    /// relu of [`Var::conv2d_relu`].
    pub fn conv2d_cat_relu(
        parts: &[&Var<F>],
        weight: &Var<F>,
        bias: Option<&Var<F>>,
        opts: Conv2dOpts,
    ) -> Var<F> {
        let input = ConvInput::new("conv2d_relu", parts, false);
        conv2d_of(input, parts, weight, bias, opts, true)
    }

    /// `F.conv2d(F.relu(self), weight, bias, ...)`, keeping `self` rather than `relu(self)`:
    /// after a norm, whose output the norm keeps anyway, the relu's output is not kept at all.
    pub fn conv2d_relu_input(
        &self,
        weight: &Var<F>,
        bias: Option<&Var<F>>,
        opts: Conv2dOpts,
    ) -> Var<F> {
        let input = ConvInput::new("conv2d", &[self], true);
        conv2d_of(input, &[self], weight, bias, opts, false)
    }
}

/// The conv of `input` (made of the values of `parts`), followed by a relu if `relu`,
/// recorded as one op.
fn conv2d_of<F: Float>(
    input: ConvInput<F>,
    parts: &[&Var<F>],
    weight: &Var<F>,
    bias: Option<&Var<F>>,
    o: Conv2dOpts,
    relu: bool,
) -> Var<F> {
    let geom = geometry(
        "conv2d",
        input.shape(),
        weight.shape(),
        o.stride,
        o.padding,
        o.dilation,
        o.groups,
    );
    check_bias("conv2d", bias, geom.cout);
    let w = weight.value_rc();
    let b = bias.map(|b| contiguous(b.value()).into_owned());
    // per group, [cout_g, k] x [k, ho wo] for each image; the same for each gradient
    let flops = move |products| {
        let (m, k, n) = (geom.cout_g(), geom.k(), geom.ho * geom.wo);
        crate::autograd::profile::count_gemm_flops(products * geom.n * geom.groups, m, k, n)
    };
    flops(1);
    let key = || conv_gemm::profile_key(&geom);
    let mut y = profile::conv_part(key, ConvPart::Forward, || {
        let taps = conv_gemm::forward_taps(&geom, &w);
        // The implicit GEMM reads the parts (through the relu) in place; im2col joins them.
        match (taps.as_deref(), input.planes()) {
            (Some(taps), Some(planes)) => {
                conv_implicit::forward(&geom, &planes, taps, b.as_deref())
            }
            (taps, _) => {
                let x = input.joined();
                conv_gemm::forward(&geom, &x, &contiguous(&w), taps, b.as_deref())
            }
        }
    });
    if relu {
        relu_in_place(&mut y);
    }
    let y = Rc::new(array(&[geom.n, geom.cout, geom.ho, geom.wo], y));
    // The relu's backward needs its output (d = [y > 0], as `Var::relu`'s).
    let kept = relu.then(|| Rc::clone(&y));
    let mut inputs = parts.to_vec();
    inputs.push(weight);
    inputs.extend(bias);
    let n_parts = parts.len();
    let name = if relu { "conv2d_relu" } else { "conv2d" };
    Var::from_op_shared(name, y, &inputs, move |g, need| {
        let need_x = need[..n_parts].iter().any(|&n| n);
        let (need_w, need_b) = (need[n_parts], need.get(n_parts + 1).copied());
        flops(need_x as usize + need_w as usize);
        let g = match &kept {
            Some(y) => Cow::Owned(zip_map(
                g,
                y,
                |g, y| if y > F::zero() { g } else { F::zero() },
            )),
            None => Cow::Borrowed(g),
        };
        let (gy, ws) = (contiguous(&g), contiguous(&w));
        let taps = need_x
            .then(|| conv_gemm::grad_input_taps(&geom, &w))
            .flatten();
        let taps = taps.as_deref();
        // The implicit weight gradient reads the parts (through the relu) in place, as the
        // forward does; joining them first was a copy of the input per backward (the GRU's
        // `cat[h, x]`).
        let planes = need_w
            .then(|| input.planes())
            .flatten()
            .filter(|_| conv_implicit::applies(&geom));
        let x = (need_w && planes.is_none()).then(|| input.joined());
        let dx = || need_x.then(|| conv_gemm::grad_input(&geom, &gy, &ws, taps));
        let dw = || match (&planes, &x) {
            (Some(planes), _) => Some(conv_weight_grad::grad_weight(&geom, planes, &gy)),
            (None, x) => x.as_ref().map(|x| conv_gemm::grad_weight(&geom, x, &gy)),
        };
        // The two gradients are independent: side by side on the pool.
        let (dx, dw) = profile::conv_grads(|| conv_gemm::profile_key(&geom), dx, dw);
        let mut grads = match dx {
            Some(dx) => input.part_grads(dx, &need[..n_parts]),
            None => vec![None; n_parts],
        };
        grads.push(dw.map(|d| array(w.shape(), d)));
        if let Some(need_b) = need_b {
            grads.push(need_b.then(|| array(&[geom.cout], conv_gemm::grad_bias(&geom, &gy))));
        }
        grads
    })
}

#[cfg(test)]
mod tests {
    use ndarray::{ArrayD, IxDyn};

    use super::*;
    use crate::autograd::gradcheck::{gradcheck, random_input};

    fn check(x: &[usize], w: &[usize], opts: Conv2dOpts, bias: bool, seed: u64) {
        let mut inputs = vec![random_input(x, seed), random_input(w, seed + 1)];
        if bias {
            inputs.push(random_input(&[w[0]], seed + 2));
        }
        gradcheck("conv2d", &inputs, |v| v[0].conv2d(&v[1], v.get(2), opts));
    }

    #[test]
    fn conv2d_gradients_plain_and_padded() {
        check(&[2, 3, 5, 7], &[4, 3, 3, 3], Conv2dOpts::new(), true, 1);
        check(
            &[2, 3, 5, 7],
            &[4, 3, 3, 2],
            Conv2dOpts::new().padding2((1, 2)),
            true,
            2,
        );
        check(&[1, 2, 6, 5], &[3, 2, 1, 1], Conv2dOpts::new(), false, 3);
    }

    #[test]
    fn conv2d_relu_gradients_and_values() {
        // Away from the kink: the pre-activations of this conv are all at least 1e-3 from 0, far
        // more than the finite differences move them.
        let (x, w, b) = (
            random_input(&[2, 3, 5, 6], 21),
            random_input(&[4, 3, 3, 3], 22),
            random_input(&[4], 23),
        );
        let pre = Var::constant(x.clone()).conv2d(
            &Var::constant(w.clone()),
            Some(&Var::constant(b.clone())),
            Conv2dOpts::new().padding(1),
        );
        assert!(
            pre.value().iter().all(|v| v.abs() > 1e-3),
            "pick another seed"
        );
        let o = Conv2dOpts::new().padding(1);
        gradcheck("conv2d_relu", &[x.clone(), w.clone(), b.clone()], |v| {
            v[0].conv2d_relu(&v[1], Some(&v[2]), o)
        });
        let fused = Var::constant(x).conv2d_relu(&Var::constant(w), Some(&Var::constant(b)), o);
        assert_eq!(fused.value(), pre.relu().value());
        let parts = [
            random_input(&[1, 2, 4, 4], 24),
            random_input(&[1, 3, 4, 4], 25),
        ];
        let w = random_input(&[3, 5, 1, 1], 26);
        gradcheck(
            "conv2d_relu",
            &[parts[0].clone(), parts[1].clone(), w],
            |v| Var::conv2d_cat_relu(&[&v[0], &v[1]], &v[2], None, Conv2dOpts::new()),
        );
    }

    #[test]
    fn kernel_columns_entirely_in_the_padding() {
        // k = 6, stride 2, padding 2 on a 2x2 input: some kernel columns only ever see padding
        // (this once sliced out of range in im2col).
        let o = Conv2dOpts::new().stride(2).padding(2);
        check(&[1, 2, 2, 2], &[3, 2, 6, 6], o, true, 9);
    }

    #[test]
    fn conv2d_gradients_stride_dilation_groups() {
        let o = Conv2dOpts::new()
            .stride2((2, 1))
            .padding(1)
            .dilation2((1, 2));
        check(&[2, 3, 7, 8], &[2, 3, 3, 2], o, true, 4);
        let o = Conv2dOpts::new().stride(2).padding(3);
        check(&[1, 2, 9, 11], &[3, 2, 7, 7], o, true, 5);
        let o = Conv2dOpts::new().padding(1).groups(2);
        check(&[2, 4, 5, 6], &[6, 2, 3, 3], o, true, 6);
        let o = Conv2dOpts::new().stride(2).dilation(2).groups(3);
        check(&[1, 3, 9, 7], &[3, 1, 2, 3], o, false, 7);
    }

    #[test]
    fn conv2d_gradients_separable_kernels() {
        check(
            &[2, 3, 5, 7],
            &[2, 3, 1, 5],
            Conv2dOpts::new().padding2((0, 2)),
            true,
            8,
        );
        check(
            &[2, 3, 5, 7],
            &[2, 3, 5, 1],
            Conv2dOpts::new().padding2((2, 0)),
            true,
            9,
        );
    }

    /// A large enough image that several row blocks (tiles) and color rounds are used.
    #[test]
    fn conv2d_tiled_matches_direct_sum() {
        let (x, w) = (
            random_input(&[2, 3, 40, 37], 10),
            random_input(&[5, 3, 3, 5], 11),
        );
        let b = random_input(&[5], 12);
        let o = Conv2dOpts::new().padding2((2, 1)).dilation2((2, 1));
        let y = Var::constant(x.clone()).conv2d(
            &Var::constant(w.clone()),
            Some(&Var::constant(b.clone())),
            o,
        );
        let (ho, wo) = (y.shape()[2], y.shape()[3]);
        assert_eq!((ho, wo), (40, 35));
        for (n, co, oy, ox) in [(0, 0, 0, 0), (1, 4, 39, 34), (1, 2, 17, 9), (0, 3, 21, 0)] {
            let mut s = b[[co]];
            for ci in 0..3 {
                for ki in 0..3 {
                    for kj in 0..5 {
                        let iy = (oy + 2 * ki) as isize - 2;
                        let ix = (ox + kj) as isize - 1;
                        if (0..40).contains(&iy) && (0..37).contains(&ix) {
                            s += w[[co, ci, ki, kj]] * x[[n, ci, iy as usize, ix as usize]];
                        }
                    }
                }
            }
            assert!(
                (y.value()[[n, co, oy, ox]] - s).abs() < 1e-12,
                "at {n},{co},{oy},{ox}"
            );
        }
    }

    #[test]
    #[should_panic(expected = "conv2d: input [1, 3, 5, 5] and weight [2, 4, 3, 3] do not match")]
    fn channel_mismatch_names_both_shapes() {
        let x = Var::constant(ArrayD::<f32>::zeros(IxDyn(&[1, 3, 5, 5])));
        let w = Var::constant(ArrayD::<f32>::zeros(IxDyn(&[2, 4, 3, 3])));
        x.conv2d(&w, None, Conv2dOpts::new());
    }
}
