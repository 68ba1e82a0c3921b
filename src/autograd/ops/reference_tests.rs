//! Every optimised conv path against the nested loops of `reference`, through the public
//! `Var` ops (forward and all gradients), in f32 and f64, on rayon pools of 1 and 2 threads.
//!
//! Each property draws shapes meant for one family of paths and asserts, on each pool, that
//! the dispatchers' own selectors (`conv_implicit::applies` / `adjoint`,
//! `conv_weight_grad::splits_by_tap`) send them there.
//!
//! Tolerance: `|fast - reference| <= TOL * magnitude` per element, where the magnitude is
//! the same sum over absolute values (the op applied to `|x|`, `|w|`, `|b|`, `|dL/dy|`), the
//! scale of the rounding error of any order of summation. `TOL` is `2e-5` for f32 (170
//! ulps, for sums of up to ~900 terms) and `1e-13` for f64. Inputs are f32 values, so one
//! f64 reference serves both types.

use std::sync::OnceLock;

use ndarray::{concatenate, ArrayD, Axis, Slice};
use proptest::prelude::*;
use proptest::test_runner::TestCaseResult;
use rayon::ThreadPool;

use super::*;
use crate::autograd::gradcheck::random_input;
use crate::autograd::ops::conv::geometry;
use crate::autograd::ops::conv_implicit::{adjoint, applies};
use crate::autograd::ops::conv_tile::tiles;
use crate::autograd::ops::conv_weight_grad::splits_by_tap;
use crate::autograd::ops::im2col::ConvGeom;
use crate::autograd::ops::reference;
use crate::autograd::tensor::convert;
use crate::autograd::{Float, Tape, Var};

/// The kernel a conv's forward, input gradient or weight gradient runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Path {
    /// Stride-1 implicit GEMM on tap-major weights (the input gradient as the adjoint conv).
    Implicit,
    /// im2col + GEMM (forward, weight gradient); `W^T dY` + col2im (input gradient).
    Im2col,
    /// 1x1 stride-1 unpadded: the input planes are the GEMM operand.
    Pointwise,
    /// Weight gradient of the implicit formulation, split by tap / by block.
    ByTap,
    ByBlock,
}
use Path::*;

/// `[forward, input gradient, weight gradient]` of `geom` on the current pool, by the
/// predicates `conv_gemm::{forward, grad_input, grad_weight}` dispatch on.
fn paths(geom: &ConvGeom) -> [Path; 3] {
    let fwd = match (applies(geom), geom.pointwise()) {
        (true, _) => Implicit,
        (false, true) => Pointwise,
        (false, false) => Im2col,
    };
    let dx = if adjoint(geom).is_some() {
        Implicit
    } else {
        Im2col
    };
    let dw = match applies(geom) {
        false => Im2col,
        true if splits_by_tap(geom, tiles(geom).len()) => ByTap,
        true => ByBlock,
    };
    [fwd, dx, dw]
}

fn pools() -> &'static [ThreadPool; 2] {
    static POOLS: OnceLock<[ThreadPool; 2]> = OnceLock::new();
    POOLS.get_or_init(|| {
        [1, 2].map(|n| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n);
            pool.build().expect("thread pool")
        })
    })
}

fn tol<F: Float>() -> f64 {
    if F::epsilon().as_f64() > 1e-10 {
        2e-5
    } else {
        1e-13
    }
}

/// Seeded values in [-1, 1), each an f32.
fn values(shape: &[usize], seed: u64) -> ArrayD<f64> {
    convert(&convert::<f64, f32>(&random_input(shape, seed)))
}

fn abs(a: &ArrayD<f64>) -> ArrayD<f64> {
    a.mapv(f64::abs)
}

fn close<F: Float>(
    what: &str,
    got: &ArrayD<F>,
    want: &ArrayD<f64>,
    mag: &ArrayD<f64>,
) -> TestCaseResult {
    prop_assert_eq!(got.shape(), want.shape(), "{}: shape", what);
    let tol = tol::<F>();
    for (i, ((g, w), m)) in got.iter().zip(want).zip(mag).enumerate() {
        let err = (g.as_f64() - w).abs();
        prop_assert!(err <= tol * m, "{what}[{i}]: {g} vs {w} (magnitude {m})");
    }
    Ok(())
}

/// A conv2d case: `x [n, cin, h, w]`, `w [cout, cin / groups, kh, kw]`, optional bias.
#[derive(Clone, Copy, Debug)]
struct Case {
    x: [usize; 4],
    w: [usize; 4],
    o: Conv2dOpts,
    bias: bool,
    seed: u64,
}

impl Case {
    fn geom(&self) -> ConvGeom {
        let o = self.o;
        geometry(
            "case", &self.x, &self.w, o.stride, o.padding, o.dilation, o.groups,
        )
    }
}

/// Shapes with `cin_g` input channels per group, kernels from `kernels`, strides from
/// `strides`; the image is at least as large as the dilated kernel, sides odd or even.
fn cases(
    cin_g: Vec<usize>,
    kernels: Vec<(usize, usize)>,
    strides: Vec<(usize, usize)>,
    max_groups: usize,
    max_cout_g: usize,
) -> impl Strategy<Value = Case> {
    (
        (
            1..=2usize,
            prop::sample::select(cin_g),
            1..=max_cout_g,
            1..=max_groups,
        ),
        (
            prop::sample::select(kernels),
            prop::sample::select(strides),
            1..=2usize,
            0..=3usize,
            0..=3usize,
        ),
        (4..=11usize, 4..=11usize, any::<bool>(), any::<u64>()),
    )
        .prop_map(
            |((n, cin_g, cout_g, g), ((kh, kw), s, d, ph, pw), (h, w, bias, seed))| {
                // Dilation only for small kernels, to keep the images small.
                let d = if kh.max(kw) <= 3 { d } else { 1 };
                let (sh, sw) = (d * (kh - 1), d * (kw - 1));
                let (ph, pw) = (ph.min(sh + 1), pw.min(sw + 1));
                let o = Conv2dOpts::new()
                    .stride2(s)
                    .padding2((ph, pw))
                    .dilation(d)
                    .groups(g);
                Case {
                    x: [n, cin_g * g, h.max(sh + 1), w.max(sw + 1)],
                    w: [cout_g * g, cin_g, kh, kw],
                    o,
                    bias,
                    seed,
                }
            },
        )
}

/// The reference's forward and gradients of a case, with their magnitudes.
struct Want {
    x: ArrayD<f64>,
    w: ArrayD<f64>,
    b: ArrayD<f64>,
    /// `dL/dy`, the seed of the backward.
    seed: ArrayD<f64>,
    y: (ArrayD<f64>, ArrayD<f64>),
    grads: (reference::ConvGrads, reference::ConvGrads),
}

fn relu(a: &ArrayD<f64>) -> ArrayD<f64> {
    a.mapv(|v| v.max(0.0))
}

/// The reference for `[relu](conv2d([relu](x), w, b))` (`relu_x`, `relu_y`).
fn want(c: &Case, relu_x: bool, relu_y: bool) -> Result<Want, TestCaseError> {
    let (x, w) = (values(&c.x, c.seed), values(&c.w, c.seed + 1));
    let b = values(&[c.w[0]], c.seed + 2);
    let bias = |b| c.bias.then_some(b);
    let xin = if relu_x { relu(&x) } else { x.clone() };
    let mut y = reference::conv2d(&xin, &w, bias(&b), c.o);
    let my = reference::conv2d(&abs(&xin), &abs(&w), bias(&abs(&b)), c.o);
    let seed = values(y.shape(), c.seed + 3);
    let mut gy = seed.clone();
    if relu_y {
        // The op masks dL/dy with its own output: away from the kink, the masks agree.
        let clear = |(y, m): (&f64, &f64)| *m == 0.0 || y.abs() > 2.0 * tol::<f32>() * m;
        prop_assume!(y.iter().zip(&my).all(clear), "a pre-activation near 0");
        gy.zip_mut_with(&y, |g, &y| *g = if y > 0.0 { *g } else { 0.0 });
        y = relu(&y);
    }
    let mut grads = reference::conv2d_backward(&xin, &w, &gy, c.o);
    let mut mg = reference::conv2d_backward(&abs(&xin), &abs(&w), &abs(&gy), c.o);
    if relu_x {
        for d in [&mut grads.x, &mut mg.x] {
            d.zip_mut_with(&x, |d, &x| *d = if x > 0.0 { *d } else { 0.0 });
        }
    }
    Ok(Want {
        x,
        w,
        b,
        seed,
        y: (y, my),
        grads: (grads, mg),
    })
}

/// The conv ops of `Var` (the fused ones read the input's channels from two parts).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Op {
    Conv2d,
    Relu,
    ReluInput,
    Cat,
    CatRelu,
}

impl Op {
    fn apply<F: Float>(
        self,
        x: &[&Var<F>],
        w: &Var<F>,
        b: Option<&Var<F>>,
        o: Conv2dOpts,
    ) -> Var<F> {
        match self {
            Op::Conv2d => x[0].conv2d(w, b, o),
            Op::Relu => x[0].conv2d_relu(w, b, o),
            Op::ReluInput => x[0].conv2d_relu_input(w, b, o),
            Op::Cat => Var::conv2d_cat(x, w, b, o),
            Op::CatRelu => Var::conv2d_cat_relu(x, w, b, o),
        }
    }
}

/// `Var::conv2d` (forward and all gradients) against the reference, on both pools, in f32
/// and f64; asserts on each pool that the case takes the paths `expect`.
fn check_conv2d(c: &Case, expect: [Path; 3]) -> TestCaseResult {
    let r = want(c, false, false)?;
    for pool in pools() {
        let p = pool.install(|| paths(&c.geom()));
        let threads = pool.current_num_threads();
        prop_assert_eq!(p, expect, "{:?} at {} thread(s)", c, threads);
        check_op_in::<f32>(Op::Conv2d, c, &r, pool)?;
        check_op_in::<f64>(Op::Conv2d, c, &r, pool)?;
    }
    Ok(())
}

/// `op` on `pool` in `F` against the reference `r`.
fn check_op_in<F: Float>(op: Op, c: &Case, r: &Want, pool: &ThreadPool) -> TestCaseResult {
    let [x, w, b, seed] = [&r.x, &r.w, &r.b, &r.seed].map(convert::<f64, F>);
    // The two-part ops get the channels split in two (one part if there is one channel).
    let split = if matches!(op, Op::Cat | Op::CatRelu) {
        c.x[1].div_ceil(2)
    } else {
        c.x[1]
    };
    let ([y, dx, dw], db) = pool.install(|| {
        let tape = Tape::new();
        let parts: Vec<Var<F>> = [0..split, split..c.x[1]]
            .into_iter()
            .filter(|r| !r.is_empty())
            .map(|r| tape.leaf(x.slice_axis(Axis(1), Slice::from(r)).to_owned()))
            .collect();
        let [wv, bv] = [w, b].map(|a| tape.leaf(a));
        let refs: Vec<&Var<F>> = parts.iter().collect();
        let y = op.apply(&refs, &wv, c.bias.then_some(&bv), c.o);
        let g = y.backward_with(seed);
        let dxs: Vec<ArrayD<F>> = parts.iter().map(|p| g.get_or_zeros(p)).collect();
        let dx = concatenate(Axis(1), &dxs.iter().map(|d| d.view()).collect::<Vec<_>>());
        let got = [
            y.value().clone(),
            dx.expect("same images"),
            g.get_or_zeros(&wv),
        ];
        (got, g.get(&bv).cloned())
    });
    let ((gw, gm), (yw, ym)) = (&r.grads, &r.y);
    close("y", &y, yw, ym)?;
    close("dx", &dx, &gw.x, &gm.x)?;
    close("dw", &dw, &gw.w, &gm.w)?;
    prop_assert_eq!(db.is_some(), c.bias);
    match db {
        Some(db) => close("db", &db, &gw.b, &gm.b),
        None => Ok(()),
    }
}

/// Whether a stride-1 conv has a stride-1 adjoint: padding within the dilated kernel.
fn has_adjoint(g: &ConvGeom) -> bool {
    g.padding.0 <= g.dilation.0 * (g.kh - 1) && g.padding.1 <= g.dilation.1 * (g.kw - 1)
}

const KERNELS: [(usize, usize); 6] = [(3, 3), (1, 5), (5, 1), (7, 7), (2, 3), (3, 1)];

proptest! {
    // a fixed seed: the same cases every run (set PROPTEST_RNG_SEED to explore others)
    #![proptest_config(ProptestConfig {
        cases: 32,
        rng_seed: proptest::test_runner::RngSeed::Fixed(2023),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Stride 1, >= 8 and >= 16 input channels per group: implicit GEMM forward on tap-major
    /// weights, weight gradient by block, input gradient as the adjoint implicit conv (or
    /// col2im when the padding exceeds the dilated kernel, which has no stride-1 adjoint).
    #[test]
    fn implicit_gemm_matches_reference(c in cases(vec![8, 9, 16, 17], KERNELS.to_vec(), vec![(1, 1)], 2, 13)) {
        let dx = if has_adjoint(&c.geom()) { Implicit } else { Im2col };
        check_conv2d(&c, [Implicit, dx, ByBlock])?;
    }

    /// Stride 2 (either axis), or fewer than 8 input channels per group: im2col everywhere;
    /// 1x1 stride-1 unpadded convs skip the im2col copy.
    #[test]
    fn im2col_matches_reference(
        c in cases(vec![1, 3, 7, 8, 16], [&KERNELS[..], &[(1, 1), (4, 4)]].concat(), vec![(2, 2), (2, 1), (1, 2), (1, 1)], 3, 5)
            .prop_filter("im2col shapes", |c| c.o.stride != (1, 1) || c.w[1] < 8)
    ) {
        let fwd = if c.geom().pointwise() { Pointwise } else { Im2col };
        check_conv2d(&c, [fwd, Im2col, Im2col])?;
    }

    /// Few blocks and >= 64 input channels per group: the weight gradient split by tap.
    #[test]
    fn weight_grad_by_tap_matches_reference(
        c in cases(vec![64, 72], vec![(3, 3), (1, 5), (5, 1)], vec![(1, 1)], 1, 4)
            // at most 6x6 with padding <= 1, batch <= 2: at most 2 blocks (see
            // conv_tile::rows_per_tile), so split by tap on 1 and 2 threads alike
            .prop_map(|c| Case {
                x: [c.x[0], c.x[1], c.x[2].min(6), c.x[3].min(6)],
                o: Conv2dOpts { padding: (c.o.padding.0.min(1), c.o.padding.1.min(1)), ..c.o },
                ..c
            })
    ) {
        let dx = if has_adjoint(&c.geom()) { Implicit } else { Im2col };
        check_conv2d(&c, [Implicit, dx, ByTap])?;
    }
}

/// The shapes RAFT's convs have (and odd variants), each against the reference in f32 (our
/// AVX-512 or AVX2 kernel where the CPU has one, `conv_kernel`) and f64 (the `gemm` crate) on
/// both pools: the update block's 3x3 GRU conv at 2x12x16 (weight gradient by tap, 242 input
/// channels: tiles of 64 rows and a last one of 50), its 1x5 and 5x1 convs (130 channels), an
/// encoder 3x3 on an odd-sized map (weight gradient by block), a dilated 3x3, the 3x3 and 1x1
/// stride-2 convs and the 7x7 stride-2 stem.
#[test]
fn raft_shapes_match_reference() {
    let pad = |p: (usize, usize)| Conv2dOpts::new().padding2(p);
    let cases = [
        ([2, 242, 12, 16], [96, 242, 3, 3], pad((1, 1))),
        ([2, 130, 12, 16], [64, 130, 1, 5], pad((0, 2))),
        ([2, 130, 12, 16], [64, 130, 5, 1], pad((2, 0))),
        ([1, 64, 24, 37], [64, 64, 3, 3], pad((1, 1))),
        ([1, 20, 13, 17], [13, 20, 3, 3], pad((2, 2)).dilation(2)),
        ([1, 64, 23, 31], [96, 64, 3, 3], pad((1, 1)).stride(2)),
        ([1, 64, 23, 31], [96, 64, 1, 1], Conv2dOpts::new().stride(2)),
        ([1, 3, 45, 61], [32, 3, 7, 7], pad((3, 3)).stride(2)),
    ];
    for (i, (x, w, o)) in cases.into_iter().enumerate() {
        let c = Case {
            x,
            w,
            o,
            bias: true,
            seed: 90 + 4 * i as u64,
        };
        let r = want(&c, false, false).unwrap();
        for pool in pools() {
            check_op_in::<f32>(Op::Conv2d, &c, &r, pool).unwrap();
            check_op_in::<f64>(Op::Conv2d, &c, &r, pool).unwrap();
        }
    }
}

/// [`raft_shapes_match_reference`] on our AVX2 kernel on a CPU whose default is AVX-512 (the
/// kernel is chosen once per process, so the test binary runs that test again in a child
/// process with `FOCUSFLOW_CONV_KERNEL=avx2`). Elsewhere the default run covers it already.
#[test]
fn raft_shapes_match_reference_on_the_avx2_kernel() {
    #[cfg(target_arch = "x86_64")]
    let both = std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma");
    #[cfg(not(target_arch = "x86_64"))]
    let both = false;
    if !both || std::env::var("FOCUSFLOW_CONV_KERNEL").is_ok() {
        return;
    }
    let name = "autograd::ops::reference::tests::raft_shapes_match_reference";
    let me = std::env::current_exe().expect("the test binary's path");
    let out = std::process::Command::new(me)
        .args(["--exact", name, "--test-threads", "1"])
        .env("FOCUSFLOW_CONV_KERNEL", "avx2")
        .output()
        .expect("the test binary runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("1 passed"), "the child ran no test:\n{text}");
}

#[path = "reference_fused_tests.rs"]
mod fused;
