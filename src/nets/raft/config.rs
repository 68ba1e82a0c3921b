//! Configurations of the RAFT family: the reference `raft`, `raft-small` and `focusraft`, and
//! any torchvision-style width configuration (the parity tests use a narrow one).

use crate::nets::cce::FusionType;
use crate::nets::encoders::EncoderConfig;
use crate::nets::layers::NormKind;

use super::update::{GruKind, UpdateConfig};

/// FocusRAFT's Condition Control Encoder settings.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CceConfig {
    pub fusion: FusionType,
    /// `cfg.TRAIN.MASK_CHANNEL` (3 by default, 1 allowed).
    pub mask_channels: usize,
    /// `cfg.MODEL.FUSE_CNET`: the context net is a CCE too (true in the paper's experiments).
    pub fuse_cnet: bool,
}

impl Default for CceConfig {
    fn default() -> Self {
        CceConfig {
            fusion: FusionType::Conv1x1,
            mask_channels: 3,
            fuse_cnet: true,
        }
    }
}

/// Every width and switch of a RAFT-family network.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RaftConfig {
    pub feature: EncoderConfig,
    pub context: EncoderConfig,
    pub corr_levels: usize,
    pub corr_radius: usize,
    pub update: UpdateConfig,
    pub cce: Option<CceConfig>,
    /// Memory-light on-the-fly correlation instead of the stored all-pairs volume.
    pub alternate_corr: bool,
}

impl RaftConfig {
    /// `RAFT(small=False)`: 5,257,536 parameters.
    pub fn raft() -> Self {
        RaftConfig {
            feature: EncoderConfig::basic(3, 256, NormKind::Instance),
            context: EncoderConfig::basic(3, 256, NormKind::Batch),
            corr_levels: 4,
            corr_radius: 4,
            update: UpdateConfig {
                corr_planes: 4 * 81,
                motion_corr_layers: vec![256, 192],
                motion_flow_layers: [128, 64],
                motion_out: 128,
                context_dim: 128,
                hidden: 128,
                gru: GruKind::Separable,
                flow_head_hidden: 256,
                mask_hidden: Some(256),
            },
            cce: None,
            alternate_corr: false,
        }
    }

    /// `RAFT(small=True)`: 990,162 parameters.
    pub fn raft_small() -> Self {
        RaftConfig {
            feature: EncoderConfig::small(3, 128, NormKind::Instance),
            context: EncoderConfig::small(3, 96 + 64, NormKind::None),
            corr_levels: 4,
            corr_radius: 3,
            update: UpdateConfig {
                corr_planes: 4 * 49,
                motion_corr_layers: vec![96],
                motion_flow_layers: [64, 32],
                motion_out: 82,
                context_dim: 64,
                hidden: 96,
                gru: GruKind::Conv3x3,
                flow_head_hidden: 128,
                mask_hidden: None,
            },
            cce: None,
            alternate_corr: false,
        }
    }

    /// FocusRAFT (`FF_RAFT_FUSION(use_fusion='parallel')`) on the basic RAFT.
    pub fn focusraft(cce: CceConfig) -> Self {
        RaftConfig {
            cce: Some(cce),
            ..RaftConfig::raft()
        }
    }

    /// FocusRAFT-small as the official `FF_RAFT_Core/raft.py` builds it with `small=True` and
    /// `inside_fusion='parallel'`: `fnet` and `cnet` are `BasicParallelFusionLayer`s, i.e.
    /// the full-width `BasicEncoder` (ResidualBlocks 64-64-96-128) with its CCE, of output
    /// 128 (instance norm) and `hdim + cdim` = 160 (no norm), with RAFT-small's
    /// `SmallUpdateBlock`, radius-3 correlation and bilinear 8x upsampling (`upflow8`):
    /// 5,264,978 parameters for 1x1conv. Only `FUSE_CNET = true`: with `false` the official
    /// code builds `SmallEncoder(in_channel=3, ...)`, a keyword `SmallEncoder` does not
    /// have (its parameter is `in_channels`), and crashes with a TypeError.
    ///
    /// RAFT-small's weights do not fit it: its encoders are `SmallEncoder`s, so nearly every
    /// encoder tensor has another shape. The official fine-tuning load
    /// (`load_model(load_raft, flag="all", strict=False)` in `FF_RAFT_FUSION`) raises there,
    /// PyTorch's `load_state_dict` reporting a size mismatch even with `strict=False`;
    /// `MODEL.LOAD_MODULE` refuses such a file the same way and loads nothing of it
    /// (`FlowModel::load`).
    pub fn focusraft_small(cce: CceConfig) -> Result<Self, String> {
        if !cce.fuse_cnet {
            return Err(
                "focusraft-small needs MODEL.FUSE_CNET = true: with false the official \
                        raft.py calls SmallEncoder(in_channel=3), which raises a TypeError"
                    .to_string(),
            );
        }
        let small = RaftConfig::raft_small();
        Ok(RaftConfig {
            feature: EncoderConfig::basic(3, small.feature.layers[4], NormKind::Instance),
            context: EncoderConfig::basic(3, small.context.layers[4], NormKind::None),
            cce: Some(cce),
            ..small
        })
    }

    /// Not an official network: the CCE around RAFT-small's narrow `SmallEncoder`s
    /// (BottleneckBlocks 32-32-64-96), 1,208,402 parameters for 1x1conv. Its encoders take
    /// a RAFT-small checkpoint's tensors, which the official FocusRAFT-small's cannot (see
    /// [`RaftConfig::focusraft_small`]); the tiny runs (`focusflow demo`, `focusflow study`)
    /// fine-tune it from their RAFT-small pre-training.
    pub fn focusraft_small_narrow(cce: CceConfig) -> Self {
        RaftConfig {
            cce: Some(cce),
            ..RaftConfig::raft_small()
        }
    }

    /// The command-line model names: `raft`, `raft-small`, `focusraft`, `focusraft-small`,
    /// `focusraft-small-narrow`.
    pub fn by_name(name: &str, fusion: FusionType, fuse_cnet: bool) -> Result<Self, String> {
        let cce = CceConfig {
            fusion,
            fuse_cnet,
            ..CceConfig::default()
        };
        match name {
            "raft" => Ok(RaftConfig::raft()),
            "raft-small" => Ok(RaftConfig::raft_small()),
            "focusraft" => Ok(RaftConfig::focusraft(cce)),
            "focusraft-small" => RaftConfig::focusraft_small(cce),
            "focusraft-small-narrow" => Ok(RaftConfig::focusraft_small_narrow(cce)),
            _ => Err(format!(
                "unknown model `{name}` (expected raft, raft-small, focusraft, focusraft-small, \
                 focusraft-small-narrow)"
            )),
        }
    }

    /// Whether the context net is a CCE.
    pub fn fuses_cnet(&self) -> bool {
        self.cce.as_ref().is_some_and(|c| c.fuse_cnet)
    }

    /// A one-paragraph architecture summary (for `focusflow info`).
    pub fn summary(&self) -> String {
        let enc = |e: &EncoderConfig| {
            format!(
                "{:?} blocks, widths {:?}, {:?} norm",
                e.block, e.layers, e.norm
            )
        };
        let mut s = format!(
            "feature net: {}\ncontext net: {} -> tanh(net {}) / relu(inp {})\n",
            enc(&self.feature),
            enc(&self.context),
            self.update.hidden,
            self.update.context_dim
        );
        s += &format!(
            "correlation: {} levels, radius {}, {}\n",
            self.corr_levels,
            self.corr_radius,
            if self.alternate_corr {
                "on the fly"
            } else {
                "all pairs"
            }
        );
        s += &format!(
            "update: motion encoder corr {:?} flow {:?} -> {}, {:?} GRU hidden {}, flow head {}, {}\n",
            self.update.motion_corr_layers,
            self.update.motion_flow_layers,
            self.update.motion_out,
            self.update.gru,
            self.update.hidden,
            self.update.flow_head_hidden,
            match self.update.mask_hidden {
                Some(m) => format!("convex upsampling (mask head {m})"),
                None => "bilinear upsampling".to_string(),
            }
        );
        if let Some(c) = &self.cce {
            s += &format!(
                "CCE: fusion {}, mask channels {}, fnet{}\n",
                c.fusion,
                c.mask_channels,
                if c.fuse_cnet { " + cnet" } else { " only" }
            );
        }
        s
    }
}
