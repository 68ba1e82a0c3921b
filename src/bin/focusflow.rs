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
    /// Train a model from a config (progress bar, metrics.jsonl, atomic checkpoints, --resume).
    Train(cli::train::TrainArgs),
    /// Evaluate weights on a validation split: Overall, key-point EPE per detector, L_c.
    Eval(cli::eval::EvalArgs),
    /// Speed benchmarks (JSON lines).
    Bench(cli::bench::BenchArgs),
    /// Write a synthetic dataset in a real dataset's layout.
    Synth(cli::synth::SynthArgs),
    /// Colour a flow file (.flo, .pfm, KITTI .png) with the Middlebury wheel, as a PNG.
    Viz(cli::viz::VizArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Demo(a) => cli::demo::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Synth(a) => cli::synth::run(a),
        Command::Viz(a) => cli::viz::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
