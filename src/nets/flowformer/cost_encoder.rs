//! FlowFormer's memory encoder (`LatentCostFormer/encoder.py`): features of both frames
//! (`feat_encoder`, then the bias-free 1x1 `channel_convertor`), the all-pairs cost volume
//! `fmap1^T fmap2` (no scaling, one cost head), and the `CostPerceiverEncoder` that turns each
//! source pixel's cost map into `K` latent tokens: `PatchEmbed` (three 6x6 stride-2 convs =
//! patch 8, plus a sine code of the patch centres, a 1x1 FFN and LayerNorm), cross-attention
//! from learned latent tokens, `encoder_depth` self-attention layers over each pixel's latents,
//! each followed by a [`VerticalLayer`] across pixels, and the residual.

use ndarray::{ArrayD, IxDyn};

use super::attention::{
    linear_position_embedding, multi_head_attention, AttentionWeights, LayerNorm,
    SelfAttentionLayer,
};
use super::config::FlowFormerConfig;
use super::vertical::VerticalLayer;
use crate::autograd::init::Init;
use crate::autograd::ops::Conv2dOpts;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::{Conv2d, ConvInit};

const PATCH: usize = 8;

/// `PatchEmbed(patch_size=8, in_chans=1, embed_dim=E)`.
#[derive(Clone, Debug)]
struct PatchEmbed {
    proj: [Conv2d; 3],
    ffn: (Conv2d, Conv2d),
    norm: LayerNorm,
    dim: usize,
}

impl PatchEmbed {
    fn new<F: Float>(vb: &VarBuilder<F>, e: usize) -> Self {
        let p = vb.pp("proj");
        let down = |i: usize, cin: usize, cout: usize| {
            // padding 2 is applied explicitly in `forward` (see there)
            let opts = Conv2dOpts::new().stride(2);
            Conv2d::new(&p.pp(i), cin, cout, (6, 6), opts, true, ConvInit::Default)
        };
        let f = vb.pp("ffn_with_coord");
        let one = |i: usize| Conv2d::square(&f.pp(i), 2 * e, 2 * e, 1, 1, ConvInit::Default);
        PatchEmbed {
            proj: [down(0, 1, e / 4), down(2, e / 4, e / 2), down(4, e / 2, e)],
            ffn: (one(0), one(2)),
            norm: LayerNorm::new(&vb.pp("norm"), 2 * e),
            dim: e,
        }
    }

    /// Cost maps `[N, 1, H2, W2]` (zero-padded right / bottom to multiples of 8) ->
    /// tokens `[N, H3 W3, 2E]` and `(H3, W3)`.
    fn forward<F: Float>(&self, ctx: &Ctx<F>, x: &Var<F>) -> (Var<F>, (usize, usize)) {
        let s = x.shape().to_vec();
        let (ph, pw) = (
            (PATCH - s[2] % PATCH) % PATCH,
            (PATCH - s[3] % PATCH) % PATCH,
        );
        let mut y = x.pad(&[(0, 0), (0, 0), (0, ph), (0, pw)], 0.0);
        for (i, c) in self.proj.iter().enumerate() {
            // `Conv2d(k=6, stride=2, padding=2)`: zero-padded first, so that the conv op never
            // sees a window lying wholly in its padding (tiny cost maps)
            let padded = y.pad(&[(0, 0), (0, 0), (2, 2), (2, 2)], 0.0);
            y = match i < 2 {
                true => c.forward_relu(ctx, &padded),
                false => c.forward(ctx, &padded),
            };
        }
        let (n, h3, w3) = (s[0], y.shape()[2], y.shape()[3]);
        let centres: Vec<(f64, f64)> = (0..h3 * w3)
            .map(|p| {
                let (py, px) = ((p / w3) as f64, (p % w3) as f64);
                let half = PATCH as f64 / 2.0;
                (px * PATCH as f64 + half, py * PATCH as f64 + half)
            })
            .collect();
        // [P, E] -> [1, E, H3, W3], the same for every cost map
        let pe: ArrayD<F> = linear_position_embedding(&centres, self.dim);
        let pe = ArrayD::from_shape_fn(IxDyn(&[n, self.dim, h3, w3]), |ix| {
            pe[[ix[2] * w3 + ix[3], ix[1]]]
        });
        let y = self.ffn.0.forward_cat_relu(ctx, &[&y, &Var::constant(pe)]);
        let y = self.ffn.1.forward(ctx, &y);
        let tokens = y.reshape(&[n, 2 * self.dim, h3 * w3]).permute(&[0, 2, 1]);
        (self.norm.forward(ctx, &tokens), (h3, w3))
    }
}

/// The encoder's `CrossAttentionLayer`: the shared latent queries attend to a pixel's patch
/// tokens; `x = q + proj(attn)`, then `x + ffn(norm2(x))`.
#[derive(Clone, Debug)]
struct LatentCrossAttention {
    w: AttentionWeights,
    heads: usize,
}

impl LatentCrossAttention {
    fn new<F: Float>(vb: &VarBuilder<F>, dim: usize, tgt: usize, heads: usize) -> Self {
        LatentCrossAttention {
            w: AttentionWeights::new(vb, dim, tgt, dim),
            heads,
        }
    }

    /// `query` `[1, K, D]`, `tgt` `[N, M, 2E]` -> `[N, K, D]`.
    fn forward<F: Float>(&self, ctx: &Ctx<F>, query: &Var<F>, tgt: &Var<F>) -> Var<F> {
        let w = &self.w;
        let q = w.q.forward(ctx, &w.norm1.forward(ctx, query));
        let (k, v) = (w.k.forward(ctx, tgt), w.v.forward(ctx, tgt));
        let a = multi_head_attention(&q, &k, &v, self.heads);
        w.feed_forward(ctx, &query.add(&w.proj.forward(ctx, &a)))
    }
}

/// What the memory encoder hands the decoder.
pub struct CostMemory<F: Float> {
    /// `cost_maps` `[B H1 W1, H2, W2]` (one head), for the decoder's local lookups.
    pub cost_maps: Var<F>,
    /// The latent cost memory `[B H1 W1, K, cost_latent_dim]`.
    pub memory: Var<F>,
    /// Frame 1's features after `channel_convertor` `[B, 256, H1, W1]`.
    pub fmap1: Var<F>,
}

/// `MemoryEncoder` minus the feature encoder (run by the caller, plain or CCE):
/// `channel_convertor` and `cost_perceiver_encoder`.
#[derive(Clone, Debug)]
pub struct CostEncoder {
    channel_convertor: Conv2d,
    patch_embed: PatchEmbed,
    latent_tokens: String,
    input_layer: LatentCrossAttention,
    encoder_layers: Vec<SelfAttentionLayer>,
    vertical_encoder_layers: Vec<VerticalLayer>,
    residual: bool,
}

impl CostEncoder {
    /// Registers `channel_convertor.weight` under `vb` (`memory_encoder`) and the rest under
    /// `vb.cost_perceiver_encoder`.
    pub fn new<F: Float>(vb: &VarBuilder<F>, cfg: &FlowFormerConfig) -> Self {
        let c = cfg.feature.layers[4];
        let opts = Conv2dOpts::default();
        let channel_convertor = Conv2d::new(
            &vb.pp("channel_convertor"),
            c,
            c,
            (1, 1),
            opts,
            false,
            ConvInit::Default,
        );
        let p = vb.pp("cost_perceiver_encoder");
        let (e, d, k) = (
            cfg.cost_latent_input_dim,
            cfg.cost_latent_dim,
            cfg.cost_latent_token_num,
        );
        CostEncoder {
            channel_convertor,
            patch_embed: PatchEmbed::new(&p.pp("patch_embed"), e),
            latent_tokens: p.param("latent_tokens", &[1, k, d], Init::Normal(1.0)),
            input_layer: LatentCrossAttention::new(&p.pp("input_layer"), d, 2 * e, cfg.num_heads),
            encoder_layers: (0..cfg.encoder_depth)
                .map(|i| SelfAttentionLayer::new(&p.pp("encoder_layers").pp(i), d, cfg.num_heads))
                .collect(),
            vertical_encoder_layers: (0..cfg.encoder_depth)
                .map(|i| {
                    let dims = (d, cfg.vert_c_dim, cfg.context.layers[4]);
                    VerticalLayer::new(&p.pp("vertical_encoder_layers").pp(i), dims, cfg.num_heads)
                })
                .collect(),
            residual: cfg.cost_encoder_res,
        }
    }

    /// Features `[B, C, H1, W1]` of both frames and frame 1's context features (for the
    /// vertical layers) -> cost maps and latent memory.
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        feat1: &Var<F>,
        feat2: &Var<F>,
        context: &Var<F>,
    ) -> CostMemory<F> {
        let f1 = self.channel_convertor.forward(ctx, feat1);
        let f2 = self.channel_convertor.forward(ctx, feat2);
        let s = f1.shape().to_vec();
        let (b, c, h, w) = (s[0], s[1], s[2], s[3]);
        let corr = f1
            .reshape(&[b, c, h * w])
            .transpose(1, 2)
            .matmul(&f2.reshape(&[b, c, h * w]));
        let cost_maps = corr.reshape(&[b * h * w, 1, h, w]);
        let (tokens, _) = self.patch_embed.forward(ctx, &cost_maps);
        let latents = ctx.param(&self.latent_tokens);
        let mut x = self.input_layer.forward(ctx, &latents, &tokens);
        let short_cut = x.clone();
        let k = x.shape()[1];
        for (layer, vertical) in self
            .encoder_layers
            .iter()
            .zip(&self.vertical_encoder_layers)
        {
            x = layer.forward(ctx, &x);
            // [B H1 W1, K, D] -> [B K, H1 W1, D] and back
            let dd = x.shape()[2];
            let xv = x
                .reshape(&[b, h * w, k, dd])
                .permute(&[0, 2, 1, 3])
                .reshape(&[b * k, h * w, dd]);
            x = vertical
                .forward(ctx, &xv, context)
                .reshape(&[b, k, h * w, dd])
                .permute(&[0, 2, 1, 3])
                .reshape(&[b * h * w, k, dd]);
        }
        if self.residual {
            x = x.add(&short_cut);
        }
        CostMemory {
            cost_maps: cost_maps.reshape(&[b * h * w, h, w]),
            memory: x,
            fmap1: f1,
        }
    }
}
