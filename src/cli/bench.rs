//! `focusflow bench`: speed figures printed as JSON lines.
//!
//! `focusflow bench ops` times the kernels the networks spend their time in, each as the
//! median of several runs after a warm-up. Each case after the sgemm also reports
//! `ratio_to_sgemm`: its GFLOP/s over the median GFLOP/s of sgemm runs interleaved with its own
//! (sgemm, case, sgemm, case, ...), so that both figures see the same load on a shared machine.

use clap::{Args, Subcommand};
use ndarray::{ArrayD, IxDyn};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use super::bench_sgemm::{once, stats, Sgemm};
use crate::autograd::ops::Conv2dOpts;
use crate::autograd::tensor::uniform;
use crate::autograd::{Tape, Var};

/// Arguments of `focusflow bench`: a subcommand, or the model benchmark's flags directly
/// (`focusflow bench --model raft ...` is `focusflow bench model --model raft ...`).
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: Option<BenchWhat>,
    #[command(flatten)]
    pub model: Option<super::bench_model::ModelBenchArgs>,
}

/// What to benchmark.
#[derive(Subcommand, Debug)]
pub enum BenchWhat {
    /// GEMM, conv2d and the correlation volume, each as GFLOP/s and as a ratio to the GEMM.
    Ops {
        /// Timed runs per case (after one warm-up run); the median is reported.
        #[arg(long, default_value_t = 7)]
        runs: usize,
        /// Only the cases whose name contains this (e.g. `conv1x5`).
        #[arg(long)]
        only: Option<String>,
    },
    /// ORB, GFTT and SIFT on a 384x512 image (median and min milliseconds, one thread).
    Keypoints,
    /// A whole network: seconds per forward (infer) or forward + loss + backward (train), and
    /// the step's GEMM FLOPs as a fraction of the sgemm peak.
    Model(super::bench_model::ModelBenchArgs),
    /// The mix loss's mechanism: RAFT fine-tuned from a finished run with L_p + lambda L_cpcl
    /// for each lambda and mu; Overall and ORB EPE in a table and a plot (minutes, not a test).
    Mechanism {
        /// A finished run folder to start from (e.g. the paper study's `runs/pretrain`).
        #[arg(long)]
        from: std::path::PathBuf,
        /// Folder for the fine-tunes, `mechanism.md`, `mechanism.json` and `mechanism.png`.
        #[arg(long, default_value = "runs/mechanism")]
        out: std::path::PathBuf,
        /// Steps of every fine-tune.
        #[arg(long, default_value_t = 300)]
        steps: usize,
        /// lambda values (0: L_p alone).
        #[arg(long, value_delimiter = ',', default_value = "0,1,4,16")]
        lambdas: Vec<f64>,
        /// CPCL neighbourhood sides, each with its official sigma (1, 5, 9, 13, 21, 31).
        #[arg(long, value_delimiter = ',', default_value = "1,9")]
        mus: Vec<usize>,
        /// Seed of the fine-tunes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// Runs the benchmark.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let Some(what) = &args.what else {
        let model = args.model.as_ref().ok_or_else(|| {
            anyhow::anyhow!("bench: name a benchmark (ops, keypoints, model) or give --model M")
        })?;
        return super::bench_model::run(model);
    };
    match what {
        BenchWhat::Ops { runs, only } => {
            anyhow::ensure!(*runs >= 1, "bench ops: --runs must be at least 1");
            bench_ops(&mut Cases {
                runs: *runs,
                only: only.clone(),
                sgemm: Sgemm::new(),
            });
            Ok(())
        }
        BenchWhat::Model(m) => super::bench_model::run(m),
        BenchWhat::Keypoints => {
            crate::data::keypoints::bench::bench_keypoints();
            Ok(())
        }
        BenchWhat::Mechanism {
            from,
            out,
            steps,
            lambdas,
            mus,
            seed,
        } => {
            anyhow::ensure!(*steps >= 1, "bench mechanism: --steps must be at least 1");
            let plan = crate::experiments::mechanism::MechanismPlan {
                steps: *steps,
                lambdas: lambdas.clone(),
                mus: mus.clone(),
                seed: *seed,
            };
            let report = crate::experiments::mechanism::run_mechanism(from, out, &plan)?;
            println!("report: {}", report.display());
            Ok(())
        }
    }
}

/// The cases of `bench ops`: how many runs each, which ones, and the sgemm they are compared with.
struct Cases {
    runs: usize,
    only: Option<String>,
    sgemm: Sgemm,
}

impl Cases {
    /// Times `f` (`runs` times after a warm-up, interleaved with sgemm runs when `vs_sgemm`)
    /// and prints its JSON line; skipped when `--only` does not match `name`.
    fn case(&mut self, name: &str, flops: f64, vs_sgemm: bool, mut f: impl FnMut()) {
        if self
            .only
            .as_ref()
            .is_some_and(|o| !name.contains(o.as_str()))
        {
            return;
        }
        f();
        let mut times = Vec::new();
        let mut base_times = Vec::new();
        for _ in 0..self.runs {
            if vs_sgemm {
                base_times.push(once(&mut || self.sgemm.run()));
            }
            times.push(once(&mut f));
        }
        let (median, min, max) = stats(times);
        let gflops = flops / median / 1e9;
        let mut line = json!({
            "case": name, "median_s": median, "min_s": min, "max_s": max, "gflops": gflops,
        });
        if !base_times.is_empty() {
            let sgemm = Sgemm::flops() / stats(base_times).0 / 1e9;
            line["ratio_to_sgemm"] = json!(gflops / sgemm);
        }
        println!("{line}");
    }

    /// One conv case: forward only, or forward plus the backward of every input. The weights
    /// are one buffer shared by every run, as a network's are across its calls (so the conv's
    /// tap-major copy of them is made once, as in a model).
    fn conv(&mut self, name: &str, (x, w): ([usize; 4], [usize; 4]), opts: Conv2dOpts) {
        let backward = name.ends_with("_bwd");
        let (xv, bv) = (rand(&x, 10), rand(&[w[0]], 12));
        let wv = std::rc::Rc::new(rand(&w, 11));
        let probe = Var::constant(xv.clone()).conv2d(&Var::constant((*wv).clone()), None, opts);
        let out_px = probe.shape()[0] * probe.shape()[2] * probe.shape()[3];
        // Forward: 2 * pixels * Cout * (Cin/g * kh * kw); the input and weight grads as much again each.
        let macs = out_px * w[0] * w[1] * w[2] * w[3];
        let passes = if backward { 3.0 } else { 1.0 };
        self.case(name, 2.0 * macs as f64 * passes, true, || {
            let tape = Tape::<f32>::new();
            let (xi, wi, bi) = if backward {
                let l = |a: &ArrayD<f32>| tape.leaf(a.clone());
                (l(&xv), tape.leaf_rc(wv.clone()), l(&bv))
            } else {
                let c = |a: &ArrayD<f32>| Var::constant(a.clone());
                (c(&xv), Tape::no_grad().leaf_rc(wv.clone()), c(&bv))
            };
            let y = xi.conv2d(&wi, Some(&bi), opts);
            if backward {
                let seed = ArrayD::from_elem(IxDyn(y.shape()), 1.0);
                std::hint::black_box(y.backward_with(seed));
            }
            std::hint::black_box(y);
        });
    }

    /// A conv case forward only and forward + backward (`<name>_fwd`, `<name>_fwd_bwd`).
    fn conv_both(&mut self, name: &str, shapes: ([usize; 4], [usize; 4]), opts: Conv2dOpts) {
        self.conv(&format!("{name}_fwd"), shapes, opts);
        self.conv(&format!("{name}_fwd_bwd"), shapes, opts);
    }
}

fn rand(shape: &[usize], seed: u64) -> ArrayD<f32> {
    uniform(shape, -1.0, 1.0, &mut ChaCha8Rng::seed_from_u64(seed))
}

fn bench_ops(cases: &mut Cases) {
    let flops = Sgemm::flops();
    let mut sgemm = Sgemm::new();
    cases.case("sgemm_1024", flops, false, || sgemm.run());
    let (a, b) = (sgemm.a.clone(), sgemm.b.clone());
    cases.case("sgemm_1024_matrixmultiply_1thread", flops, true, || {
        std::hint::black_box(a.dot(&b));
    });

    let pad1 = Conv2dOpts::new().padding(1);
    cases.conv_both(
        "conv3x3_64_64_96x128",
        ([1, 64, 96, 128], [64, 64, 3, 3]),
        pad1,
    );
    // RAFT's update block at 1/8 of a 2x96x128 batch: small maps, wide channels. The SepConvGRU
    // 1x5 conv, the motion encoder's 3x3 and 1x1 convs.
    let shapes = ([2, 384, 12, 16], [128, 384, 1, 5]);
    cases.conv_both(
        "conv1x5_384_128_2x12x16",
        shapes,
        Conv2dOpts::new().padding2((0, 2)),
    );
    let shapes = ([2, 256, 12, 16], [192, 256, 3, 3]);
    cases.conv_both("conv3x3_256_192_2x12x16", shapes, pad1);
    let shapes = ([2, 324, 12, 16], [256, 324, 1, 1]);
    cases.conv_both("conv1x1_324_256_2x12x16", shapes, Conv2dOpts::new());
    // RAFT at 1x368x496 (inference): the update block's convs on the 46x62 map at batch 1, and
    // the encoder's 3x3 convs at 1/2 resolution.
    let pad_1x5 = Conv2dOpts::new().padding2((0, 2));
    cases.conv(
        "conv1x5_384_256_1x46x62_fwd",
        ([1, 384, 46, 62], [256, 384, 1, 5]),
        pad_1x5,
    );
    let shapes = ([1, 256, 46, 62], [192, 256, 3, 3]);
    cases.conv("conv3x3_256_192_1x46x62_fwd", shapes, pad1);
    let shapes = ([1, 64, 184, 248], [64, 64, 3, 3]);
    cases.conv("conv3x3_64_64_1x184x248_fwd", shapes, pad1);
    let shapes = ([2, 3, 368, 496], [64, 3, 7, 7]);
    let opts = Conv2dOpts::new().stride(2).padding(3);
    cases.conv("conv7x7s2_3_64_368x496_fwd", shapes, opts);

    // RAFT's all-pairs correlation at 1/8 of 368x496: fmap1^T fmap2 per image, as the op.
    let (hw, d) = (46 * 62, 256);
    let f1 = Var::constant(rand(&[2, hw, d], 3));
    let f2 = Var::constant(rand(&[2, d, hw], 4));
    let flops = 2.0 * (2 * hw * hw * d) as f64;
    cases.case("corr_matmul_2x2852x256x2852", flops, true, || {
        std::hint::black_box(f1.matmul(&f2));
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Bench {
        #[command(flatten)]
        args: BenchArgs,
    }

    fn parse(line: &str) -> Result<BenchArgs, clap::Error> {
        Bench::try_parse_from(line.split_whitespace()).map(|b| b.args)
    }

    #[test]
    fn model_flags_work_with_and_without_the_subcommand() {
        let flags = "--model raft --mode train --batch 2 --height 96 --width 128 --iters 12";
        let direct = parse(&format!("bench {flags}")).unwrap();
        let named = parse(&format!("bench model {flags}")).unwrap();
        let Some(BenchWhat::Model(named)) = named.what else {
            panic!("`bench model` parsed as {named:?}");
        };
        assert!(direct.what.is_none());
        assert_eq!(format!("{:?}", direct.model.unwrap()), format!("{named:?}"));
        // A subcommand and the model flags together are refused, not silently merged.
        assert!(parse("bench --model raft ops").is_err());
        assert!(parse("bench --mode train").is_err());
        let twins = parse("bench --model flowformer --encoder twins").unwrap();
        assert_eq!(twins.model.unwrap().encoder, "twins");
        let basic = parse("bench --model flowformer").unwrap();
        assert_eq!(basic.model.unwrap().encoder, "basic");
    }
}
