//! Experiment configs: TOML files with the official YAML's sections, keys and meanings
//! (`FocusFlow_official/core/models/ff-raft/config/*.yaml`), so an official experiment is
//! reproduced by copying its values. Unknown keys and bad values are errors naming the key and
//! the file; `--set SECTION.KEY=VALUE` overrides any value from the command line.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use super::config_augment::Augment;
pub use super::config_optim::{Optimizer, Scheduler};
use super::config_override::apply_override;

/// A whole experiment.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// `GLOBAL`: name and seed.
    #[serde(rename = "GLOBAL")]
    pub global: Global,
    /// `TRAIN`: data, loss and schedule.
    #[serde(rename = "TRAIN")]
    pub train: Train,
    /// `MODEL`: network and fine-tuning mode.
    #[serde(rename = "MODEL")]
    pub model: Model,
    /// `CRITERION`: validation datasets.
    #[serde(rename = "CRITERION")]
    pub criterion: Criterion,
    /// `OPTIMIZER`: AdamW.
    #[serde(rename = "OPTIMIZER")]
    pub optimizer: Optimizer,
    /// `SCHEDULER`: OneCycleLR.
    #[serde(rename = "SCHEDULER")]
    pub scheduler: Scheduler,
    /// `AUGMENT`: changes to the official augmentation (ours; absent in official configs).
    #[serde(rename = "AUGMENT")]
    pub augment: Augment,
}

/// `GLOBAL` section.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct Global {
    /// Experiment name (run folder suffix).
    pub name: String,
    /// Seed of initialization, shuffling and augmentation.
    pub seed: u64,
}

impl Default for Global {
    fn default() -> Self {
        Global {
            name: "experiment".into(),
            seed: 1234,
        }
    }
}

/// `TRAIN` section.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct Train {
    /// `chairs`, `things`, `sintel` (C+T+S) or `kitti` (C+T+S+K).
    pub stage: String,
    /// Dataset root folder (holds `FlyingChairs_release/`, `mask/`, ...).
    pub data_root: PathBuf,
    /// Add Gaussian noise of std U(0, 5) to the images (official `ADD_NOISE`).
    pub add_noise: bool,
    /// Optimizer steps.
    pub num_steps: usize,
    /// Pairs per step.
    pub batch_size: usize,
    /// Crop size `[H, W]`.
    pub image_size: [usize; 2],
    /// `EPELoss` (L_p), `CPCL` or `MixLoss`.
    pub loss_type: String,
    /// Key-point detector whose masks are used: `orb`, `sift`, `goodfeature`, `silk`, ...
    pub mask_type: String,
    /// Input pattern: `point`, `neighborE`, `neighborG`, `context`, `frame`.
    pub mask_modal: String,
    /// Mask channels fed to the CFE (1 or 3).
    pub mask_channel: usize,
    /// Diameter of the neighbour patterns' dilation.
    pub mask_dilate: usize,
    /// Gaussian kernel size of `neighborG`.
    pub kernel_size: usize,
    /// Gaussian sigma of `neighborG`.
    pub kernel_sigma: f64,
    /// Gradient-norm clip.
    pub clip: f64,
    /// Sequence-loss decay.
    pub loss_gamma: f64,
    /// Ground truth at or above this magnitude is not supervised.
    pub max_flow: f64,
    /// CPCL `mu`.
    pub loss_kernel_size: usize,
    /// CPCL `sigma`.
    pub loss_sigma: f64,
    /// Mix-loss `lambda` (the official spelling).
    pub loss_lamda: f64,
    /// CPCL definition: `official` or `paper`.
    pub cpcl_mode: String,
    /// How key-point masks follow the augmentation's rescale: `official` (bilinear, as the
    /// frames) or `points` (each key point moved as one pixel).
    pub mask_aug: String,
    /// PWC-Net's EPE map (official `ff-pwcnet` YAML): `pretrain` (L2) or `ft` / `finetune`
    /// (the robust `(|d|_1 + LOSS_EPSILON)^LOSS_Q`).
    pub loss_mode: String,
    /// PWC-Net's per-scale weights, finest first (five).
    pub loss_weights: Vec<f64>,
    /// Exponent `q` of the robust fine-tuning loss.
    pub loss_q: f64,
    /// `epsilon` of the robust fine-tuning loss.
    pub loss_epsilon: f64,
    /// Validate every this many steps (0: only at the end).
    pub val_freq: usize,
    /// Write a checkpoint every this many steps (0: only at the end).
    pub checkpoint_freq: usize,
    /// On a non-finite loss or gradient: `skip` the step or `stop`.
    pub on_nonfinite: String,
    /// Names of plain RAFT's checkpoints (ours): `auto` (the layout `LOAD_MODULE` or the resumed
    /// checkpoint was in; `focusflow` from scratch), `focusflow` (FF_RAFT_FUSION's `flow_net.`),
    /// `torchvision` (`raft_large` / `raft_small`) or `princeton-vl` (`module.` + `RAFT`'s);
    /// other models: `auto` or `focusflow`. See `src/nets/raft/layout.rs`, `docs/pytorch.md`.
    pub save_layout: String,
}

impl Default for Train {
    fn default() -> Self {
        Train {
            stage: "chairs".into(),
            data_root: PathBuf::from("data"),
            add_noise: false,
            num_steps: 100,
            batch_size: 4,
            image_size: [96, 128],
            loss_type: "EPELoss".into(),
            mask_type: "orb".into(),
            mask_modal: "point".into(),
            mask_channel: 3,
            mask_dilate: 31,
            kernel_size: 31,
            kernel_sigma: 5.0,
            clip: 1.0,
            loss_gamma: 0.8,
            max_flow: 400.0,
            loss_kernel_size: 1,
            loss_sigma: 0.01,
            loss_lamda: 1.0,
            cpcl_mode: "official".into(),
            mask_aug: "official".into(),
            loss_mode: "pretrain".into(),
            loss_weights: vec![0.005, 0.01, 0.02, 0.08, 0.32],
            loss_q: 0.4,
            loss_epsilon: 0.01,
            val_freq: 0,
            checkpoint_freq: 0,
            on_nonfinite: "skip".into(),
            save_layout: "auto".into(),
        }
    }
}

/// `MODEL` section.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct Model {
    /// `raft`, `raft-small`, `focusraft`, `pwcnet`, `focuspwc`, `flowformer-lite`, ...
    pub name: String,
    /// CCE fusion: `1x1conv`, `1x1conv-unidirection`, `concat`, `SA`, `CA`.
    pub fusion_type: String,
    /// Weights to start from (.safetensors or .pth); empty: from scratch.
    pub load_module: String,
    /// Also copy the FFE weights into the CFE (branch init).
    pub load_module_to_branch: bool,
    /// Freeze the host network, train CFE and fusion only (prompt tuning).
    pub freeze_module: bool,
    /// RAFT-small instead of RAFT.
    pub small: bool,
    /// Make the context encoder a CCE too.
    pub fuse_cnet: bool,
    /// FlowFormer / FocusFlowFormer: both encoders (the official `cnet` and `fnet`), `basic`
    /// (RAFT's) or `twins` (Twins-SVT-large, the official configs' choice); other models
    /// accept only `basic`.
    pub encoder: String,
    /// Refinement iterations.
    pub iters: usize,
    /// How the CCE's fusion convs start: `kaiming` (the official init: the loop at the end of
    /// `BasicParallelFusionLayer.__init__` sets every conv weight of the CCE, fusion units
    /// included, with `kaiming_normal_(mode='fan_out', nonlinearity='relu')`; biases keep
    /// PyTorch's default `U(+-1/sqrt(fan_in))`) or `zero` (ControlNet-style: each fusion unit
    /// starts as the identity on the frame features, so a FocusRAFT loaded from RAFT computes
    /// RAFT's flow).
    pub fusion_init: String,
    /// Dropout in the encoders.
    pub dropout: f64,
    /// RAFT / FocusRAFT: correlate on the fly instead of storing the all-pairs volume (the
    /// reference's `--alternate_corr`; same numbers, far less memory on large images).
    pub alternate_corr: bool,
    /// PWC-Net / FocusPWC: `sniklaus` or `official` input and flow convention; empty: the
    /// model's own (pwcnet: sniklaus, as network-default.pytorch; focuspwc: official).
    pub pwc_convention: String,
    /// PWC-Net / FocusPWC: the feature warp, `exact` (x + flow, NVlabs) or `focusflow`
    /// (x + flow W / (W - 1), the official FocusPWC code); empty: the model's own (pwcnet:
    /// exact, focuspwc: focusflow). See `docs/pwcnet.md`.
    pub pwc_warp: String,
}

impl Default for Model {
    fn default() -> Self {
        Model {
            name: "raft".into(),
            fusion_type: "1x1conv".into(),
            load_module: String::new(),
            load_module_to_branch: false,
            freeze_module: false,
            small: false,
            fuse_cnet: true,
            encoder: "basic".into(),
            iters: 12,
            fusion_init: "kaiming".into(),
            dropout: 0.0,
            alternate_corr: false,
            pwc_convention: String::new(),
            pwc_warp: String::new(),
        }
    }
}

/// `CRITERION` section.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct Criterion {
    /// Datasets validated on.
    pub val_dataset: Vec<String>,
    /// Key-point detectors whose EPE is reported.
    pub val_masks: Vec<String>,
    /// Evaluation iterations; 0: the official `evaluate.py`'s (12 Chairs, 32 Sintel and KITTI).
    pub val_iters: usize,
}

impl Default for Criterion {
    fn default() -> Self {
        Criterion {
            val_dataset: vec!["chairs".into()],
            val_masks: vec!["orb".into()],
            val_iters: 0,
        }
    }
}

/// The values of `TRAIN.SAVE_LAYOUT`: `auto` and [`RaftLayout::ALL`]'s.
///
/// [`RaftLayout::ALL`]: crate::nets::raft::layout::RaftLayout::ALL
pub const SAVE_LAYOUTS: [&str; 4] = ["auto", "focusflow", "torchvision", "princeton-vl"];

/// A config that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {error}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why (shown in the message, so not repeated as a `source`).
        error: std::io::Error,
    },
    /// Not TOML, an unknown key, or a value of the wrong type.
    #[error("{path}: {message}")]
    Invalid {
        /// The file (or `--set` for overrides).
        path: PathBuf,
        /// What was wrong, naming the key.
        message: String,
    },
}

impl Config {
    /// Reads a config file and applies `SECTION.KEY=VALUE` overrides (values in TOML syntax;
    /// bare words are taken as strings).
    pub fn load(path: &Path, overrides: &[String]) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::parse(&text, path, overrides)
    }

    /// Parses config text; `path` is only used in messages.
    pub fn parse(text: &str, path: &Path, overrides: &[String]) -> Result<Config, ConfigError> {
        let invalid = |message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let mut value: toml::Value = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        for item in overrides {
            apply_override(&mut value, item).map_err(|message| ConfigError::Invalid {
                path: PathBuf::from("--set"),
                message,
            })?;
        }
        let config: Config = value
            .try_into()
            .map_err(|e: toml::de::Error| invalid(e.to_string()))?;
        config.validate().map_err(invalid)?;
        Ok(config)
    }

    /// Checks values serde cannot (names from closed sets, ranges).
    pub fn validate(&self) -> Result<(), String> {
        let one_of = |key: &str, v: &str, allowed: &[&str]| {
            if allowed.contains(&v) {
                Ok(())
            } else {
                Err(format!("{key} = {v:?} is not one of {allowed:?}"))
            }
        };
        let t = &self.train;
        one_of(
            "TRAIN.STAGE",
            &t.stage,
            &["chairs", "things", "sintel", "kitti"],
        )?;
        one_of(
            "TRAIN.LOSS_TYPE",
            &t.loss_type,
            &["EPELoss", "CPCL", "MixLoss"],
        )?;
        one_of(
            "TRAIN.MASK_MODAL",
            &t.mask_modal,
            &["point", "neighborE", "neighborG", "context", "frame"],
        )?;
        one_of("TRAIN.CPCL_MODE", &t.cpcl_mode, &["official", "paper"])?;
        one_of("TRAIN.MASK_AUG", &t.mask_aug, &["official", "points"])?;
        one_of(
            "MODEL.FUSION_INIT",
            &self.model.fusion_init,
            &["kaiming", "zero"],
        )?;
        self.augment.validate()?;
        one_of(
            "TRAIN.LOSS_MODE",
            &t.loss_mode,
            &["pretrain", "ft", "finetune"],
        )?;
        let w = &t.loss_weights;
        if w.len() != 5 || w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(format!(
                "TRAIN.LOSS_WEIGHTS must be five finite weights >= 0 (finest first), got {w:?}"
            ));
        }
        if !(t.loss_q.is_finite() && t.loss_q > 0.0) {
            return Err(format!("TRAIN.LOSS_Q must be positive, got {}", t.loss_q));
        }
        if !(t.loss_epsilon.is_finite() && t.loss_epsilon >= 0.0) {
            return Err(format!(
                "TRAIN.LOSS_EPSILON must be >= 0, got {}",
                t.loss_epsilon
            ));
        }
        one_of("TRAIN.ON_NONFINITE", &t.on_nonfinite, &["skip", "stop"])?;
        one_of("TRAIN.SAVE_LAYOUT", &t.save_layout, &SAVE_LAYOUTS)?;
        one_of(
            "MODEL.FUSION_TYPE",
            &self.model.fusion_type,
            &["1x1conv", "1x1conv-unidirection", "concat", "SA", "CA"],
        )?;
        one_of(
            "MODEL.ENCODER",
            &self.model.encoder,
            &["basic", "basicencoder", "twins"],
        )?;
        one_of(
            "SCHEDULER.ANNEAL_STRATEGY",
            &self.scheduler.anneal_strategy,
            &["linear", "cos"],
        )?;
        let pct = self.scheduler.pct_start;
        if !(pct > 0.0 && pct < 1.0) {
            return Err(format!("SCHEDULER.PCT_START must be in (0, 1), got {pct}"));
        }
        if ![1, 3].contains(&t.mask_channel) {
            return Err(format!(
                "TRAIN.MASK_CHANNEL must be 1 or 3, got {}",
                t.mask_channel
            ));
        }
        if t.loss_kernel_size.is_multiple_of(2) {
            return Err(format!(
                "TRAIN.LOSS_KERNEL_SIZE must be odd, got {}",
                t.loss_kernel_size
            ));
        }
        if t.num_steps == 0 || t.batch_size == 0 || self.model.iters == 0 {
            return Err(
                "TRAIN.NUM_STEPS, TRAIN.BATCH_SIZE and MODEL.ITERS must be positive".into(),
            );
        }
        if t.image_size.iter().any(|&s| s == 0 || s % 8 != 0) {
            return Err(format!(
                "TRAIN.IMAGE_SIZE must be positive multiples of 8, got {:?}",
                t.image_size
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
#[path = "config_tests.rs"]
mod tests;
