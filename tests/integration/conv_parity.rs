//! Forward parity with PyTorch for conv2d, conv_transpose2d, unfold and avg_pool2d, on the
//! float64 fixtures written by `scripts/fixtures/make_conv_fixtures.py`. Each case runs in
//! f64 (agreement to round-off) and in f32 (relative error ~1e-5, as training runs).

use std::collections::BTreeMap;

use ndarray::{ArrayD, IxDyn};
use safetensors::{Dtype, SafeTensors};

use focusflow::autograd::ops::{Conv2dOpts, ConvTranspose2dOpts};
use focusflow::autograd::tensor::convert;
use focusflow::autograd::{Float, Var};

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/ops_conv.safetensors"
);

fn load() -> BTreeMap<String, ArrayD<f64>> {
    let bytes = std::fs::read(FIXTURE).expect("fixture file");
    let st = SafeTensors::deserialize(&bytes).expect("valid safetensors");
    st.tensors()
        .into_iter()
        .map(|(name, view)| {
            assert_eq!(view.dtype(), Dtype::F64, "{name}");
            let data: Vec<f64> = view
                .data()
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect();
            (
                name,
                ArrayD::from_shape_vec(IxDyn(view.shape()), data).unwrap(),
            )
        })
        .collect()
}

/// Runs `f` on the case's `x`, `w` and optional `b` in both precisions and compares with `y`.
fn check(
    t: &BTreeMap<String, ArrayD<f64>>,
    case: &str,
    f32_op: impl Fn(&Var<f32>, Option<&Var<f32>>, Option<&Var<f32>>) -> Var<f32>,
    f64_op: impl Fn(&Var<f64>, Option<&Var<f64>>, Option<&Var<f64>>) -> Var<f64>,
) {
    let get = |k: &str| t.get(&format!("{case}.{k}")).cloned();
    let want = get("y").unwrap_or_else(|| panic!("fixture has no case {case}"));
    fn run<F: Float>(
        x: &ArrayD<f64>,
        w: Option<&ArrayD<f64>>,
        b: Option<&ArrayD<f64>>,
        op: impl Fn(&Var<F>, Option<&Var<F>>, Option<&Var<F>>) -> Var<F>,
    ) -> ArrayD<f64> {
        let c = |a: &ArrayD<f64>| Var::constant(convert::<f64, F>(a));
        let (w, b) = (w.map(c), b.map(c));
        convert(op(&c(x), w.as_ref(), b.as_ref()).value())
    }
    let (x, w, b) = (get("x").expect("x"), get("w"), get("b"));
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (got, tol) in [
        (run::<f64>(&x, w.as_ref(), b.as_ref(), &f64_op), 1e-12),
        (run::<f32>(&x, w.as_ref(), b.as_ref(), &f32_op), 1e-5),
    ] {
        assert_eq!(got.shape(), want.shape(), "{case}: shape");
        for (i, (g, e)) in got.iter().zip(want.iter()).enumerate() {
            let err = (g - e).abs() / scale.max(1e-8);
            assert!(
                err <= tol,
                "{case}: element {i}: {g} vs torch {e} (error {err:e} > {tol:e})"
            );
        }
    }
}

macro_rules! both {
    ($t:expr, $case:expr, |$x:ident, $w:ident, $b:ident| $body:expr) => {
        check($t, $case, |$x, $w, $b| $body, |$x, $w, $b| $body)
    };
}

#[test]
fn conv2d_matches_pytorch() {
    let t = load();
    let o = |s: (usize, usize), p: (usize, usize), d: (usize, usize), g: usize| {
        Conv2dOpts::new()
            .stride2(s)
            .padding2(p)
            .dilation2(d)
            .groups(g)
    };
    let cases = [
        ("conv_3x3_pad1", o((1, 1), (1, 1), (1, 1), 1)),
        ("conv_7x7_s2_p3", o((2, 2), (3, 3), (1, 1), 1)),
        ("conv_1x5", o((1, 1), (0, 2), (1, 1), 1)),
        ("conv_5x1", o((1, 1), (2, 0), (1, 1), 1)),
        ("conv_dil_groups", o((2, 1), (2, 1), (2, 3), 2)),
        ("conv_1x1", o((1, 1), (0, 0), (1, 1), 1)),
    ];
    for (case, opts) in cases {
        both!(&t, case, |x, w, b| x.conv2d(w.unwrap(), b, opts));
    }
}

#[test]
fn conv_transpose2d_matches_pytorch() {
    let t = load();
    let o = |s, p, op, d, groups| ConvTranspose2dOpts {
        stride: s,
        padding: p,
        output_padding: op,
        dilation: d,
        groups,
    };
    let cases = [
        ("deconv_4x4_s2_p1", o((2, 2), (1, 1), (0, 0), (1, 1), 1)),
        ("deconv_outpad", o((2, 3), (1, 0), (1, 2), (1, 1), 1)),
        ("deconv_dil_groups", o((1, 2), (1, 1), (0, 1), (2, 1), 2)),
    ];
    for (case, opts) in cases {
        both!(&t, case, |x, w, b| x.conv_transpose2d(w.unwrap(), b, opts));
    }
}

#[test]
fn unfold_and_avg_pool2d_match_pytorch() {
    let t = load();
    both!(&t, "unfold_3x3_p1", |x, _w, _b| x.unfold((3, 3), (1, 1)));
    both!(&t, "unfold_2x3_p02", |x, _w, _b| x.unfold((2, 3), (0, 2)));
    both!(&t, "avg_pool_2x2_s2", |x, _w, _b| x
        .avg_pool2d((2, 2), (2, 2)));
    both!(&t, "avg_pool_3x2_s12", |x, _w, _b| x
        .avg_pool2d((3, 2), (1, 2)));
}
