//! `focusflow synth chairs`: writes a synthetic FlyingChairs in the real dataset's layout
//! (see [`crate::data::synthetic`]).

use crate::data::keypoints::detect::Detector;
use crate::data::synthetic::{write_chairs, write_chairs_detector_masks, SynthConfig};
use anyhow::Context;
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// `focusflow synth <dataset>`.
#[derive(Args, Debug)]
pub struct SynthArgs {
    #[command(subcommand)]
    pub dataset: SynthDataset,
}

/// Which synthetic dataset to write.
#[derive(Subcommand, Debug)]
pub enum SynthDataset {
    /// FlyingChairs-like pairs: DIR/FlyingChairs_release/{data/*.ppm|*.flo, FlyingChairs_train_val.txt}.
    Chairs(ChairsArgs),
}

/// Options of `focusflow synth chairs`.
#[derive(Args, Debug)]
pub struct ChairsArgs {
    /// Output folder; FlyingChairs_release/ is created inside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of image pairs.
    #[arg(long, default_value_t = 1000)]
    pub pairs: usize,
    /// Frame height in pixels (the real dataset: 384).
    #[arg(long, default_value_t = 96)]
    pub height: usize,
    /// Frame width in pixels (the real dataset: 512).
    #[arg(long, default_value_t = 128)]
    pub width: usize,
    /// Random seed; the same seed writes the same files.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Fraction of pairs marked as validation (2) in the split file (the real one: 640/22872).
    #[arg(long, default_value_t = 0.028)]
    pub val_fraction: f64,
    /// Also write key-point masks in the official layout (`DIR/mask/FlyingChairs_release/<type>/`)
    /// with these detectors, comma-separated: orb, sift, gftt.
    #[arg(long, value_delimiter = ',')]
    pub masks: Vec<Detector>,
}

/// Runs `focusflow synth ...`.
pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    match &args.dataset {
        SynthDataset::Chairs(a) => {
            anyhow::ensure!(a.pairs > 0, "--pairs must be at least 1");
            anyhow::ensure!(
                a.height >= 8 && a.width >= 8,
                "frames must be at least 8x8, got {}x{}",
                a.height,
                a.width
            );
            anyhow::ensure!(
                (0.0..=1.0).contains(&a.val_fraction),
                "--val-fraction must be in [0, 1]"
            );
            let cfg = SynthConfig {
                pairs: a.pairs,
                height: a.height,
                width: a.width,
                seed: a.seed,
                val_fraction: a.val_fraction,
            };
            let start = std::time::Instant::now();
            let root = write_chairs(&a.out, &cfg).with_context(|| {
                format!("writing synthetic FlyingChairs to {}", a.out.display())
            })?;
            println!(
                "wrote {} pairs of {}x{} to {} in {:.1} s",
                a.pairs,
                a.height,
                a.width,
                root.display(),
                start.elapsed().as_secs_f64()
            );
            for &det in &a.masks {
                let n = write_chairs_detector_masks(&a.out, det)?;
                println!("wrote {n} {} masks", det.mask_type());
            }
            Ok(())
        }
    }
}
