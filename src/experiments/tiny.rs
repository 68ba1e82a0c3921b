//! The recipe for training at tiny scale (2 CPU cores, minutes): the official RAFT/FocusFlow
//! recipe with the departures a 96x128 synthetic crop needs. Shared by `focusflow demo` and
//! `focusflow study`; each departure is a config key, so a run folder's `config.toml` states it.
//!
//! | setting | official (368x496 crops) | tiny | why |
//! |---|---|---|---|
//! | `SCHEDULER.EXTRA_STEPS` | 100 | 0 | a 200-step run would end at a third of the peak rate |
//! | `AUGMENT.MIN_SCALE`, `MAX_SCALE` | -0.1, 1.0 (log2) | 0.0, 0.4 | the study's frames are the crop size (no room to shrink), and 2x upscales leave a quarter of the scene; the demo keeps the range |
//! | `AUGMENT.MIN_SCALE_PAD` | 8 | 0 | `(crop + 8) / size` would upscale every sample by >= 1.08 |
//! | `AUGMENT.MAX_STRETCH` | 0.2 | 0.1 | halved with the scale range |
//! | `AUGMENT.ERASER_SIZE` | 50-100 px | 13-26 px | the official sides scaled by 96/368, the crop height ratio |
//! | `TRAIN.IMAGE_SIZE` | 368x496 | 96x128 | the crop a 2-core step can afford |
//! | frames (`focusflow synth`) | 384x512 | 96x128 (study), 192x256 (demo, [`DEMO_FRAME`]) | see below |
//! | `OPTIMIZER.LR`, `SCHEDULER.LR` of runs from scratch | 4e-4 | 1e-3 ([`from_scratch`]) | see below |
//!
//! The from-scratch peak rate was chosen on synthetic data of another seed (7) than the demo's
//! and the study's (2023), raft-small, 1200 steps, 12-iteration validation EPE: 4e-4 gave 2.097,
//! 1e-3 gave 1.935 (zero flow 3.6); fine-tuning runs keep the official 4e-4.
//!
//! Frames: FlyingChairs' chairs span many cells of RAFT's 1/8 grid. Scaled down to 96x128,
//! an object of radius 11-29 px spans 3-7 cells, so motion boundaries cross a large share of
//! them, and RAFT-small's bilinear 8x upsampling blurs them whatever it learns: the best 1/8
//! flow scores 0.16 x the zero-flow EPE on 96x128 frames, 0.08 x on 192x256 and 0.04 x on
//! 384x512 (`cargo run --release --example upsampling_floor -- H W 800 2023`). The demo
//! therefore draws 192x256 frames and trains on 96x128 crops of them, as the official recipe
//! trains on crops of larger frames: a step costs what it did, validation runs on whole frames.
//! The study keeps 96x128 frames (`docs/study.md` was run on them).
//!
//! The demo's frame size and steps were chosen on data of seed 7 (`scripts/tiny_recipe_runs.sh`:
//! RAFT-small from scratch with the demo's pre-training config, 800 pairs, validation EPE at 12
//! iterations against zero flow's 3.508 on 96x128 frames and 7.016 on 192x256):
//!
//! | frames | steps | change | EPE | x zero flow |
//! |---|---|---|---|---|
//! | 96x128 | 600 | | 2.151 | 0.61 |
//! | 192x256 | 600 | | 3.381 | 0.48 |
//! | 192x256 | 1200 | | 2.855 | 0.41 |
//! | 192x256 | 2400 | | 2.445 | 0.35 |
//! | 192x256 | 4000 | | 2.268 | 0.32 |
//! | 192x256 | 6000 | | 2.013 | 0.29 |
//! | 192x256 | 600 | batch 4 (the cost of 1200 steps) | 3.110 | 0.44 |
//! | 192x256 | 1200 | peak rate 1.5e-3 | 3.052 | 0.43 |
//! | 192x256 | 1200 | no augmentation | 2.966 | 0.42 |
//! | 192x256 | 1200 | 4 iterations | 2.993 | 0.43 |
//! | 192x256 | 1200 | 64x96 crops, batch 4 | 3.869 | 0.55 |
//! | 192x256 | 600 | 192x256 crops, batch 1 (the cost of 1200 steps) | 3.059 | 0.44 |
//!
//! (Five of these ran two at a time on one thread each, so their last digits differ from a
//! two-thread rerun.) Only more steps helped. The demo first pre-trained 6000 steps and
//! fine-tuned 200; it now follows the paper's protocol (fine-tunes of 2.5 x the pre-training,
//! `DemoPlan::full` in `demo_plan.rs`), which in the same time allows an 800-step pre-training.
//!
//! Everything else (AdamW, 4e-4 peak for fine-tuning, OneCycle with 5% warm-up, clip 1, gamma 0.8, photometric
//! jitter and flips, `MASK_AUG = official`) is the official value.

use std::path::Path;

use anyhow::{Context, Result};

use crate::data::keypoints::detect::Detector;
use crate::data::synthetic::{write_chairs, write_chairs_detector_masks, SynthConfig};
use crate::train::config::Config;

/// The frame and crop size of tiny runs.
pub const TINY_SIZE: [usize; 2] = [96, 128];

/// The synthetic frames of the demo: twice the crop's side (see the module docs).
pub const DEMO_FRAME: [usize; 2] = [192, 256];

/// The synthetic FlyingChairs of tiny runs: `pairs` pairs of `frame` (`[height, width]`), 5%
/// validation, one fixed seed (the data is the same for every seed of a study).
pub fn tiny_synth(pairs: usize, frame: [usize; 2]) -> SynthConfig {
    SynthConfig {
        pairs,
        height: frame[0],
        width: frame[1],
        seed: 2023,
        val_fraction: 0.05,
    }
}

/// The peak learning rate of tiny runs that start from random weights (see the module docs).
pub const TINY_SCRATCH_LR: f64 = 1e-3;

/// `c` as a run from random weights: the peak learning rate [`TINY_SCRATCH_LR`].
pub fn from_scratch(mut c: Config) -> Config {
    c.optimizer.lr = TINY_SCRATCH_LR;
    c.scheduler.lr = TINY_SCRATCH_LR;
    c
}

/// A tiny-scale run of `model` with `loss` for `steps` on the synthetic chairs under `data`.
pub fn tiny_config(data: &Path, model: &str, loss: &str, steps: usize, seed: u64) -> Config {
    let mut c = Config::default();
    c.global.name = format!("tiny-{model}-{loss}");
    c.global.seed = seed;
    let t = &mut c.train;
    t.data_root = data.to_path_buf();
    t.num_steps = steps;
    t.batch_size = 2;
    t.image_size = TINY_SIZE;
    t.loss_type = loss.into();
    t.mask_type = "orb".into();
    t.checkpoint_freq = 100;
    // FocusRAFT fine-tunes from a RAFT-small pre-training here: the narrow variant, whose
    // encoders take RAFT-small's tensors (the official FocusRAFT-small's full-width ones cannot)
    c.model.name = match model {
        "focusraft" => "focusraft-small-narrow",
        m => m,
    }
    .into();
    c.model.small = true;
    c.model.iters = 6;
    c.criterion.val_masks = vec!["orb".into()];
    c.optimizer.weight_decay = 1e-4;
    c.scheduler.extra_steps = 0;
    let a = &mut c.augment;
    a.min_scale = Some(0.0);
    a.max_scale = Some(0.4);
    a.min_scale_pad = Some(0);
    a.max_stretch = Some(0.1);
    a.eraser_size = Some([13, 26]);
    c
}

/// Writes the synthetic chairs and their ORB masks under `data` unless a previous call wrote
/// the same ones (its `synth.json` equal to this one).
pub fn ensure_data(data: &Path, synth: &SynthConfig) -> Result<()> {
    let stamp = data.join("synth.json");
    let want = format!("{synth:?}");
    if std::fs::read_to_string(&stamp).is_ok_and(|s| s == want) {
        println!("      reusing {}", data.display());
        return Ok(());
    }
    write_chairs(data, synth).with_context(|| format!("writing {}", data.display()))?;
    let masks = write_chairs_detector_masks(data, Detector::Orb)?;
    println!("      ORB masks for {masks} frames");
    std::fs::write(&stamp, want).with_context(|| format!("writing {}", stamp.display()))
}
