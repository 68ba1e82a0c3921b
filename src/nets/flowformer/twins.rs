//! The Twins-SVT encoder of FlowFormer and FocusFlowFormer: the first two stages of timm's
//! `twins_svt_large` (`timm/models/twins.py`), as FlowFormer-Official `core/FlowFormer/encoders.py`
//! `twins_svt_large` keeps them (it deletes `head` and stages 2 and 3 of `patch_embeds`,
//! `blocks` and `pos_block`; `pos_drops` has no tensors; the final `norm`, 1024 wide, stays
//! registered and unused, so it is here too). Tensor names are timm's under `svt.`.
//!
//! Stage `i`: `PatchEmbed` (a `p x p` stride-`p` convolution, `p` 4 then 2, flooring sizes
//! that are not multiples, then `nn.LayerNorm` eps 1e-5); two `Block`s, the first with a
//! locally-grouped attention in 7x7 windows (LSA), the second a global sub-sampled attention
//! (GSA); the `PosConv` position code after the first block; the tokens back to `[B, C, h, w]`.
//! Output: 256 channels at `floor(floor(H / 4) / 2)` x the same of `W`.
//!
//! (Both official codes also define `twins_svt_large_context`, built on a timm model of that
//! name that timm does not have; neither instantiates it, so it is not reproduced.)

use crate::autograd::init::Init;
use crate::autograd::ops::Conv2dOpts;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::encoders::StagedEncoder;

use super::attention::{multi_head_attention, LayerNorm, Linear};

/// Widths of a Twins-SVT, truncated to the stages an encoder keeps.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TwinsConfig {
    pub in_channels: usize,
    /// `embed_dims` of the kept stages.
    pub embed_dims: Vec<usize>,
    pub num_heads: Vec<usize>,
    /// Blocks per kept stage (LSA and GSA alternate, LSA first).
    pub depths: Vec<usize>,
    pub sr_ratios: Vec<usize>,
    /// `wss`: the LSA window (7 in every stage of every Twins-SVT).
    pub window: usize,
    pub mlp_ratio: usize,
    /// Width of the final `norm` (the full model's last `embed_dims`), registered unused.
    pub final_norm: usize,
}

impl TwinsConfig {
    /// `twins_svt_large` (embed_dims 128, 256, 512, 1024; heads 4, 8, 16, 32; depths 2, 2, 18,
    /// 2; sr_ratios 8, 4, 2, 1; wss 7; mlp_ratios 4), first two stages.
    pub fn svt_large(in_channels: usize) -> Self {
        TwinsConfig {
            in_channels,
            embed_dims: vec![128, 256],
            num_heads: vec![4, 8],
            depths: vec![2, 2],
            sr_ratios: vec![8, 4],
            window: 7,
            mlp_ratio: 4,
            final_norm: 1024,
        }
    }

    /// The smallest image side every stage accepts: the GSA sub-sampling of stage `i` needs
    /// at least `sr_ratios[i]` tokens per side (timm's conv has no padding).
    pub fn min_side(&self) -> usize {
        let mut stride = 4;
        let mut min = 4;
        for &sr in &self.sr_ratios {
            min = min.max(stride * sr);
            stride *= 2;
        }
        min
    }

    /// Image pixels per output cell (8 for two stages).
    pub fn stride(&self) -> usize {
        4 << (self.embed_dims.len() - 1)
    }
}

/// timm's `_init_weights` for `nn.Linear`: N(0, 0.02^2) (timm truncates at +-2, a 1e-45
/// event at this std) and a zero bias.
fn linear<F: Float>(vb: &VarBuilder<F>, cin: usize, cout: usize) -> Linear {
    Linear::with_init(vb, cin, cout, Init::Normal(0.02), Init::Const(0.0))
}

/// An `nn.Conv2d` of timm's `_init_weights`: N(0, 2 / fan_out) with `fan_out = k k cout /
/// groups`, zero bias. Returns the parameter names.
fn conv_params<F: Float>(vb: &VarBuilder<F>, shape: [usize; 4], groups: usize) -> (String, String) {
    let fan_out = shape[0] * shape[2] * shape[3] / groups;
    let std = (2.0 / fan_out as f64).sqrt();
    (
        vb.param("weight", &shape, Init::Normal(std)),
        vb.param("bias", &[shape[0]], Init::Const(0.0)),
    )
}

/// `[B, C, h, w]` -> tokens `[B, h w, C]`.
fn to_tokens<F: Float>(x: &Var<F>) -> Var<F> {
    let s = x.shape().to_vec();
    x.reshape(&[s[0], s[1], s[2] * s[3]]).permute(&[0, 2, 1])
}

/// Tokens `[B, h w, C]` -> `[B, C, h, w]`.
fn to_map<F: Float>(x: &Var<F>, (h, w): (usize, usize)) -> Var<F> {
    let s = x.shape().to_vec();
    x.permute(&[0, 2, 1]).reshape(&[s[0], s[2], h, w])
}

/// `PatchEmbed`: `proj` (`p x p`, stride `p`, bias) and `norm` (`nn.LayerNorm`, eps 1e-5).
#[derive(Clone, Debug)]
struct PatchEmbed {
    weight: String,
    bias: String,
    patch: usize,
    norm: LayerNorm,
}

impl PatchEmbed {
    fn new<F: Float>(vb: &VarBuilder<F>, cin: usize, cout: usize, patch: usize) -> Self {
        let (weight, bias) = conv_params(&vb.pp("proj"), [cout, cin, patch, patch], 1);
        PatchEmbed {
            weight,
            bias,
            patch,
            norm: LayerNorm::new(&vb.pp("norm"), cout),
        }
    }

    /// `[B, C, H, W]` -> tokens `[B, h w, C']` and `(h, w) = (H / p, W / p)` floored.
    fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> (Var<F>, (usize, usize)) {
        let opts = Conv2dOpts::new().stride(self.patch);
        let y = x.conv2d(&ctx.param(&self.weight), Some(&ctx.param(&self.bias)), opts);
        let size = (y.shape()[2], y.shape()[3]);
        (self.norm.forward(ctx, &to_tokens(&y)), size)
    }
}

/// `LocallyGroupedAttn` (LSA): `qkv` and `proj`, attention inside each `ws x ws` window.
#[derive(Clone, Debug)]
struct LocalAttention {
    qkv: Linear,
    proj: Linear,
    heads: usize,
    ws: usize,
}

impl LocalAttention {
    /// As timm's `forward` ("zero padding" variant): the `[B, h, w, C]` grid is zero-padded
    /// at the bottom / right to multiples of `ws`; the padded cells take part as keys and
    /// values (their `qkv` is the bias), their outputs are cropped.
    fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>, (h, w): (usize, usize)) -> Var<F> {
        let (b, n, c) = (x.shape()[0], x.shape()[1], x.shape()[2]);
        let ws = self.ws;
        let (ph, pw) = ((ws - h % ws) % ws, (ws - w % ws) % ws);
        let grid = x
            .reshape(&[b, h, w, c])
            .pad(&[(0, 0), (0, ph), (0, pw), (0, 0)], 0.0);
        let (nh, nw) = ((h + ph) / ws, (w + pw) / ws);
        let windows = grid
            .reshape(&[b, nh, ws, nw, ws, c])
            .permute(&[0, 1, 3, 2, 4, 5])
            .reshape(&[b * nh * nw, ws * ws, c]);
        // `qkv` output channels are (3, heads, head_dim): q, k, v are its thirds
        let qkv = self.qkv.forward(ctx, &windows);
        let part = |i: usize| qkv.narrow(2, i * c, c);
        let out = multi_head_attention(&part(0), &part(1), &part(2), self.heads)
            .reshape(&[b, nh, nw, ws, ws, c])
            .permute(&[0, 1, 3, 2, 4, 5])
            .reshape(&[b, nh * ws, nw * ws, c])
            .narrow(1, 0, h)
            .narrow(2, 0, w)
            .reshape(&[b, n, c]);
        self.proj.forward(ctx, &out)
    }
}

/// `GlobalSubSampleAttn` (GSA): queries from every token, keys and values from the grid
/// sub-sampled by `sr` (an `sr x sr` stride-`sr` conv without padding, floored sizes, then
/// `nn.LayerNorm` eps 1e-5) when `sr > 1`.
#[derive(Clone, Debug)]
struct GlobalAttention {
    q: Linear,
    kv: Linear,
    proj: Linear,
    /// `sr` conv weight, bias, ratio, and `norm`.
    sr: Option<(String, String, usize, LayerNorm)>,
    heads: usize,
}

impl GlobalAttention {
    fn new<F: Float>(vb: &VarBuilder<F>, dim: usize, heads: usize, sr: usize) -> Self {
        let sr = (sr > 1).then(|| {
            let (w, b) = conv_params(&vb.pp("sr"), [dim, dim, sr, sr], 1);
            (w, b, sr, LayerNorm::new(&vb.pp("norm"), dim))
        });
        GlobalAttention {
            q: linear(&vb.pp("q"), dim, dim),
            kv: linear(&vb.pp("kv"), dim, 2 * dim),
            proj: linear(&vb.pp("proj"), dim, dim),
            sr,
            heads,
        }
    }

    fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>, size: (usize, usize)) -> Var<F> {
        let c = x.shape()[2];
        let q = self.q.forward(ctx, x);
        let src = match &self.sr {
            Some((w, b, sr, norm)) => {
                let opts = Conv2dOpts::new().stride(*sr);
                let y = to_map(x, size).conv2d(&ctx.param(w), Some(&ctx.param(b)), opts);
                norm.forward(ctx, &to_tokens(&y))
            }
            None => x.clone(),
        };
        // `kv` output channels are (2, heads, head_dim)
        let kv = self.kv.forward(ctx, &src);
        let out = multi_head_attention(&q, &kv.narrow(2, 0, c), &kv.narrow(2, c, c), self.heads);
        self.proj.forward(ctx, &out)
    }
}

#[derive(Clone, Debug)]
enum Attention {
    Local(LocalAttention),
    Global(GlobalAttention),
}

/// timm's Twins `Block`: `x + attn(norm1(x))`, `x + mlp(norm2(x))`, both norms eps 1e-6
/// (Twins' `norm_layer = partial(nn.LayerNorm, eps=1e-6)`), `Mlp` = `fc2(GELU(fc1))` with
/// the exact (erf) GELU of `nn.GELU()`.
#[derive(Clone, Debug)]
struct Block {
    norm1: LayerNorm,
    attn: Attention,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

impl Block {
    /// `ws`: `Some(window)` for an LSA block, `None` for a GSA block of ratio `sr`.
    fn new<F: Float>(
        vb: &VarBuilder<F>,
        dim: usize,
        heads: usize,
        mlp: usize,
        ws: Option<usize>,
        sr: usize,
    ) -> Self {
        let a = vb.pp("attn");
        let attn = match ws {
            Some(ws) => Attention::Local(LocalAttention {
                qkv: linear(&a.pp("qkv"), dim, 3 * dim),
                proj: linear(&a.pp("proj"), dim, dim),
                heads,
                ws,
            }),
            None => Attention::Global(GlobalAttention::new(&a, dim, heads, sr)),
        };
        Block {
            norm1: LayerNorm::with_eps(&vb.pp("norm1"), dim, 1e-6),
            attn,
            norm2: LayerNorm::with_eps(&vb.pp("norm2"), dim, 1e-6),
            fc1: linear(&vb.pp("mlp").pp("fc1"), dim, mlp * dim),
            fc2: linear(&vb.pp("mlp").pp("fc2"), mlp * dim, dim),
        }
    }

    fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>, size: (usize, usize)) -> Var<F> {
        let h = self.norm1.forward(ctx, x);
        let a = match &self.attn {
            Attention::Local(l) => l.forward(ctx, &h, size),
            Attention::Global(g) => g.forward(ctx, &h, size),
        };
        let x = x.add(&a);
        let m = self.fc1.forward(ctx, &self.norm2.forward(ctx, &x)).gelu();
        x.add(&self.fc2.forward(ctx, &m))
    }
}

/// One kept stage: `patch_embeds.{i}`, `blocks.{i}.*`, `pos_block.{i}` (`PosConv`: a 3x3
/// depthwise conv with bias, `proj.0`, added to its input as stride is 1).
#[derive(Clone, Debug)]
struct Stage {
    embed: PatchEmbed,
    blocks: Vec<Block>,
    pos_weight: String,
    pos_bias: String,
    dim: usize,
}

impl Stage {
    fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> Var<F> {
        let (mut x, size) = self.embed.forward(ctx, x);
        for (j, blk) in self.blocks.iter().enumerate() {
            x = blk.forward(ctx, &x, size);
            // encoders.py: `if j == 0: x = pos_blk(x, size)`, after the first block
            if j == 0 {
                let map = to_map(&x, size);
                let opts = Conv2dOpts::new().padding(1).groups(self.dim);
                let pe = map.conv2d(
                    &ctx.param(&self.pos_weight),
                    Some(&ctx.param(&self.pos_bias)),
                    opts,
                );
                x = to_tokens(&pe.add(&map));
            }
        }
        to_map(&x, size)
    }
}

/// The truncated Twins-SVT (`svt` of the official wrapper).
#[derive(Clone, Debug)]
pub struct TwinsSvt {
    stages: Vec<Stage>,
    cfg: TwinsConfig,
}

impl TwinsSvt {
    /// Registers timm's names under `vb` (the wrapper's `svt` / `mask_svt`).
    pub fn new<F: Float>(vb: &VarBuilder<F>, cfg: &TwinsConfig) -> Self {
        let mut cin = cfg.in_channels;
        let mut stages = Vec::new();
        for (i, &dim) in cfg.embed_dims.iter().enumerate() {
            let patch = if i == 0 { 4 } else { 2 };
            let embed = PatchEmbed::new(&vb.pp("patch_embeds").pp(i), cin, dim, patch);
            let (heads, sr) = (cfg.num_heads[i], cfg.sr_ratios[i]);
            let blocks = (0..cfg.depths[i])
                .map(|j| {
                    let ws = (j % 2 == 0).then_some(cfg.window);
                    let bvb = vb.pp("blocks").pp(i).pp(j);
                    Block::new(&bvb, dim, heads, cfg.mlp_ratio, ws, sr)
                })
                .collect();
            let (pos_weight, pos_bias) = conv_params(
                &vb.pp("pos_block").pp(i).pp("proj").pp(0),
                [dim, 1, 3, 3],
                dim,
            );
            stages.push(Stage {
                embed,
                blocks,
                pos_weight,
                pos_bias,
                dim,
            });
            cin = dim;
        }
        LayerNorm::with_eps(&vb.pp("norm"), cfg.final_norm, 1e-6);
        TwinsSvt {
            stages,
            cfg: cfg.clone(),
        }
    }

    pub fn config(&self) -> &TwinsConfig {
        &self.cfg
    }
}

impl StagedEncoder for TwinsSvt {
    fn stage_channels(&self) -> Vec<usize> {
        self.cfg.embed_dims.clone()
    }

    fn forward_stage<F: Float>(&self, ctx: &Ctx<F>, i: usize, x: &Var<F>) -> Var<F> {
        self.stages[i].forward(ctx, x)
    }
}
