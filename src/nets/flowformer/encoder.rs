//! FlowFormer's frame encoders (`cfg.cnet`, `cfg.fnet`): RAFT's `basicencoder` or the first two
//! stages of Twins-SVT-large ([`super::twins`]); FocusFlowFormer wraps either in a Condition
//! Control Encoder.
//!
//! The Twins CCE is FocusFlow's `twins_svt_large_CCE` (`ff-flowformer/FF_FlowFormer_Core/
//! FlowFormer/encoders.py`): the FFE `svt` (timm `twins_svt_large`, ImageNet weights in the
//! official code) and the CFE `mask_svt`, a second `twins_svt_large` built with
//! `pretrained=False` (the same architecture with the same deletions, its own unused final
//! `norm` included, but no ImageNet weights) run on the mask; after stage `i` the unit
//! `fusion_blks.{i}` fuses, `FusionUnit(128, '1x1conv', True)` after the first stage (both
//! ways) and `FusionUnit(256, '1x1conv', False)` after the second (CFE -> FFE only). That
//! file's `FusionUnit` knows `1x1conv` and `1x1conv-unidirection` only and
//! `twins_svt_large_CCE` hard-codes `1x1conv`; here the configured fusion type is used, and
//! types other than those two are refused ([`super::FlowFormerConfig::validate`]).

use std::fmt;
use std::str::FromStr;

use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::cce::Cce;
use crate::nets::encoders::{EncoderConfig, StagedEncoder};
use crate::nets::raft::{CceConfig, Encoder};

use super::twins::{TwinsConfig, TwinsSvt};

/// `MODEL.ENCODER`: the official `cnet` / `fnet` (both the same in every official config).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EncoderKind {
    /// `basicencoder`: RAFT's encoder, 256 channels at 1/8, instance norm.
    #[default]
    Basic,
    /// `twins`: Twins-SVT-large's first two stages, 256 channels at 1/8.
    Twins,
}

impl FromStr for EncoderKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "basic" | "basicencoder" => Ok(EncoderKind::Basic),
            "twins" => Ok(EncoderKind::Twins),
            _ => Err(format!("unknown encoder `{s}` (expected basic or twins)")),
        }
    }
}

impl fmt::Display for EncoderKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EncoderKind::Basic => "basic",
            EncoderKind::Twins => "twins",
        })
    }
}

/// One of FlowFormer's two encoders.
#[derive(Clone, Debug)]
pub(crate) enum FlowEncoder {
    Basic(Encoder),
    Twins(Box<TwinsSvt>),
    TwinsCce(Box<Cce<TwinsSvt>>),
}

impl FlowEncoder {
    /// Registers the encoder under `vb`: the basic encoder's names, or `svt.*` (plus
    /// `mask_svt.*` and `fusion_blks.*` with a CCE).
    pub(crate) fn new<F: Float>(
        vb: &VarBuilder<F>,
        kind: EncoderKind,
        basic: &EncoderConfig,
        cce: Option<&CceConfig>,
    ) -> Self {
        match (kind, cce) {
            (EncoderKind::Basic, _) => FlowEncoder::Basic(Encoder::new(vb, basic, cce)),
            (EncoderKind::Twins, None) => FlowEncoder::Twins(Box::new(TwinsSvt::new(
                &vb.pp("svt"),
                &TwinsConfig::svt_large(3),
            ))),
            (EncoderKind::Twins, Some(c)) => {
                let ffe = TwinsSvt::new(&vb.pp("svt"), &TwinsConfig::svt_large(3));
                let cfe =
                    TwinsSvt::new(&vb.pp("mask_svt"), &TwinsConfig::svt_large(c.mask_channels));
                FlowEncoder::TwinsCce(Box::new(Cce::with_fusion_names(
                    vb,
                    ffe,
                    cfe,
                    c.fusion,
                    |i| format!("fusion_blks.{i}"),
                )))
            }
        }
    }

    /// Encodes `x` `[N, 3, H, W]` (with its normalised mask for a CCE).
    pub(crate) fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        x: &Var<F>,
        mask: Option<&Var<F>>,
    ) -> Var<F> {
        match (self, mask) {
            (FlowEncoder::Basic(e), _) => e.forward(ctx, x, mask),
            (FlowEncoder::Twins(t), _) => t.forward(ctx, x),
            (FlowEncoder::TwinsCce(c), Some(m)) => c.forward(ctx, x, m),
            (FlowEncoder::TwinsCce(_), None) => {
                panic!("FlowFormer: a CCE encoder needs a mask (validated)")
            }
        }
    }
}
