//! FlowFormer (Huang et al. 2022, drinkingcoder/FlowFormer-Official
//! `core/FlowFormer/LatentCostFormer/transformer.py`) and FocusFlowFormer, on RAFT's pieces.
//!
//! `forward`: images 0..255 -> `2 x / 255 - 1`; `context_encoder` on frame 1; the memory
//! encoder (`feat_encoder` on both frames, all-pairs cost maps, latent cost tokens,
//! [`cost_encoder`]); the memory decoder ([`decoder`], with [`gma`] when `cfg.gma`) refines
//! `coords1` `iters` times. FocusFlowFormer makes both encoders Condition Control Encoders
//! fed with frame 1's key-point mask and an all-255 reference mask, as FocusRAFT.
//!
//! Encoders (`cfg.encoder`, `MODEL.ENCODER`): `basic` (RAFT's `basicencoder`, the official
//! alternative; images must be multiples of 8) or `twins` (the official default: the first
//! two stages of timm's Twins-SVT-large, [`twins`]; any size of at least 32, floored to the
//! 1/8 grid as the official code, so the flow is `8 floor(H / 8)` x `8 floor(W / 8)`). With
//! a CCE, `twins` is FocusFlow's `twins_svt_large_CCE` (`encoder`).
//!
//! Parameter names are the official state-dict names (`module.` dropped on load), so official
//! checkpoints load strictly: FlowFormer-Official's and FocusFlow's (Twins, `gma = "GMA"`)
//! into `flowformer` / `focusflowformer` with `twins`, those trained with `basicencoder` into
//! `basic` (`gma = False` into a config with `gma: false`); GMA's constant `pos_emb.rel_ind`
//! index buffer is skipped.
//!
//! Parity (tests/integration/flowformer_parity.rs, fixtures by scripts/fixtures/make_flowformer_fixtures.py
//! from the official code with small dims, batch 2 at 80x72, GMA off and on): context
//! features, cost memory and all iterations' flow agree to 3e-13 in float64 and 1.2e-4 px in
//! float32; one training step's loss and gradients (encoders, cost encoder, vertical layers,
//! decoder, GMA's attention, aggregator and widened GRU) to 1e-13. With Twins
//! (tests/integration/flowformer_twins_parity.rs, make_flowformer_twins_fixtures.py: the
//! full-size Twins stages, small transformer dims, 98x78): FlowFormer-Official and FocusFlow's
//! `FF_FlowFormer` to 1.7e-12 px in float64 and 2.2e-4 px in float32, gradients to 1e-13
//! (relative).
//!
//! Parameters (equal to the official code's count for the same config, asserted there):
//! `flowformer` (things.py dims, basicencoder, GMA on as the official default) 9,864,561
//! (9,242,224 with GMA off; GMA's count includes its relative position tables, registered
//! but unused, as in the official code); `flowformer-lite` (GMA off) 5,714,360;
//! `focusflowformer-lite` (both encoders CCEs, 1x1-conv fusion) 8,116,216; `focusflowformer`
//! (GMA on) 12,266,417. With `twins` (the paper's models): `flowformer` 16,168,113 (the
//! paper's 16.16M; 15,545,776 without GMA), `focusflowformer` 24,802,993 (24.80M); each
//! Twins encoder 4,218,624, each Twins CCE 8,536,064.
//!
//! Not reproduced: timm's ImageNet weights (the official `pretrain = True` downloads them;
//! load a checkpoint instead). `cost_heads_num` is 1, `pe = linear`, `use_mlp` and
//! `vertical_conv` off, `context_concat` off, as every official config.

pub mod attention;
mod config;
pub mod cost_encoder;
pub mod decoder;
mod encoder;
pub mod gma;
pub mod twins;
pub mod vertical;

pub use config::FlowFormerConfig;
pub use encoder::EncoderKind;

use std::collections::BTreeMap;
use std::path::Path;

use crate::autograd::params::{Ctx, LoadReport, ParamError, ParamStore, StoredTensor, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::raft::{normalize, validate_input_sized, RaftError, RaftInput};
use cost_encoder::CostEncoder;
use decoder::MemoryDecoder;
use encoder::FlowEncoder;
use twins::TwinsConfig;

/// Everything a forward pass produces.
pub struct FlowFormerOutput<F: Float> {
    /// Upsampled flow after every iteration, `[B, 2, H, W]` (the sequence loss's input).
    pub predictions: Vec<Var<F>>,
    /// `coords1 - coords0` after every iteration, `[B, 2, H/8, W/8]`.
    pub lowres: Vec<Var<F>>,
    /// The context encoder's output on frame 1 `[B, 256, H/8, W/8]`.
    pub context: Var<F>,
    /// Frame 1's features as they enter the cost volume `[B, 256, H/8, W/8]`.
    pub fmap1: Var<F>,
    /// The latent cost memory `[B H/8 W/8, K, cost_latent_dim]`.
    pub memory: Var<F>,
}

/// FlowFormer / FlowFormer-lite / FocusFlowFormer.
#[derive(Clone, Debug)]
pub struct FlowFormer {
    cfg: FlowFormerConfig,
    feat_encoder: FlowEncoder,
    context_encoder: FlowEncoder,
    cost_encoder: CostEncoder,
    decoder: MemoryDecoder,
}

impl FlowFormer {
    /// Registers every tensor under `vb` with the official names (`context_encoder.*`,
    /// `memory_encoder.feat_encoder.*`, `memory_encoder.channel_convertor.weight`,
    /// `memory_encoder.cost_perceiver_encoder.*`, `memory_decoder.*`).
    ///
    /// Panics on a config that [`FlowFormerConfig::validate`] refuses (the constructors that
    /// take user input validate first).
    pub fn new<F: Float>(vb: &VarBuilder<F>, cfg: FlowFormerConfig) -> Self {
        if let Err(e) = cfg.validate() {
            panic!("FlowFormer: {e}");
        }
        let me = vb.pp("memory_encoder");
        let (cce, kind) = (cfg.cce.as_ref(), cfg.encoder);
        FlowFormer {
            feat_encoder: FlowEncoder::new(&me.pp("feat_encoder"), kind, &cfg.feature, cce),
            context_encoder: FlowEncoder::new(&vb.pp("context_encoder"), kind, &cfg.context, cce),
            cost_encoder: CostEncoder::new(&me, &cfg),
            decoder: MemoryDecoder::new(&vb.pp("memory_decoder"), &cfg),
            cfg,
        }
    }

    pub fn config(&self) -> &FlowFormerConfig {
        &self.cfg
    }

    /// Runs the network. Errors on invalid input shapes; never panics on them.
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        input: &RaftInput<F>,
    ) -> Result<FlowFormerOutput<F>, RaftError> {
        // the Twins encoders floor any size to the 1/8 grid (as the official code); the
        // basic encoder needs multiples of 8
        let min_side =
            (self.cfg.encoder == EncoderKind::Twins).then(|| TwinsConfig::svt_large(3).min_side());
        let masks = validate_input_sized(input, self.cfg.cce.as_ref(), min_side)?;
        let n = input.image1.shape()[0];
        let im1 = Var::constant(normalize(&input.image1));
        let im2 = Var::constant(normalize(&input.image2));
        let (m1, m2) = match masks {
            Some((a, b)) => (Some(Var::constant(a)), Some(Var::constant(b))),
            None => (None, None),
        };
        let context = self.context_encoder.forward(ctx, &im1, m1.as_ref());
        // instance norm: encoding both frames in one batch equals two separate calls
        let x = Var::concat(&[&im1, &im2], 0);
        let m = match (&m1, &m2) {
            (Some(a), Some(b)) => Some(Var::concat(&[a, b], 0)),
            _ => None,
        };
        let feats = self
            .feat_encoder
            .forward(ctx, &x, m.as_ref())
            .split(0, &[n, n]);
        let mem = self
            .cost_encoder
            .forward(ctx, &feats[0], &feats[1], &context);
        let out = self.decoder.forward(
            ctx,
            &mem.cost_maps,
            &mem.memory,
            &context,
            input.flow_init.as_ref(),
            input.iters,
        );
        Ok(FlowFormerOutput {
            predictions: out.predictions,
            lowres: out.lowres,
            context,
            fmap1: mem.fmap1,
            memory: mem.memory,
        })
    }
}

/// Loads a FlowFormer checkpoint strictly: `.pth` / `.pt` as PyTorch, anything else as
/// safetensors; the `module.` prefix of the official (DataParallel) checkpoints is dropped.
pub fn load_weights<F: Float>(
    store: &ParamStore<F>,
    path: &Path,
) -> Result<LoadReport, ParamError> {
    load_weights_with(store, path, true)
}

/// [`load_weights`] with PyTorch's `strict` flag (non-strict loads the tensors that match).
pub fn load_weights_with<F: Float>(
    store: &ParamStore<F>,
    path: &Path,
    strict: bool,
) -> Result<LoadReport, ParamError> {
    // GMA's `pos_emb.rel_ind` is a constant index table, not stored (see `gma::GmaAttention`)
    let strip = |n: &str| {
        let n = n.strip_prefix("module.").unwrap_or(n);
        (!n.ends_with(REL_IND)).then(|| n.to_string())
    };
    match path.extension().and_then(|e| e.to_str()) {
        Some("pth" | "pt") => store.load_pth_mapped(path, strict, strip),
        _ => store.load_safetensors_mapped(path, strict, strip),
    }
}

/// The buffer name suffix of GMA's relative-position index table.
const REL_IND: &str = "att.pos_emb.rel_ind";

/// The store's tensors plus what the official `FlowFormer` / `FF_FlowFormer` state_dict
/// holds besides: each `RelPosEmb`'s `rel_ind` buffer (`gma.py`: `deltas + max_pos_size - 1`
/// with `deltas[i, j] = j - i`, int64 `[max_pos_size, max_pos_size]`), next to its
/// `rel_height` table of `2 max_pos_size - 1` rows. `load_state_dict(strict=True)` demands it.
pub fn official_state_dict<F: Float>(store: &ParamStore<F>) -> BTreeMap<String, StoredTensor> {
    let mut out = store.state_dict();
    let tables: Vec<(String, usize)> = out
        .iter()
        .filter_map(|(name, t)| {
            let prefix = name.strip_suffix("pos_emb.rel_height.weight")?;
            Some((format!("{prefix}pos_emb.rel_ind"), t.shape()[0].div_ceil(2)))
        })
        .collect();
    for (name, max_pos) in tables {
        let ind = ndarray::ArrayD::from_shape_fn(ndarray::IxDyn(&[max_pos, max_pos]), |ix| {
            (ix[1] as i64) - (ix[0] as i64) + max_pos as i64 - 1
        });
        out.insert(name, StoredTensor::I64(ind));
    }
    out
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod twins_tests;
