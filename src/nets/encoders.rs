//! RAFT's feature / context encoders (`core/extractor.py`): `BasicEncoder` (ResidualBlocks,
//! widths 64-64-96-128) and `SmallEncoder` (BottleneckBlocks, widths 32-32-64-96), both
//! downsampling by 8 with strides 2, 1, 2, 2 and ending in a 1x1 output convolution.
//!
//! An encoder is a list of stages ([`StagedEncoder`]) so that a Condition Control Encoder
//! (`nets::cce`, which builds on this trait) can fuse two of them stage by stage. `Dropout2d` (0 in every RAFT
//! configuration the paper trains) is not implemented.

use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::{Block, BlockKind, Conv2d, ConvInit, Norm, NormKind};

/// An encoder seen as a sequence of stages, each mapping the previous stage's output.
pub trait StagedEncoder {
    /// Output channels of every stage, in order.
    fn stage_channels(&self) -> Vec<usize>;
    /// Runs stage `i` on `x`.
    fn forward_stage<F: Float>(&self, ctx: &Ctx<F>, i: usize, x: &Var<F>) -> Var<F>;
    /// Runs every stage.
    fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let mut y = x.clone();
        for i in 0..self.stage_channels().len() {
            y = self.forward_stage(ctx, i, &y);
        }
        y
    }
}

/// Widths and blocks of an encoder (torchvision's `FeatureEncoder(layers=..., block=...)`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncoderConfig {
    pub in_channels: usize,
    /// Stem width, layer1..3 widths, output width.
    pub layers: [usize; 5],
    pub block: BlockKind,
    pub norm: NormKind,
}

impl EncoderConfig {
    /// `BasicEncoder(output_dim, norm_fn)`.
    pub fn basic(in_channels: usize, output_dim: usize, norm: NormKind) -> Self {
        EncoderConfig {
            in_channels,
            layers: [64, 64, 96, 128, output_dim],
            block: BlockKind::Residual,
            norm,
        }
    }

    /// `SmallEncoder(output_dim, norm_fn)`.
    pub fn small(in_channels: usize, output_dim: usize, norm: NormKind) -> Self {
        EncoderConfig {
            in_channels,
            layers: [32, 32, 64, 96, output_dim],
            block: BlockKind::Bottleneck,
            norm,
        }
    }
}

/// A RAFT encoder: `conv1` 7x7/2 + `norm1` + relu, `layer1..3` (two blocks each, the first
/// with stride 1, 2, 2), `conv2` 1x1. Module names get `prefix` (the CFE uses `mask_`).
#[derive(Clone, Debug)]
pub struct FeatureEncoder {
    conv1: Conv2d,
    norm1: Norm,
    layers: [[Block; 2]; 3],
    conv2: Conv2d,
    channels: [usize; 5],
}

impl FeatureEncoder {
    /// Registers the encoder's tensors as `{prefix}conv1.weight`, `{prefix}layer1.0.conv1.weight`...
    pub fn new<F: Float>(vb: &VarBuilder<F>, cfg: &EncoderConfig, prefix: &str) -> Self {
        let [c0, c1, c2, c3, out] = cfg.layers;
        let stem_norm = match cfg.norm {
            NormKind::Group(_) => NormKind::Group(8),
            k => k,
        };
        let name = |s: &str| vb.pp(format!("{prefix}{s}"));
        let layer = |i: usize, cin: usize, planes: usize, stride: usize| {
            let lv = name(&format!("layer{i}"));
            [
                Block::new(&lv.pp(0), cfg.block, cin, planes, cfg.norm, stride),
                Block::new(&lv.pp(1), cfg.block, planes, planes, cfg.norm, 1),
            ]
        };
        FeatureEncoder {
            conv1: Conv2d::square(
                &name("conv1"),
                cfg.in_channels,
                c0,
                7,
                2,
                ConvInit::KaimingFanOut,
            ),
            norm1: Norm::new(&name("norm1"), stem_norm, c0),
            layers: [
                layer(1, c0, c1, 1),
                layer(2, c1, c2, 2),
                layer(3, c2, c3, 2),
            ],
            conv2: Conv2d::square(&name("conv2"), c3, out, 1, 1, ConvInit::KaimingFanOut),
            channels: cfg.layers,
        }
    }
}

impl StagedEncoder for FeatureEncoder {
    fn stage_channels(&self) -> Vec<usize> {
        self.channels.to_vec()
    }

    fn forward_stage<F: Float>(&self, ctx: &Ctx<F>, i: usize, x: &Var<F>) -> Var<F> {
        match i {
            0 => self.norm1.forward(ctx, &self.conv1.forward(ctx, x)).relu(),
            1..=3 => {
                let [a, b] = &self.layers[i - 1];
                b.forward(ctx, &a.forward(ctx, x))
            }
            4 => self.conv2.forward(ctx, x),
            _ => panic!("FeatureEncoder has 5 stages, asked for stage {i}"),
        }
    }
}
