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
    /// Speed benchmarks (JSON lines).
    Bench(cli::bench::BenchArgs),
    /// Architecture summary and parameter count of a model.
    Info(cli::info::InfoArgs),
    /// Optical flow of one image pair with RAFT / RAFT-small / FocusRAFT.
    Infer(cli::infer::InferArgs),
    /// Convert a PyTorch .pth checkpoint to safetensors.
    Convert(cli::convert::ConvertArgs),
    /// Colour a flow file (.flo, .pfm, KITTI .png) with the Middlebury wheel, as a PNG.
    Viz(cli::viz::VizArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Demo(a) => cli::demo::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Info(a) => cli::info::run(a),
        Command::Infer(a) => cli::infer::run(a),
        Command::Convert(a) => cli::convert::run(a),
        Command::Viz(a) => cli::viz::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
