//! GMA (Jiang et al. 2021, "Learning to Estimate Hidden Motions with Global Motion
//! Aggregation") in FlowFormer's decoder, as the official `LatentCostFormer/gma.py` and
//! `gru.py`'s `GMAUpdateBlock` with the decoder's settings (one head of width 128 on the
//! 128-channel context `inp`, `max_pos_size = 160`):
//!
//! - `Attention` (`memory_decoder.att`), once per forward: `q, k = to_qk(inp).chunk(2)` (1x1
//!   conv without bias), `attn = softmax_j(128^-1/2 q_i . k_j)` over all pixel pairs of the
//!   1/8 grid, `[B, HW, HW]`. Its `pos_emb` (relative position embeddings) is registered, as
//!   the official module has it, but unused: the official forward computes content attention
//!   only (`position_only` / `position_and_content` are commented out).
//! - `Aggregate` (`memory_decoder.update_block.aggregator`), every iteration: the motion
//!   features `m` (RAFT's `BasicMotionEncoder`) become `m + gamma * attn . to_v(m)` (`to_v` a
//!   1x1 conv without bias, `gamma` a learned scalar starting at 0; no `project` since the
//!   widths agree), and the GRU's input is `cat[inp, m, aggregated]`.
//!
//! The official code fixes the head width to 128, which is both the context and the motion
//! width of every official config; here the head width is that width (`context_dim`,
//! `motion_out`), so narrower test configs keep the same structure without `project`.

use crate::autograd::init::Init;
use crate::autograd::ops::Conv2dOpts;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::{Conv2d, ConvInit};
use crate::nets::raft::update::UpdateBlock;

/// The official decoder's `Attention(dim=128, heads=1, max_pos_size=160, dim_head=128)`.
const MAX_POS_SIZE: usize = 160;

/// `nn.Conv2d(cin, cout, 1, bias=False)`.
fn conv1x1<F: Float>(vb: &VarBuilder<F>, cin: usize, cout: usize) -> Conv2d {
    Conv2d::new(
        vb,
        cin,
        cout,
        (1, 1),
        Conv2dOpts::default(),
        false,
        ConvInit::Default,
    )
}

/// `[B, C, H, W]` -> `[B, HW, C]` (pixels as rows).
fn pixels_as_rows<F: Float>(x: &Var<F>) -> Var<F> {
    let s = x.shape().to_vec();
    x.reshape(&[s[0], s[1], s[2] * s[3]]).permute(&[0, 2, 1])
}

/// `memory_decoder.att`: the global attention map over the context features.
#[derive(Clone, Debug)]
pub struct GmaAttention {
    to_qk: Conv2d,
    dim: usize,
}

impl GmaAttention {
    /// Registers `to_qk.weight` and `pos_emb.rel_height.weight` / `pos_emb.rel_width.weight`
    /// (`nn.Embedding(2 max_pos_size - 1, dim)`, N(0, 1) as PyTorch initializes them) under
    /// `vb`. The official `pos_emb.rel_ind` index buffer (`j - i + max_pos_size - 1`) is a
    /// constant and is not stored: `flowformer::load_weights` skips it, and
    /// `flowformer::official_state_dict` computes it for the files `focusflow train` writes.
    pub fn new<F: Float>(vb: &VarBuilder<F>, dim: usize) -> Self {
        let pe = vb.pp("pos_emb");
        for table in ["rel_height", "rel_width"] {
            pe.pp(table)
                .param("weight", &[2 * MAX_POS_SIZE - 1, dim], Init::Normal(1.0));
        }
        GmaAttention {
            to_qk: conv1x1(&vb.pp("to_qk"), dim, 2 * dim),
            dim,
        }
    }

    /// `inp` `[B, dim, H, W]` -> `attn` `[B, HW, HW]`, rows summing to 1.
    pub fn forward<F: Float>(&self, ctx: &Ctx<F>, inp: &Var<F>) -> Var<F> {
        let qk = self.to_qk.forward(ctx, inp).split(1, &[self.dim, self.dim]);
        let q = pixels_as_rows(&qk[0]).mul_scalar((self.dim as f64).powf(-0.5));
        let k = pixels_as_rows(&qk[1]).permute(&[0, 2, 1]);
        q.matmul(&k).softmax(2)
    }
}

/// `update_block.aggregator` and the GMA update block built around RAFT's.
#[derive(Clone, Debug)]
pub struct GmaUpdate {
    to_v: Conv2d,
    gamma: String,
}

impl GmaUpdate {
    /// Registers `aggregator.to_v.weight` and `aggregator.gamma` under `vb` (`update_block`).
    pub fn new<F: Float>(vb: &VarBuilder<F>, dim: usize) -> Self {
        let a = vb.pp("aggregator");
        GmaUpdate {
            to_v: conv1x1(&a.pp("to_v"), dim, dim),
            gamma: a.param("gamma", &[1], Init::Const(0.0)),
        }
    }

    /// `Aggregate(attn, motion)`: `motion + gamma * (attn . to_v(motion))`, `[B, C, H, W]`.
    pub fn aggregate<F: Float>(&self, ctx: &Ctx<F>, attn: &Var<F>, motion: &Var<F>) -> Var<F> {
        let s = motion.shape().to_vec();
        let v = pixels_as_rows(&self.to_v.forward(ctx, motion));
        let out = attn.matmul(&v).permute(&[0, 2, 1]).reshape(&s);
        let gamma = ctx.param(&self.gamma).reshape(&[1, 1, 1, 1]);
        motion.add(&out.mul(&gamma))
    }

    /// `GMAUpdateBlock.forward(net, inp, corr, flow, attention)`: returns
    /// `(net', up_mask, delta_flow)`. `block` must have been built with
    /// `UpdateBlock::with_extra_input(.., motion_out)`.
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        block: &UpdateBlock,
        (net, inp): (&Var<F>, &Var<F>),
        (corr, flow): (&Var<F>, &Var<F>),
        attn: &Var<F>,
    ) -> (Var<F>, Option<Var<F>>, Var<F>) {
        let motion = block.motion_features(ctx, flow, corr);
        let global = self.aggregate(ctx, attn, &motion);
        block.step(ctx, net, &[inp, &motion, &global], true)
    }
}
