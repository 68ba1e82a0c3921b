//! The network a run trains or evaluates, with its parameters: one type for every model name
//! of the command line, so training and evaluation code is written once.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use ndarray::{Array4, ArrayD};

use super::config::Config;
use super::save_layout::SaveLayout;
use crate::autograd::params::{Ctx, ParamError, ParamStore, StoredTensor};
use crate::autograd::Var;
use crate::data::keypoints::patterns::{init_mask, MaskModal, PatternParams};
use crate::nets::cce::FusionType;
use crate::nets::flowformer::{self, EncoderKind, FlowFormer, FlowFormerConfig};
use crate::nets::pwcnet::{self, InputConvention, PwcConfig, PwcNet};
use crate::nets::raft::layout::RaftLayout;
use crate::nets::raft::{self, Raft, RaftConfig, RaftInput};

/// A network and its parameters.
pub struct FlowModel {
    /// Command-line name (`raft`, `focusraft`, ...).
    pub name: String,
    /// Parameters and buffers, under the official PyTorch names.
    pub store: ParamStore<f32>,
    net: Net,
    pattern: PatternParams,
    /// The names checkpoints are written under (`TRAIN.SAVE_LAYOUT`, the loaded layout).
    layout: SaveLayout,
}

enum Net {
    Raft(Box<Raft>),
    FlowFormer(Box<FlowFormer>),
    /// PWC-Net / FocusPWC-Net (`sniklaus/pytorch-pwc`, official `ff_pwcnet.py`).
    Pwc(Box<PwcNet>),
}

/// What a forward pass gives the training loop and the evaluation.
pub struct Prediction {
    /// Every full-resolution prediction `[N, 2, H, W]`, earliest first.
    pub flows: Vec<Var<f32>>,
    /// Frame 1's encoder features at 1/8 resolution (for `L_c`).
    pub features: Var<f32>,
    /// PWC-Net's five outputs (finest first, in its convention's unit) for its multi-scale
    /// loss; empty for RAFT and FlowFormer. PWC's `flows` then holds one untracked
    /// full-resolution flow.
    pub multiscale: Vec<Var<f32>>,
    /// PWC-Net's input convention (the unit of `multiscale`); `None` for RAFT and FlowFormer.
    pub convention: Option<InputConvention>,
}

impl FlowModel {
    /// Builds the model of `config.MODEL` with freshly initialized parameters.
    pub fn from_config(config: &Config) -> Result<Self> {
        let m = &config.model;
        let fusion = parse_fusion(&m.fusion_type)?;
        let name = match (m.small, m.name.as_str()) {
            (true, "raft") => "raft-small",
            (true, "focusraft") => "focusraft-small",
            (_, n) => n,
        };
        let encoder: EncoderKind = m
            .encoder
            .parse()
            .map_err(|e| anyhow::anyhow!("MODEL.ENCODER: {e}"))?;
        if encoder != EncoderKind::Basic && !FlowFormerConfig::is_flowformer(name) {
            bail!("MODEL.ENCODER = {encoder}: only FlowFormer and FocusFlowFormer have other encoders than basic");
        }
        let store = ParamStore::new(config.global.seed);
        let net = match name {
            "raft" | "raft-small" | "focusraft" | "focusraft-small" | "focusraft-small-narrow" => {
                // `focusraft` with MODEL.SMALL = true is the official FocusRAFT-small
                let mut cfg = RaftConfig::by_name(name, fusion, m.fuse_cnet)
                    .map_err(|e| anyhow::anyhow!("MODEL.NAME = {name}: {e}"))?;
                if let Some(cce) = cfg.cce.as_mut() {
                    cce.mask_channels = config.train.mask_channel;
                }
                cfg.alternate_corr = m.alternate_corr;
                Net::Raft(Box::new(Raft::new(&store.root(), cfg)))
            }
            n if FlowFormerConfig::is_flowformer(n) => {
                let mut cfg = FlowFormerConfig::by_name(n, fusion)
                    .and_then(|c| c.with_encoder(encoder))
                    .map_err(|e| anyhow::anyhow!("MODEL: {e}"))?;
                if let Some(cce) = cfg.cce.as_mut() {
                    cce.mask_channels = config.train.mask_channel;
                }
                Net::FlowFormer(Box::new(FlowFormer::new(&store.root(), cfg)))
            }
            "pwcnet" | "focuspwc" => {
                let convention = match m.pwc_convention.as_str() {
                    "" => None,
                    c => Some(c.parse().map_err(|e| anyhow::anyhow!("MODEL.PWC_CONVENTION: {e}"))?),
                };
                let warp = match m.pwc_warp.as_str() {
                    "" => None,
                    w => Some(w.parse().map_err(|e| anyhow::anyhow!("MODEL.PWC_WARP: {e}"))?),
                };
                let cfg = if name == "pwcnet" { PwcConfig::pwcnet() } else { PwcConfig::focuspwc(fusion) };
                Net::Pwc(Box::new(PwcNet::new(&store.root(), cfg.with_convention(convention).with_warp(warp))))
            }
            other => bail!("MODEL.NAME: unknown model `{other}` (raft, raft-small, focusraft, focusraft-small, focusraft-small-narrow, pwcnet, focuspwc, flowformer, flowformer-lite, focusflowformer-lite)"),
        };
        if m.fusion_init == "zero" {
            crate::nets::fusion_init::zero_init_fusions(&store)?;
        }
        let pattern = PatternParams {
            modal: parse_modal(&config.train.mask_modal)?,
            mask_channel: config.train.mask_channel,
            mask_dilate: config.train.mask_dilate,
            kernel_size: config.train.kernel_size,
            kernel_sigma: config.train.kernel_sigma,
        };
        let raft_cfg = match &net {
            Net::Raft(r) => Some(r.config()),
            _ => None,
        };
        let layout = SaveLayout::new(&config.train.save_layout, name, raft_cfg)?;
        Ok(FlowModel {
            name: name.to_string(),
            store,
            net,
            pattern,
            layout,
        })
    }

    /// Whether the network takes a key-point mask (a FocusFlow variant).
    pub fn uses_mask(&self) -> bool {
        match &self.net {
            Net::Raft(r) => r.config().cce.is_some(),
            Net::FlowFormer(f) => f.config().cce.is_some(),
            Net::Pwc(p) => p.is_focus(),
        }
    }

    /// Loads `path` strictly; a state-dict mismatch becomes one line naming the file, a
    /// missing and an unexpected key, and the fix ([`super::weights_check::explain`]).
    pub fn load_strict(&self, path: &Path) -> Result<()> {
        let err = match self.load(path, true) {
            Ok(_) => return Ok(()),
            Err(e) => e,
        };
        let report = err
            .chain()
            .find_map(|c| match c.downcast_ref::<ParamError>() {
                Some(ParamError::Mismatch { report, .. }) => Some(report.as_ref().clone()),
                _ => None,
            });
        match report {
            Some(r) => bail!("{}", super::weights_check::explain(&r, &self.name, path)),
            None => Err(err),
        }
    }

    /// Loads weights in the paper's fine-tuning modes. `strict` demands every tensor (loading a
    /// model's own checkpoint); otherwise the tensors present are loaded (RAFT weights into a
    /// FocusRAFT's FFE, context FFE and updater), the CFE and fusion keep their
    /// initialization, and the names loaded are returned.
    ///
    /// Non-strict loading is the official `load_model(path, flag="all", strict=False)`
    /// (`ff-raft/FF_RAFT_Core/raft.py`, run for `MODEL.LOAD_MODULE`): PyTorch's
    /// `load_state_dict(strict=False)` ignores missing and unexpected names but raises on a
    /// tensor of another shape, so e.g. RAFT-small weights (narrow `SmallEncoder`s) do not
    /// load into the official FocusRAFT-small (full-width encoders) there, and are refused
    /// here. A file refused (tensors of another shape or type, names none of which fit, or
    /// names outside the model and its FocusFlow branch) leaves the model as it was: never
    /// loaded partly. A plain RAFT remembers the layout of the file it loaded
    /// ([`FlowModel::save_layout`]).
    pub fn load(&self, path: &Path, strict: bool) -> Result<Vec<String>> {
        let context = || format!("loading {} into {}", path.display(), self.name);
        let before = (!strict).then(|| self.store.state_dict());
        let mut layout = None;
        let report = match &self.net {
            Net::Raft(r) => raft::weights::read_weights(path).and_then(|tensors| {
                layout = Some(RaftLayout::detect(tensors.keys().map(String::as_str)));
                let source = path.display().to_string();
                raft::weights::load_state_dict_with(
                    &self.store,
                    r.config(),
                    tensors,
                    &source,
                    strict,
                )
            }),
            Net::Pwc(_) => pwcnet::weights::load_weights(&self.store, path, strict),
            Net::FlowFormer(_) => flowformer::load_weights_with(&self.store, path, strict),
        }
        .with_context(context)?;
        let Some(before) = before else {
            self.layout.note_loaded(layout);
            return Ok(self.store.names());
        };
        if let Some(why) = super::weights_check::refusal(&report) {
            // put back what the load copied: a refused file changes nothing
            self.store
                .load_tensors(before, true, "the model's own state", |n| {
                    Some(n.to_string())
                })
                .context("restoring the model after a refused load")?;
            bail!(
                "{}: does not fit `{}` ({}): {why}; nothing loaded",
                path.display(),
                self.name,
                if report.shape_mismatch.is_empty() {
                    "MODEL.LOAD_MODULE"
                } else {
                    "as the official load_model(strict=False), where PyTorch raises on a size \
                     mismatch"
                }
            );
        }
        self.layout.note_loaded(layout);
        let missing: std::collections::BTreeSet<_> = report.missing.iter().cloned().collect();
        Ok(self
            .store
            .names()
            .into_iter()
            .filter(|n| !missing.contains(n))
            .collect())
    }

    /// The tensors under the names of the official model's `state_dict()`, as `focusflow
    /// train` writes them to `weights.safetensors`: PyTorch's
    /// `model.load_state_dict(state_dict, strict=True)` takes them as they are.
    /// - RAFT family: [`FlowModel::save_layout`]'s names ([`RaftLayout`]): the official
    ///   `FF_RAFT_FUSION`'s (`flow_net.` prefix, shortcut norms as `norm3` / `norm4` and
    ///   `downsample.1`), or for plain RAFT torchvision's or princeton-vl's.
    /// - FlowFormer: the decoder's GMA `RelPosEmb` registers its constant index table
    ///   `rel_ind` as a (persistent) buffer; it is computed here and written with the rest.
    /// - PWC-Net / FocusPWC: the store's names are `FF_PWCNET`'s / pytorch-pwc's.
    ///
    /// Reading the file back ([`FlowModel::load`]) strips the prefix, takes either copy of a
    /// shortcut norm and skips `rel_ind`; files of the store's own names load as before.
    pub fn official_state_dict(&self) -> BTreeMap<String, StoredTensor> {
        match &self.net {
            Net::Raft(r) => self.layout.get().state_dict(&self.store, r.config()),
            Net::FlowFormer(_) => flowformer::official_state_dict(&self.store),
            Net::Pwc(_) => self.store.state_dict(),
        }
    }

    /// The layout [`FlowModel::official_state_dict`] writes: `TRAIN.SAVE_LAYOUT`, or the
    /// layout of the file last loaded into a plain RAFT, or `focusflow`.
    pub fn save_layout(&self) -> RaftLayout {
        self.layout.get()
    }

    /// `MODEL.FREEZE_MODULE` (prompt tuning) as the official `FF_RAFT_FUSION.freeze_self`
    /// (`ff-raft/FF_RAFT_Core/ff_raft.py` -> `raft.py` -> `parallel_fusion.py`, `update.py`):
    /// frozen are each encoder's `conv1`, `norm1`, `layer1..3`, `conv2` and the updater's
    /// motion encoder and GRU; the CFE, the fusion units, the flow head and the upsampling-mask
    /// head train ([`raft::training::PromptTune::Official`]). The official code freezes whether
    /// or not `LOAD_MODULE` is set, and so does this. Two official crashes are given the same
    /// rule here: with `FUSE_CNET = false` the plain `cnet` has no `freeze_self`
    /// (AttributeError; here it is frozen whole), and RAFT-small's `SmallUpdateBlock` has none
    /// either (here its encoder and GRU are frozen, its flow head trains). Returns the number
    /// of tensors frozen; other nets are an error (the official `ff-pwcnet` and
    /// `ff-flowformer` never read `FREEZE_MODULE`, and plain RAFT's `FF_RAFT_FUSION` ignores it).
    pub fn freeze_for_prompt_tuning(&self) -> Result<usize> {
        match &self.net {
            Net::Raft(r) if r.config().cce.is_some() => {
                Ok(raft::training::freeze_for_prompt_tuning(
                    &self.store,
                    raft::training::PromptTune::Official,
                ))
            }
            _ => bail!(
                "MODEL.FREEZE_MODULE: prompt tuning applies to focusraft and focusraft-small only \
                 (the official code freezes only FF_RAFT_FUSION's parallel fusion; {} has {})",
                self.name,
                if self.uses_mask() {
                    "no official freezing"
                } else {
                    "no condition encoder to train"
                }
            ),
        }
    }

    /// `MODEL.LOAD_MODULE_TO_BRANCH`: the condition branch starts as a copy of the frame
    /// encoder. RAFT: [`raft::training::copy_ffe_to_cfe`] (the official `copy_to_branch`:
    /// `conv1`, `layer1..3`, `conv2`, not `norm1`). FocusPWC: the same copy of
    /// `netExtractor.netOne..netSix` into `mask_netOne..mask_netSix` (the official
    /// `ff-pwcnet` has no such switch; this applies the RAFT rule to its pyramid). FlowFormer:
    /// nothing (no official counterpart). Returns the names written; fails when shapes differ.
    pub fn copy_ffe_to_cfe(&self) -> Result<Vec<String>> {
        const PWC_LEVELS: [&str; 6] = ["netOne", "netTwo", "netThr", "netFou", "netFiv", "netSix"];
        let copied = match &self.net {
            Net::Raft(_) => raft::training::copy_ffe_to_cfe(&self.store),
            Net::Pwc(_) => {
                raft::training::copy_modules_to_branch(&self.store, &["netExtractor."], &PWC_LEVELS)
            }
            Net::FlowFormer(_) => Ok(Vec::new()),
        };
        copied.with_context(|| format!("LOAD_MODULE_TO_BRANCH on {}", self.name))
    }

    /// The network's input for images `[N, 3, H, W]` in 0..255 and frame 1's key-point mask
    /// `[N, 1, H, W]` (0/255; required by FocusFlow variants, ignored otherwise): both masks
    /// of the official `init_mask` (`ff_raft.py`; FlowFormer's `transformer.py`), the reference
    /// all 255 for the point patterns and image 2 for `context` and `frame`.
    pub fn input(
        &self,
        img1: &Array4<f32>,
        img2: &Array4<f32>,
        mask1: Option<&Array4<f32>>,
        iters: usize,
    ) -> Result<RaftInput<f32>> {
        let masks = if self.uses_mask() {
            let m = mask1.context("this model needs key-point masks (TRAIN.MASK_TYPE)")?;
            let (pattern, reference) = init_mask(img1, img2, m, &self.pattern)?;
            Some((pattern.into_dyn(), reference.into_dyn()))
        } else {
            None
        };
        let (mask1, mask2) = masks.unzip();
        Ok(RaftInput {
            image1: img1.clone().into_dyn(),
            image2: img2.clone().into_dyn(),
            mask1,
            mask2,
            iters,
            flow_init: None,
        })
    }

    /// The forward pass on [`FlowModel::input`]'s input.
    pub fn predict(
        &self,
        ctx: &Ctx<f32>,
        img1: &Array4<f32>,
        img2: &Array4<f32>,
        mask1: Option<&Array4<f32>>,
        iters: usize,
    ) -> Result<Prediction> {
        let input = self.input(img1, img2, mask1, iters)?;
        match &self.net {
            Net::FlowFormer(f) => {
                let out = f.forward(ctx, &input)?;
                Ok(Prediction {
                    flows: out.predictions,
                    features: out.fmap1,
                    multiscale: Vec::new(),
                    convention: None,
                })
            }
            Net::Pwc(p) => {
                // The net's input convention and test-mode estimate (sides resized to multiples
                // of 64 when they are not, as `FF_PWCNET.preprocess`), with the train-mode
                // `flow_list`.
                let (out, full) = pwcnet::estimate_with_outputs(
                    p,
                    ctx,
                    &input.image1,
                    &input.image2,
                    input.mask1.as_ref().zip(input.mask2.as_ref()),
                )?;
                Ok(Prediction {
                    flows: vec![Var::constant(full)],
                    features: out.features,
                    multiscale: out.flows,
                    convention: Some(p.config().convention),
                })
            }
            Net::Raft(r) => {
                // Outside training only the final flow is used: skip upsampling the others.
                let out = if ctx.is_training() {
                    r.forward(ctx, &input)?
                } else {
                    r.forward_final(ctx, &input)?
                };
                Ok(Prediction {
                    flows: out.predictions,
                    features: out.fmap1,
                    multiscale: Vec::new(),
                    convention: None,
                })
            }
        }
    }
}

/// Parses `MODEL.FUSION_TYPE`.
pub fn parse_fusion(s: &str) -> Result<FusionType> {
    s.parse::<FusionType>()
        .map_err(|e| anyhow::anyhow!("MODEL.FUSION_TYPE: {e}"))
}

/// Parses `TRAIN.MASK_MODAL` (the official spellings).
pub fn parse_modal(s: &str) -> Result<MaskModal> {
    Ok(match s {
        "point" => MaskModal::Point,
        "neighborE" => MaskModal::NeighborE,
        "neighborG" => MaskModal::NeighborG,
        "context" => MaskModal::Context,
        "frame" => MaskModal::Frame,
        other => bail!("TRAIN.MASK_MODAL: unknown pattern `{other}`"),
    })
}

/// `[N, C, H, W]` view of a dynamic array known to be 4-D.
pub fn as4(a: ArrayD<f32>) -> Array4<f32> {
    a.into_dimensionality().expect("a 4-D array")
}

#[cfg(test)]
#[path = "model_tests.rs"]
mod tests;
