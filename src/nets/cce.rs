//! The Condition Control Encoder (CCE, paper Sec. "Conditional Modeling" / "FocusFlow
//! Framework"): a frame feature encoder (FFE, the host network's encoder), a condition feature
//! encoder (CFE, a mirror of it run on the key-point mask) and a FusionUnit after every stage.
//!
//! As the official `BasicParallelFusionLayer` (`ff-raft/FF_RAFT_Core/parallel_fusion.py`):
//! after stage `i` the unit `fusion{i+1}` computes `img = mask2img(img, mask)` and, for every
//! stage but the last, `mask = img2mask(mask, img)` (bidirectional); the last unit (after the
//! output convolutions) fuses CFE -> FFE only. Generic over the encoder ([`StagedEncoder`]) so
//! PWC-Net and FlowFormer reuse it with their own stage lists.

use std::fmt;
use std::str::FromStr;

use crate::autograd::ops::Conv2dOpts;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::encoders::StagedEncoder;
use crate::nets::layers::{Conv2d, ConvInit};

/// The fusion types of the paper's ablation (`cfg.MODEL.FUSION_TYPE`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FusionType {
    /// `q + conv1x1(v)` both ways (the default).
    #[default]
    Conv1x1,
    /// `q + conv1x1(v)` from the CFE to the FFE only.
    Conv1x1Unidirection,
    /// `conv1x1(cat[q, v])`.
    Concat,
    /// Spatial attention: `q + sigmoid(conv3x3(cat[mean_c, max_c](conv_q(cat[q, v])))) * conv_v(v)`.
    Sa,
    /// Channel attention: `q + (c_map(avgpool(q1)) + c_map(maxpool(q1))) * conv_v(v)`.
    Ca,
}

impl FromStr for FusionType {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "1x1conv" => FusionType::Conv1x1,
            "1x1conv-unidirection" => FusionType::Conv1x1Unidirection,
            "concat" => FusionType::Concat,
            "SA" | "sa" => FusionType::Sa,
            "CA" | "ca" => FusionType::Ca,
            _ => {
                return Err(format!(
                    "unknown fusion type `{s}` (expected 1x1conv, 1x1conv-unidirection, concat, SA, CA)"
                ))
            }
        })
    }
}

impl fmt::Display for FusionType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FusionType::Conv1x1 => "1x1conv",
            FusionType::Conv1x1Unidirection => "1x1conv-unidirection",
            FusionType::Concat => "concat",
            FusionType::Sa => "SA",
            FusionType::Ca => "CA",
        })
    }
}

/// One direction of a FusionUnit: `forward(q, v)` updates `q` with information from `v`.
#[derive(Clone, Debug)]
enum FusionOp {
    Conv1x1(Conv2d),
    Concat(Conv2d),
    Sa {
        conv_q: Conv2d,
        conv_v: Conv2d,
        s_map: Conv2d,
    },
    Ca {
        conv_q: Conv2d,
        conv_v: Conv2d,
        c1: Conv2d,
        c2: Conv2d,
    },
}

impl FusionOp {
    fn new<F: Float>(vb: &VarBuilder<F>, ty: FusionType, c: usize) -> Self {
        let init = ConvInit::KaimingFanOut;
        let conv3 = |vb: &VarBuilder<F>, cin, cout, bias| {
            Conv2d::new(
                vb,
                cin,
                cout,
                (3, 3),
                Conv2dOpts::new().padding(1),
                bias,
                init,
            )
        };
        match ty {
            FusionType::Conv1x1 | FusionType::Conv1x1Unidirection => {
                FusionOp::Conv1x1(Conv2d::square(&vb.pp("conv"), c, c, 1, 1, init))
            }
            FusionType::Concat => {
                FusionOp::Concat(Conv2d::square(&vb.pp("conv"), 2 * c, c, 1, 1, init))
            }
            FusionType::Sa => FusionOp::Sa {
                conv_q: conv3(&vb.pp("conv_q"), 2 * c, c, false),
                conv_v: conv3(&vb.pp("conv_v").pp(0), c, c, false),
                s_map: conv3(&vb.pp("s_map").pp(0), 2, 1, false),
            },
            FusionType::Ca => FusionOp::Ca {
                conv_q: conv3(&vb.pp("conv_q"), 2 * c, c, true),
                conv_v: conv3(&vb.pp("conv_v").pp(0), c, c, true),
                c1: Conv2d::square(&vb.pp("c_map").pp(0), c, c / 16, 1, 1, init),
                c2: Conv2d::square(&vb.pp("c_map").pp(2), c / 16, c, 1, 1, init),
            },
        }
    }

    fn forward<F: Float>(&self, ctx: &Ctx<F>, q: &Var<F>, v: &Var<F>) -> Var<F> {
        match self {
            FusionOp::Conv1x1(conv) => q.add(&conv.forward(ctx, v)),
            FusionOp::Concat(conv) => conv.forward(ctx, &Var::concat(&[q, v], 1)),
            FusionOp::Sa {
                conv_q,
                conv_v,
                s_map,
            } => {
                let q1 = conv_q.forward(ctx, &Var::concat(&[q, v], 1));
                let v = conv_v.forward(ctx, v);
                let mean = q1.mean_axes(&[1], true);
                let max = q1.max_axes(&[1], true);
                let s = s_map
                    .forward(ctx, &Var::concat(&[&mean, &max], 1))
                    .sigmoid();
                s.mul(&v).add(q)
            }
            FusionOp::Ca {
                conv_q,
                conv_v,
                c1,
                c2,
            } => {
                let q1 = conv_q.forward(ctx, &Var::concat(&[q, v], 1));
                let v = conv_v.forward(ctx, v);
                let c_map = |x: &Var<F>| c2.forward(ctx, &c1.forward_relu(ctx, x)).sigmoid();
                let c =
                    c_map(&q1.adaptive_avg_pool2d_1x1()).add(&c_map(&q1.adaptive_max_pool2d_1x1()));
                c.mul(&v).add(q)
            }
        }
    }
}

/// `FusionUnit(channels, fusion_type, bi_direction)`: `mask2img` and optional `img2mask`.
#[derive(Clone, Debug)]
pub struct FusionUnit {
    mask2img: FusionOp,
    img2mask: Option<FusionOp>,
}

impl FusionUnit {
    pub fn new<F: Float>(
        vb: &VarBuilder<F>,
        channels: usize,
        ty: FusionType,
        bidirectional: bool,
    ) -> Self {
        let both = bidirectional && ty != FusionType::Conv1x1Unidirection;
        FusionUnit {
            mask2img: FusionOp::new(&vb.pp("mask2img"), ty, channels),
            img2mask: both.then(|| FusionOp::new(&vb.pp("img2mask"), ty, channels)),
        }
    }

    /// Returns `(mask_out, img_out)`; both directions read the inputs before the update.
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, mask: &Var<F>, img: &Var<F>) -> (Var<F>, Var<F>) {
        let img_out = self.mask2img.forward(ctx, img, mask);
        let mask_out = match &self.img2mask {
            Some(op) => op.forward(ctx, mask, img),
            None => mask.clone(),
        };
        (mask_out, img_out)
    }
}

/// FFE + CFE + one FusionUnit per stage (`fusion1`, `fusion2`, ...).
#[derive(Clone, Debug)]
pub struct Cce<E> {
    ffe: E,
    cfe: E,
    fusions: Vec<FusionUnit>,
    fusion_type: FusionType,
}

impl<E: StagedEncoder> Cce<E> {
    /// Wraps two encoders with identical stage widths; registers `fusion{i}` under `vb`.
    pub fn new<F: Float>(vb: &VarBuilder<F>, ffe: E, cfe: E, fusion_type: FusionType) -> Self {
        Self::with_fusion_names(vb, ffe, cfe, fusion_type, |i| format!("fusion{}", i + 1))
    }

    /// As [`Cce::new`], the unit after stage `i` (from 0) registered as `name(i)` under `vb`.
    pub fn with_fusion_names<F: Float>(
        vb: &VarBuilder<F>,
        ffe: E,
        cfe: E,
        fusion_type: FusionType,
        name: impl Fn(usize) -> String,
    ) -> Self {
        let ch = ffe.stage_channels();
        assert_eq!(
            ch,
            cfe.stage_channels(),
            "Cce: FFE and CFE stage widths differ"
        );
        let last = ch.len() - 1;
        let fusions = ch
            .iter()
            .enumerate()
            .map(|(i, &c)| FusionUnit::new(&vb.pp(name(i)), c, fusion_type, i < last))
            .collect();
        Cce {
            ffe,
            cfe,
            fusions,
            fusion_type,
        }
    }

    pub fn fusion_type(&self) -> FusionType {
        self.fusion_type
    }

    /// Encodes frame `x` under the condition `mask` (both `[N, C, H, W]`, in [-1, 1]).
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>, mask: &Var<F>) -> Var<F> {
        let mut x = x.clone();
        let mut mask = mask.clone();
        for (i, fusion) in self.fusions.iter().enumerate() {
            x = self.ffe.forward_stage(ctx, i, &x);
            mask = self.cfe.forward_stage(ctx, i, &mask);
            (mask, x) = fusion.forward(ctx, &mask, &x);
        }
        x
    }
}
