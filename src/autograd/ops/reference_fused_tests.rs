//! The fused convs, `conv_transpose2d` and `residual_relu` against `reference`, with the
//! tolerance, pools and path checks of `reference_tests.rs`.

use super::*;
use crate::autograd::ops::ConvTranspose2dOpts;

/// Shapes for the implicit GEMM (stride 1, >= 8 channels per group) or for im2col (stride 2).
fn implicit_or_im2col() -> impl Strategy<Value = (Case, bool)> {
    let kernels = vec![(3, 3), (1, 5), (5, 1), (7, 7)];
    prop_oneof![
        cases(vec![8, 16], kernels.clone(), vec![(1, 1)], 2, 4).prop_map(|c| (c, true)),
        cases(vec![3, 8], kernels, vec![(2, 2), (2, 1)], 2, 4).prop_map(|c| (c, false)),
    ]
}

/// A `conv_transpose2d` case: `x [n, cin, h, w]`, `w [cin, cout / groups, kh, kw]`.
#[derive(Clone, Copy, Debug)]
struct TCase {
    x: [usize; 4],
    w: [usize; 4],
    o: ConvTranspose2dOpts,
    seed: u64,
}

fn transpose_cases() -> impl Strategy<Value = TCase> {
    (
        (
            1..=2usize,
            1..=4usize,
            prop::sample::select(vec![2usize, 8, 9]),
            1..=2usize,
        ),
        (
            prop::sample::select(vec![(3, 3), (4, 4), (1, 5), (5, 1), (2, 3)]),
            prop::sample::select(vec![(1, 1), (2, 2), (2, 1)]),
        ),
        (
            1..=2usize,
            0..=3usize,
            0..=3usize,
            0..=1usize,
            3..=7usize,
            3..=7usize,
            any::<u64>(),
        ),
    )
        .prop_map(
            |((n, cin_g, cout_g, g), ((kh, kw), s), (d, ph, pw, op, h, w, seed))| {
                // Padding up to half the dilated kernel (a non-empty output); output padding below
                // the stride or the dilation, as PyTorch requires.
                let (ph, pw) = (ph.min(d * (kh - 1) / 2), pw.min(d * (kw - 1) / 2));
                let op = |s: usize| if op < s.max(d) { op } else { 0 };
                let o = ConvTranspose2dOpts {
                    stride: s,
                    padding: (ph, pw),
                    output_padding: (op(s.0), op(s.1)),
                    dilation: (d, d),
                    groups: g,
                };
                TCase {
                    x: [n, cin_g * g, h, w],
                    w: [cin_g * g, cout_g, kh, kw],
                    o,
                    seed,
                }
            },
        )
}

impl TCase {
    /// The conv this transposed conv is the adjoint of (as `conv_transpose2d` builds it).
    fn geom(&self, y: &[usize]) -> ConvGeom {
        let o = self.o;
        let mut g = geometry(
            "t",
            &[y[0], y[1], y[2], y[3]],
            &self.w,
            o.stride,
            o.padding,
            o.dilation,
            o.groups,
        );
        (g.ho, g.wo) = (self.x[2], self.x[3]);
        g
    }
}

fn check_transpose_in<F: Float>(c: &TCase, pool: &ThreadPool) -> TestCaseResult {
    let (x, w) = (values(&c.x, c.seed), values(&c.w, c.seed + 1));
    let b = values(&[c.w[1] * c.o.groups], c.seed + 2);
    let y = reference::conv_transpose2d(&x, &w, Some(&b), c.o);
    let my = reference::conv_transpose2d(&abs(&x), &abs(&w), Some(&abs(&b)), c.o);
    let gy = values(y.shape(), c.seed + 3);
    let gw = reference::conv_transpose2d_backward(&x, &w, &gy, c.o);
    let gm = reference::conv_transpose2d_backward(&abs(&x), &abs(&w), &abs(&gy), c.o);
    // Its forward is the adjoint conv's input gradient: implicit for stride 1 with >= 8
    // channels per group and no output padding (which the adjoint conv would not produce).
    let implicit = c.o.stride == (1, 1) && c.w[1] >= 8 && c.o.output_padding == (0, 0);
    let (p, got) = pool.install(|| {
        let tape = Tape::new();
        let [xv, wv, bv] = [&x, &w, &b].map(|a| tape.leaf(convert::<f64, F>(a)));
        let yv = xv.conv_transpose2d(&wv, Some(&bv), c.o);
        let g = yv.backward_with(convert(&gy));
        let got = [
            yv.value().clone(),
            g.get_or_zeros(&xv),
            g.get_or_zeros(&wv),
            g.get_or_zeros(&bv),
        ];
        (paths(&c.geom(yv.shape())), got)
    });
    prop_assert_eq!(p[1] == Implicit, implicit, "{:?}: paths {:?}", c, p);
    let [yf, dx, dw, db] = got;
    close("y", &yf, &y, &my)?;
    close("dx", &dx, &gw.x, &gm.x)?;
    close("dw", &dw, &gw.w, &gm.w)?;
    close("db", &db, &gw.b, &gm.b)
}

proptest! {
    // a fixed seed: the same cases every run (set PROPTEST_RNG_SEED to explore others)
    #![proptest_config(ProptestConfig {
        cases: 24,
        rng_seed: proptest::test_runner::RngSeed::Fixed(2023),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// `conv2d_relu`, `conv2d_cat`, `conv2d_cat_relu` (two parts) and `conv2d_relu_input`,
    /// forward and all gradients, on implicit-GEMM and im2col shapes.
    #[test]
    fn fused_convs_match_reference((c, implicit) in implicit_or_im2col()) {
        let plain = want(&c, false, false)?;
        let relu_y = want(&c, false, true)?;
        let relu_x = want(&c, true, false)?;
        for pool in pools() {
            prop_assert_eq!(pool.install(|| paths(&c.geom()))[0] == Implicit, implicit);
            for (op, r) in [(Op::Cat, &plain), (Op::Relu, &relu_y), (Op::CatRelu, &relu_y), (Op::ReluInput, &relu_x)] {
                check_op_in::<f32>(op, &c, r, pool)?;
                check_op_in::<f64>(op, &c, r, pool)?;
            }
        }
    }

    /// `conv_transpose2d` (stride, padding, output padding, dilation, groups), forward and
    /// all gradients.
    #[test]
    fn conv_transpose2d_matches_reference(c in transpose_cases()) {
        for pool in pools() {
            check_transpose_in::<f32>(&c, pool)?;
            check_transpose_in::<f64>(&c, pool)?;
        }
    }

    /// `residual_relu`, on arrays below and above the parallel threshold of `zip_map`.
    #[test]
    fn residual_relu_matches_reference(n in 1..=3usize, side in prop::sample::select(vec![5usize, 17, 64]), seed in any::<u64>()) {
        for pool in pools() {
            check_residual_in::<f32>([n, 9, side, side], seed, pool)?;
            check_residual_in::<f64>([n, 9, side, side], seed, pool)?;
        }
    }
}

fn check_residual_in<F: Float>(shape: [usize; 4], seed: u64, pool: &ThreadPool) -> TestCaseResult {
    let (x, br, g) = (
        values(&shape, seed),
        values(&shape, seed + 1),
        values(&shape, seed + 2),
    );
    let (out, dx, dbr) = reference::residual_relu(&x, &br, &g);
    let [o, gx, gb] = pool.install(|| {
        let tape = Tape::new();
        let [xv, bv] = [&x, &br].map(|a| tape.leaf(convert::<f64, F>(a)));
        let y = xv.residual_relu(&bv);
        let grads = y.backward_with(convert(&g));
        [
            y.value().clone(),
            grads.get_or_zeros(&xv),
            grads.get_or_zeros(&bv),
        ]
    });
    close("out", &o, &out, &(&abs(&x) + &abs(&br)))?;
    // The masks agree exactly (a rounded sum has the sign of the exact sum), so the gradients
    // are copies of dL/dout or zeros: exact.
    close("dx", &gx, &dx, &ArrayD::zeros(dx.raw_dim()))?;
    close("dbranch", &gb, &dbr, &ArrayD::zeros(dbr.raw_dim()))
}
