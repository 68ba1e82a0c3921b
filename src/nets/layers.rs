//! Building blocks shared by the host networks, registered under PyTorch's state_dict names:
//! [`Conv2d`] (`nn.Conv2d`), [`Norm`] (`BatchNorm2d` / `InstanceNorm2d` / `GroupNorm` / none),
//! and RAFT's [`ResidualBlock`] and [`BottleneckBlock`] (`core/extractor.py`).

use crate::autograd::init::Init;
use crate::autograd::ops::Conv2dOpts;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};

/// How a fresh convolution's weight is initialised (only matters when training from scratch).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvInit {
    /// PyTorch's `nn.Conv2d` default: `kaiming_uniform_(a=sqrt(5))`.
    Default,
    /// `kaiming_normal_(mode='fan_out', nonlinearity='relu')`, as RAFT's encoders do.
    KaimingFanOut,
}

/// `nn.Conv2d(cin, cout, (kh, kw), stride, padding, bias=...)`: parameters `weight`, `bias`.
#[derive(Clone, Debug)]
pub struct Conv2d {
    weight: String,
    bias: Option<String>,
    opts: Conv2dOpts,
    out_channels: usize,
}

impl Conv2d {
    /// Registers `weight` `[cout, cin, kh, kw]` (and `bias` `[cout]`) under `vb`.
    pub fn new<F: Float>(
        vb: &VarBuilder<F>,
        cin: usize,
        cout: usize,
        kernel: (usize, usize),
        opts: Conv2dOpts,
        bias: bool,
        init: ConvInit,
    ) -> Self {
        let fan_in = cin * kernel.0 * kernel.1;
        let winit = match init {
            ConvInit::Default => Init::KaimingUniform { fan_in },
            ConvInit::KaimingFanOut => Init::KaimingNormalFanOut {
                fan_out: cout * kernel.0 * kernel.1,
            },
        };
        let weight = vb.param("weight", &[cout, cin, kernel.0, kernel.1], winit);
        let bias = bias.then(|| vb.param("bias", &[cout], Init::default_bias(fan_in)));
        Conv2d {
            weight,
            bias,
            opts,
            out_channels: cout,
        }
    }

    /// A `kh x kw` stride-1 convolution with "same" padding `(kh / 2, kw / 2)`, with bias and
    /// PyTorch's default init: every convolution of RAFT's update block and GRU (`nn.Conv2d(cin,
    /// cout, (1, 5), padding=(0, 2))` and the like, `core/update.py`).
    pub fn same<F: Float>(vb: &VarBuilder<F>, cin: usize, cout: usize, k: (usize, usize)) -> Self {
        let opts = Conv2dOpts::new().padding2((k.0 / 2, k.1 / 2));
        Conv2d::new(vb, cin, cout, k, opts, true, ConvInit::Default)
    }

    /// A square `k x k` convolution with "same" padding `k / 2`, stride `stride`, with bias.
    pub fn square<F: Float>(
        vb: &VarBuilder<F>,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        init: ConvInit,
    ) -> Self {
        let opts = Conv2dOpts::new().stride(stride).padding(k / 2);
        Conv2d::new(vb, cin, cout, (k, k), opts, true, init)
    }

    /// Number of output channels.
    pub fn out_channels(&self) -> usize {
        self.out_channels
    }

    /// `F.conv2d(x, weight, bias, stride, padding)`.
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let w = ctx.param(&self.weight);
        let b = self.bias.as_ref().map(|b| ctx.param(b));
        x.conv2d(&w, b.as_ref(), self.opts)
    }

    /// `F.relu(F.conv2d(x, weight, bias, ...))` as one op ([`Var::conv2d_relu`]).
    pub fn forward_relu<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        self.forward_cat_relu(ctx, &[x])
    }

    /// `F.relu(F.conv2d(torch.cat(parts, 1), weight, bias, ...))` as one op
    /// ([`Var::conv2d_cat_relu`]).
    pub fn forward_cat_relu<F: Float>(&self, ctx: &Ctx<F>, parts: &[&Var<F>]) -> Var<F> {
        let w = ctx.param(&self.weight);
        let b = self.bias.as_ref().map(|b| ctx.param(b));
        Var::conv2d_cat_relu(parts, &w, b.as_ref(), self.opts)
    }

    /// `F.conv2d(F.relu(x), weight, bias, ...)`, keeping `x` ([`Var::conv2d_relu_input`]).
    pub fn forward_relu_input<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let w = ctx.param(&self.weight);
        let b = self.bias.as_ref().map(|b| ctx.param(b));
        x.conv2d_relu_input(&w, b.as_ref(), self.opts)
    }

    /// `F.conv2d(torch.cat(parts, 1), weight, bias, ...)`, keeping only the parts
    /// ([`Var::conv2d_cat`]).
    pub fn forward_cat<F: Float>(&self, ctx: &Ctx<F>, parts: &[&Var<F>]) -> Var<F> {
        let w = ctx.param(&self.weight);
        let b = self.bias.as_ref().map(|b| ctx.param(b));
        Var::conv2d_cat(parts, &w, b.as_ref(), self.opts)
    }

    /// `[conv.forward_cat(parts) for conv in convs]` (same input, kernel and options) as one
    /// conv with the weights stacked along the output channels: the input is read once and the
    /// GEMMs get the combined width (RAFT's GRU gates `convz`, `convr`). The stacked weights
    /// are made once per pass ([`Ctx::derived`]), so their gradient splits back into each
    /// conv's once.
    pub fn forward_stacked<F: Float>(
        ctx: &Ctx<F>,
        parts: &[&Var<F>],
        convs: &[&Conv2d],
    ) -> Vec<Var<F>> {
        let first = convs.first().expect("forward_stacked: no convs");
        assert!(
            convs
                .iter()
                .all(|c| c.opts == first.opts && c.bias.is_some() == first.bias.is_some()),
            "forward_stacked: the convs differ in options or bias"
        );
        let key = convs
            .iter()
            .map(|c| c.weight.as_str())
            .collect::<Vec<_>>()
            .join("+");
        let stack = |names: Vec<&String>| {
            let parts: Vec<Var<F>> = names.iter().map(|n| ctx.param(n)).collect();
            Var::concat(&parts.iter().collect::<Vec<_>>(), 0)
        };
        let w = ctx.derived(&key, || stack(convs.iter().map(|c| &c.weight).collect()));
        let b = first.bias.as_ref().map(|_| {
            let biases = convs.iter().filter_map(|c| c.bias.as_ref()).collect();
            ctx.derived(&format!("{key} bias"), || stack(biases))
        });
        let sizes: Vec<usize> = convs.iter().map(|c| c.out_channels).collect();
        Var::conv2d_cat(parts, &w, b.as_ref(), first.opts).split(1, &sizes)
    }
}

/// Which normalisation a block uses (RAFT's `norm_fn`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NormKind {
    /// `nn.BatchNorm2d` (momentum 0.1, eps 1e-5, running statistics).
    Batch,
    /// `nn.InstanceNorm2d` (affine=False, no running statistics).
    Instance,
    /// `nn.GroupNorm(num_groups, C)` with affine parameters.
    Group(usize),
    /// `nn.Sequential()`: the identity, no parameters.
    None,
}

/// A normalisation layer and the names of its tensors.
#[derive(Clone, Debug)]
pub enum Norm {
    Batch {
        weight: String,
        bias: String,
        running_mean: String,
        running_var: String,
        num_batches_tracked: String,
    },
    Instance,
    Group {
        groups: usize,
        weight: String,
        bias: String,
    },
    None,
}

const NORM_EPS: f64 = 1e-5;
const BN_MOMENTUM: f64 = 0.1;

impl Norm {
    /// Registers the tensors of a `kind` norm over `channels` under `vb`.
    pub fn new<F: Float>(vb: &VarBuilder<F>, kind: NormKind, channels: usize) -> Self {
        match kind {
            NormKind::Batch => Norm::Batch {
                weight: vb.param("weight", &[channels], Init::Const(1.0)),
                bias: vb.param("bias", &[channels], Init::Const(0.0)),
                running_mean: vb.buffer("running_mean", &[channels], Init::Const(0.0)),
                running_var: vb.buffer("running_var", &[channels], Init::Const(1.0)),
                num_batches_tracked: vb.int_buffer("num_batches_tracked"),
            },
            NormKind::Instance => Norm::Instance,
            NormKind::Group(groups) => Norm::Group {
                groups,
                weight: vb.param("weight", &[channels], Init::Const(1.0)),
                bias: vb.param("bias", &[channels], Init::Const(0.0)),
            },
            NormKind::None => Norm::None,
        }
    }

    /// Normalises `x` `[N, C, H, W]`. BatchNorm in training mode normalises with the batch
    /// statistics (biased variance) and updates the running ones (unbiased variance,
    /// momentum 0.1), as `nn.BatchNorm2d.train()`.
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        match self {
            Norm::Batch {
                weight,
                bias,
                running_mean,
                running_var,
                num_batches_tracked,
            } => {
                let w = ctx.param(weight);
                let b = ctx.param(bias);
                if ctx.is_training() {
                    let (y, mean, var) = x.batch_norm_train(Some(&w), Some(&b), NORM_EPS);
                    let m = F::cast(BN_MOMENTUM);
                    let one_m = F::cast(1.0 - BN_MOMENTUM);
                    let rm = ctx.buffer(running_mean);
                    let rv = ctx.buffer(running_var);
                    let mean = mean.into_dyn();
                    let var = var.into_dyn();
                    ctx.set_buffer(running_mean, rm.mapv(|v| v * one_m) + mean.mapv(|v| v * m));
                    ctx.set_buffer(running_var, rv.mapv(|v| v * one_m) + var.mapv(|v| v * m));
                    ctx.increment_int_buffer(num_batches_tracked);
                    y
                } else {
                    let rm = ctx.buffer(running_mean);
                    let rv = ctx.buffer(running_var);
                    x.batch_norm_eval(&rm, &rv, Some(&w), Some(&b), NORM_EPS)
                }
            }
            Norm::Instance => x.instance_norm(NORM_EPS),
            Norm::Group {
                groups,
                weight,
                bias,
            } => {
                let w = ctx.param(weight);
                let b = ctx.param(bias);
                x.group_norm(*groups, Some(&w), Some(&b), NORM_EPS)
            }
            Norm::None => x.clone(),
        }
    }
}

/// Norm kind of a block's layer: group norm uses `planes / 8` groups inside the blocks.
fn block_norm(kind: NormKind, planes: usize) -> NormKind {
    match kind {
        NormKind::Group(_) => NormKind::Group(planes / 8),
        k => k,
    }
}

/// RAFT's `ResidualBlock`: relu(norm1(conv1 3x3/s)) -> relu(norm2(conv2 3x3)), plus a
/// shortcut (`downsample` = 1x1/s conv + `norm3` when stride != 1), then relu(x + y).
///
/// The official module registers its shortcut norm twice (`norm3` and `downsample.1`); the
/// store keeps it once as `norm3` (RAFT's weight loaders map `downsample.1` onto it).
#[derive(Clone, Debug)]
pub struct ResidualBlock {
    conv1: Conv2d,
    norm1: Norm,
    conv2: Conv2d,
    norm2: Norm,
    downsample: Option<(Conv2d, Norm)>,
}

impl ResidualBlock {
    pub fn new<F: Float>(
        vb: &VarBuilder<F>,
        cin: usize,
        planes: usize,
        norm: NormKind,
        stride: usize,
    ) -> Self {
        let kind = block_norm(norm, planes);
        let init = ConvInit::KaimingFanOut;
        let downsample = (stride != 1).then(|| {
            let opts = Conv2dOpts::new().stride(stride);
            let conv = Conv2d::new(
                &vb.pp("downsample").pp(0),
                cin,
                planes,
                (1, 1),
                opts,
                true,
                init,
            );
            (conv, Norm::new(&vb.pp("norm3"), kind, planes))
        });
        ResidualBlock {
            conv1: Conv2d::square(&vb.pp("conv1"), cin, planes, 3, stride, init),
            norm1: Norm::new(&vb.pp("norm1"), kind, planes),
            conv2: Conv2d::square(&vb.pp("conv2"), planes, planes, 3, 1, init),
            norm2: Norm::new(&vb.pp("norm2"), kind, planes),
            downsample,
        }
    }

    /// Each `relu(norm(..))` is read by what follows it instead of being kept: the next conv
    /// keeps the norm's output ([`Conv2d::forward_relu_input`]); the last relu, the shortcut's
    /// add and the block's relu are one op ([`Var::residual_relu`]).
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let y = self.norm1.forward(ctx, &self.conv1.forward(ctx, x));
        let y = self
            .norm2
            .forward(ctx, &self.conv2.forward_relu_input(ctx, &y));
        let x = match &self.downsample {
            Some((conv, norm)) => norm.forward(ctx, &conv.forward(ctx, x)),
            None => x.clone(),
        };
        x.residual_relu(&y)
    }
}

/// RAFT's `BottleneckBlock` (SmallEncoder): 1x1 -> 3x3/s -> 1x1 with planes/4 inner
/// channels, each conv + norm + relu; shortcut `downsample` = 1x1/s conv + `norm4`.
#[derive(Clone, Debug)]
pub struct BottleneckBlock {
    convs: [(Conv2d, Norm); 3],
    downsample: Option<(Conv2d, Norm)>,
}

impl BottleneckBlock {
    pub fn new<F: Float>(
        vb: &VarBuilder<F>,
        cin: usize,
        planes: usize,
        norm: NormKind,
        stride: usize,
    ) -> Self {
        let q = planes / 4;
        let init = ConvInit::KaimingFanOut;
        // the official code uses planes/8 groups for every norm of the block
        let kind = block_norm(norm, planes);
        let downsample = (stride != 1).then(|| {
            let opts = Conv2dOpts::new().stride(stride);
            let conv = Conv2d::new(
                &vb.pp("downsample").pp(0),
                cin,
                planes,
                (1, 1),
                opts,
                true,
                init,
            );
            (conv, Norm::new(&vb.pp("norm4"), kind, planes))
        });
        BottleneckBlock {
            convs: [
                (
                    Conv2d::square(&vb.pp("conv1"), cin, q, 1, 1, init),
                    Norm::new(&vb.pp("norm1"), kind, q),
                ),
                (
                    Conv2d::square(&vb.pp("conv2"), q, q, 3, stride, init),
                    Norm::new(&vb.pp("norm2"), kind, q),
                ),
                (
                    Conv2d::square(&vb.pp("conv3"), q, planes, 1, 1, init),
                    Norm::new(&vb.pp("norm3"), kind, planes),
                ),
            ],
            downsample,
        }
    }

    /// Each `relu(norm(..))` is read by what follows it instead of being kept, as in
    /// [`ResidualBlock::forward`].
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let [first, rest @ ..] = &self.convs;
        let mut y = first.1.forward(ctx, &first.0.forward(ctx, x));
        for (conv, norm) in rest {
            y = norm.forward(ctx, &conv.forward_relu_input(ctx, &y));
        }
        let x = match &self.downsample {
            Some((conv, norm)) => norm.forward(ctx, &conv.forward(ctx, x)),
            None => x.clone(),
        };
        x.residual_relu(&y)
    }
}

/// Either residual block: what an encoder stage is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockKind {
    Residual,
    Bottleneck,
}

/// One block of either kind.
#[derive(Clone, Debug)]
pub enum Block {
    Residual(Box<ResidualBlock>),
    Bottleneck(Box<BottleneckBlock>),
}

impl Block {
    pub fn new<F: Float>(
        vb: &VarBuilder<F>,
        kind: BlockKind,
        cin: usize,
        planes: usize,
        norm: NormKind,
        stride: usize,
    ) -> Self {
        match kind {
            BlockKind::Residual => {
                Block::Residual(Box::new(ResidualBlock::new(vb, cin, planes, norm, stride)))
            }
            BlockKind::Bottleneck => Block::Bottleneck(Box::new(BottleneckBlock::new(
                vb, cin, planes, norm, stride,
            ))),
        }
    }

    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        match self {
            Block::Residual(b) => b.forward(ctx, x),
            Block::Bottleneck(b) => b.forward(ctx, x),
        }
    }
}
