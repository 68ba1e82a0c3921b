//! The `focusflow` command line. Each subcommand lives in `focusflow::cli::<name>`.

use clap::{Parser, Subcommand};
use focusflow::cli;

#[derive(Parser, Debug)]
#[command(
    name = "focusflow",
    version,
    about = "FocusFlow: key-point-focused optical flow, on the CPU"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Synthetic FlyingChairs -> pre-train RAFT -> fine-tune RAFT and FocusRAFT -> compare.
    Demo(cli::demo::DemoArgs),
    /// The paper's comparison and ablation tables at tiny scale, over seeds.
    Study(cli::study::StudyArgs),
    /// Train a model from a config (progress bar, metrics.jsonl, atomic checkpoints, --resume).
    Train(cli::train::TrainArgs),
    /// Evaluate weights on a validation split: Overall, key-point EPE per detector, L_c.
    Eval(cli::eval::EvalArgs),
    /// The paper's tables (Overall, key-point EPE per detector) for any method's flow files.
    EvalFlows(cli::eval_flows::EvalFlowsArgs),
    /// Optical flow of one image pair.
    Infer(cli::infer::InferArgs),
    /// Architecture summary and parameter count of a model.
    Info(cli::info::InfoArgs),
    /// Detect key points as OpenCV 4.7 (ORB, SIFT, GFTT) and write FocusFlow's input masks.
    Keypoints(cli::keypoints::KeypointsArgs),
    /// Write a synthetic dataset in the real on-disk layout.
    Synth(cli::synth::SynthArgs),
    /// Colour-code a flow file (.flo, KITTI .png, .pfm), or draw key-point matches.
    Viz(cli::viz::VizArgs),
    /// Convert a PyTorch .pth checkpoint to safetensors.
    Convert(cli::convert::ConvertArgs),
    /// Speed benchmarks (JSON lines).
    Bench(cli::bench::BenchArgs),
}

fn main() {
    reuse_freed_memory();
    let cli = Cli::parse();
    // Run the command on a worker of the rayon pool, not beside it: every parallel op then
    // starts on this worker (the other workers steal from it) instead of being sent to the
    // pool while this thread sleeps until it is done, a wake-up and a sleep per op.
    let result = match rayon::ThreadPoolBuilder::new().build() {
        Ok(pool) => pool.install(|| run(&cli.command)),
        Err(e) => Err(anyhow::anyhow!("could not start the thread pool: {e}")),
    };
    if let Err(e) = result {
        eprintln!("error: {}", cli::error_line(&e));
        std::process::exit(1);
    }
}

fn run(command: &Command) -> anyhow::Result<()> {
    match command {
        Command::Demo(a) => cli::demo::run(a),
        Command::Study(a) => cli::study::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::EvalFlows(a) => cli::eval_flows::run(a),
        Command::Infer(a) => cli::infer::run(a),
        Command::Info(a) => cli::info::run(a),
        Command::Keypoints(a) => cli::keypoints::run(a),
        Command::Synth(a) => cli::synth::run(a),
        Command::Viz(a) => cli::viz::run(a),
        Command::Convert(a) => cli::convert::run(a),
        Command::Bench(a) => cli::bench::run(a),
    }
}

/// glibc's malloc serves blocks above a threshold (128 KiB, rising to at most 32 MiB) by `mmap`
/// and unmaps them when freed, so every large tensor (a conv's output, RAFT's 32 MB correlation
/// volume at 368x496) comes back as fresh pages and page-faults on first touch, the faults
/// serialized in the kernel across our threads. Serving them from the heap and keeping freed
/// memory there lets later tensors reuse the pages; one arena for all threads keeps the
/// memory one thread frees reusable by the others (with an arena per thread, raft train
/// 1x368x496 peaked at 1307 MB instead of 1102 MB).
/// Measured on 2 cores with the same settings as environment variables, in turns: raft infer
/// 1x368x496 median of medians 2.36 -> 2.23 s (6 rounds); the one arena changed neither raft
/// infer nor raft train 2x96x128 (1.91 / 0.95 s either way).
/// A user's own `MALLOC_MMAP_THRESHOLD_`, `MALLOC_TRIM_THRESHOLD_` or `MALLOC_ARENA_MAX` is
/// left to rule.
fn reuse_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    for (param, value, var) in [
        (libc::M_MMAP_THRESHOLD, 1 << 30, "MALLOC_MMAP_THRESHOLD_"),
        (libc::M_TRIM_THRESHOLD, 1 << 30, "MALLOC_TRIM_THRESHOLD_"),
        (libc::M_ARENA_MAX, 1, "MALLOC_ARENA_MAX"),
    ] {
        if std::env::var_os(var).is_none() {
            // SAFETY: mallopt only sets a malloc parameter; called before any thread starts.
            unsafe { libc::mallopt(param, value) };
        }
    }
}
