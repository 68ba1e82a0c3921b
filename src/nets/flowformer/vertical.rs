//! The cost encoder's "vertical" attention (`encoder.py` `VerticalSelfAttentionLayer`, built
//! from `twins.py` blocks): after every latent self-attention layer, each of the `K` latent
//! tokens attends across the 1/8 grid of source pixels, first inside 7x7 windows
//! (`local_block`, `LocallyGroupedAttnRPEContext`), then to a 4x4-sub-sampled grid
//! (`global_block`, `GlobalSubSampleAttnRPEContext`). Queries and keys see the pixel's context
//! feature (`context_proj`: 256 -> `vert_c_dim`) and a sine code of the position; values do not.
//!
//! As the official code: the grid is zero-padded (bottom / right) to a multiple of the window
//! (7) or sub-sampling (4) size and the padded cells take part as keys (no masking); the scale
//! is `(dim / heads)^-1/2`; the context of sequence `i` of the `B K` sequences (ordered
//! `b K + k`) is `context[i mod B]` (`context.repeat`), which for batches above one is not
//! sequence `i`'s own image: reproduced, as checkpoints were trained with it.

use ndarray::ArrayD;

use super::attention::{linear_position_embedding, multi_head_attention, LayerNorm, Linear};
use crate::autograd::ops::Conv2dOpts;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::{Conv2d, ConvInit};

/// `LocallyGroupedAttnRPEContext`'s window size.
const WS: usize = 7;
/// `GlobalSubSampleAttnRPEContext`'s sub-sampling ratio.
const SR: usize = 4;

/// Sine codes of the cells of an `h x w` grid, `(x, y) = (col, row) * step`, as `[1, h w, dim]`.
fn grid_code<F: Float>(h: usize, w: usize, step: f64, dim: usize) -> Var<F> {
    let pts: Vec<(f64, f64)> = (0..h * w)
        .map(|p| ((p % w) as f64 * step, (p / w) as f64 * step))
        .collect();
    let pe: ArrayD<F> = linear_position_embedding(&pts, dim);
    Var::constant(
        pe.into_shape_with_order(vec![1, h * w, dim])
            .expect("grid code"),
    )
}

/// `x` `[S, h, w, C]` zero-padded at the bottom / right to multiples of `m`.
fn pad_to<F: Float>(x: &Var<F>, m: usize) -> Var<F> {
    let s = x.shape();
    let (ph, pw) = ((m - s[1] % m) % m, (m - s[2] % m) % m);
    x.pad(&[(0, 0), (0, ph), (0, pw), (0, 0)], 0.0)
}

/// `[S, N, C]` tokens of an `h x w` grid plus their context code `[S, N, vc]` ->
/// `(x, cat[x, context])` as `[S, h, w, C]`, `[S, h, w, C + vc]`.
fn with_context<F: Float>(x: &Var<F>, c: &Var<F>, (h, w): (usize, usize)) -> (Var<F>, Var<F>) {
    let (s, ch, vc) = (x.shape()[0], x.shape()[2], c.shape()[2]);
    let x4 = x.reshape(&[s, h, w, ch]);
    let qk = Var::concat(&[&x4, &c.reshape(&[s, h, w, vc])], 3);
    (x4, qk)
}

/// The query / key / value / output projections and the context projection of one attention.
#[derive(Clone, Debug)]
struct Projections {
    context_proj: Linear,
    q: Linear,
    k: Linear,
    v: Linear,
    proj: Linear,
}

impl Projections {
    /// `k_in`: the key projection's input width (`dim + vc` local, `dim` global); `dims`
    /// `(dim, vc, context width)` (the official context width is 256).
    fn new<F: Float>(
        vb: &VarBuilder<F>,
        (dim, vc, cw): (usize, usize, usize),
        k_in: usize,
    ) -> Self {
        Projections {
            context_proj: Linear::new(&vb.pp("context_proj"), cw, vc),
            q: Linear::new(&vb.pp("q"), dim + vc, dim),
            k: Linear::new(&vb.pp("k"), k_in, dim),
            v: Linear::new(&vb.pp("v"), dim, dim),
            proj: Linear::new(&vb.pp("proj"), dim, dim),
        }
    }

    /// `context` `[B, HW, cw]` -> `[S, HW, vc]` for `S = B K` sequences (`repeat`, see above).
    fn context<F: Float>(&self, ctx: &Ctx<F>, context: &Var<F>, s: usize) -> Var<F> {
        let c = self.context_proj.forward(ctx, context);
        let reps = s / context.shape()[0];
        Var::concat(&vec![&c; reps], 0)
    }
}

/// `LocallyGroupedAttnRPEContext` (ws 7): attention inside each 7x7 window of the grid.
#[derive(Clone, Debug)]
struct LocalAttention {
    p: Projections,
    heads: usize,
}

impl LocalAttention {
    /// `[S, h, w, C]` -> windows `[S nh nw, 49, C]`.
    fn windows<F: Float>(x: &Var<F>) -> Var<F> {
        let s = x.shape().to_vec();
        let (nh, nw, c) = (s[1] / WS, s[2] / WS, s[3]);
        x.reshape(&[s[0], nh, WS, nw, WS, c])
            .permute(&[0, 1, 3, 2, 4, 5])
            .reshape(&[s[0] * nh * nw, WS * WS, c])
    }

    fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        x: &Var<F>,
        context: &Var<F>,
        (h, w): (usize, usize),
    ) -> Var<F> {
        let (s, n, c) = (x.shape()[0], x.shape()[1], x.shape()[2]);
        let cc = self.p.context(ctx, context, s);
        let (x4, qk) = with_context(x, &cc, (h, w));
        let (x4, qk) = (pad_to(&x4, WS), pad_to(&qk, WS));
        let (hp, wp) = (x4.shape()[1], x4.shape()[2]);
        let v = self.p.v.forward(ctx, &Self::windows(&x4));
        let cqk = qk.shape()[3];
        let qk = Self::windows(&qk).add(&grid_code(WS, WS, 1.0, cqk));
        let q = self.p.q.forward(ctx, &qk);
        let k = self.p.k.forward(ctx, &qk);
        let out = multi_head_attention(&q, &k, &v, self.heads);
        let out = out
            .reshape(&[s, hp / WS, wp / WS, WS, WS, c])
            .permute(&[0, 1, 3, 2, 4, 5])
            .reshape(&[s, hp, wp, c])
            .narrow(1, 0, h)
            .narrow(2, 0, w)
            .reshape(&[s, n, c]);
        self.p.proj.forward(ctx, &out)
    }
}

/// `GlobalSubSampleAttnRPEContext` (sr 4): every cell attends to the grid sub-sampled by
/// 4x4 stride-4 convolutions (`sr_key` on `cat[x, context]`, `sr_value` on `x`), both followed
/// by the one shared `norm`.
#[derive(Clone, Debug)]
struct GlobalAttention {
    p: Projections,
    sr_key: Conv2d,
    sr_value: Conv2d,
    norm: LayerNorm,
    heads: usize,
}

impl GlobalAttention {
    fn new<F: Float>(vb: &VarBuilder<F>, dims: (usize, usize, usize), heads: usize) -> Self {
        let (dim, vc, _) = dims;
        let conv = |name: &str, cin: usize| {
            let opts = Conv2dOpts::new().stride(SR);
            Conv2d::new(
                &vb.pp(name),
                cin,
                dim,
                (SR, SR),
                opts,
                true,
                ConvInit::Default,
            )
        };
        GlobalAttention {
            p: Projections::new(vb, dims, dim),
            sr_key: conv("sr_key", dim + vc),
            sr_value: conv("sr_value", dim),
            norm: LayerNorm::new(&vb.pp("norm"), dim),
            heads,
        }
    }

    /// `[S, hp, wp, C]` -> sub-sampled tokens `[S, hp wp / 16, dim]` after `norm`.
    fn sub_sample<F: Float>(&self, ctx: &Ctx<F>, conv: &Conv2d, x: &Var<F>) -> Var<F> {
        let y = conv.forward(ctx, &x.permute(&[0, 3, 1, 2]));
        let s = y.shape().to_vec();
        let t = y.reshape(&[s[0], s[1], s[2] * s[3]]).permute(&[0, 2, 1]);
        self.norm.forward(ctx, &t)
    }

    fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        x: &Var<F>,
        context: &Var<F>,
        (h, w): (usize, usize),
    ) -> Var<F> {
        let (s, n, c) = (x.shape()[0], x.shape()[1], x.shape()[2]);
        let cc = self.p.context(ctx, context, s);
        let (x4, qk) = with_context(x, &cc, (h, w));
        let cqk = qk.shape()[3];
        // queries of padded cells are cropped by the official code: computed only where real
        let q_in = qk.reshape(&[s, n, cqk]).add(&grid_code(h, w, 1.0, cqk));
        let q = self.p.q.forward(ctx, &q_in);
        let (x4, qk) = (pad_to(&x4, SR), pad_to(&qk, SR));
        let (hs, ws) = (x4.shape()[1] / SR, x4.shape()[2] / SR);
        let keys = self.sub_sample(ctx, &self.sr_key, &qk);
        let k = self
            .p
            .k
            .forward(ctx, &keys.add(&grid_code(hs, ws, SR as f64, c)));
        let v = self
            .p
            .v
            .forward(ctx, &self.sub_sample(ctx, &self.sr_value, &x4));
        let out = multi_head_attention(&q, &k, &v, self.heads);
        self.p.proj.forward(ctx, &out)
    }
}

/// timm's `Mlp(dim, 4 dim)`: `fc2(GELU(fc1(x)))`.
#[derive(Clone, Debug)]
struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    fn new<F: Float>(vb: &VarBuilder<F>, dim: usize) -> Self {
        Mlp {
            fc1: Linear::new(&vb.pp("fc1"), dim, 4 * dim),
            fc2: Linear::new(&vb.pp("fc2"), 4 * dim, dim),
        }
    }
}

/// The attention of a twins `Block`.
#[derive(Clone, Debug)]
enum BlockAttention {
    Local(Box<LocalAttention>),
    Global(Box<GlobalAttention>),
}

/// twins `Block`: `x + attn(norm1(x))`, then `x + mlp(norm2(x))`.
#[derive(Clone, Debug)]
struct Block {
    norm1: LayerNorm,
    attn: BlockAttention,
    norm2: LayerNorm,
    mlp: Mlp,
}

impl Block {
    fn new<F: Float>(
        vb: &VarBuilder<F>,
        dims: (usize, usize, usize),
        heads: usize,
        local: bool,
    ) -> Self {
        let (dim, vc, _) = dims;
        let a = vb.pp("attn");
        let attn = if local {
            BlockAttention::Local(Box::new(LocalAttention {
                p: Projections::new(&a, dims, dim + vc),
                heads,
            }))
        } else {
            BlockAttention::Global(Box::new(GlobalAttention::new(&a, dims, heads)))
        };
        Block {
            norm1: LayerNorm::new(&vb.pp("norm1"), dim),
            attn,
            norm2: LayerNorm::new(&vb.pp("norm2"), dim),
            mlp: Mlp::new(&vb.pp("mlp"), dim),
        }
    }

    fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        x: &Var<F>,
        context: &Var<F>,
        size: (usize, usize),
    ) -> Var<F> {
        let h = self.norm1.forward(ctx, x);
        let a = match &self.attn {
            BlockAttention::Local(l) => l.forward(ctx, &h, context, size),
            BlockAttention::Global(g) => g.forward(ctx, &h, context, size),
        };
        let x = x.add(&a);
        let m = &self.mlp;
        let y = m.fc2.forward(
            ctx,
            &m.fc1.forward(ctx, &self.norm2.forward(ctx, &x)).gelu(),
        );
        x.add(&y)
    }
}

/// `VerticalSelfAttentionLayer`: `local_block` then `global_block`, on `[B K, H1 W1, D]`.
#[derive(Clone, Debug)]
pub struct VerticalLayer {
    local_block: Block,
    global_block: Block,
}

impl VerticalLayer {
    /// `dims`: `(cost_latent_dim, vert_c_dim, context width)`.
    pub fn new<F: Float>(vb: &VarBuilder<F>, dims: (usize, usize, usize), heads: usize) -> Self {
        VerticalLayer {
            local_block: Block::new(&vb.pp("local_block"), dims, heads, true),
            global_block: Block::new(&vb.pp("global_block"), dims, heads, false),
        }
    }

    /// `x` `[B K, H1 W1, D]`; `context` the context encoder's output `[B, cw, H1, W1]`.
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>, context: &Var<F>) -> Var<F> {
        let s = context.shape().to_vec();
        let (b, c, h, w) = (s[0], s[1], s[2], s[3]);
        let tokens = context.reshape(&[b, c, h * w]).permute(&[0, 2, 1]);
        let x = self.local_block.forward(ctx, x, &tokens, (h, w));
        self.global_block.forward(ctx, &x, &tokens, (h, w))
    }
}
