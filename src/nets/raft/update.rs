//! RAFT's update operator (`core/update.py`): the motion encoder (correlation and flow
//! features), the convolutional GRU (`SepConvGRU` 1x5 then 5x1, or `ConvGRU` 3x3 for
//! raft-small), the flow head (delta flow) and the upsampling-mask head (scaled by 0.25 "to
//! balance gradients").

use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::layers::Conv2d;

use super::gru::GruCell;

/// Which recurrent cell the update block uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GruKind {
    /// `SepConvGRU`: a (1, 5) GRU (`convz1`, `convr1`, `convq1`) then a (5, 1) one (`*2`).
    Separable,
    /// `ConvGRU`: one 3x3 GRU (`convz`, `convr`, `convq`).
    Conv3x3,
}

/// Widths of the update block (torchvision's `_raft` arguments).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UpdateConfig {
    /// `levels * (2r+1)^2`.
    pub corr_planes: usize,
    /// `convc1` (1x1) and optionally `convc2` (3x3) widths.
    pub motion_corr_layers: Vec<usize>,
    /// `convf1` (7x7) and `convf2` (3x3) widths.
    pub motion_flow_layers: [usize; 2],
    /// Motion features incl. the 2 flow channels (`conv` outputs `motion_out - 2`).
    pub motion_out: usize,
    pub context_dim: usize,
    pub hidden: usize,
    pub gru: GruKind,
    pub flow_head_hidden: usize,
    /// Hidden width of the mask head (`None`: raft-small, bilinear upsampling).
    pub mask_hidden: Option<usize>,
}

/// `BasicMotionEncoder` / `SmallMotionEncoder`: `cat[relu(conv(cat[cor, flo])), flow]`.
#[derive(Clone, Debug)]
struct MotionEncoder {
    convc: Vec<Conv2d>,
    convf1: Conv2d,
    convf2: Conv2d,
    conv: Conv2d,
}

impl MotionEncoder {
    fn new<F: Float>(vb: &VarBuilder<F>, cfg: &UpdateConfig) -> Self {
        let mut convc = Vec::new();
        let mut cin = cfg.corr_planes;
        for (i, &c) in cfg.motion_corr_layers.iter().enumerate() {
            let k = if i == 0 { 1 } else { 3 };
            convc.push(Conv2d::same(
                &vb.pp(format!("convc{}", i + 1)),
                cin,
                c,
                (k, k),
            ));
            cin = c;
        }
        let [f1, f2] = cfg.motion_flow_layers;
        MotionEncoder {
            convc,
            convf1: Conv2d::same(&vb.pp("convf1"), 2, f1, (7, 7)),
            convf2: Conv2d::same(&vb.pp("convf2"), f1, f2, (3, 3)),
            conv: Conv2d::same(&vb.pp("conv"), cin + f2, cfg.motion_out - 2, (3, 3)),
        }
    }

    /// The parts `[out, flow]` of the motion features' channel concatenation.
    fn forward<F: Float>(&self, ctx: &Ctx<F>, flow: &Var<F>, corr: &Var<F>) -> [Var<F>; 2] {
        let mut cor = corr.clone();
        for c in &self.convc {
            cor = c.forward_relu(ctx, &cor);
        }
        let flo = self.convf1.forward_relu(ctx, flow);
        let flo = self.convf2.forward_relu(ctx, &flo);
        let out = self.conv.forward_cat_relu(ctx, &[&cor, &flo]);
        [out, flow.clone()]
    }
}

/// The update block: motion encoder, GRU, flow head, optional mask head.
#[derive(Clone, Debug)]
pub struct UpdateBlock {
    encoder: MotionEncoder,
    gru: Vec<GruCell>,
    flow_head: (Conv2d, Conv2d),
    mask: Option<(Conv2d, Conv2d)>,
}

impl UpdateBlock {
    /// Registers `encoder.*`, `gru.*`, `flow_head.*` and `mask.0` / `mask.2` under `vb`.
    pub fn new<F: Float>(vb: &VarBuilder<F>, cfg: &UpdateConfig) -> Self {
        UpdateBlock::with_extra_input(vb, cfg, 0)
    }

    /// As [`UpdateBlock::new`], with `extra` more GRU input channels after the context and
    /// motion features (GMA's aggregated motion features, `GMAUpdateBlock`).
    pub(crate) fn with_extra_input<F: Float>(
        vb: &VarBuilder<F>,
        cfg: &UpdateConfig,
        extra: usize,
    ) -> Self {
        let input = cfg.motion_out + cfg.context_dim + extra;
        let g = vb.pp("gru");
        let gru = match cfg.gru {
            GruKind::Separable => vec![
                GruCell::new(&g, "1", cfg.hidden, input, (1, 5)),
                GruCell::new(&g, "2", cfg.hidden, input, (5, 1)),
            ],
            GruKind::Conv3x3 => vec![GruCell::new(&g, "", cfg.hidden, input, (3, 3))],
        };
        let fh = vb.pp("flow_head");
        let mask = cfg.mask_hidden.map(|mh| {
            let m = vb.pp("mask");
            (
                Conv2d::same(&m.pp(0), cfg.hidden, mh, (3, 3)),
                Conv2d::same(&m.pp(2), mh, 64 * 9, (1, 1)),
            )
        });
        UpdateBlock {
            encoder: MotionEncoder::new(&vb.pp("encoder"), cfg),
            gru,
            flow_head: (
                Conv2d::same(&fh.pp("conv1"), cfg.hidden, cfg.flow_head_hidden, (3, 3)),
                Conv2d::same(&fh.pp("conv2"), cfg.flow_head_hidden, 2, (3, 3)),
            ),
            mask,
        }
    }

    /// One refinement: returns `(net', up_mask, delta_flow)`.
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        net: &Var<F>,
        inp: &Var<F>,
        corr: &Var<F>,
        flow: &Var<F>,
    ) -> (Var<F>, Option<Var<F>>, Var<F>) {
        self.forward_with(ctx, (net, inp), corr, flow, true)
    }

    /// As [`UpdateBlock::forward`]; the mask head runs only when `want_mask` (its output
    /// feeds nothing but the upsampling).
    pub fn forward_with<F: Float>(
        &self,
        ctx: &Ctx<F>,
        (net, inp): (&Var<F>, &Var<F>),
        corr: &Var<F>,
        flow: &Var<F>,
        want_mask: bool,
    ) -> (Var<F>, Option<Var<F>>, Var<F>) {
        let [out, flow] = self.encoder.forward(ctx, flow, corr);
        self.step(ctx, net, &[inp, &out, &flow], want_mask)
    }

    /// `BasicMotionEncoder(flow, corr)`: `[B, motion_out, H, W]`.
    pub(crate) fn motion_features<F: Float>(
        &self,
        ctx: &Ctx<F>,
        flow: &Var<F>,
        corr: &Var<F>,
    ) -> Var<F> {
        let [out, flow] = self.encoder.forward(ctx, flow, corr);
        Var::concat(&[&out, &flow], 1)
    }

    /// The GRU on the input `x` (the parts of `cat[inp, motion, ..]`), then the flow and
    /// mask heads.
    pub(crate) fn step<F: Float>(
        &self,
        ctx: &Ctx<F>,
        net: &Var<F>,
        x: &[&Var<F>],
        want_mask: bool,
    ) -> (Var<F>, Option<Var<F>>, Var<F>) {
        let mut h = net.clone();
        for cell in &self.gru {
            h = cell.forward(ctx, &h, x);
        }
        let (c1, c2) = &self.flow_head;
        let delta = c2.forward(ctx, &c1.forward_relu(ctx, &h));
        let mask = self
            .mask
            .as_ref()
            .filter(|_| want_mask)
            .map(|(m0, m2)| m2.forward(ctx, &m0.forward_relu(ctx, &h)).mul_scalar(0.25));
        (h, mask, delta)
    }
}
