//! PWC-Net (Sun et al. 2018) as sniklaus/pytorch-pwc `run.py`, and FocusPWC-Net as the
//! official FocusFlow `core/models/ff-pwcnet/PWCNet_Core/ff_pwcnet.py`, with their state_dict
//! names (`netExtractor.netOne.0.weight`, `netSix.netOne.0.weight`, ...,
//! `netRefiner.netMain.0.weight`), so `network-default.pytorch` and FocusPWC checkpoints load
//! (and NVlabs `PWCDCNet` checkpoints, renamed by [`weights`]). The feature warp is the
//! net's [`Warp`]: NVlabs's exact one for `pwcnet`, the official FocusPWC one for `focuspwc`.
//!
//! [`PwcNet::forward`] takes images already in the net's [`InputConvention`] (sniklaus: BGR
//! / 255, flows in units of 20 px; official FocusPWC: RGB 0..255, flows in pixels), height
//! and width multiples of 64; [`estimate`] takes RGB 0..255 of any size and returns pixels.

pub mod backwarp;
pub mod convention;
pub mod correlation;
pub mod decoder;
pub mod extractor;
pub mod refiner;
pub mod weights;

use ndarray::{ArrayD, Axis};

pub use backwarp::Warp;
pub use convention::{InputConvention, PwcConfig};

use crate::autograd::ops::resize_bilinear;
use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use decoder::{Decoder, Estimate};
use extractor::Extractor;
use refiner::Refiner;

/// Invalid input to [`PwcNet::forward`].
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PwcError {
    #[error("{what} must be [B, 3, H, W] with H, W positive multiples of 64, got {shape:?}")]
    BadShape {
        what: &'static str,
        shape: Vec<usize>,
    },
    #[error("FocusPWC-Net needs both masks; PWC-Net takes none")]
    MaskMismatch,
}

/// All five flows, finest first (as `flow_list` of `ff_pwcnet.py`): level two (refined),
/// three, four, five, six; in the unit of [`InputConvention::flow_unit`].
pub struct PwcOutput<F: Float> {
    pub flows: Vec<Var<F>>,
    /// Frame one's level-three features (1/8 resolution, 64 channels).
    pub features: Var<F>,
}

#[derive(Clone, Debug)]
pub struct PwcNet {
    config: PwcConfig,
    extractor: Extractor,
    decoders: Vec<Decoder>,
    refiner: Refiner,
}

impl PwcNet {
    /// Registers PWC-Net at the root of `vb`; `config.fusion` makes it FocusPWC-Net.
    pub fn new<F: Float>(vb: &VarBuilder<F>, config: PwcConfig) -> Self {
        let names = ["netTwo", "netThr", "netFou", "netFiv", "netSix"];
        PwcNet {
            config,
            extractor: Extractor::new(&vb.pp("netExtractor"), config.fusion),
            decoders: (2..=6)
                .map(|l| Decoder::new(&vb.pp(names[l - 2]), l))
                .collect(),
            refiner: Refiner::new(&vb.pp("netRefiner")),
        }
    }

    pub fn config(&self) -> PwcConfig {
        self.config
    }

    pub fn is_focus(&self) -> bool {
        self.extractor.is_focus()
    }

    /// `Network.forward(tenOne, tenTwo)` (FocusPWC: with `mask1`, `mask2` `[B, 3, H, W]`
    /// already through `init_mask`, e.g. the key-point mask 0..255 and an all-255 mask).
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        image1: &Var<F>,
        image2: &Var<F>,
        masks: Option<(&Var<F>, &Var<F>)>,
    ) -> Result<PwcOutput<F>, PwcError> {
        for (what, v) in [("image1", image1), ("image2", image2)] {
            let s = v.shape();
            let ok = s.len() == 4 && s[1] == 3 && s[2] > 0 && s[3] > 0;
            if !ok || s[2] % 64 != 0 || s[3] % 64 != 0 || s != image1.shape() {
                return Err(PwcError::BadShape {
                    what,
                    shape: s.to_vec(),
                });
            }
        }
        if masks.is_some() != self.is_focus() {
            return Err(PwcError::MaskMismatch);
        }
        if let Some((m1, m2)) = masks {
            for (what, m) in [("mask1", m1), ("mask2", m2)] {
                if m.shape() != image1.shape() {
                    return Err(PwcError::BadShape {
                        what,
                        shape: m.shape().to_vec(),
                    });
                }
            }
        }
        let f1 = self.extractor.forward(ctx, image1, masks.map(|m| m.0));
        let f2 = self.extractor.forward(ctx, image2, masks.map(|m| m.1));
        let mut estimate: Option<Estimate<F>> = None;
        let mut flows = Vec::with_capacity(5);
        for dec in self.decoders.iter().rev() {
            let l = dec.level();
            let e = dec.forward(
                ctx,
                &f1[l - 1],
                &f2[l - 1],
                estimate.as_ref(),
                self.config.warp,
            );
            flows.insert(0, e.flow.clone());
            estimate = Some(e);
        }
        let last = estimate.expect("five decoders ran");
        flows[0] = last.flow.add(&self.refiner.forward(ctx, &last.feat));
        Ok(PwcOutput {
            flows,
            features: f1[2].clone(),
        })
    }
}

/// The references' test mode on RGB images 0..255 `[B, 3, H, W]` (masks as `init_mask`
/// makes them, `[B, 3, H, W]` 0..255): the images put in the net's [`InputConvention`],
/// images and masks resized bilinearly to multiples of 64, the network run, then
/// `flow_unit * interpolate(level-2 flow, (H, W))` with each component rescaled by `W / W64`,
/// `H / H64` (sniklaus `estimate`; official `FF_PWCNET.forward(test_mode=True)`). Returns
/// pixels `[B, 2, H, W]`.
pub fn estimate<F: Float>(
    net: &PwcNet,
    ctx: &Ctx<F>,
    image1: &ArrayD<F>,
    image2: &ArrayD<F>,
    masks: Option<(&ArrayD<F>, &ArrayD<F>)>,
) -> Result<ArrayD<F>, PwcError> {
    Ok(estimate_with_outputs(net, ctx, image1, image2, masks)?.1)
}

/// [`estimate`] that also returns the network's outputs (its five flows, at the resized
/// resolution: the official training-mode `flow_list` for the multi-scale loss). Inputs
/// whose sides are already multiples of 64 are not resized (bilinear to the same size is
/// the identity).
pub fn estimate_with_outputs<F: Float>(
    net: &PwcNet,
    ctx: &Ctx<F>,
    image1: &ArrayD<F>,
    image2: &ArrayD<F>,
    masks: Option<(&ArrayD<F>, &ArrayD<F>)>,
) -> Result<(PwcOutput<F>, ArrayD<F>), PwcError> {
    let s = image1.shape();
    if s.len() != 4 || s[2] == 0 || s[3] == 0 {
        return Err(PwcError::BadShape {
            what: "image1",
            shape: s.to_vec(),
        });
    }
    let (h, w) = (s[2], s[3]);
    let (h64, w64) = (h.div_ceil(64) * 64, w.div_ceil(64) * 64);
    let convention = net.config().convention;
    let prep = |a: &ArrayD<F>| {
        Var::constant(if (h, w) == (h64, w64) {
            a.clone()
        } else {
            resize_bilinear(a, h64, w64, false)
        })
    };
    let masks = masks.map(|(a, b)| (prep(a), prep(b)));
    let out = net.forward(
        ctx,
        &prep(&convention.prepare_image(image1)),
        &prep(&convention.prepare_image(image2)),
        masks.as_ref().map(|(a, b)| (a, b)),
    )?;
    let mut flow = resize_bilinear(out.flows[0].value(), h, w, false);
    let unit = convention.flow_unit();
    let (sx, sy) = (unit * w as f64 / w64 as f64, unit * h as f64 / h64 as f64);
    flow.index_axis_mut(Axis(1), 0)
        .mapv_inplace(|v| v * F::cast(sx));
    flow.index_axis_mut(Axis(1), 1)
        .mapv_inplace(|v| v * F::cast(sy));
    Ok((out, flow))
}

#[cfg(test)]
mod tests;
