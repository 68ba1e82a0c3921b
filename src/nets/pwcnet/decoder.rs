//! PWC-Net's per-level flow estimator (`Decoder(intLevel)` of sniklaus/pytorch-pwc `run.py`).
//!
//! Level 6 (coarsest) correlates the raw features; every finer level upsamples the coarser
//! flow and features with 4x4 stride-2 transposed convolutions (`netUpflow`, `netUpfeat`),
//! backward-warps frame two's features by `flow * fltBackwarp` (0.625, 1.25, 2.5, 5.0 for
//! levels 5..2, i.e. `20 / 2^l`: right for sniklaus's flows in units of 20 px at full
//! resolution; the official FocusPWC keeps these factors while it trains its flows in
//! pixels, and so does this port) under the net's [`Warp`], correlates, and feeds
//! `cat[volume, first, flow, feat]` to a DenseNet of five 3x3 convolutions (128, 128, 96, 64,
//! 32, each output concatenated in front of its input) and a final 3x3 conv to 2 channels.

use crate::autograd::init::Init;
use crate::autograd::ops::ConvTranspose2dOpts;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::Conv2d;
use crate::nets::pwcnet::backwarp::{backwarp, Warp};
use crate::nets::pwcnet::correlation::{correlation, CHANNELS};
use crate::nets::pwcnet::extractor::{conv3, LEVEL_CHANNELS, SLOPE};

/// Widths of the DenseNet convolutions `netOne` ... `netFiv`; their sum is 448.
const DENSE: [usize; 5] = [128, 128, 96, 64, 32];
const DENSE_NAMES: [&str; 6] = ["One", "Two", "Thr", "Fou", "Fiv", "Six"];

/// `intCurrent`: the decoder input width at `level` (2..=6).
pub fn input_channels(level: usize) -> usize {
    match level {
        6 => CHANNELS,
        _ => CHANNELS + LEVEL_CHANNELS[level - 1] + 2 + 2,
    }
}

/// `intCurrent + 448`: the width of the features a decoder returns.
pub fn feature_channels(level: usize) -> usize {
    input_channels(level) + DENSE.iter().sum::<usize>()
}

/// `nn.ConvTranspose2d(cin, cout, 4, stride 2, padding 1)` with PyTorch's default init
/// (`fan_in = weight.size(1) * 16 = cout * 16`).
#[derive(Clone, Debug)]
struct UpConv {
    weight: String,
    bias: String,
}

impl UpConv {
    fn new<F: Float>(vb: &VarBuilder<F>, cin: usize, cout: usize) -> Self {
        let fan_in = cout * 16;
        UpConv {
            weight: vb.param(
                "weight",
                &[cin, cout, 4, 4],
                Init::KaimingUniform { fan_in },
            ),
            bias: vb.param("bias", &[cout], Init::default_bias(fan_in)),
        }
    }

    fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let opts = ConvTranspose2dOpts::new().stride(2).padding(1);
        x.conv_transpose2d(&ctx.param(&self.weight), Some(&ctx.param(&self.bias)), opts)
    }
}

/// A decoder's result: the flow (in the net's [`super::InputConvention::flow_unit`], at full
/// resolution) and the features.
#[derive(Clone)]
pub struct Estimate<F: Float> {
    pub flow: Var<F>,
    pub feat: Var<F>,
}

#[derive(Clone, Debug)]
pub struct Decoder {
    level: usize,
    up: Option<(UpConv, UpConv, f64)>,
    dense: Vec<Conv2d>,
    predict: Conv2d,
}

impl Decoder {
    /// Registers `Decoder(level)` under `vb` (= `netTwo` ... `netSix`).
    pub fn new<F: Float>(vb: &VarBuilder<F>, level: usize) -> Self {
        assert!(
            (2..=6).contains(&level),
            "PWC-Net decoders exist for levels 2..=6"
        );
        let up = (level < 6).then(|| {
            let upflow = UpConv::new(&vb.pp("netUpflow"), 2, 2);
            let upfeat = UpConv::new(&vb.pp("netUpfeat"), feature_channels(level + 1), 2);
            (upflow, upfeat, 20.0 / (1usize << level) as f64)
        });
        let mut cin = input_channels(level);
        let dense = DENSE
            .iter()
            .zip(DENSE_NAMES)
            .map(|(&c, name)| {
                let conv = conv3(&vb.pp(format!("net{name}")).pp(0), cin, c, 1, 1);
                cin += c;
                conv
            })
            .collect();
        let predict = conv3(&vb.pp("netSix").pp(0), cin, 2, 1, 1);
        Decoder {
            level,
            up,
            dense,
            predict,
        }
    }

    pub fn level(&self) -> usize {
        self.level
    }

    /// `forward(tenFirst, tenSecond, objPrevious)`, warping with `warp`.
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        first: &Var<F>,
        second: &Var<F>,
        previous: Option<&Estimate<F>>,
        warp: Warp,
    ) -> Estimate<F> {
        let mut feat = match (&self.up, previous) {
            (Some((upflow, upfeat, scale)), Some(prev)) => {
                let flow = upflow.forward(ctx, &prev.flow);
                let up = upfeat.forward(ctx, &prev.feat);
                let warped = backwarp(second, &flow.mul_scalar(*scale), warp);
                let volume = correlation(first, &warped).leaky_relu(SLOPE);
                Var::concat(&[&volume, first, &flow, &up], 1)
            }
            (None, None) => correlation(first, second).leaky_relu(SLOPE),
            _ => panic!(
                "PWC-Net decoder {}: a previous estimate is required below level 6 only",
                self.level
            ),
        };
        for conv in &self.dense {
            let y = conv.forward(ctx, &feat).leaky_relu(SLOPE);
            feat = Var::concat(&[&y, &feat], 1);
        }
        Estimate {
            flow: self.predict.forward(ctx, &feat),
            feat,
        }
    }
}
