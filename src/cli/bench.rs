//! `focusflow bench`: speed figures printed as JSON lines.
//!
//! `focusflow bench ops` times the kernels the networks spend their time in, each as the
//! median of several runs after a warm-up, and gives every conv as a ratio to the sgemm figure
//! of the same run (the machine is shared, so ratios are steadier than absolute times).

use std::time::Instant;

use clap::{Args, Subcommand};
use ndarray::{Array2, ArrayD, IxDyn};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use crate::autograd::gemm::{matmul_into, Par};
use crate::autograd::ops::Conv2dOpts;
use crate::autograd::tensor::uniform;
use crate::autograd::{Tape, Var};

/// Arguments of `focusflow bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

/// What to benchmark.
#[derive(Subcommand, Debug)]
pub enum BenchWhat {
    /// GEMM, conv2d and the correlation volume, each as GFLOP/s and as a ratio to the GEMM.
    Ops {
        /// Timed runs per case (after one warm-up run); the median is reported.
        #[arg(long, default_value_t = 7)]
        runs: usize,
    },
}

/// Runs the benchmark.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchWhat::Ops { runs } => {
            anyhow::ensure!(runs >= 1, "bench ops: --runs must be at least 1");
            bench_ops(runs);
            Ok(())
        }
    }
}

/// Median, min and max seconds of `runs` calls of `f` after one warm-up call.
fn time(runs: usize, mut f: impl FnMut()) -> (f64, f64, f64) {
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    (t[t.len() / 2], t[0], t[t.len() - 1])
}

/// Times one case and prints its JSON line; returns its GFLOP/s.
fn case(name: &str, flops: f64, sgemm: Option<f64>, runs: usize, f: impl FnMut()) -> f64 {
    let (median, min, max) = time(runs, f);
    let gflops = flops / median / 1e9;
    let mut line = json!({
        "case": name, "median_s": median, "min_s": min, "max_s": max, "gflops": gflops,
    });
    if let Some(base) = sgemm {
        line["ratio_to_sgemm"] = json!(gflops / base);
    }
    println!("{line}");
    gflops
}

fn rand(shape: &[usize], seed: u64) -> ArrayD<f32> {
    uniform(shape, -1.0, 1.0, &mut ChaCha8Rng::seed_from_u64(seed))
}

fn rand2(r: usize, c: usize, seed: u64) -> Array2<f32> {
    rand(&[r, c], seed).into_dimensionality().expect("2-D")
}

/// One conv case: forward only, or forward plus the backward of every input.
fn conv_case(
    name: &str,
    x: [usize; 4],
    w: [usize; 4],
    opts: Conv2dOpts,
    backward: bool,
    sgemm: f64,
    runs: usize,
) {
    let (xv, wv, bv) = (rand(&x, 10), rand(&w, 11), rand(&[w[0]], 12));
    let f = || {
        let tape = Tape::<f32>::new();
        let (xi, wi, bi) = if backward {
            (
                tape.leaf(xv.clone()),
                tape.leaf(wv.clone()),
                tape.leaf(bv.clone()),
            )
        } else {
            let c = |a: &ArrayD<f32>| Var::constant(a.clone());
            (c(&xv), c(&wv), c(&bv))
        };
        let y = xi.conv2d(&wi, Some(&bi), opts);
        if backward {
            let seed = ArrayD::from_elem(IxDyn(y.shape()), 1.0);
            std::hint::black_box(y.backward_with(seed));
        }
        std::hint::black_box(y);
    };
    let probe = Var::constant(xv.clone()).conv2d(&Var::constant(wv.clone()), None, opts);
    let out_px = probe.shape()[0] * probe.shape()[2] * probe.shape()[3];
    // Forward: 2 * pixels * Cout * (Cin/g * kh * kw); the backward adds input and weight grads.
    let macs = out_px * w[0] * w[1] * w[2] * w[3];
    let passes = if backward { 3.0 } else { 1.0 };
    case(name, 2.0 * macs as f64 * passes, Some(sgemm), runs, f);
}

fn bench_ops(runs: usize) {
    let n = 1024;
    let (a, b) = (rand2(n, n, 1), rand2(n, n, 2));
    let mut c = Array2::<f32>::zeros((n, n));
    let flops = 2.0 * (n * n * n) as f64;
    let sgemm = case("sgemm_1024", flops, None, runs, || {
        matmul_into(c.view_mut(), a.view(), b.view(), 0.0, Par::Auto)
    });
    case(
        "sgemm_1024_matrixmultiply_1thread",
        flops,
        None,
        runs,
        || c = a.dot(&b),
    );

    let opts = Conv2dOpts::new().padding(1);
    let (x, w) = ([1, 64, 96, 128], [64, 64, 3, 3]);
    conv_case("conv3x3_64_64_96x128_fwd", x, w, opts, false, sgemm, runs);
    conv_case(
        "conv3x3_64_64_96x128_fwd_bwd",
        x,
        w,
        opts,
        true,
        sgemm,
        runs,
    );
    let opts = Conv2dOpts::new().stride(2).padding(3);
    let (x, w) = ([2, 3, 368, 496], [64, 3, 7, 7]);
    conv_case("conv7x7s2_3_64_368x496_fwd", x, w, opts, false, sgemm, runs);

    // RAFT's all-pairs correlation at 1/8 of 368x496: fmap1^T fmap2 per image, as the op.
    let (hw, d) = (46 * 62, 256);
    let f1 = Var::constant(rand(&[2, hw, d], 3));
    let f2 = Var::constant(rand(&[2, d, hw], 4));
    let flops = 2.0 * (2 * hw * hw * d) as f64;
    case(
        "corr_matmul_2x2852x256x2852",
        flops,
        Some(sgemm),
        runs,
        || {
            std::hint::black_box(f1.matmul(&f2));
        },
    );
}
