//! RAFT (Teed & Deng 2020) and FocusRAFT, numerically as the reference code
//! (princeton-vl/RAFT `core/raft.py`, FocusFlow's `ff-raft/FF_RAFT_Core/raft.py`).
//!
//! `forward`: images 0..255 -> `2 x / 255 - 1`; feature net on both frames; all-pairs
//! correlation pyramid (or the on-the-fly variant); context net on frame 1 split into
//! `tanh(net)` and `relu(inp)`; `iters` refinements of `coords1` (detached at the start of
//! every iteration, as the reference), each prediction upsampled (convex, or bilinear for
//! raft-small). FocusRAFT replaces both encoders by Condition Control Encoders fed with the
//! query mask (frame 1) and the reference mask (frame 2), both normalised to [-1, 1]: all 255
//! for the point patterns, image 2 for `context` and `frame` (the official `init_mask` in
//! `ff-raft/FF_RAFT_Core/ff_raft.py`).
//!
//! Any image size that is a positive multiple of 8 is accepted (torchvision refuses sizes
//! under 128x128): pyramid levels of side 1 or 0 contribute zero correlation features, which
//! is what the official code computes for side 1 (see [`corr`]).
//!
//! Measured (1 x 368 x 496, 12 iterations, inference, peak RSS of `focusflow infer`): all-pairs
//! 198 MB, on-the-fly 193 MB; at 736 x 992: all-pairs 1.84 GB, on-the-fly 0.65 GB.

mod config;
pub mod corr;
mod corr_fly;
mod gru;
mod input;
pub mod layout;
pub mod torchvision_names;
pub mod training;
pub mod update;
pub mod upsample;
pub mod weights;

pub use config::{CceConfig, RaftConfig};
pub use corr::CorrPyramid;
pub use corr_fly::OnTheFlyCorr;
pub(crate) use input::{validate_input, validate_input_sized};

use ndarray::{ArrayD, IxDyn};

use crate::autograd::params::{Ctx, VarBuilder};
use crate::autograd::{Float, Var};
use crate::nets::cce::Cce;
use crate::nets::encoders::{FeatureEncoder, StagedEncoder};
use crate::nets::layers::NormKind;
use update::UpdateBlock;

/// Invalid input to [`Raft::forward`].
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RaftError {
    #[error("{what} must be [B, {channels}, H, W], got {shape:?}")]
    BadShape {
        what: &'static str,
        channels: String,
        shape: Vec<usize>,
    },
    #[error("image1 {a:?} and image2 {b:?} differ in shape")]
    PairMismatch { a: Vec<usize>, b: Vec<usize> },
    #[error("image height and width must be positive multiples of 8, got {h}x{w}")]
    NotDivisibleBy8 { h: usize, w: usize },
    #[error("image height and width must be at least {min} for this encoder, got {h}x{w}")]
    TooSmall { h: usize, w: usize, min: usize },
    #[error("{0}")]
    Mask(String),
    #[error("iters must be at least 1")]
    NoIterations,
}

/// The inputs of one forward pass (arrays: inputs are never differentiated).
pub struct RaftInput<F: Float> {
    /// `[B, 3, H, W]`, values 0..255.
    pub image1: ArrayD<F>,
    pub image2: ArrayD<F>,
    /// FocusRAFT's key-point mask of frame 1, `[B, 1 or MASK_CHANNEL, H, W]`, 0..255, with the
    /// input pattern (point, neighbor-E, ...) already applied.
    pub mask1: Option<ArrayD<F>>,
    /// The reference mask of frame 2 as the official `init_mask` builds it (0..255, same shape
    /// rules as `mask1`): image 2 for the `context` and `frame` patterns. `None` is the all-255
    /// mask of the `point`, `neighborE` and `neighborG` patterns.
    pub mask2: Option<ArrayD<F>>,
    pub iters: usize,
    /// Warm start `[B, 2, H/8, W/8]` (added to `coords1`).
    pub flow_init: Option<ArrayD<F>>,
}

/// Everything a forward pass produces: every prediction plus the intermediates the parity
/// tests check.
pub struct RaftOutput<F: Float> {
    /// Upsampled flow after every iteration, `[B, 2, H, W]` (the sequence loss's input);
    /// only the last one from [`Raft::forward_final`].
    pub predictions: Vec<Var<F>>,
    /// `coords1 - coords0` after every iteration, `[B, 2, H/8, W/8]`.
    pub lowres: Vec<Var<F>>,
    pub fmap1: Var<F>,
    pub fmap2: Var<F>,
    /// The context net's output before the split.
    pub context: Var<F>,
    /// Correlation features of the first lookup.
    pub corr_first: Var<F>,
    /// The hidden state after the first iteration.
    pub net_first: Var<F>,
}

/// The normalised masks `(query, reference)` of a net with a CCE (`None` without one).
pub(crate) type Masks<F> = Option<(ArrayD<F>, ArrayD<F>)>;

/// An encoder, plain or conditioned.
#[derive(Clone, Debug)]
pub(crate) enum Encoder {
    Plain(Box<FeatureEncoder>),
    Cce(Box<Cce<FeatureEncoder>>),
}

impl Encoder {
    pub(crate) fn new<F: Float>(
        vb: &VarBuilder<F>,
        cfg: &crate::nets::encoders::EncoderConfig,
        cce: Option<&CceConfig>,
    ) -> Self {
        let ffe = FeatureEncoder::new(vb, cfg, "");
        match cce {
            None => Encoder::Plain(Box::new(ffe)),
            Some(c) => {
                let mut mcfg = cfg.clone();
                mcfg.in_channels = c.mask_channels;
                let cfe = FeatureEncoder::new(vb, &mcfg, "mask_");
                Encoder::Cce(Box::new(Cce::new(vb, ffe, cfe, c.fusion)))
            }
        }
    }

    pub(crate) fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        x: &Var<F>,
        mask: Option<&Var<F>>,
    ) -> Var<F> {
        match (self, mask) {
            (Encoder::Plain(e), _) => e.forward(ctx, x),
            (Encoder::Cce(c), Some(m)) => c.forward(ctx, x, m),
            (Encoder::Cce(_), None) => panic!("Raft: a CCE encoder needs a mask (validated)"),
        }
    }
}

/// RAFT / RAFT-small / FocusRAFT.
#[derive(Clone, Debug)]
pub struct Raft {
    cfg: RaftConfig,
    fnet: Encoder,
    cnet: Encoder,
    update_block: UpdateBlock,
}

/// `coords_grid`: `[B, 2, h, w]` with channel 0 = x, channel 1 = y.
pub(crate) fn coords_grid<F: Float>(b: usize, h: usize, w: usize) -> ArrayD<F> {
    ArrayD::from_shape_fn(IxDyn(&[b, 2, h, w]), |ix| {
        F::cast(if ix[1] == 0 { ix[3] } else { ix[2] } as f64)
    })
}

/// `2 * (x / 255) - 1`, in that order (as the reference, for bit-equal inputs).
pub(crate) fn normalize<F: Float>(x: &ArrayD<F>) -> ArrayD<F> {
    let (c255, two, one) = (F::cast(255.0), F::cast(2.0), F::one());
    x.mapv(|v| two * (v / c255) - one)
}

impl Raft {
    /// Registers every tensor under `vb` with the official names.
    pub fn new<F: Float>(vb: &VarBuilder<F>, cfg: RaftConfig) -> Self {
        let cce = cfg.cce.as_ref();
        let fnet = Encoder::new(&vb.pp("fnet"), &cfg.feature, cce);
        let cnet_cce = cce.filter(|c| c.fuse_cnet);
        let cnet = Encoder::new(&vb.pp("cnet"), &cfg.context, cnet_cce);
        let update_block = UpdateBlock::new(&vb.pp("update_block"), &cfg.update);
        Raft {
            cfg,
            fnet,
            cnet,
            update_block,
        }
    }

    pub fn config(&self) -> &RaftConfig {
        &self.cfg
    }

    /// Checks shapes; returns the masks `(query, reference)` normalised, if the net has a CCE.
    fn validate<F: Float>(&self, input: &RaftInput<F>) -> Result<Masks<F>, RaftError> {
        validate_input(input, self.cfg.cce.as_ref())
    }

    /// Runs RAFT, upsampling every iteration's flow (the sequence loss needs them all).
    /// Errors on invalid input shapes; never panics on them.
    pub fn forward<F: Float>(
        &self,
        ctx: &Ctx<F>,
        input: &RaftInput<F>,
    ) -> Result<RaftOutput<F>, RaftError> {
        self.run(ctx, input, true)
    }

    /// As [`Raft::forward`], but only the last iteration's flow is upsampled, so
    /// `predictions` has one entry (inference: the reference computes the mask head and
    /// convex upsampling every iteration and throws all but the last away; the last is the
    /// same either way).
    ///
    /// Inferring the flow of a pair, here with FocusRAFT, which also takes frame 1's key-point
    /// mask (RAFT and RAFT-small take `mask1: None`); a no-grad tape records nothing:
    ///
    /// ```
    /// use focusflow::autograd::params::ParamStore;
    /// use focusflow::autograd::Tape;
    /// use focusflow::nets::raft::{CceConfig, Raft, RaftConfig, RaftInput};
    /// use ndarray::{ArrayD, IxDyn};
    ///
    /// let store = ParamStore::<f32>::new(0);
    /// let net = Raft::new(&store.root(), RaftConfig::focusraft(CceConfig::default()));
    /// // (load trained weights here: `nets::raft::weights::load_weights`)
    ///
    /// // Frames `[B, 3, H, W]` with values 0..255 (H, W multiples of 8); frame 2 is frame 1
    /// // moved one pixel to the right.
    /// let (h, w) = (64, 64);
    /// let texture = |x: usize, y: usize| ((x * 37 + y * 91) % 255) as f32;
    /// let image1 = ArrayD::from_shape_fn(IxDyn(&[1, 3, h, w]), |i| texture(i[3], i[2]));
    /// let image2 = ArrayD::from_shape_fn(IxDyn(&[1, 3, h, w]), |i| texture(i[3] + 63, i[2]));
    /// // Frame 1's mask: 255 at the key points (`data::keypoints::detect::detect_mask`).
    /// let mut mask1 = ArrayD::<f32>::zeros(IxDyn(&[1, 1, h, w]));
    /// mask1[[0, 0, 20, 30]] = 255.0;
    ///
    /// let input = RaftInput {
    ///     image1,
    ///     image2,
    ///     mask1: Some(mask1),
    ///     mask2: None,
    ///     iters: 2,
    ///     flow_init: None,
    /// };
    /// let tape = Tape::no_grad();
    /// let ctx = store.ctx(&tape, false);
    /// let out = net.forward_final(&ctx, &input).unwrap();
    /// let flow = out.predictions[0].value(); // [1, 2, H, W]: (u, v) per pixel
    /// assert_eq!(flow.shape(), &[1, 2, h, w]);
    /// assert!(flow.iter().all(|v| v.is_finite()));
    /// assert!(tape.is_empty());
    ///
    /// // Bad input is an error, never a panic: sizes must be multiples of 8.
    /// let odd = RaftInput {
    ///     image1: ArrayD::zeros(IxDyn(&[1, 3, 60, 64])),
    ///     image2: ArrayD::zeros(IxDyn(&[1, 3, 60, 64])),
    ///     mask1: None,
    ///     mask2: None,
    ///     iters: 1,
    ///     flow_init: None,
    /// };
    /// assert!(net.forward_final(&ctx, &odd).is_err());
    /// ```
    pub fn forward_final<F: Float>(
        &self,
        ctx: &Ctx<F>,
        input: &RaftInput<F>,
    ) -> Result<RaftOutput<F>, RaftError> {
        self.run(ctx, input, false)
    }

    fn run<F: Float>(
        &self,
        ctx: &Ctx<F>,
        input: &RaftInput<F>,
        upsample_all: bool,
    ) -> Result<RaftOutput<F>, RaftError> {
        let masks = self.validate(input)?;
        let s = input.image1.shape();
        let (n, h8, w8) = (s[0], s[2] / 8, s[3] / 8);
        let im1 = Var::constant(normalize(&input.image1));
        let im2 = Var::constant(normalize(&input.image2));
        let (m1, m2) = match masks {
            Some((a, b)) => (Some(Var::constant(a)), Some(Var::constant(b))),
            None => (None, None),
        };
        let (fmap1, fmap2) = self.features(ctx, &im1, &im2, m1.as_ref(), m2.as_ref());
        let corr_fn = CorrFn::new(&fmap1, &fmap2, &self.cfg);
        let context = self.cnet.forward(
            ctx,
            &im1,
            if self.cfg.fuses_cnet() {
                m1.as_ref()
            } else {
                None
            },
        );
        let (hdim, cdim) = (self.cfg.update.hidden, self.cfg.update.context_dim);
        let parts = context.split(1, &[hdim, cdim]);
        let mut net = parts[0].tanh();
        let inp = parts[1].relu();

        let coords0 = coords_grid::<F>(n, h8, w8);
        let mut coords1 = match &input.flow_init {
            Some(f) => &coords0 + f,
            None => coords0.clone(),
        };
        let c0 = Var::constant(coords0.clone());
        let (mut predictions, mut lowres) = (Vec::new(), Vec::new());
        let (mut corr_first, mut net_first) = (None, None);
        for it in 0..input.iters {
            let upsample = upsample_all || it + 1 == input.iters;
            let corr = corr_fn.lookup(&coords1);
            let flow = Var::constant(&coords1 - &coords0);
            let (next, up_mask, delta) =
                self.update_block
                    .forward_with(ctx, (&net, &inp), &corr, &flow, upsample);
            net = next;
            let c1 = Var::constant(coords1).add(&delta);
            let flow_lr = c1.sub(&c0);
            if upsample {
                predictions.push(match &up_mask {
                    Some(m) => upsample::convex_upsample(&flow_lr, m),
                    None => upsample::upflow8(&flow_lr),
                });
            }
            corr_first.get_or_insert(corr);
            net_first.get_or_insert_with(|| net.clone());
            coords1 = c1.value().clone();
            lowres.push(flow_lr);
        }
        Ok(RaftOutput {
            predictions,
            lowres,
            fmap1,
            fmap2,
            context,
            corr_first: corr_first.expect("iters >= 1"),
            net_first: net_first.expect("iters >= 1"),
        })
    }

    /// The feature net on both frames: one batched call (`fnet([image1, image2])`) unless
    /// BatchNorm in training mode makes the batch composition matter (the official FocusRAFT
    /// then encodes the frames separately).
    fn features<F: Float>(
        &self,
        ctx: &Ctx<F>,
        im1: &Var<F>,
        im2: &Var<F>,
        m1: Option<&Var<F>>,
        m2: Option<&Var<F>>,
    ) -> (Var<F>, Var<F>) {
        let separate =
            self.cfg.cce.is_some() && ctx.is_training() && self.cfg.feature.norm == NormKind::Batch;
        if separate {
            return (
                self.fnet.forward(ctx, im1, m1),
                self.fnet.forward(ctx, im2, m2),
            );
        }
        let n = im1.shape()[0];
        let x = Var::concat(&[im1, im2], 0);
        let m = match (m1, m2) {
            (Some(a), Some(b)) => Some(Var::concat(&[a, b], 0)),
            _ => None,
        };
        let f = self.fnet.forward(ctx, &x, m.as_ref());
        let parts = f.split(0, &[n, n]);
        (parts[0].clone(), parts[1].clone())
    }
}

/// The correlation block in use.
enum CorrFn<F: Float> {
    AllPairs(CorrPyramid<F>),
    OnTheFly(OnTheFlyCorr<F>),
}

impl<F: Float> CorrFn<F> {
    fn new(f1: &Var<F>, f2: &Var<F>, cfg: &RaftConfig) -> Self {
        if cfg.alternate_corr {
            CorrFn::OnTheFly(OnTheFlyCorr::new(f1, f2, cfg.corr_levels, cfg.corr_radius))
        } else {
            CorrFn::AllPairs(CorrPyramid::new(f1, f2, cfg.corr_levels, cfg.corr_radius))
        }
    }

    fn lookup(&self, coords: &ArrayD<F>) -> Var<F> {
        match self {
            CorrFn::AllPairs(c) => c.lookup(coords),
            CorrFn::OnTheFly(c) => c.lookup(coords),
        }
    }
}
