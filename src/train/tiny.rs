//! The recipe for training at tiny scale (2 CPU cores, minutes): the official RAFT/FocusFlow
//! recipe with the departures a 96x128 synthetic crop needs. Shared by `focusflow demo` and
//! `focusflow study`; each departure is a config key, so a run folder's `config.toml` states it.
//!
//! | setting | official (368x496 crops) | tiny | why |
//! |---|---|---|---|
//! | `SCHEDULER.EXTRA_STEPS` | 100 | 0 | a 300-step run would end at a third of the peak rate |
//! | `AUGMENT.MIN_SCALE`, `MAX_SCALE` | -0.1, 1.0 (log2) | 0.0, 0.4 | frames are the crop size: no room to shrink, and 2x upscales leave a quarter of the scene |
//! | `AUGMENT.MIN_SCALE_PAD` | 8 | 0 | `(crop + 8) / size` would upscale every sample by >= 1.08 |
//! | `AUGMENT.MAX_STRETCH` | 0.2 | 0.1 | halved with the scale range |
//! | `AUGMENT.ERASER_SIZE` | 50-100 px | 13-26 px | the official sides scaled by 96/368, the crop height ratio |
//! | `TRAIN.IMAGE_SIZE` | 368x496 | 96x128 | the synthetic frames' size |
//! | `OPTIMIZER.LR`, `SCHEDULER.LR` of runs from scratch | 4e-4 | 1e-3 ([`from_scratch`]) | see below |
//!
//! The from-scratch peak rate was chosen on synthetic data of another seed (7) than the demo's
//! and the study's (2023), raft-small, 1200 steps, 12-iteration validation EPE: 4e-4 gave 2.097,
//! 1e-3 gave 1.935 (zero flow 3.6); fine-tuning runs keep the official 4e-4.
//!
//! Everything else (AdamW, 4e-4 peak for fine-tuning, OneCycle with 5% warm-up, clip 1, gamma 0.8, photometric
//! jitter and flips, `MASK_AUG = official`) is the official value.

use std::path::Path;

use super::config::Config;
use crate::data::synthetic::SynthConfig;

/// The frame and crop size of tiny runs.
pub const TINY_SIZE: [usize; 2] = [96, 128];

/// The synthetic FlyingChairs of tiny runs: `pairs` pairs of [`TINY_SIZE`], 5% validation,
/// one fixed seed (the data is the same for every seed of a study).
pub fn tiny_synth(pairs: usize) -> SynthConfig {
    SynthConfig {
        pairs,
        height: TINY_SIZE[0],
        width: TINY_SIZE[1],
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
    c.model.name = model.into();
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
