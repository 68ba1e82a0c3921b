//! FlowFormer's memory decoder (`LatentCostFormer/decoder.py`). Every iteration: the 9x9
//! window of the pixel's cost map around its current position `coords1` (`encode_flow_token`,
//! RAFT's level-0 lookup with radius 4) is embedded (`flow_token_encoder`: 1x1 conv, GELU,
//! 1x1 conv) into a query that, plus a sine code of `coords1`, attends to the pixel's latent
//! cost memory (`CrossAttentionLayer`; keys and values computed once). `cat[global, local]`
//! is the correlation input of RAFT's update block (GRU, flow head, mask head); the flow is
//! convex-upsampled after every iteration. With `gma`, the update block aggregates the
//! motion features with a global attention over the context ([`super::gma`]).

use ndarray::ArrayD;

use super::attention::{linear_position_embedding, multi_head_attention, AttentionWeights};
use super::config::FlowFormerConfig;
use super::gma::{GmaAttention, GmaUpdate};
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::{Conv2d, ConvInit};
use crate::nets::raft::corr::lookup_level;
use crate::nets::raft::update::UpdateBlock;
use crate::nets::raft::upsample::convex_upsample;

/// The decoder's `CrossAttentionLayer` (`add_flow_token=True`): `x = s + proj(cat[attn, s])`
/// with `attn = MHA(q(norm1(s) + pe(coords1)), k(memory), v(memory))`, then `x + ffn(norm2(x))`.
#[derive(Clone, Debug)]
struct CrossAttend {
    w: AttentionWeights,
    dim: usize,
    heads: usize,
}

impl CrossAttend {
    fn new<F: Float>(vb: &VarBuilder<F>, dim: usize, tgt: usize, heads: usize) -> Self {
        CrossAttend {
            w: AttentionWeights::new(vb, dim, tgt, 2 * dim),
            dim,
            heads,
        }
    }

    /// `query` `[N, 1, D]`, keys / values `[N, K, D]`, `coords1` `[B, 2, H1, W1]` (N = B H1 W1).
    fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        query: &Var<F>,
        kv: &(Var<F>, Var<F>),
        coords1: &ArrayD<F>,
    ) -> Var<F> {
        let s = coords1.shape();
        let (b, h, w) = (s[0], s[2], s[3]);
        let points: Vec<(f64, f64)> = (0..b * h * w)
            .map(|n| {
                let (bi, y, x) = (n / (h * w), (n / w) % h, n % w);
                (
                    coords1[[bi, 0, y, x]].as_f64(),
                    coords1[[bi, 1, y, x]].as_f64(),
                )
            })
            .collect();
        let pe: ArrayD<F> = linear_position_embedding(&points, self.dim);
        let pe = Var::constant(
            pe.into_shape_with_order(vec![b * h * w, 1, self.dim])
                .expect("pe"),
        );
        let w = &self.w;
        let q = w.q.forward(ctx, &w.norm1.forward(ctx, query).add(&pe));
        let a = multi_head_attention(&q, &kv.0, &kv.1, self.heads);
        w.feed_forward(
            ctx,
            &query.add(&w.proj.forward(ctx, &Var::concat(&[&a, query], 2))),
        )
    }
}

/// `MemoryDecoder`.
#[derive(Clone, Debug)]
pub struct MemoryDecoder {
    flow_token_encoder: (Conv2d, Conv2d),
    proj: Conv2d,
    cross_attend: CrossAttend,
    update_block: UpdateBlock,
    /// `att` and `update_block.aggregator` when `cfg.gma`.
    gma: Option<(GmaAttention, GmaUpdate)>,
    query_dim: usize,
    hidden: usize,
    context_dim: usize,
}

/// The decoder's outputs.
pub struct Decoded<F: Float> {
    /// Upsampled flow after every iteration `[B, 2, 8 H1, 8 W1]`.
    pub predictions: Vec<Var<F>>,
    /// `coords1 - coords0` after every iteration `[B, 2, H1, W1]`.
    pub lowres: Vec<Var<F>>,
}

impl MemoryDecoder {
    /// Registers `flow_token_encoder.{0,2}`, `proj`, `decoder_layer.cross_attend.*`,
    /// `update_block.*` and, with GMA, `att.*` under `vb` (`memory_decoder`).
    pub fn new<F: Float>(vb: &VarBuilder<F>, cfg: &FlowFormerConfig) -> Self {
        let ub = vb.pp("update_block");
        let motion = cfg.update.motion_out;
        let gma = cfg.gma.then(|| {
            (
                GmaAttention::new(&vb.pp("att"), cfg.update.context_dim),
                GmaUpdate::new(&ub, motion),
            )
        });
        let extra = if cfg.gma { motion } else { 0 };
        let q = cfg.query_latent_dim;
        let t = vb.pp("flow_token_encoder");
        let ctx_ch = cfg.context.layers[4];
        let (hidden, context_dim) = (cfg.update.hidden, cfg.update.context_dim);
        assert_eq!(
            ctx_ch,
            hidden + context_dim,
            "FlowFormer: context width must be hidden + context_dim"
        );
        MemoryDecoder {
            flow_token_encoder: (
                Conv2d::square(&t.pp(0), 81, q, 1, 1, ConvInit::Default),
                Conv2d::square(&t.pp(2), q, q, 1, 1, ConvInit::Default),
            ),
            proj: Conv2d::square(&vb.pp("proj"), ctx_ch, ctx_ch, 1, 1, ConvInit::Default),
            cross_attend: CrossAttend::new(
                &vb.pp("decoder_layer").pp("cross_attend"),
                q,
                cfg.cost_latent_dim,
                cfg.num_heads,
            ),
            update_block: UpdateBlock::with_extra_input(&ub, &cfg.update, extra),
            gma,
            query_dim: q,
            hidden,
            context_dim,
        }
    }

    /// Runs `iters` refinements from `coords1 = coords0 + flow_init`.
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        cost_maps: &Var<F>,
        memory: &Var<F>,
        context: &Var<F>,
        flow_init: Option<&ArrayD<F>>,
        iters: usize,
    ) -> Decoded<F> {
        let s = context.shape().to_vec();
        let (b, h, w) = (s[0], s[2], s[3]);
        let coords0 = crate::nets::raft::coords_grid::<F>(b, h, w);
        let mut coords1 = match flow_init {
            Some(f) => &coords0 + f,
            None => coords0.clone(),
        };
        let c0 = Var::constant(coords0.clone());
        let parts = self
            .proj
            .forward(ctx, context)
            .split(1, &[self.hidden, self.context_dim]);
        let mut net = parts[0].tanh();
        let inp = parts[1].relu();
        let attention = self.gma.as_ref().map(|(att, _)| att.forward(ctx, &inp));
        let ca = &self.cross_attend;
        let kv = (ca.w.k.forward(ctx, memory), ca.w.v.forward(ctx, memory));
        let (mut predictions, mut lowres) = (Vec::new(), Vec::new());
        for _ in 0..iters {
            let cost_forward = lookup_level(cost_maps, &coords1, 0, 4);
            let (t0, t2) = &self.flow_token_encoder;
            let query = t2.forward(ctx, &t0.forward(ctx, &cost_forward).gelu());
            let query = query
                .permute(&[0, 2, 3, 1])
                .reshape(&[b * h * w, 1, self.query_dim]);
            let global = ca.forward(ctx, &query, &kv, &coords1);
            let global = global
                .reshape(&[b, h, w, self.query_dim])
                .permute(&[0, 3, 1, 2]);
            let corr = Var::concat(&[&global, &cost_forward], 1);
            let flow = Var::constant(&coords1 - &coords0);
            let ub = &self.update_block;
            let (next, up_mask, delta) = match (&self.gma, &attention) {
                (Some((_, agg)), Some(attn)) => {
                    agg.forward(ctx, ub, (&net, &inp), (&corr, &flow), attn)
                }
                _ => ub.forward(ctx, &net, &inp, &corr, &flow),
            };
            net = next;
            let c1 = Var::constant(coords1).add(&delta);
            let flow_lr = c1.sub(&c0);
            let mask = up_mask.expect("FlowFormer's update block has a mask head");
            predictions.push(convex_upsample(&flow_lr, &mask));
            coords1 = c1.value().clone();
            lowres.push(flow_lr);
        }
        Decoded {
            predictions,
            lowres,
        }
    }
}
