//! Configurations of FlowFormer (Huang et al. 2022): `flowformer` at the dimensions of
//! drinkingcoder/FlowFormer-Official's `configs/things.py` (`basicencoder` for both encoders by
//! default, the official `twins` with [`FlowFormerConfig::with_encoder`]), the CPU-sized
//! `flowformer-lite`, and FocusFlowFormer (both encoders Condition Control Encoders).

use super::encoder::EncoderKind;
use crate::nets::cce::FusionType;
use crate::nets::encoders::EncoderConfig;
use crate::nets::layers::NormKind;
use crate::nets::raft::update::{GruKind, UpdateConfig};
use crate::nets::raft::CceConfig;

/// Every width of a FlowFormer (the official `cfg.latentcostformer` names).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FlowFormerConfig {
    /// `cnet` and `fnet`: both basic encoders ([`FlowFormerConfig::feature`], `context`) or
    /// both Twins-SVT-large (`feature` and `context` then unused).
    pub encoder: EncoderKind,
    /// `memory_encoder.feat_encoder` (`BasicEncoder(output_dim=256, norm_fn='instance')`).
    pub feature: EncoderConfig,
    /// `context_encoder` (the same, on frame 1).
    pub context: EncoderConfig,
    /// `patch_embed` output width `E` (its tokens have `2E` channels after the position code).
    pub cost_latent_input_dim: usize,
    /// `K`, the latent cost tokens per source pixel.
    pub cost_latent_token_num: usize,
    pub cost_latent_dim: usize,
    pub query_latent_dim: usize,
    /// Self-attention layers over the latent tokens (each followed by a vertical layer).
    pub encoder_depth: usize,
    /// `vert_c_dim`: width of the context code in the vertical layers' queries and keys.
    pub vert_c_dim: usize,
    /// `cost_encoder_res`: add the cross-attention output back after the self-attention.
    pub cost_encoder_res: bool,
    /// Heads of every attention (the official code fixes 8).
    pub num_heads: usize,
    /// The GRU update block; `corr_planes` must be `81 + query_latent_dim`.
    pub update: UpdateConfig,
    /// `gma`: global motion aggregation in the update block (the official default `"GMA"`,
    /// [`super::gma`]).
    pub gma: bool,
    /// FocusFlowFormer's CCE settings (`fuse_cnet` must be true: both encoders are CCEs).
    pub cce: Option<CceConfig>,
    /// `decoder_depth`: refinement iterations by default.
    pub iters: usize,
}

/// FlowFormer's `BasicUpdateBlock` (`LatentCostFormer/gru.py`): RAFT's widths, correlation
/// input `81 + query_latent_dim` (local cost window and the global cost feature).
fn update(query_latent_dim: usize) -> UpdateConfig {
    UpdateConfig {
        corr_planes: 81 + query_latent_dim,
        motion_corr_layers: vec![256, 192],
        motion_flow_layers: [128, 64],
        motion_out: 128,
        context_dim: 128,
        hidden: 128,
        gru: GruKind::Separable,
        flow_head_hidden: 256,
        mask_hidden: Some(256),
    }
}

impl FlowFormerConfig {
    /// `flowformer`: the official things/sintel dimensions (GMA on) with basic encoders.
    pub fn official() -> Self {
        FlowFormerConfig {
            encoder: EncoderKind::Basic,
            feature: EncoderConfig::basic(3, 256, NormKind::Instance),
            context: EncoderConfig::basic(3, 256, NormKind::Instance),
            cost_latent_input_dim: 64,
            cost_latent_token_num: 8,
            cost_latent_dim: 128,
            query_latent_dim: 64,
            encoder_depth: 3,
            vert_c_dim: 64,
            cost_encoder_res: true,
            num_heads: 8,
            update: update(64),
            gma: true,
            cce: None,
            iters: 12,
        }
    }

    /// `flowformer-lite`: 4 latent tokens of 64, queries of 32, one encoder layer (with its
    /// vertical layer, context code 32), 8 iterations, no GMA; the update block keeps the
    /// official widths.
    pub fn lite() -> Self {
        FlowFormerConfig {
            cost_latent_input_dim: 32,
            cost_latent_token_num: 4,
            cost_latent_dim: 64,
            query_latent_dim: 32,
            encoder_depth: 1,
            vert_c_dim: 32,
            update: update(32),
            gma: false,
            iters: 8,
            ..FlowFormerConfig::official()
        }
    }

    /// The command-line names: `flowformer`, `flowformer-lite`, `focusflowformer-lite`,
    /// `focusflowformer`.
    pub fn by_name(name: &str, fusion: FusionType) -> Result<Self, String> {
        let focus = |base: FlowFormerConfig| FlowFormerConfig {
            cce: Some(CceConfig {
                fusion,
                ..CceConfig::default()
            }),
            ..base
        };
        match name {
            "flowformer" => Ok(FlowFormerConfig::official()),
            "flowformer-lite" => Ok(FlowFormerConfig::lite()),
            "focusflowformer" => Ok(focus(FlowFormerConfig::official())),
            "focusflowformer-lite" => Ok(focus(FlowFormerConfig::lite())),
            _ => Err(format!(
                "unknown model `{name}` (expected flowformer, flowformer-lite, \
                 focusflowformer, focusflowformer-lite)"
            )),
        }
    }

    /// The same with both encoders of `kind`; errors where the combination is not built
    /// ([`FlowFormerConfig::validate`]).
    pub fn with_encoder(self, kind: EncoderKind) -> Result<Self, String> {
        let cfg = FlowFormerConfig {
            encoder: kind,
            ..self
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Errors for a combination the official code does not have: a Twins CCE fuses with
    /// `1x1conv` or `1x1conv-unidirection` only (`encoders.py` `FusionUnit`).
    pub fn validate(&self) -> Result<(), String> {
        match (&self.cce, self.encoder) {
            (Some(c), EncoderKind::Twins)
                if !matches!(
                    c.fusion,
                    FusionType::Conv1x1 | FusionType::Conv1x1Unidirection
                ) =>
            {
                Err(format!(
                    "fusion type {} is not available with the Twins encoder (the official \
                     twins_svt_large_CCE's FusionUnit has 1x1conv and 1x1conv-unidirection)",
                    c.fusion
                ))
            }
            _ => Ok(()),
        }
    }

    /// Whether `name` is one of [`FlowFormerConfig::by_name`]'s names.
    pub fn is_flowformer(name: &str) -> bool {
        name.contains("flowformer")
    }

    /// A one-paragraph architecture summary (for `focusflow info`).
    pub fn summary(&self) -> String {
        let mut s = match self.encoder {
            EncoderKind::Basic => format!(
                "feature net / context net: basic encoders {:?}, {:?} norm\n",
                self.feature.layers, self.feature.norm
            ),
            EncoderKind::Twins => "feature net / context net: Twins-SVT-large stages 1-2 \
                 (patch 4 -> 128, LSA 7x7 + GSA sr 8; patch 2 -> 256, LSA 7x7 + GSA sr 4; \
                 PosConv after each stage's first block)\n"
                .to_string(),
        };
        s += &format!(
            "cost encoder: patch 8 -> {} (+ position code), {} latent tokens of {}, \
             {} self-attention layer(s) each with a vertical (7x7 window + 4x4 sub-sampled) \
             layer across pixels (context code {}), {} heads\n",
            self.cost_latent_input_dim,
            self.cost_latent_token_num,
            self.cost_latent_dim,
            self.encoder_depth,
            self.vert_c_dim,
            self.num_heads
        );
        s += &format!(
            "decoder: 9x9 cost window -> query {}, cross-attention to the cost memory, \
             SepConvGRU hidden {}{}, convex upsampling, {} iterations\n",
            self.query_latent_dim,
            self.update.hidden,
            if self.gma { " with GMA" } else { "" },
            self.iters
        );
        if let Some(c) = &self.cce {
            s += &format!(
                "CCE: fusion {}, mask channels {}, fnet + cnet\n",
                c.fusion, c.mask_channels
            );
        }
        s
    }
}
